"""The Kalman filter on the reduced state: gain, missing pixels, disturbances."""

import control
import numpy as np
import pytest

import dmdctrl as dc


def _system(seed=0, r=3, q=2, p=8):
    """A stable discrete system with an orthonormal-column C (a POD basis)."""
    rng = np.random.default_rng(seed)
    A = np.diag(rng.uniform(0.5, 0.9, r)) + 0.05 * rng.standard_normal((r, r))
    B = rng.standard_normal((r, q))
    C = np.linalg.qr(rng.standard_normal((p, r)))[0]
    return control.ss(A, B, C, 0, 1.0)


def _augmented(sys, disturbance):
    """The augmented model written out independently of the module."""
    A, B, C = (np.asarray(M) for M in (sys.A, sys.B, sys.C))
    r, q = B.shape
    if disturbance == "input":
        return (np.block([[A, B], [np.zeros((q, r)), np.eye(q)]]),
                np.hstack([C, np.zeros((C.shape[0], q))]))
    if disturbance == "output":
        return np.block([[A, np.zeros((r, r))], [np.zeros((r, r)), np.eye(r)]]), \
            np.hstack([C, C])
    return A, C


@pytest.mark.parametrize("disturbance", [None, "input", "output"])
@pytest.mark.parametrize("per_pixel", [False, True])
def test_steady_gain_matches_dlqe(disturbance, per_pixel):
    sys = _system()
    p, r = sys.C.shape
    sigma = (np.linspace(0.01, 0.05, p) if per_pixel else 0.02)
    process = np.array([0.01, 0.02, 0.03])
    kf = dc.KalmanFilter(sys, measurement_std=sigma, process_std=process,
                         disturbance=disturbance, disturbance_std=0.005)
    A_aug, C_aug = _augmented(sys, disturbance)
    n_d = A_aug.shape[0] - r
    Qw = np.diag(np.concatenate([process, np.full(n_d, 0.005)]) ** 2)
    R = np.diag(np.broadcast_to(sigma, (p,)) ** 2)
    L, P, _ = control.dlqe(A_aug, np.eye(A_aug.shape[0]), C_aug, Qw, R)
    np.testing.assert_allclose(kf.steady_covariance, P, rtol=1e-7, atol=1e-12)
    # dlqe's L is the predictor gain A K of the filter gain K.
    dense_gain = P @ C_aug.T @ np.linalg.inv(C_aug @ P @ C_aug.T + R)
    np.testing.assert_allclose(kf.gain, dense_gain, rtol=1e-7, atol=1e-10)
    np.testing.assert_allclose(A_aug @ kf.gain, L, rtol=1e-6, atol=1e-10)


def _dense_update(prior_x, prior_P, C_aug, R_diag, y, valid):
    """The textbook Kalman update on the valid rows, with the full covariance."""
    Cv, Rv = C_aug[valid], np.diag(R_diag[valid])
    K = prior_P @ Cv.T @ np.linalg.inv(Cv @ prior_P @ Cv.T + Rv)
    return prior_x + K @ (y[valid] - Cv @ prior_x), prior_P - K @ Cv @ prior_P


