"""Constraint adaptation: the per-pixel output residual of the Kalman filter
moves the MPC's output bounds (docs/theory.rst, constraint-adaptation)."""

import numpy as np
import pytest
import scipy.linalg
import control

import dmdctrl as dc
from dmdctrl.estimation import random_walk_gain


@pytest.mark.parametrize("walk, sigma", [(0.02, 0.1), (1e-3, 0.03), (0.5, 0.01)])
def test_random_walk_gain_is_the_scalar_dare_gain(walk, sigma):
    P = scipy.linalg.solve_discrete_are([[1.0]], [[1.0]], [[walk ** 2]],
                                        [[sigma ** 2]])[0, 0]
    assert np.isclose(random_walk_gain(walk, sigma), P / (P + sigma ** 2),
                      rtol=1e-10)
    # control.dlqe on the same random walk gives the same (a-posteriori) gain.
    L, _, _ = control.dlqe(1.0, 1.0, 1.0, walk ** 2, sigma ** 2)
    assert np.isclose(random_walk_gain(walk, sigma), float(np.ravel(L)[0]),
                      rtol=1e-8)


def _two_pixel_model():
    # One state seen equally by two pixels; the plate also has a field
    # (+delta, -delta) that is orthogonal to C: the model cannot see it.
    C = np.array([[1.0], [1.0]]) / np.sqrt(2.0)
    return control.ss([[0.5]], [[1.0]], C, 0, 1.0), C


def _run(mpc, C, delta, steps):
    outside = np.array([delta, -delta])
    x, u = 0.0, np.zeros(1)
    for _ in range(steps):
        y = C[:, 0] * x + outside
        u = mpc.control(y)
        x = 0.5 * x + u[0]
    return C[:, 0] * x + outside


def test_adapted_bounds_hold_on_the_true_pixels():
    sys, C = _two_pixel_model()
    delta, reference = 0.05, np.array([2.0, 2.0])
    plain = dc.MPC(sys, horizon=5, u_max=10.0, y_max=1.0,
                   estimator=dc.KalmanFilter(sys, measurement_std=0.01,
                                             process_std=1e-3))
    plain.set_target(reference)
    y_plain = _run(plain, C, delta, 60)
    # Without adaptation the model's bound C x <= 1 lets pixel 0 reach 1 + delta.
    assert np.isclose(y_plain.max(), 1.0 + delta, atol=1e-6)
    kf = dc.KalmanFilter(sys, measurement_std=0.01, process_std=1e-3,
                         residual_std=0.1)
    adapted = dc.MPC(sys, horizon=5, u_max=10.0, y_max=1.0, estimator=kf)
    adapted.set_target(reference)
    y = _run(adapted, C, delta, 60)
    assert np.isclose(y.max(), 1.0, atol=1e-6)
    assert np.allclose(kf.output_residual, [delta, -delta], atol=1e-6)
    # The adapted target is the target of a model whose bounds are moved
    # by the residual (an independent solve, no estimator).
    moved = dc.MPC(sys, horizon=5, u_max=10.0, y_max=1.0 - kf.output_residual)
    assert np.allclose(moved.set_target(reference).u, adapted.target.u,
                       atol=1e-6)


def test_residual_does_not_change_the_state_estimate_and_skips_dead_pixels():
    sys, C = _two_pixel_model()
    with_residual = dc.KalmanFilter(sys, measurement_std=0.01, process_std=1e-3,
                                    disturbance="input", residual_std=0.05)
    without = dc.KalmanFilter(sys, measurement_std=0.01, process_std=1e-3,
                              disturbance="input")
    assert without.output_residual is None and without.residual_gain is None
    rng = np.random.default_rng(3)
    for _ in range(20):
        y, u = rng.standard_normal(2), rng.standard_normal(1)
        assert np.array_equal(with_residual.update(y, u), without.update(y, u))
    before = with_residual.output_residual.copy()
    with_residual.update(np.array([np.nan, 0.3]), np.zeros(1))
    after = with_residual.output_residual
    assert after[0] == before[0] and after[1] != before[1]
    with_residual.reset()
    assert np.array_equal(with_residual.output_residual, np.zeros(2))
    gain = random_walk_gain(0.05, 0.01)
    assert np.allclose(with_residual.output_residual_std, 0.01 * np.sqrt(gain))


def test_residual_std_is_checked():
    sys, _ = _two_pixel_model()
    with pytest.raises(ValueError, match="residual_std"):
        dc.KalmanFilter(sys, residual_std=-1.0)
    with pytest.raises(ValueError, match="residual_std"):
        dc.KalmanFilter(sys, residual_std=[0.1, 0.1, 0.1])


def test_adapted_margins_drop_a_constant_out_of_basis_bias():
    # Exact model plus a constant 0.01 on an output the state does not reach:
    # the plain steady margin is the bias, the adapted one zero.
    sys = control.ss([[0.5]], [[1.0]], [[1.0], [0.0]], 0, 1.0)
    u = np.repeat([[1.0, 0.0, 2.0]], 40, axis=1)
    x = np.zeros(121)
    for t in range(120):
        x[t + 1] = 0.5 * x[t] + u[0, t]
    Y = np.vstack([x, np.full(121, 0.01)])
    plain = dc.constraint_margins(sys, Y, u, horizon=3, settle=5)
    adapted = dc.constraint_margins(sys, Y, u, horizon=3, settle=5, adapted=True)
    assert np.allclose(plain.upper[:, 1], 0.01)
    assert np.allclose(adapted.upper, 0.0, atol=1e-12)
    with pytest.raises(TypeError, match="adapted"):
        dc.constraint_margins(sys, Y, u, horizon=3, adapted="yes")


