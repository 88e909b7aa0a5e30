"""MPC: the unconstrained case against the Riccati recursion, models, arguments."""

import dataclasses

import control
import numpy as np
import pytest

import dmdctrl as dc

def test_unconstrained_equals_finite_horizon_lqr(system):
    mpc = dc.MPC(system, horizon=6, Q=np.diag([1.0, 2.0, 0.5, 1.0]), QN=3.0,
                 R=0.2, u_min=None, u_max=None, y_min=None, y_max=None)
    A, B = mpc.A, mpc.B
    y_ref = np.random.default_rng(1).standard_normal(mpc.n_outputs)
    target = mpc.set_target(y_ref)
    # Unconstrained target: least squares over the steady states (I-A)^-1 B u.
    gain = np.linalg.solve(np.eye(mpc.n_states) - A, B)
    x_ref = np.linalg.lstsq(mpc.C, y_ref, rcond=None)[0]
    u_s = np.linalg.lstsq(gain, x_ref, rcond=None)[0]
    np.testing.assert_allclose(target.u, u_s, atol=1e-8)
    np.testing.assert_allclose(target.x, gain @ u_s, atol=1e-8)
    # Backward Riccati recursion of the finite-horizon LQR.
    P = mpc.QN
    for _ in range(mpc.horizon):
        K = np.linalg.solve(mpc.R + B.T @ P @ B, B.T @ P @ A)
        P_next = mpc.Q + A.T @ P @ (A - B @ K)
        P, K_first = P_next, K
    x0 = np.random.default_rng(2).standard_normal(mpc.n_states)
    u0 = mpc.control(mpc.C @ x0)
    deviation = x0 - target.x
    np.testing.assert_allclose(u0, target.u - K_first @ deviation, atol=1e-8)
    cost = deviation @ P @ deviation
    assert mpc.last.objective == pytest.approx(cost, rel=1e-9, abs=1e-10)
    assert mpc.last.rows == 0 and mpc.last.solves == 1


def test_dmdc_model_and_images(reference_model):
    """A DMDcModel is accepted directly and images are flattened row-major."""
    mpc = dc.MPC(reference_model, horizon=3)
    image = dc.gaussian_field()
    target = mpc.set_target(image)
    np.testing.assert_allclose(mpc.project(image), reference_model.basis.T
                               @ image.ravel(), atol=1e-12)
    u_image = mpc.control(0.5 * image)
    u_vector = mpc.control((0.5 * image).ravel())
    np.testing.assert_allclose(u_image, u_vector, atol=1e-9)
    assert target.u.shape == (36,) and np.all(target.u >= -1e-9)
    assert target.info.max_violation <= 1e-8


def test_bad_input(system):
    with pytest.raises(ValueError, match="horizon"):
        dc.MPC(system, horizon=0)
    with pytest.raises(ValueError, match="R must be positive definite"):
        dc.MPC(system, R=0.0)
    with pytest.raises(ValueError, match="Q must be"):
        dc.MPC(system, Q=np.ones(3))
    with pytest.raises(ValueError, match="u_min"):
        dc.MPC(system, u_min=np.zeros(5))
    with pytest.raises(ValueError, match="y_min must not exceed"):
        dc.MPC(system, y_min=2.0, y_max=1.0)
    with pytest.raises(ValueError, match="constraints"):
        dc.MPC(system, constraints="some")
    with pytest.raises(TypeError, match="model"):
        dc.MPC(np.eye(3))
    with pytest.raises(ValueError, match="discrete"):
        dc.MPC(control.ss(-np.eye(2), np.ones((2, 1)), np.eye(2), 0))
    with pytest.raises(ValueError, match="D = 0"):
        dc.MPC(control.ss(0.5 * np.eye(2), np.ones((2, 1)), np.eye(2),
                          np.ones((2, 1)), 1.0))
    mpc = dc.MPC(system)
    with pytest.raises(RuntimeError, match="set_target"):
        mpc.control(np.zeros(30))
    with pytest.raises(ValueError, match="y_ref must be a vector of 30"):
        mpc.set_target(np.zeros(29))
    mpc.set_target(np.zeros(30))
    with pytest.raises(ValueError, match="NaN"):
        mpc.control(np.full(30, np.nan))
    with pytest.raises(ValueError, match="solver_settings"):
        dc.MPC(system, solver_settings={"no_such_setting": 1}).set_target(np.zeros(30))