@pytest.mark.parametrize("steady_state", [True, False])
@pytest.mark.parametrize("disturbance", [None, "input"])
def test_missing_pixel_update_matches_dense_update(steady_state, disturbance):
    sys = _system(seed=1, p=10)
    p, r = sys.C.shape
    sigma = np.linspace(0.01, 0.04, p)
    kf = dc.KalmanFilter(sys, measurement_std=sigma, process_std=0.02,
                         disturbance=disturbance, disturbance_std=0.01,
                         steady_state=steady_state)
    A_aug, C_aug = _augmented(sys, disturbance)
    rng = np.random.default_rng(3)
    kf.update(sys.C @ rng.standard_normal(r))
    x, P = kf.state.copy(), kf.covariance.copy()
    Qw = kf.process_covariance
    for step in range(6):
        u = rng.standard_normal(sys.ninputs)
        y = sys.C @ rng.standard_normal(r) + 0.01 * rng.standard_normal(p)
        valid = np.ones(p, dtype=bool)
        valid[rng.choice(p, size=step % 4 + 1, replace=False)] = False
        # Dead pixels as NaN on even steps, as a mask on odd ones.
        measured = np.where(valid, y, np.nan) if step % 2 == 0 else y
        mask = None if step % 2 == 0 else valid
        estimate = kf.update(measured, u, mask=mask)
        prior_x = A_aug @ x + np.concatenate([sys.B @ u, np.zeros(A_aug.shape[0] - r)])
        prior_P = kf.steady_covariance if steady_state else A_aug @ P @ A_aug.T + Qw
        x, P = _dense_update(prior_x, prior_P, C_aug, sigma ** 2, y, valid)
        np.testing.assert_allclose(estimate, x, rtol=1e-9, atol=1e-11)
        if not steady_state:
            np.testing.assert_allclose(kf.covariance, P, rtol=1e-8, atol=1e-13)
        assert kf.valid_pixels == valid.sum()
        x = estimate          # both follow the same trajectory from here


def test_first_image_is_weighted_least_squares_on_valid_rows():
    sys = _system(seed=2, p=9)
    sigma = np.linspace(0.01, 0.09, 9)
    kf = dc.KalmanFilter(sys, measurement_std=sigma)
    rng = np.random.default_rng(0)
    y = rng.standard_normal(9)
    y[[1, 4]] = np.nan
    valid = np.isfinite(y)
    W = np.diag(1 / sigma[valid] ** 2)
    Cv = np.asarray(sys.C)[valid]
    expected = np.linalg.solve(Cv.T @ W @ Cv, Cv.T @ W @ y[valid])
    np.testing.assert_allclose(kf.update(y), expected, rtol=1e-10)


def test_constant_input_disturbance_is_estimated():
    sys = _system(seed=4, r=4, q=2, p=12)
    A, B, C = (np.asarray(M) for M in (sys.A, sys.B, sys.C))
    d = np.array([0.25, -0.15])
    kf = dc.KalmanFilter(sys, measurement_std=0.005, process_std=1e-3,
                         disturbance="input", disturbance_std=0.01)
    rng = np.random.default_rng(5)
    x = np.zeros(4)
    u = None
    for _ in range(400):
        kf.update(C @ x + 0.005 * rng.standard_normal(12), u)
        u = rng.uniform(-1, 1, 2)
        x = A @ x + B @ (u + d)
    kf.update(C @ x, u)
    np.testing.assert_allclose(kf.disturbance, d, atol=0.01)
    # The state estimate follows the true state.
    np.testing.assert_allclose(kf.x, x, atol=0.02)


def test_constant_output_disturbance_is_estimated_exactly_without_noise():
    sys = _system(seed=6, r=3, q=2, p=7)
    A, B, C = (np.asarray(M) for M in (sys.A, sys.B, sys.C))
    d = np.array([0.1, -0.2, 0.05])
    kf = dc.KalmanFilter(sys, measurement_std=0.01, process_std=1e-3,
                         disturbance="output", disturbance_std=0.01)
    rng = np.random.default_rng(1)
    x, u = np.zeros(3), None
    for _ in range(500):
        kf.update(C @ (x + d), u)
        u = rng.uniform(-1, 1, 2)
        x = A @ x + B @ u
    np.testing.assert_allclose(kf.disturbance, d, atol=1e-6)
    kf.update(C @ (x + d), u)
    np.testing.assert_allclose(kf.x, x, atol=1e-6)
    np.testing.assert_allclose(kf.measured_state, x + d, atol=1e-6)


