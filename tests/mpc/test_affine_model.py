"""An affine DMD model (x+ = A x + B u + c) in the MPC and the estimator."""

import numpy as np
import pytest

import dmdctrl as dc


def _affine_model(offset):
    # one state seen by one pixel: x+ = 0.5 x + u + c, y = x
    return dc.DMDcModel(A=[[0.5]], B=[[1.0]], basis=[[1.0]], dt=1.0,
                        offset=None if offset is None else [offset])


def test_target_solves_the_affine_steady_state():
    # y_s = 0.8 needs u_s = (1 - 0.5) 0.8 - c by hand
    for offset, expected in ((0.2, 0.2), (None, 0.4)):
        mpc = dc.MPC(_affine_model(offset), horizon=5)
        target = mpc.set_target(np.array([0.8]))
        np.testing.assert_allclose(target.u, [expected], atol=1e-7)
        np.testing.assert_allclose(target.y, [0.8], atol=1e-7)


def test_closed_loop_on_the_affine_system_reaches_the_reference():
    model = _affine_model(0.2)
    mpc = dc.MPC(model, horizon=5)
    mpc.set_target(np.array([0.8]))
    x = np.zeros(1)
    for _ in range(40):
        u = mpc.control(x)
        x = 0.5 * x + u + 0.2            # the true affine system
    np.testing.assert_allclose(x, [0.8], atol=1e-6)


def test_kalman_filter_predicts_with_the_offset():
    kalman = dc.KalmanFilter(_affine_model(0.2), measurement_std=0.01,
                             process_std=0.01)
    kalman.update(np.array([0.1]))
    estimate = float(kalman.state[0])
    kalman.predict(np.array([0.3]))
    # x+ = 0.5 x + u + c from the estimate, by hand
    assert kalman.state[0] == pytest.approx(0.5 * estimate + 0.3 + 0.2, abs=1e-12)


def test_margins_of_an_exact_affine_model_are_zero():
    # data from x+ = 0.5 x + u + 0.2 itself: the prediction errors vanish
    model = _affine_model(0.2)
    u = np.tile([0.0, 0.3, 0.1], 20)[None, :]
    x = np.zeros(u.shape[1] + 1)
    for k in range(u.shape[1]):
        x[k + 1] = 0.5 * x[k] + u[0, k] + 0.2
    margins = dc.constraint_margins(model, x[None, :], u, horizon=3, statistic="max")
    assert margins.upper.max() < 1e-12 and margins.lower.max() < 1e-12
