"""The 'input_gain' disturbance model: the filter estimates relative heater
gains theta, the MPC plans the delivered input v = (1 + theta) u."""

import numpy as np
import pytest
import control

import dmdctrl as dc


def _plant():
    C = np.linalg.qr(np.random.default_rng(0).standard_normal((4, 2)))[0]
    sys = control.ss([[0.8, 0.1], [0.0, 0.7]], [[1.0, 0.2], [0.3, 0.5]], C, 0, 1.0)
    return sys, C


def test_filter_recovers_relative_gains_under_changing_inputs():
    sys, C = _plant()
    gains = np.array([0.7, 1.2])
    kf = dc.KalmanFilter(sys, measurement_std=1e-3, process_std=1e-5,
                         disturbance="input_gain", disturbance_std=1e-2)
    assert not kf.steady_state
    rng = np.random.default_rng(1)
    x = np.zeros(2)
    kf.update(C @ x)
    for _ in range(300):
        u = rng.uniform(0.5, 2.0, 2)
        x = sys.A @ x + sys.B @ (gains * u)
        kf.update(C @ x, u)
    np.testing.assert_allclose(kf.disturbance, gains - 1.0, atol=1e-3)
    with pytest.raises(ValueError, match="steady_state"):
        dc.KalmanFilter(sys, disturbance="input_gain", steady_state=True)


def test_target_equals_the_mpc_of_the_scaled_model():
    # With the gains known (the filter started at them, a frozen walk), the
    # commanded target is the target of the model whose B is B diag(1 + theta).
    sys, C = _plant()
    theta = np.array([-0.3, 0.25])
    kf = dc.KalmanFilter(sys, measurement_std=1e-3, process_std=1e-6,
                         disturbance="input_gain", disturbance_std=1e-9,
                         x0=np.concatenate([np.zeros(2), theta]))
    mpc = dc.MPC(sys, horizon=5, u_max=1.5, y_max=1.0, estimator=kf)
    reference = np.array([1.0, 0.8, 0.9, 1.2])
    mpc.set_target(reference)
    u = mpc.control(np.zeros(4))
    scaled = control.ss(sys.A, sys.B * (1.0 + theta), C, 0, 1.0)
    twin = dc.MPC(scaled, horizon=5, u_max=1.5, y_max=1.0)
    target = twin.set_target(reference)
    delivered = (1.0 + kf.disturbance)
    np.testing.assert_allclose(mpc.target.u / delivered, target.u, atol=1e-6)
    # The first command is the scaled model's first input (same QP in v).
    np.testing.assert_allclose(u, twin.control(np.zeros(4)), atol=1e-5)
    assert np.all(u <= 1.5 + 1e-9)


def test_loop_with_weak_heaters_settles_on_the_true_target():
    sys, C = _plant()
    gains = np.array([0.8, 0.9])
    kf = dc.KalmanFilter(sys, measurement_std=1e-3, process_std=1e-5,
                         disturbance="input_gain", disturbance_std=1e-2)
    mpc = dc.MPC(sys, horizon=5, u_max=3.0, y_min=-np.inf, y_max=np.inf,
                 estimator=kf)
    # The steady output of the true plant at u = (1, 1.5): reachable.
    x_s = np.linalg.solve(np.eye(2) - sys.A, sys.B @ (gains * [1.0, 1.5]))
    reference = C @ x_s
    mpc.set_target(reference)
    x = np.zeros(2)
    for _ in range(150):
        u = mpc.control(C @ x)
        assert np.all(u <= 3.0 + 1e-9) and np.all(u >= -1e-9)
        x = sys.A @ x + sys.B @ (gains * u)
    np.testing.assert_allclose(C @ x, reference, atol=1e-5)
    np.testing.assert_allclose(1.0 + kf.disturbance, gains, atol=1e-3)
    np.testing.assert_allclose(u, [1.0, 1.5], atol=1e-4)


def test_closed_loop_records_theta_times_u_for_the_actuator_report():
    plant = dc.HeatPlant2D(grid_shape=11, length=5.0, alpha=0.5,
                           heater_positions=[[3, 3], [7, 7]], window=((1, 10), (1, 10)))
    u = dc.random_steps(2, 300, hold=10, seed=0)
    model = dc.fit_dmdc(plant.observe(plant.simulate(u)), u, r=6, s=8)
    kf = dc.KalmanFilter(model, measurement_std=1e-3, process_std=1e-4,
                         disturbance="input_gain", disturbance_std=1e-2)
    mpc = dc.MPC(model, horizon=5, estimator=kf)
    mpc.set_target(np.full(plant.image_shape, 0.3))
    result = dc.closed_loop(plant, mpc, steps=60, input_gain=[0.5, 1.0])
    np.testing.assert_allclose(result.input_disturbance[:, -1],
                               kf.disturbance * result.inputs[:, -1])
    report = result.actuator_report()
    assert abs(report.relative_effect[0] - 0.5) < 0.1
    assert abs(report.relative_effect[1] - 1.0) < 0.1
