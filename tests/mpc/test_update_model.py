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


def test_image_shape_is_checked():
    basis = np.linalg.qr(np.random.default_rng(0).standard_normal((6, 2)))[0]
    model = dc.DMDcModel(A=np.diag([0.9, 0.5]), B=np.ones((2, 1)), basis=basis,
                         image_shape=(2, 3))
    mpc = dc.MPC(model, horizon=4)
    other = dc.DMDcModel(A=model.A, B=model.B, basis=basis, image_shape=(3, 2))
    with pytest.raises(ValueError, match=r"model has image shape \(3, 2\)"):
        mpc.update_model(other)


# ----------------------------------------------------- with an estimator
DISTURBANCES = ["input", "output", "input_gain", "combined"]
# A reachable reference whose target sits on y_max (row bounds bind).
BOUNDED = dict(horizon=8, u_min=-2.0, u_max=2.0, y_min=-1.0, y_max=0.6,
               output_margin=0.02)


def _reachable_reference(system, u_s=(0.3, -0.2)):
    G = np.linalg.solve(np.eye(system.nstates) - system.A, system.B)
    return system.C @ G @ np.asarray(u_s) + 0.01


def _rotated(system, seed):
    """The same model in the basis C Q (Q orthogonal)."""
    Q = np.linalg.qr(np.random.default_rng(seed).standard_normal(
        (system.nstates,) * 2))[0]
    return control.ss(Q.T @ system.A @ Q, Q.T @ system.B, system.C @ Q, 0,
                      system.dt), Q


def _run(system, mpcs, steps, seed=5, swap=None):
    """Close the loop on a plant with weak heaters and a load; `swap` (step,
    callable) swaps in a model before that step.  Returns each MPC's inputs."""
    rng, x = np.random.default_rng(seed), np.zeros(system.nstates)
    inputs = [[] for _ in mpcs]
    for k in range(steps):
        y = system.C @ x + 1e-3 * rng.standard_normal(system.noutputs)
        if swap is not None and k == swap[0]:
            swap[1]()
        for mpc, record in zip(mpcs, inputs):
            record.append(mpc.control(y))
        x = system.A @ x + system.B @ (np.array([0.9, 1.1]) * inputs[0][-1] + 0.05)
    return [np.array(record) for record in inputs]


@pytest.mark.parametrize("disturbance", DISTURBANCES)
def test_swapping_in_the_same_model_in_a_rotated_basis_changes_nothing(
        system, disturbance):
    reference = _reachable_reference(system)
    kept, swapped = (dc.MPC(system, disturbance=disturbance, **BOUNDED)
                     for _ in range(2))
    for mpc in (kept, swapped):
        mpc.set_target(reference)
    rotated, Q = _rotated(system, 11)
    u_kept, u_swapped = _run(system, [kept, swapped], steps=12,
                             swap=(5, lambda: swapped.update_model(rotated)))
    assert np.abs(u_kept[5:]).max() > 0.1            # the loop is doing work
    np.testing.assert_allclose(u_swapped, u_kept, rtol=0, atol=1e-8)
    # The estimate is the same one, in the rotated coordinates.
    np.testing.assert_allclose(Q @ swapped.estimator.x, kept.estimator.x,
                               atol=1e-8)
    np.testing.assert_allclose(swapped.estimator.measured_state,
                               Q.T @ kept.estimator.measured_state, atol=1e-8)
    np.testing.assert_allclose(swapped.A, rotated.A)


def _expected_map(old, new_filter, new):
    """``L`` with ``[x; d]_new = L [x; d]_old``, written from the rules: x by
    T = C_new' C_old, input disturbances kept, reduced output offsets by T,
    'combined''s output offsets split onto the new filter's directions N and
    the steady-input range (that part held by heater offsets G^+ rest)."""
    r, q = old.n_states, old.n_inputs
    T = new.C.T @ old.C
    n_old, n_new = old.state.size, r + new_filter.n_disturbances
    L = np.zeros((n_new, n_old))
    L[:r, :r] = T
    if old.disturbance_model in ("input", "input_gain"):
        L[r:, r:] = np.eye(q)
    elif old.disturbance_model == "output":
        L[r:, r:] = T
    else:
        N_old = old.disturbance_output[:, 2 * q:]
        N_new = new_filter.disturbance_output[:, 2 * q:]
        G = np.linalg.solve(np.eye(r) - new.A, new.B)
        rest = (np.eye(r) - N_new @ N_new.T) @ T @ N_old
        L[r:r + 2 * q, r:r + 2 * q] = np.eye(2 * q)
        L[r + 2 * q:, r + 2 * q:] = N_new.T @ T @ N_old
        L[:r, r + 2 * q:] = rest
        L[r + q:r + 2 * q, r + 2 * q:] = np.linalg.pinv(G) @ rest
    return L


