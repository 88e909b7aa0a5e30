"""MPC.update_model: swapping in an updated model equals a fresh MPC."""

import control
import numpy as np
import pytest

import dmdctrl as dc
from mpc_helpers import random_system

SETTINGS = dict(horizon=8, u_max=2.0, y_max=0.6, output_margin=0.02)
# The measurements start above y_max: the working set to carry is PIQP's
# (the default takes such hot steps to the dual method, which carries none).
PIQP_HOT = dict(SETTINGS, hot_start_method="piqp")


def _perturbed(system, seed, size=0.02):
    rng = np.random.default_rng(seed)
    A = system.A + size * rng.standard_normal(system.A.shape)
    return control.ss(A, system.B * 1.05, system.C, 0, system.dt)


def _measurements(system, steps=6, seed=4):
    rng = np.random.default_rng(seed)
    return [system.C @ rng.uniform(0.0, 0.8, system.nstates) for _ in range(steps)]


@pytest.mark.parametrize("settings", [PIQP_HOT, SETTINGS])
def test_control_after_the_swap_equals_a_fresh_mpc(system, reference, settings):
    mpc = dc.MPC(system, **settings)
    mpc.set_target(reference)
    for y in _measurements(system):
        mpc.control(y)
    carried = mpc._tracking.hard.members.copy()
    if settings is PIQP_HOT:
        assert carried.any()                        # a working set to keep
    updated = _perturbed(system, 1)
    target = mpc.update_model(updated)
    np.testing.assert_array_equal(mpc._tracking.hard.members, carried)
    fresh = dc.MPC(updated, **settings)
    expected = fresh.set_target(reference)
    np.testing.assert_allclose(target.x, expected.x, atol=1e-7)
    np.testing.assert_allclose(target.u, expected.u, atol=1e-7)
    np.testing.assert_array_equal(mpc.A, updated.A)
    for y in _measurements(system, seed=9):
        np.testing.assert_allclose(mpc.control(y), fresh.control(y), atol=1e-6)
        assert abs(mpc.last.objective - fresh.last.objective) <= 1e-6 * max(
            1.0, abs(fresh.last.objective))


def test_swap_before_a_target_and_of_a_streamed_model():
    plant = dc.HeatPlant2D(grid_shape=8, length=4.0, alpha=0.5,
                           heater_positions=[[3, 3], [4, 5]],
                           window=((1, 7), (1, 7)))
    u = dc.random_steps(2, 300, hold=10, seed=0)
    images = plant.observe(plant.simulate(u))
    stream = dc.StreamingDMDc(r=4, s=6, buffer_rank=2)
    mpc = dc.MPC(stream.update(images[:151], u[:, :150]), horizon=6, u_max=5.0,
                 y_max=0.3)
    assert mpc.update_model(stream.update(images[150:], u[:, 150:])) is None
    reference = np.full((6, 6), 0.4)                 # beyond y_max: bounds bind
    mpc.set_target(reference)
    fresh = dc.MPC(stream.model, horizon=6, u_max=5.0, y_max=0.3)
    fresh.set_target(reference)
    for frame in images[250::10]:
        np.testing.assert_allclose(mpc.control(frame), fresh.control(frame),
                                   atol=1e-6)


@pytest.mark.parametrize("change, match", [
    (lambda s: random_system(5, r=5), "model has states 5"),
    (lambda s: random_system(5, q=3), "model has inputs 3"),
    (lambda s: random_system(5, p=20), "model has outputs 20"),
    (lambda s: control.ss(s.A, s.B, s.C, 0, 0.5), "model has dt 0.5")])
def test_a_model_of_other_sizes_is_refused(system, reference, change, match):
    mpc = dc.MPC(system, **SETTINGS)
    mpc.set_target(reference)
    with pytest.raises(ValueError, match=match):
        mpc.update_model(change(system))
    np.testing.assert_array_equal(mpc.A, system.A)   # nothing swapped


def test_image_shape_and_estimator_are_checked():
    basis = np.linalg.qr(np.random.default_rng(0).standard_normal((6, 2)))[0]
    model = dc.DMDcModel(A=np.diag([0.9, 0.5]), B=np.ones((2, 1)), basis=basis,
                         image_shape=(2, 3))
    mpc = dc.MPC(model, horizon=4)
    other = dc.DMDcModel(A=model.A, B=model.B, basis=basis, image_shape=(3, 2))
    with pytest.raises(ValueError, match=r"model has image shape \(3, 2\)"):
        mpc.update_model(other)
    filtered = dc.MPC(model, horizon=4, disturbance="output")
    with pytest.raises(ValueError, match="estimator"):
        filtered.update_model(model)