def test_time_varying_covariance_converges_to_steady_one():
    sys = _system(seed=7)
    kf = dc.KalmanFilter(sys, measurement_std=0.02, process_std=0.01,
                         disturbance="input", disturbance_std=0.01,
                         steady_state=False, x0=np.zeros(3))
    for _ in range(300):
        kf.update(np.zeros(8), np.zeros(2))
    # After a correction the covariance is the posterior of the steady prior.
    kf.predict(np.zeros(2))
    np.testing.assert_allclose(kf.covariance, kf.steady_covariance, rtol=1e-6,
                               atol=1e-12)


def test_too_few_or_degenerate_valid_pixels_raise_and_leave_the_state():
    sys = _system(seed=8, r=3, p=6)
    kf = dc.KalmanFilter(sys)
    kf.update(np.zeros(6))
    before = kf.state.copy()
    y = np.full(6, np.nan)
    y[:2] = 0.1
    with pytest.raises(ValueError, match="2 valid pixels cannot determine the 3"):
        kf.update(y, np.zeros(2))
    np.testing.assert_array_equal(kf.state, before)
    # Three valid rows that are rank deficient: C on rows where one basis
    # vector vanishes.
    C = np.zeros((6, 3))
    C[:3] = np.eye(3)
    C[3:, :2] = np.linalg.qr(np.ones((3, 2)) + np.eye(3)[:, :2])[0]
    C = np.linalg.qr(C)[0]
    degenerate = control.ss(np.diag([0.5, 0.6, 0.7]), np.eye(3)[:, :2], C, 0, 1.0)
    kf = dc.KalmanFilter(degenerate)
    dead = np.abs(C[:, 2]) > 1e-12
    with pytest.raises(ValueError, match="rank deficient"):
        kf.update(np.zeros(6), mask=~dead)


def test_detectability_and_argument_checks():
    A = np.diag([1.0, 0.5])           # an integrator: no output disturbance
    sys = control.ss(A, [[1.0], [1.0]], np.eye(2), 0, 1.0)
    with pytest.raises(ValueError, match="not detectable"):
        dc.KalmanFilter(sys, disturbance="output")
    dc.KalmanFilter(sys, disturbance="input")
    twin = control.ss(np.diag([0.5, 0.6]), [[1.0, 1.0], [0.0, 0.0]], np.eye(2), 0, 1.0)
    with pytest.raises(ValueError, match="not detectable"):
        dc.KalmanFilter(twin, disturbance="input")
    wide = control.ss(np.diag([0.5, 0.6]), np.eye(2), [[1.0, 0.0]], 0, 1.0)
    with pytest.raises(ValueError, match="full column rank"):
        dc.KalmanFilter(wide)
    good = _system()
    with pytest.raises(ValueError, match="disturbance must be"):
        dc.KalmanFilter(good, disturbance="state")
    with pytest.raises(ValueError, match="measurement_std"):
        dc.KalmanFilter(good, measurement_std=[0.1, 0.2])
    with pytest.raises(ValueError, match="process_std"):
        dc.KalmanFilter(good, process_std=0.0)
    kf = dc.KalmanFilter(good)
    with pytest.raises(ValueError, match="mask"):
        kf.update(np.zeros(8), mask=np.ones(8))
    with pytest.raises(ValueError, match="y must have 8"):
        kf.update(np.zeros(7))
    with pytest.raises(RuntimeError, match="first image"):
        kf.predict(np.zeros(2))


