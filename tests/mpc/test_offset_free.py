"""Offset-free MPC: the estimator hook, the per-step target, zero offset."""

import cvxpy as cp
import numpy as np
import pytest

import dmdctrl as dc
from mpc_helpers import CLARABEL, random_system


class GainPlant(dc.HeatPlant2D):
    """A plate whose heaters deliver `gain` times the commanded input."""

    def __init__(self, gain, **options):
        super().__init__(**options)
        object.__setattr__(self, "_gain", gain)

    def step(self, x, u):
        return super().step(x, self._gain * np.asarray(u))


PLATE = dict(grid_shape=9, length=4.0, alpha=0.5,
             heater_positions=[[2, 2], [4, 5], [6, 3]], window=((1, 8), (1, 8)))


def _reachable_case():
    """Exact model of a small plate (C = I on the interior) and a reference
    it reaches inside the bounds."""
    nominal = dc.HeatPlant2D(**PLATE)
    model = nominal.to_statespace()
    gain = nominal.steady_state_gain()
    y_ref = gain @ np.array([0.4, 0.7, 0.5])
    return model, y_ref


def _run(plant, mpc, steps):
    # The exact model has no image shape: hand it the pixels as a vector.
    return dc.closed_loop(plant, mpc, steps=steps,
                          measure=lambda field: plant.observe(field).ravel())


@pytest.mark.parametrize("disturbance", ["input", "output"])
def test_zero_steady_state_error_under_an_input_gain_mismatch(disturbance):
    model, y_ref = _reachable_case()
    plant = GainPlant(0.8, **PLATE)
    common = dict(horizon=5, u_max=2.0, y_max=10.0)
    plain = dc.MPC(model, **common)
    plain.set_target(y_ref)
    estimator = dc.KalmanFilter(model, measurement_std=0.01, process_std=1e-4,
                                disturbance=disturbance, disturbance_std=0.01)
    offset_free = dc.MPC(model, estimator=estimator, **common)
    offset_free.set_target(y_ref)
    scale = np.linalg.norm(y_ref)
    plain_run = _run(plant, plain, 150)
    run = _run(plant, offset_free, 150)
    # The plain MPC holds the model's steady input: 20 % too little heat.
    assert plain_run.final_error > 0.1 * scale
    assert run.final_error < 1e-6 * scale
    if disturbance == "input":
        # The input offset d = (0.8 - 1) u of the true plant.
        np.testing.assert_allclose(estimator.disturbance, -0.2 * run.inputs[:, -1],
                                   atol=1e-6)


def test_default_estimator_from_disturbance_keyword():
    model, y_ref = _reachable_case()
    mpc = dc.MPC(model, horizon=5, u_max=2.0, y_max=10.0, disturbance="input")
    assert isinstance(mpc.estimator, dc.KalmanFilter)
    assert mpc.estimator.disturbance_model == "input"
    mpc.set_target(y_ref)
    run = _run(GainPlant(1.2, **PLATE), mpc, 200)
    assert run.final_error < 1e-4 * np.linalg.norm(y_ref)


def _cvxpy_target(mpc, drift, low, high):
    x, u = cp.Variable(mpc.n_states), cp.Variable(mpc.n_inputs)
    x_ref = np.linalg.lstsq(mpc.C, mpc.y_ref, rcond=None)[0]
    problem = cp.Problem(cp.Minimize(cp.sum_squares(x - x_ref)),
                         [x == mpc.A @ x + mpc.B @ u + drift, u >= mpc.u_min,
                          u <= mpc.u_max, mpc.C @ x <= high, mpc.C @ x >= low])
    problem.solve(**CLARABEL)
    assert problem.status == "optimal"
    return x.value, u.value


def _cvxpy_tracking(mpc, x0, drift):
    A, B, C, N = mpc.A, mpc.B, mpc.C, mpc.horizon
    x_s, u_s = mpc.target.x, mpc.target.u
    x = cp.Variable((mpc.n_states, N + 1))
    u = cp.Variable((mpc.n_inputs, N))
    constraints = [x[:, 0] == x0,
                   x[:, 1:] == A @ x[:, :-1] + B @ u + drift[:, None],
                   u >= mpc.u_min[:, None], u <= mpc.u_max[:, None],
                   C @ x[:, 1:] <= mpc.y_max[:, None],
                   C @ x[:, 1:] >= mpc.y_min[:, None]]
    cost = sum(cp.quad_form(x[:, k] - x_s, mpc.Q) + cp.quad_form(u[:, k] - u_s, mpc.R)
               for k in range(N)) + cp.quad_form(x[:, N] - x_s, mpc.QN)
    problem = cp.Problem(cp.Minimize(cost), constraints)
    problem.solve(**CLARABEL)
    assert problem.status == "optimal"
    return u.value[:, 0]


@pytest.mark.parametrize("prediction", [True, False])
def test_per_step_target_and_tracking_match_direct_solves(prediction):
    """After each re-centring, the target and the tracking QP are those of
    the disturbed model (stated directly in cvxpy), on both solve paths."""
    system = random_system(3)
    rng = np.random.default_rng(2)
    y_ref = system.C @ rng.uniform(0.5, 1.5, system.nstates) + 0.3
    estimator = dc.KalmanFilter(system, measurement_std=0.01, process_std=0.01,
                                disturbance="input", disturbance_std=0.05)
    mpc = dc.MPC(system, horizon=6, u_min=-1.0, u_max=1.0, y_min=-0.5,
                 y_max=0.8, estimator=estimator, active_set_prediction=prediction)
    mpc.set_target(y_ref)
    A, B, C = mpc.A, mpc.B, mpc.C
    x, d = np.zeros(system.nstates), np.array([0.3, -0.2])
    statuses = set()
    for _ in range(12):
        u = mpc.control(C @ x)
        statuses.add(mpc.target.info.status)
        drift = B @ estimator.disturbance
        x_s, u_s = _cvxpy_target(mpc, drift, mpc.y_min, mpc.y_max)
        np.testing.assert_allclose(mpc.target.x, x_s, atol=2e-5)
        np.testing.assert_allclose(mpc.target.u, u_s, atol=2e-5)
        np.testing.assert_allclose(u, _cvxpy_tracking(mpc, estimator.measured_state,
                                                      drift), atol=2e-5)
        assert mpc.last.max_violation <= 1e-7
        x = A @ x + B @ (u + d)
    # The per-step target was certified on its active set, not only PIQP.
    assert statuses == {"ACTIVE_SET_VERIFIED", "PIQP_SOLVED"}