def test_robustness_config_checks_residual_accuracy():
    for bad in (0.0, 0.02, True):
        with pytest.raises(ValueError, match="residual_accuracy"):
            dc.RobustnessConfig(residual_accuracy=bad)
    assert dc.RobustnessConfig(residual_accuracy=None).residual_accuracy is None


@pytest.mark.parametrize("accuracy, sigma", [(2.5e-3, 0.01), (1e-3, 0.03), (0.05, 0.1)])
def test_residual_walk_std_inverts_the_posterior_std(accuracy, sigma):
    from dmdctrl.estimation import residual_walk_std

    w = residual_walk_std(accuracy, sigma)
    assert np.isclose(sigma * np.sqrt(random_walk_gain(w, sigma)), accuracy,
                      rtol=1e-10)
    sys, _ = _two_pixel_model()
    kf = dc.KalmanFilter(sys, measurement_std=sigma, residual_std=w)
    assert np.allclose(kf.output_residual_std, accuracy, rtol=1e-10)


def test_residual_walk_std_refuses_an_accuracy_beyond_the_noise():
    from dmdctrl.estimation import residual_walk_std

    for bad in (0.0, 0.01, np.nan):
        with pytest.raises(ValueError, match="accuracy"):
            residual_walk_std(bad, 0.01)


def test_last_step_carries_the_estimate_behind_it():
    sys, C = _two_pixel_model()
    kf = dc.KalmanFilter(sys, measurement_std=0.01, process_std=1e-3,
                         disturbance="input", residual_std=0.05)
    mpc = dc.MPC(sys, horizon=4, u_max=10.0, y_max=1.0, estimator=kf)
    mpc.set_target([0.5, 0.5])
    mpc.control(np.array([0.1, 0.2]))
    mpc.control(np.array([0.3, 0.2]))
    assert np.array_equal(mpc.last.disturbance, kf.disturbance)
    assert mpc.last.disturbance.shape == (1,)
    assert np.array_equal(mpc.last.output_residual, kf.output_residual)
    # A copy: the next update does not rewrite the record.
    recorded = mpc.last.output_residual.copy()
    kf.update(np.array([0.9, 0.1]), np.zeros(1))
    assert np.array_equal(mpc.last.output_residual, recorded)
    plain = dc.MPC(sys, horizon=4, u_max=10.0, y_max=1.0)
    plain.set_target([0.5, 0.5])
    plain.control(np.array([0.1, 0.2]))
    assert plain.last.disturbance is None and plain.last.output_residual is None


def _backoff_loop(backoff, steps=25):
    """The two-pixel plant with a heater offset of 0.3 under an MPC whose
    time-varying filter starts uncertain about it; per step: the back-off,
    the target input before the step, the bounds and target outputs."""
    sys, C = _two_pixel_model()
    kf = dc.KalmanFilter(sys, measurement_std=0.01, process_std=1e-3,
                         disturbance="input", steady_state=False,
                         initial_disturbance_std=0.5,
                         uncertainty_backoff=backoff)
    mpc = dc.MPC(sys, horizon=5, u_max=10.0, y_max=1.0, estimator=kf)
    mpc.set_target(np.array([2.0, 2.0]))
    x, records, inputs = 0.0, [], []
    for _ in range(steps):
        previous_target = mpc.target.u.copy()
        u = mpc.control(C[:, 0] * x)
        inputs.append(u)
        records.append((mpc._offset_free.backoff, previous_target,
                        mpc._y_bounds, mpc.target.y, kf))
        x = 0.5 * x + u[0] + 0.3
    return records, np.array(inputs), C[:, 0] * x


def test_uncertainty_backoff_lowers_the_upper_bounds_by_the_filter_std():
    records, _, y_final = _backoff_loop(2.0)
    kf = records[-1][-1]
    largest = []
    for backoff, previous_target, (low, high), y_s, _ in records:
        largest.append(backoff.max())
        # Only y_max moves; the target meets the lowered bound.
        np.testing.assert_array_equal(low, 0.0)
        np.testing.assert_allclose(high, 1.0 - backoff, rtol=0, atol=1e-15)
        assert np.all(y_s <= high + 1e-6)
    # The last step's back-off is the filter's for the target it started from.
    np.testing.assert_allclose(records[-1][0], kf.output_backoff(records[-1][1]),
                               rtol=1e-12)
    np.testing.assert_allclose(
        records[-1][0], 2.0 * kf.steady_output_std(records[-1][1]), rtol=1e-5)
    # Tight while the filter learns the offset, about 0 once it has.
    assert largest[0] > 0.1 and largest[-1] < 1e-3 * largest[0]
    assert np.isclose(y_final.max(), 1.0, atol=1e-3)


def test_zero_uncertainty_backoff_is_the_adaptation_without_it():
    _, with_zero, _ = _backoff_loop(0.0, steps=10)
    _, without, _ = _backoff_loop(None, steps=10)
    np.testing.assert_allclose(with_zero, without, rtol=0, atol=1e-9)


def test_robustness_config_checks_uncertainty_backoff():
    for bad in (-1.0, np.inf, True, "2"):
        with pytest.raises(ValueError, match="uncertainty_backoff"):
            dc.RobustnessConfig(uncertainty_backoff=bad)
    assert dc.RobustnessConfig().uncertainty_backoff == 2.0
    assert dc.RobustnessConfig(uncertainty_backoff=None).uncertainty_backoff is None