def test_noise_from_residuals_recovers_the_noise_levels():
    r, p = 2, 6
    rng = np.random.default_rng(11)
    C = np.linalg.qr(rng.standard_normal((p, r)))[0]
    A, B = np.diag([0.8, 0.6]), np.array([[1.0], [0.5]])
    sys = control.ss(A, B, C, 0, 1.0)
    m = 20000
    u = rng.standard_normal((1, m))
    z = np.zeros((r, m + 1))
    for t in range(m):
        z[:, t + 1] = A @ z[:, t] + B @ u[:, t] + np.array([0.02, 0.04]) * rng.standard_normal(r)
    # Pixel noise only outside the basis: the in-basis part is process noise.
    outside = np.eye(p) - C @ C.T
    X = C @ z + outside @ (0.03 * rng.standard_normal((p, m + 1)))
    noise = dc.noise_from_residuals(sys, X, u)
    np.testing.assert_allclose(noise.process_std, [0.02, 0.04], rtol=0.03)
    expected = 0.03 * np.sqrt(np.diag(outside))
    np.testing.assert_allclose(noise.measurement_std, expected, rtol=0.03)
    kf = dc.KalmanFilter(sys, **noise.as_kwargs())
    assert kf.steady_covariance.shape == (2, 2)
    with pytest.raises(ValueError, match="U must have shape"):
        dc.noise_from_residuals(sys, X, u[:, 1:])


@pytest.mark.parametrize("blas_threads", [1, None])
def test_update_runs_with_its_blas_threads(monkeypatch, blas_threads):
    from threadpoolctl import threadpool_info, threadpool_limits

    def now():
        return {info["filepath"]: info["num_threads"] for info in threadpool_info()
                if info["user_api"] == "blas"}

    seen = []
    original = dc.KalmanFilter._correct

    def recording(self, *args):
        seen.append(now())
        return original(self, *args)

    monkeypatch.setattr(dc.KalmanFilter, "_correct", recording)
    kf = dc.KalmanFilter(_system(), blas_threads=blas_threads)
    with threadpool_limits(limits=2, user_api="blas"):
        caller = now()
        if 2 not in caller.values():
            pytest.skip("the BLAS here cannot run two threads")
        kf.update(np.zeros(8))
        assert now() == caller                     # restored on return
    expected = caller if blas_threads is None else {
        path: min(count, blas_threads) for path, count in caller.items()}
    assert seen == [expected]


# ------------------------------------------------- the 'combined' model
def _combined(sys, **options):
    options = {"measurement_std": 0.02, "process_std": 0.01,
               "disturbance_std": [0.0, 0.0, 0.004, 0.004, 0.002], **options}
    return dc.KalmanFilter(sys, disturbance="combined", **options)


def test_combined_start_covariance_matches_dlqe_of_its_offsets():
    import scipy.linalg

    sys = _system(seed=3)
    A, B, C = (np.asarray(M) for M in (sys.A, sys.B, sys.C))
    kf = _combined(sys, initial_disturbance_std=[0.3, 0.3, 0.5, 0.5, 0.0])
    N = kf.disturbance_output[:, 4:]
    # N spans the states no steady input reaches (independently: SciPy).
    reference = scipy.linalg.null_space(np.linalg.solve(np.eye(3) - A, B).T)
    assert N.shape == (3, 1)
    assert abs(float(N[:, 0] @ reference[:, 0])) == pytest.approx(1.0)
    # The walking part [x; c; d_o], written out: its DARE is the start
    # covariance; the gains are uncorrelated with their prior.
    A_w = np.block([[A, B, np.zeros((3, 1))],
                    [np.zeros((3, 3)), np.eye(3)]])
    C_w = np.hstack([C, np.zeros((8, 2)), C @ N])
    Qw = np.diag(np.array([0.01, 0.01, 0.01, 0.004, 0.004, 0.002]) ** 2)
    _, P, _ = control.dlqe(A_w, np.eye(6), C_w, Qw, 0.02 ** 2 * np.eye(8))
    keep = [0, 1, 2, 5, 6, 7]
    np.testing.assert_allclose(kf.steady_covariance[np.ix_(keep, keep)], P,
                               rtol=1e-7, atol=1e-12)
    np.testing.assert_array_equal(kf.steady_covariance[3:5], 0.0)
    # The start adds the prior: the gains' (uncorrelated) and the offsets'.
    np.testing.assert_allclose(
        kf.initial_covariance - kf.steady_covariance,
        np.diag([0, 0, 0, 0.09, 0.09, 0.25, 0.25, 0.0]), atol=1e-15)
    np.testing.assert_array_equal(kf.covariance, kf.initial_covariance)