def test_problem_and_solver_objects_equal_the_flat_keywords(system, reference):
    flat = dc.MPC(system, horizon=6, Q=2.0, u_min=-1.0, u_max=1.0, y_min=-0.5,
                  y_max=0.8, tolerance=1e-8, constraints="all")
    grouped = dc.MPC(system, problem=dc.MPCProblem(
        horizon=6, Q=2.0, u_min=-1.0, u_max=1.0, y_min=-0.5, y_max=0.8),
        solver=dc.MPCSolverOptions(tolerance=1e-8, constraints="all"))
    for mpc in (flat, grouped):
        mpc.set_target(reference)
    y = flat.C @ (1.1 * flat.target.x)
    np.testing.assert_array_equal(flat.control(y), grouped.control(y))
    assert grouped.horizon == 6 and grouped.tolerance == 1e-8
    np.testing.assert_array_equal(grouped.problem.Q, 2.0 * np.eye(4))
    assert grouped.solver_options.constraints == "all"
    with pytest.raises(dataclasses.FrozenInstanceError):
        grouped.problem.horizon = 3
    with pytest.raises(ValueError, match="either problem= or the keywords"):
        dc.MPC(system, horizon=3, problem=dc.MPCProblem())
    with pytest.raises(TypeError, match="solver must be a MPCSolverOptions"):
        dc.MPC(system, solver={"tolerance": 1e-8})
    with pytest.raises(ValueError, match="target_weight"):
        dc.MPC(system, problem=dc.MPCProblem(target_weight=-np.ones(4)))


def test_quirk_keyword_is_the_proxy_target_weight(system, reference):
    from dmdctrl.proxy import script_target_weight

    quirk = dc.MPC(system, drop_last_target_coordinate=True)
    weighted = dc.MPC(system, problem=dc.MPCProblem(
        target_weight=script_target_weight(4)))
    np.testing.assert_array_equal(quirk.set_target(reference).x,
                                  weighted.set_target(reference).x)


def test_reset_forgets_the_working_set_and_the_prediction(system, reference):
    mpc = dc.MPC(system, horizon=8, u_min=-1.0, u_max=1.0, y_min=-0.5, y_max=0.8)
    mpc.set_target(reference)
    y = mpc.C @ (1.1 * mpc.target.x)
    mpc.control(y)
    mpc.control(y)
    assert mpc.last.status == "ACTIVE_SET_VERIFIED"
    mpc.reset()
    mpc.control(y)
    assert mpc.last.status == "PIQP_SOLVED" and mpc.last.solves >= 1


def _assert_freed_without_the_collector(make):
    """What ``make()`` returns, its only reference dropped, is freed at once
    with the cyclic garbage collector off (no reference cycle holds it)."""
    import gc
    import weakref

    made = make()
    alive = weakref.ref(made)
    enabled = gc.isenabled()
    gc.disable()
    try:
        del made
        assert alive() is None
    finally:
        if enabled:
            gc.enable()


def test_a_dropped_filter_or_image_iosystem_is_freed_without_the_collector(
        system, reference):
    # As the controllers below: no reference cycle in the Kalman filter or
    # in the I/O system wrapping a controller (its update function's state).
    def filtered():
        kalman = dc.KalmanFilter(system, disturbance="input")
        kalman.update(system.C @ np.ones(4), np.zeros(system.ninputs))
        return kalman

    def wrapped():
        return dc.create_image_mpc_iosystem(
            system, reference, horizon=6, u_min=-1.0, u_max=1.0, y_min=-0.5,
            y_max=0.8)

    for make in (filtered, wrapped):
        _assert_freed_without_the_collector(make)


@pytest.mark.parametrize("options", [{}, {"method": "dual_active_set"},
                                     {"method": "interior_point"},
                                     {"disturbance": "input"}])
def test_a_dropped_controller_is_freed_without_the_cycle_collector(
        system, reference, options):
    # No reference cycle through the engines' builders or the offset-free
    # target's controller: the last reference gone, the controller is
    # freed at once (its arrays not left to a collection inside a later
    # controller's step), with the collector off.
    def used():
        mpc = dc.MPC(system, horizon=6, u_min=-1.0, u_max=1.0, y_min=-0.5,
                     y_max=0.8, **options)
        mpc.set_target(reference)
        for scale in (3.0, 1.1):
            mpc.control(mpc.C @ (scale * mpc.target.x))
        return mpc

    _assert_freed_without_the_collector(used)