def test_dead_pixels_with_an_estimator():
    model = random_system(5)           # 30 pixels, 4 states
    y_ref = model.C @ np.full(4, 0.5)
    mpc = dc.MPC(model, horizon=5, u_min=-1.0, u_max=1.0, disturbance="input")
    mpc.set_target(y_ref)
    image = np.zeros(model.noutputs)
    image[[3, 17]] = np.nan
    u = mpc.control(image)
    assert u.shape == (2,) and np.all(np.isfinite(u))
    assert mpc.estimator.valid_pixels == model.noutputs - 2
    plain = dc.MPC(model, horizon=5, u_min=-1.0, u_max=1.0)
    plain.set_target(y_ref)
    with pytest.raises(ValueError, match="NaN"):
        plain.control(image)


def test_without_estimator_or_margin_nothing_changes():
    system = random_system(4)
    y_ref = system.C @ np.full(system.nstates, 0.9)
    options = dict(horizon=6, u_min=-1.0, u_max=1.0, y_min=-0.5, y_max=0.6)
    plain = dc.MPC(system, **options)
    neutral = dc.MPC(system, estimator=None, disturbance=None, output_margin=0.0,
                     **options)
    assert plain.estimator is None and neutral.estimator is None
    for mpc in (plain, neutral):
        mpc.set_target(y_ref)
    np.testing.assert_array_equal(plain.target.x, neutral.target.x)
    x = np.zeros(system.nstates)
    for _ in range(8):
        u = plain.control(system.C @ x)
        np.testing.assert_array_equal(u, neutral.control(system.C @ x))
        x = plain.A @ x + plain.B @ u + 0.01


def test_estimator_argument_checks():
    model, _ = _reachable_case()
    other = dc.HeatPlant2D(**{**PLATE, "alpha": 0.6}).to_statespace()
    with pytest.raises(ValueError, match="another model"):
        dc.MPC(model, estimator=dc.KalmanFilter(other))
    with pytest.raises(ValueError, match="disturbance model"):
        dc.MPC(model, estimator=dc.KalmanFilter(model), disturbance="input")
    with pytest.raises(TypeError, match="KalmanFilter"):
        dc.MPC(model, estimator=object())
    with pytest.raises(ValueError, match="disturbance must be"):
        dc.MPC(model, disturbance="heaters")
    mpc = dc.MPC(model, disturbance="output")
    with pytest.raises(RuntimeError, match="set_target"):
        mpc.control(np.zeros(model.noutputs))


def _gain_and_load_case():
    """3 states, 2 heaters with gains 0.8 and 1.15, and a constant load in
    all three states (partly where no steady input reaches); the reference
    is the true plant's steady output at u = (1, 1.5): reachable."""
    import control

    rng = np.random.default_rng(0)
    C = np.linalg.qr(rng.standard_normal((5, 3)))[0]
    A = np.array([[0.8, 0.1, 0.0], [0.0, 0.7, 0.1], [0.0, 0.0, 0.6]])
    B = np.array([[1.0, 0.2], [0.3, 0.5], [0.1, 0.4]])
    gains, load = np.array([0.8, 1.15]), np.array([0.05, -0.03, 0.04])
    x_s = np.linalg.solve(np.eye(3) - A, B @ (gains * [1.0, 1.5]) + load)
    return control.ss(A, B, C, 0, 1.0), gains, load, C @ x_s


@pytest.mark.parametrize("disturbance", ["combined", "input", "input_gain"])
def test_combined_model_is_offset_free_under_a_gain_error_and_a_load(disturbance):
    sys, gains, load, y_ref = _gain_and_load_case()
    A, B, C = (np.asarray(M) for M in (sys.A, sys.B, sys.C))
    stds = {"combined": [0.0, 0.0, 1e-2, 1e-2, 1e-2], "input": 1e-2,
            "input_gain": 1e-2}
    estimator = dc.KalmanFilter(sys, measurement_std=1e-3, process_std=1e-5,
                                disturbance=disturbance,
                                disturbance_std=stds[disturbance])
    mpc = dc.MPC(sys, horizon=5, u_max=3.0, y_min=-np.inf, y_max=np.inf,
                 estimator=estimator)
    mpc.set_target(y_ref)
    x = np.zeros(3)
    for _ in range(300):
        u = mpc.control(C @ x)
        x = A @ x + B @ (gains * u) + load
    error = np.linalg.norm(C @ x - y_ref) / np.linalg.norm(y_ref)
    if disturbance == "combined":
        # Zero offset: the true plant's steady input, and the gains found.
        assert error < 1e-6
        np.testing.assert_allclose(u, [1.0, 1.5], atol=1e-5)
        np.testing.assert_allclose(1.0 + estimator.gain_error, gains, atol=0.05)
    else:
        # q = 2 disturbances cannot explain a load in 3 states: an offset.
        assert error > 1e-3