def test_combined_time_varying_step_matches_the_dense_filter():
    sys = _system(seed=4)
    A, B, C = (np.asarray(M) for M in (sys.A, sys.B, sys.C))
    kf = _combined(sys)
    N = kf.disturbance_output[:, 4:]
    rng = np.random.default_rng(5)
    kf.update(C @ rng.standard_normal(3))
    x, P = kf.state.copy(), kf.covariance.copy()
    Q = np.diag(np.array([0.01] * 3 + [0.0, 0.0, 0.004, 0.004, 0.002]) ** 2)
    for _ in range(5):
        u, y = rng.uniform(0.5, 2.0, 2), C @ rng.standard_normal(3)
        # x+ = A x + B u + B diag(u) theta + B c; y = C (x + N d_o).
        A_u = np.block([[A, B * u, B, np.zeros((3, 1))],
                        [np.zeros((5, 3)), np.eye(5)]])
        C_aug = np.hstack([C, np.zeros((8, 4)), C @ N])
        x = A_u @ x + np.concatenate([B @ u, np.zeros(5)])
        P = A_u @ P @ A_u.T + Q
        x, P = _dense_update(x, P, C_aug, np.full(8, 0.02 ** 2), y,
                             np.ones(8, bool))
        np.testing.assert_allclose(kf.update(y, u), x, rtol=1e-8, atol=1e-10)
        np.testing.assert_allclose(kf.covariance, P, rtol=1e-7, atol=1e-12)
    np.testing.assert_allclose(kf.input_disturbance(u),
                               kf.disturbance[:2] * u + kf.disturbance[2:4])


@pytest.mark.parametrize("per_pixel", [False, True])
def test_combined_step_with_dead_pixels_matches_the_dense_filter(per_pixel):
    # The time-varying update in square-root form on each information path:
    # C'WC = I / sigma^2 (a scalar root), per-pixel weights (a Cholesky
    # root) and, at every other step, dead pixels (a root of the downdate).
    sys = _system(seed=8)
    A, B, C = (np.asarray(M) for M in (sys.A, sys.B, sys.C))
    sigma = np.linspace(0.01, 0.04, 8) if per_pixel else 0.02
    kf = _combined(sys, measurement_std=sigma)
    N = kf.disturbance_output[:, 4:]
    rng = np.random.default_rng(9)
    kf.update(C @ rng.standard_normal(3))
    x, P = kf.state.copy(), kf.covariance.copy()
    Q = np.diag(np.array([0.01] * 3 + [0.0, 0.0, 0.004, 0.004, 0.002]) ** 2)
    R_diag = np.broadcast_to(np.asarray(sigma) ** 2, (8,))
    for step in range(6):
        u, y = rng.uniform(0.5, 2.0, 2), C @ rng.standard_normal(3)
        valid = np.ones(8, dtype=bool)
        if step % 2:
            valid[rng.choice(8, size=2, replace=False)] = False
        A_u = np.block([[A, B * u, B, np.zeros((3, 1))],
                        [np.zeros((5, 3)), np.eye(5)]])
        C_aug = np.hstack([C, np.zeros((8, 4)), C @ N])
        x = A_u @ x + np.concatenate([B @ u, np.zeros(5)])
        x, P = _dense_update(x, A_u @ P @ A_u.T + Q, C_aug, R_diag, y, valid)
        estimate = kf.update(np.where(valid, y, np.nan), u)
        np.testing.assert_allclose(estimate, x, rtol=1e-8, atol=1e-10)
        np.testing.assert_allclose(kf.covariance, P, rtol=1e-7, atol=1e-12)
        np.testing.assert_array_equal(kf.covariance, kf.covariance.T)