def _perturbed_basis(system, seed, size=0.05):
    """A perturbed model with another orthonormal basis (a streaming update
    moves both)."""
    rng = np.random.default_rng(seed)
    C = np.linalg.qr(system.C + size * rng.standard_normal(system.C.shape))[0]
    A = system.A + 0.02 * rng.standard_normal(system.A.shape)
    return control.ss(A, system.B * 1.05, C, 0, system.dt)


@pytest.mark.parametrize("disturbance", DISTURBANCES)
def test_after_a_swap_the_control_is_a_fresh_mpc_of_the_mapped_estimate(
        system, disturbance):
    # Targets inside the bounds (the carried target active set backs off
    # from a bound by 2e-6, the fresh MPC's first PIQP target does not), an
    # estimator of non-default settings with a per-pixel residual.
    settings = dict(BOUNDED, y_min=-5.0, y_max=5.0)
    reference = _reachable_reference(system)
    built = dict(measurement_std=2e-3, process_std=3e-3, disturbance=disturbance,
                 residual_std=1e-3)
    mpc = dc.MPC(system, estimator=dc.KalmanFilter(system, **built), **settings)
    mpc.set_target(reference)
    (u_before,) = _run(system, [mpc], steps=6)
    old = mpc.estimator
    old_state, old_covariance = old.state.copy(), old.covariance.copy()
    residual = old.output_residual.copy()
    updated = _perturbed_basis(system, 2)
    mpc.update_model(updated)
    kf = mpc.estimator
    assert kf is not old and kf._settings == old._settings
    np.testing.assert_array_equal(old.state, old_state)      # old one untouched
    np.testing.assert_array_equal(kf.output_residual, residual)
    # The same filter built from scratch on the new model, its state set to
    # the estimate mapped here.
    expected = dc.KalmanFilter(updated, **built)
    L = _expected_map(old, expected, updated)
    expected.state = L @ old_state
    if not expected.steady_state:
        expected.covariance = L @ old_covariance @ L.T
    expected.output_residual = residual.copy()
    np.testing.assert_allclose(kf.state, expected.state, atol=1e-12)
    if not expected.steady_state:
        np.testing.assert_allclose(kf.covariance, expected.covariance, atol=1e-12)
    # The measured reduced state is carried exactly, by T, in every model.
    T = updated.C.T @ system.C
    np.testing.assert_allclose(kf.measured_state, T @ old.measured_state,
                               atol=1e-12)
    if disturbance == "combined":
        q = system.ninputs
        # The state moved by what the new heater offsets hold at steady state.
        G = np.linalg.solve(np.eye(4) - updated.A, updated.B)
        moved = kf.x - T @ old.x
        assert np.linalg.norm(moved) > 1e-6               # the case is exercised
        np.testing.assert_allclose(
            moved, G @ (kf.disturbance[q:2 * q] - old.disturbance[q:2 * q]),
            atol=1e-12)
    # The next prediction uses the input sent last: apply it here, then the
    # fresh MPC (no input sent yet) only corrects.
    expected.predict(u_before[-1])
    fresh = dc.MPC(updated, estimator=expected, **settings)
    fresh.set_target(reference)
    y = system.C @ np.random.default_rng(8).uniform(-0.2, 0.2, 4)
    np.testing.assert_allclose(mpc.control(y), fresh.control(y), rtol=0,
                               atol=1e-7)
    np.testing.assert_allclose(mpc.estimator.state, expected.state, atol=1e-12)


def test_a_filter_carried_to_a_model_of_other_sizes_is_refused(system):
    kf = dc.KalmanFilter(system, disturbance="output")
    for other, match in ((random_system(5, r=5), "model has states 5"),
                         (random_system(5, q=3), "model has inputs 3"),
                         (random_system(5, p=20), "model has outputs 20")):
        with pytest.raises(ValueError, match=match):
            kf.for_model(other)


def test_an_mpc_with_an_estimator_refuses_other_sizes_untouched(system):
    mpc = dc.MPC(system, disturbance="combined", **BOUNDED)
    mpc.set_target(_reachable_reference(system))
    _run(system, [mpc], steps=3)
    estimator = mpc.estimator
    with pytest.raises(ValueError, match="model has states 5"):
        mpc.update_model(random_system(5, r=5))
    assert mpc.estimator is estimator
    np.testing.assert_array_equal(mpc.A, system.A)


def test_settings_that_do_not_fit_the_new_model_name_the_argument(system):
    # Explicit stds for the 2 output offsets of 'combined' (r - q): a new
    # model whose steady inputs reach one direction fewer has 3.
    kf = dc.KalmanFilter(system, disturbance="combined",
                         disturbance_std=[0, 0, 1e-3, 1e-3, 1e-4, 1e-4])
    B = np.column_stack([system.B[:, 0], 2 * system.B[:, 0]])   # rank G = 1
    with pytest.raises(ValueError, match="disturbance_std must be"):
        kf.for_model(control.ss(system.A, B, system.C, 0, system.dt))
