"""Closed loop on the reference plate: DMD-MPC against the controllability
limit and against the standard (proxy) MPC."""

import cvxpy as cp
import numpy as np
import pytest

import dmdctrl as dc

FIELDS = ("gaussian", "constant", "sliced")


def controllability_limit(gain, y_ref, u_max=10.0, y_max=1.0):
    """Best steady error: min ||G u - y_ref|| over 0 <= u <= u_max, 0 <= G u <= y_max."""
    u = cp.Variable(gain.shape[1])
    problem = cp.Problem(cp.Minimize(cp.norm(gain @ u - y_ref, 2)),
                         [u >= 0, u <= u_max, gain @ u >= 0, gain @ u <= y_max])
    problem.solve(solver="CLARABEL")
    assert problem.status == "optimal"
    return problem.value


@pytest.fixture(scope="module")
def limits(reference_plant):
    gain = reference_plant.steady_state_gain()
    return {name: controllability_limit(gain, dc.reference_field(name).ravel())
            for name in FIELDS}


@pytest.fixture(scope="module")
def dmd_runs(reference_plant, reference_model):
    runs = {}
    for name in FIELDS:
        mpc = dc.MPC(reference_model, horizon=10)
        mpc.set_target(dc.reference_field(name))
        runs[name] = dc.closed_loop(reference_plant, mpc, steps=30)
    return runs


@pytest.fixture(scope="module")
def proxy_sensor_model(reference_plant):
    return dc.proxy_model(reference_plant)


def test_limits_are_the_reference_numbers(limits):
    assert limits["gaussian"] == pytest.approx(1.609, abs=2e-3)
    assert limits["constant"] == pytest.approx(6.75, abs=1e-2)
    assert limits["sliced"] == pytest.approx(1.583, abs=2e-3)


@pytest.mark.slow
@pytest.mark.parametrize("name", FIELDS)
def test_dmd_mpc_reaches_the_controllability_limit(name, dmd_runs, limits):
    result = dmd_runs[name]
    assert result.error[0] == pytest.approx(np.linalg.norm(dc.reference_field(name)))
    assert abs(result.final_error - limits[name]) <= 0.01 * limits[name]
    # Bounds: the model is not the plant, but the excess stays tiny.
    assert result.max_violation.max() <= 0.02
    assert result.images.min() >= -1e-12
    assert np.all(result.inputs >= -1e-8) and np.all(result.inputs <= 10 + 1e-8)
    assert set(result.statuses) <= {"PIQP_SOLVED", "ACTIVE_SET_VERIFIED"}


@pytest.mark.slow
def test_closed_loop_record_is_consistent(reference_plant, dmd_runs):
    result = dmd_runs["gaussian"]
    # Replaying the applied inputs open loop reproduces the trajectory.
    np.testing.assert_allclose(reference_plant.simulate(result.inputs),
                               result.fields, atol=1e-10)
    np.testing.assert_allclose(result.images, reference_plant.observe(result.fields))
    error = np.linalg.norm((result.images - result.reference).reshape(31, -1), axis=1)
    np.testing.assert_allclose(result.error, error)
    excess = np.maximum(np.maximum(result.images - 1.0, -result.images), 0)
    excess = excess.reshape(31, -1).max(axis=1)
    np.testing.assert_allclose(result.max_violation, excess)
    assert result.solve_times.shape == (30,) and np.all(result.solve_times > 0)
    assert len(result.infos) == 30
    np.testing.assert_allclose([info.inputs[:, 0] for info in result.infos],
                               result.inputs.T)


def test_proxy_model_ranks(reference_plant, proxy_sensor_model):
    assert (proxy_sensor_model.r, proxy_sensor_model.s) == (36, 72)
    assert proxy_sensor_model.spectral_radius == pytest.approx(0.93, abs=0.02)
    replay = dc.proxy_model(reference_plant, rank="reference")
    assert (replay.r, replay.s) == (36, 36)
    # The reference's truncation leaves a nearly static model.
    assert replay.spectral_radius < 0.1


def test_sensor_reference_samples_the_image(reference_plant):
    image = np.arange(2500.0).reshape(50, 50)
    values = dc.sensor_reference(reference_plant, image)
    lines = np.array([5, 13, 21, 27, 35, 44])
    np.testing.assert_array_equal(values, image[np.repeat(lines, 6), np.tile(lines, 6)])
    with pytest.raises(ValueError, match="outside the camera window"):
        dc.sensor_reference(reference_plant, image, positions=[[2, 2]])


@pytest.mark.slow
@pytest.mark.parametrize("name", ["gaussian", "sliced"])
def test_dmd_mpc_beats_the_proxy_mpc(name, reference_plant, proxy_sensor_model,
                                     dmd_runs):
    reference = dc.reference_field(name)
    proxy = dc.proxy_mpc(reference_plant, reference, proxy_sensor_model)
    result = dc.closed_loop(reference_plant, proxy, steps=30, reference=reference)
    # The proxy measures 36 sensors, but the error is the whole window's.
    assert proxy.n_outputs == 36
    assert result.error[0] == pytest.approx(np.linalg.norm(reference))
    assert set(result.statuses) <= {"PIQP_SOLVED", "ACTIVE_SET_VERIFIED"}
    assert dmd_runs[name].final_error < 0.8 * result.final_error


def test_closed_loop_bad_input_and_progress(reference_plant):
    class Constant:
        def control(self, image):
            return np.ones(36)

    with pytest.raises(ValueError, match="steps"):
        dc.closed_loop(reference_plant, Constant(), steps=0,
                       reference=np.zeros((50, 50)))
    with pytest.raises(TypeError, match="control"):
        dc.closed_loop(reference_plant, object(), reference=np.zeros((50, 50)))
    with pytest.raises(ValueError, match="reference is required"):
        dc.closed_loop(reference_plant, Constant())
    with pytest.raises(ValueError, match="reference must be an image"):
        dc.closed_loop(reference_plant, Constant(), reference=np.zeros(7))
    result = dc.closed_loop(reference_plant, Constant(), steps=2,
                            reference=np.zeros((50, 50)), y_max=1.0,
                            progress=True)
    assert result.statuses == ["n/a", "n/a"] and result.infos == [None, None]
    np.testing.assert_allclose(result.max_violation,
                               np.maximum(result.images.reshape(3, -1).max(axis=1) - 1, 0))


def test_dmd_mpc_recovers_from_a_field_above_the_bound(reference_plant,
                                                      reference_model):
    """Hot start: a patch 0.5 above y_max that no input can cool in one
    step.  The soft QP carries the first step(s); the loop goes on."""
    mpc = dc.MPC(reference_model)
    mpc.set_target(dc.gaussian_field())
    hot = np.zeros(reference_plant.grid_shape)
    hot[30:40, 30:40] = 1.5
    result = dc.closed_loop(reference_plant, mpc, steps=4, x0=hot)
    assert result.infos[0].relaxed and result.infos[0].slack > 1e-3
    assert result.infos[0].initial_violation > 0.1
    assert set(result.statuses) <= {"PIQP_SOLVED", "ACTIVE_SET_VERIFIED"}
    assert result.max_violation[0] == pytest.approx(0.5)
    assert np.all(np.diff(result.max_violation) <= 0)     # cooling down
    assert result.max_violation[1:].max() <= 0.02
    assert np.all(result.inputs >= -1e-8) and np.all(result.inputs <= 10 + 1e-8)
    hard = dc.MPC(reference_model, soft=False)
    hard.set_target(dc.gaussian_field())
    with pytest.raises(dc.MPCInfeasibleError):
        hard.control(reference_plant.observe(hot))