def test_combined_gain_variance_stays_within_its_prior_at_constant_input():
    sys = _system(seed=6)
    u = np.array([1.0, 2.0])
    variances = []
    for bounded in (True, False):
        # Walking gains (not the default): the walk feeds the split of theta
        # u + c that a constant input does not show.
        kf = _combined(sys, initial_disturbance_std=[0.1, 0.1, 0.0, 0.0, 0.0],
                       disturbance_std=[0.02, 0.02, 0.05, 0.05, 0.002])
        if not bounded:
            kf._bounded_gains = None
        kf.update(np.zeros(8))
        for _ in range(400):
            kf.update(np.zeros(8), u)
        assert np.all(np.linalg.eigvalsh(kf.covariance) > -1e-12)
        variances.append(np.diag(kf.covariance)[3:5])
    assert np.all(variances[0] <= 0.1 ** 2 * (1 + 1e-12))
    # Unbounded: far above the prior.
    assert np.all(variances[1] > 4 * 0.1 ** 2)


def test_combined_gains_without_a_walk_need_no_bound():
    # The default: the gains do not walk, so their variances never grow and
    # the filter skips the bound; they stay within the prior all the same.
    sys = _system(seed=6)
    kf = _combined(sys, initial_disturbance_std=[0.1, 0.1, 0.0, 0.0, 0.0],
                   disturbance_std=[0.0, 0.0, 0.05, 0.05, 0.002])
    assert kf._bounded_gains is None
    rng = np.random.default_rng(4)
    kf.update(np.zeros(8))
    for _ in range(200):
        kf.update(0.01 * rng.standard_normal(8), rng.uniform(0.0, 2.0, 2))
        assert np.all(np.diag(kf.covariance)[3:5] <= 0.1 ** 2 * (1 + 1e-12))


def test_combined_detectability_and_argument_errors():
    # B of rank 1 for 2 heaters: the message says so and what to do.
    twin = control.ss(np.diag([0.5, 0.6, 0.7]), [[1.0, 1.0], [0.5, 0.5], [0.0, 0.0]],
                      np.linalg.qr(np.eye(4)[:, :3])[0], 0, 1.0)
    for model in ("input", "combined"):
        with pytest.raises(ValueError, match=r"B has numerical rank 1 < q = 2"):
            dc.KalmanFilter(twin, disturbance=model)
    integrator = control.ss(np.diag([1.0, 0.5]), [[1.0], [1.0]], np.eye(2), 0, 1.0)
    with pytest.raises(ValueError, match="eigenvalue 1"):
        dc.KalmanFilter(integrator, disturbance="combined")
    sys = _system()
    with pytest.raises(ValueError, match="disturbance_std must be positive"):
        _combined(sys, disturbance_std=[0.0, 0.0, 0.0, 0.004, 0.002])
    with pytest.raises(ValueError, match="gains of 'combined' need a positive"):
        _combined(sys, initial_disturbance_std=[0.0, 0.1, 0.1, 0.1, 0.1])
    with pytest.raises(ValueError, match="time-varying filter"):
        dc.KalmanFilter(sys, disturbance="input", initial_disturbance_std=0.1)
    with pytest.raises(ValueError, match="initial_disturbance_std"):
        _combined(sys, initial_disturbance_std=[0.1, 0.1])
    with pytest.raises(ValueError, match="steady_state"):
        _combined(sys, steady_state=True)
    with pytest.raises(ValueError, match="disturbance must be one of"):
        dc.KalmanFilter(sys, disturbance=["input"])


def test_combined_default_walks_follow_the_camera_noise():
    from dmdctrl import estimation

    sys = _system()
    stds = [_combined(sys, disturbance_std=None, measurement_std=sigma)
            .process_covariance.diagonal()[3:] ** 0.5 for sigma in (0.01, 0.03)]
    for std, sigma in zip(stds, (0.01, 0.03)):
        np.testing.assert_array_equal(std[:2], 0.0)
        np.testing.assert_allclose(std[2:4], estimation.COMBINED_OFFSET_WALK
                                   * 0.01 ** 2 / sigma)
        np.testing.assert_allclose(std[4:], estimation.COMBINED_OUTPUT_WALK
                                   * 0.01 ** 2 / sigma)
    # A three times noisier camera: walks three times slower.
    np.testing.assert_allclose(stds[0][2:], 3 * stds[1][2:])


def test_detectability_error_names_a_rank_deficient_identified_b():
    # Two input changes for four heaters: the fitted B has rank <= 3.
    plant = dc.HeatPlant2D(grid_shape=13, length=6.0, alpha=0.5,
                           heater_positions=[[3, 3], [3, 9], [9, 3], [9, 9]],
                           window=((1, 12), (1, 12)))
    u = dc.random_steps(q=4, steps=300, hold=100, seed=0)
    # The fit itself already warns that B lost rank.
    with pytest.warns(UserWarning, match="numerical rank 3 < q = 4"):
        model = dc.fit_dmdc(plant.observe(plant.simulate(u)), u, r=8, s=10)
    rank = np.linalg.matrix_rank(model.B, tol=1e-10 * np.abs(model.B).max())
    assert rank < 4
    with pytest.raises(ValueError, match=rf"B has numerical rank {rank} < q = 4 "
                                         r".*fewer input changes than heaters"):
        dc.KalmanFilter(model, disturbance="input")


# -------------------------------------------- the uncertainty back-off
def _dense_steady_output_std(kf, sys, u, disturbance, posterior_of_steady):
    """Per-pixel std of the steady output, written out on p x p matrices:
    J(u) from its definition, P_dd from the filter's covariance (or the
    steady posterior from the pixel innovation covariance)."""
    A, B, C = (np.asarray(M) for M in (sys.A, sys.B, sys.C))
    r, q = B.shape
    G = np.linalg.solve(np.eye(r) - A, B)
    if disturbance == "input":
        J = G
    else:                                   # combined: [G diag(u), G, N]
        N = kf.disturbance_output[:, 2 * q:]
        J = np.hstack([G * u, G, N])
    P_dd = kf.covariance[r:, r:]
    if posterior_of_steady:
        P = kf.steady_covariance
        C_aug = C @ kf.H
        innovation = C_aug @ P @ C_aug.T + np.diag(kf._sigma ** 2)
        gain = P @ C_aug.T @ np.linalg.inv(innovation)
        P_dd = P_dd - (P - gain @ C_aug @ P)[r:, r:]
    pixels = C @ J @ P_dd @ J.T @ C.T
    return np.sqrt(np.maximum(np.diag(pixels), 0.0))


@pytest.mark.parametrize("disturbance", ["input", "combined"])
def test_steady_output_std_matches_the_dense_pixel_covariance(disturbance):
    sys = _system(seed=5)
    options = (dict(disturbance_std=[0.0, 0.0, 0.004, 0.004, 0.002])
               if disturbance == "combined"
               else dict(steady_state=False, initial_disturbance_std=0.2))
    kf = dc.KalmanFilter(sys, measurement_std=0.02, process_std=0.01,
                         disturbance=disturbance, uncertainty_backoff=2.0,
                         **options)
    rng = np.random.default_rng(6)
    x = np.zeros(3)
    kf.update(np.asarray(sys.C) @ x)
    for _ in range(4):
        u = rng.uniform(0.5, 2.0, 2)
        x = np.asarray(sys.A) @ x + np.asarray(sys.B) @ (0.9 * u)
        kf.update(np.asarray(sys.C) @ x, u)
    u_s = np.array([1.5, 0.7])
    for excess in (False, True):
        expected = _dense_steady_output_std(kf, sys, u_s, disturbance, excess)
        np.testing.assert_allclose(kf.steady_output_std(u_s, excess=excess),
                                   expected, rtol=1e-9, atol=1e-12)
    # The MPC's back-off: the factor times the excess std, in single
    # precision (relative error about 1e-7 of the largest variance).
    expected = 2.0 * _dense_steady_output_std(kf, sys, u_s, disturbance, True)
    np.testing.assert_allclose(kf.output_backoff(u_s), expected,
                               rtol=1e-5, atol=1e-6 * expected.max())
    # On a few pixels: their rows only, in double precision.
    pixels = np.array([5, 0, 7])
    np.testing.assert_allclose(kf.output_backoff(u_s, pixels=pixels),
                               expected[pixels], rtol=1e-9, atol=1e-12)
    for bad in ([0.5], [8], [-1], [[1, 2]]):
        with pytest.raises(ValueError, match="pixels"):
            kf.output_backoff(u_s, pixels=bad)
    assert np.all(kf.steady_output_std(u_s) > 0)
    # A larger input: for 'combined' its gains' error grows the std.
    u_large = 3.0 * u_s
    larger = 2.0 * _dense_steady_output_std(kf, sys, u_large, disturbance, True)
    np.testing.assert_allclose(kf.output_backoff(u_large), larger,
                               rtol=1e-5, atol=1e-6 * larger.max())
    if disturbance == "combined":
        assert larger.max() > expected.max()


def test_backoff_shrinks_to_the_steady_value_as_the_filter_converges():
    # A time-varying input-offset filter started with a prior converges to
    # the steady filter: its excess std falls from the prior's to 0.
    sys = _system(seed=7)
    kf = dc.KalmanFilter(sys, measurement_std=0.02, process_std=0.01,
                         disturbance="input", steady_state=False,
                         initial_disturbance_std=0.3, uncertainty_backoff=1.0)
    A, B, C = (np.asarray(M) for M in (sys.A, sys.B, sys.C))
    u, x = np.array([1.0, -0.5]), np.zeros(3)
    kf.update(C @ x)
    largest = [kf.output_backoff(u).max()]
    for _ in range(200):
        x = A @ x + B @ (u + 0.2)
        kf.update(C @ x, u)
        largest.append(kf.output_backoff(u).max())
    largest = np.array(largest)
    # Non-increasing (up to the single precision of the pixel products).
    assert np.all(np.diff(largest) <= 1e-6 * largest[0])
    assert largest[-1] < 1e-4 * largest[0]
    # ... the covariance it converged to is the steady filter's posterior.
    np.testing.assert_allclose(kf.covariance, kf.steady_posterior,
                               rtol=1e-6, atol=1e-12)
    # Without the excess the std is the steady filter's own (not 0).
    steady = dc.KalmanFilter(sys, measurement_std=0.02, process_std=0.01,
                             disturbance="input")
    assert np.all(kf.steady_output_std(u, excess=False) > 0)
    np.testing.assert_allclose(kf.steady_output_std(u, excess=False),
                               steady.steady_output_std(u, excess=False),
                               rtol=1e-6)


def test_uncertainty_backoff_argument_checks():
    sys = _system()
    for value in (-1.0, np.nan, True, [1.0]):
        with pytest.raises(ValueError, match="uncertainty_backoff"):
            dc.KalmanFilter(sys, disturbance="combined", uncertainty_backoff=value)
    # A steady-state filter (or none) has nothing to back off from.
    for options in (dict(disturbance="input"), dict(disturbance=None,
                                                    steady_state=False)):
        with pytest.raises(ValueError, match="uncertainty_backoff needs"):
            dc.KalmanFilter(sys, uncertainty_backoff=1.0, **options)
    kf = dc.KalmanFilter(sys, disturbance="combined")
    assert kf.uncertainty_backoff is None and kf.output_backoff([1.0, 1.0]) is None
    with pytest.raises(ValueError, match="u must be 2"):
        kf.steady_output_std([1.0])
