"""Gramians: dense solvers, the modal closed form and the low-rank Smith factor."""

import control
import numpy as np
import pytest
import scipy.linalg

import dmdctrl as dc
from _analysis_helpers import explicit_sum, random_stable_system, relative
from _analysis_helpers import plate15, plate15_ss  # noqa: F401  (fixtures)


# ------------------------------------------------------------------ Gramians
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_gramians_match_scipy_and_control_gram(seed):
    sys = random_stable_system(np.random.default_rng(seed))
    a, b, c = sys.A, sys.B, sys.C
    reference_c = scipy.linalg.solve_discrete_lyapunov(a, b @ b.T)
    reference_o = scipy.linalg.solve_discrete_lyapunov(a.T, c.T @ c)
    for method in ("slycot", "scipy", "auto"):
        wc = dc.controllability_gramian(sys, method=method)
        wo = dc.observability_gramian(sys, method=method)
        assert relative(wc, reference_c) < 1e-9
        assert relative(wo, reference_o) < 1e-9
        # The Lyapunov residual, independently of any solver.
        assert relative(a @ wc @ a.T + b @ b.T, wc) < 1e-9
    assert relative(dc.controllability_gramian(sys), control.gram(sys, "c")) < 1e-9
    assert relative(dc.observability_gramian(sys), control.gram(sys, "o")) < 1e-9


@pytest.mark.parametrize("horizon", [1, 2, 7, 30])
def test_finite_horizon_is_the_explicit_sum(horizon, rng):
    sys = random_stable_system(rng)
    a, b, c = sys.A, sys.B, sys.C
    assert relative(dc.controllability_gramian(sys, horizon=horizon),
                    explicit_sum(a, b @ b.T, horizon)) < 1e-12
    assert relative(dc.observability_gramian(sys, horizon=horizon, method="scipy"),
                    explicit_sum(a.T, c.T @ c, horizon)) < 1e-12


def test_unstable_system_needs_a_horizon(rng):
    sys = random_stable_system(rng, radius=1.05)
    with pytest.raises(ValueError, match="not asymptotically stable.*horizon"):
        dc.controllability_gramian(sys)
    with pytest.raises(ValueError, match="not asymptotically stable"):
        dc.observability_gramian(sys, method="scipy")
    # Finite horizons exist for any A.
    finite = dc.controllability_gramian(sys, horizon=5)
    assert relative(finite, explicit_sum(sys.A, sys.B @ sys.B.T, 5)) < 1e-12
    with pytest.raises(ValueError, match="not asymptotically stable"):
        dc.hankel_singular_values(sys)


def test_bad_arguments(rng):
    sys = random_stable_system(rng)
    with pytest.raises(ValueError, match="discrete-time"):
        dc.controllability_gramian(control.ss(-np.eye(2), np.ones((2, 1)),
                                              np.ones((1, 2)), 0))
    with pytest.raises(TypeError, match="control.StateSpace"):
        dc.controllability_gramian(np.eye(3))
    with pytest.raises(ValueError, match="horizon"):
        dc.controllability_gramian(sys, horizon=0)
    with pytest.raises(ValueError, match="method"):
        dc.controllability_gramian(sys, method="magic")
    with pytest.raises(ValueError, match="not symmetric"):
        dc.controllability_gramian(sys, method="modal")
    with pytest.raises(ValueError, match="space"):
        dc.controllability_report(sys, space="pixels")


@pytest.mark.parametrize("horizon", [None, 6])
def test_plate_modal_gramians_match_dense_solvers(plate15, plate15_ss, horizon):
    for kind in ("controllability", "observability", "output_controllability"):
        modal = getattr(dc, f"{kind}_gramian")(plate15, horizon=horizon)
        for method in ("slycot", "scipy"):
            dense = getattr(dc, f"{kind}_gramian")(plate15_ss, horizon=horizon,
                                                   method=method)
            assert relative(modal, dense) < 1e-9, (kind, method)
    if horizon is None:
        assert relative(dc.controllability_gramian(plate15),
                        control.gram(plate15_ss, "c")) < 1e-9


def test_symmetric_statespace_modal_path(rng):
    sys = random_stable_system(rng, n=9, symmetric=True)
    for horizon in (None, 4):
        assert relative(dc.controllability_gramian(sys, horizon=horizon, method="modal"),
                        dc.controllability_gramian(sys, horizon=horizon,
                                                   method="scipy")) < 1e-10
    assert relative(dc.observability_gramian(sys, method="modal"),
                    control.gram(sys, "o")) < 1e-9


def test_modal_path_on_a_medium_plate_matches_dense_dlyap():
    plant = dc.HeatPlant2D(grid_shape=(21, 19), heater_positions=[[4, 4], [10, 13], [17, 7]],
                           window=((3, 18), (2, 16)))
    sys = plant.to_statespace()
    wy = dc.output_controllability_gramian(plant)
    dense = scipy.linalg.solve_discrete_lyapunov(sys.A, sys.B @ sys.B.T)
    assert relative(wy, sys.C @ dense @ sys.C.T) < 1e-9


def test_low_rank_smith_factor(rng, plate15):
    sys = random_stable_system(rng, n=40, q=3, p=2, radius=0.95)
    for kind in ("controllability", "observability"):
        function = getattr(dc, f"{kind}_gramian")
        assert relative(function(sys, method="smith"), function(sys, method="scipy")) < 1e-9
    factor = dc.controllability_gramian_factor(sys, horizon=12)
    assert relative(factor @ factor.T, explicit_sum(sys.A, sys.B @ sys.B.T, 12)) < 1e-9
    # The plate's factor is iterated with its fast solver, not a dense A.
    plate_factor = dc.controllability_gramian_factor(plate15)
    assert plate_factor.shape[1] < plate15.n_states
    assert relative(plate_factor @ plate_factor.T, dc.controllability_gramian(plate15)) < 1e-9
    assert relative(dc.output_controllability_gramian(plate15, method="smith"),
                    dc.output_controllability_gramian(plate15)) < 1e-9
    with pytest.raises(ValueError, match="not asymptotically stable"):
        dc.controllability_gramian_factor(random_stable_system(rng, radius=1.01))
    with pytest.raises(RuntimeError, match="did not converge"):
        dc.controllability_gramian_factor(sys, max_steps=5)


# ------------------------------------ factor accuracy on slow systems (issue 13)
def _slow_systems():
    rng = np.random.default_rng(13)
    n = 20
    general = rng.standard_normal((n, n))
    laplacian = -2 * np.eye(n) + np.eye(n, k=1) + np.eye(n, k=-1)
    return {
        # a sampled 1-D heat equation: rho(A) = 0.99996, ||W|| ~ 1e3 ||B B'||
        "heat": scipy.linalg.expm(0.01 * laplacian),
        "nonnormal": 0.999 * general / np.max(np.abs(np.linalg.eigvals(general))),
    }


@pytest.mark.parametrize("name", ["heat", "nonnormal"])
@pytest.mark.parametrize("kind", ["c", "o"])
def test_gramian_factors_meet_a_1e10_stein_residual_on_slow_systems(name, kind):
    a = _slow_systems()[name]
    rng = np.random.default_rng(1)
    b, c = rng.standard_normal((20, 2)), rng.standard_normal((1, 20))
    sys = control.ss(a, b, c, 0, 1.0)
    if kind == "c":
        z, q, step = dc.controllability_gramian_factor(sys), b @ b.T, a
    else:
        z, q, step = dc.observability_gramian_factor(sys), c.T @ c, a.T
    w = z @ z.T
    residual = np.linalg.norm(step @ w @ step.T - w + q)
    assert residual <= 1e-10 * np.linalg.norm(w)
    # pyMOR's measure, relative to the right-hand side, holds too
    assert residual <= 1e-10 * np.linalg.norm(q)
    dense = scipy.linalg.solve_discrete_lyapunov(step, q)
    assert relative(w, dense) <= 1e-10
    # python-control's convention: W = R' R with R upper triangular
    r = dc.upper_cholesky_factor(factor=z)
    np.testing.assert_allclose(r.T @ r, w, rtol=0, atol=1e-12 * np.linalg.norm(w))


def test_observability_factor_is_the_dual_and_refuses_unstable(rng):
    sys = random_stable_system(rng, n=6, q=2, p=3)
    z = dc.observability_gramian_factor(sys)
    dense = scipy.linalg.solve_discrete_lyapunov(sys.A.T, sys.C.T @ sys.C)
    np.testing.assert_allclose(z @ z.T, dense, atol=1e-11 * np.linalg.norm(dense))
    np.testing.assert_allclose(dc.observability_gramian_factor(sys, horizon=4)
                               @ dc.observability_gramian_factor(sys, horizon=4).T,
                               explicit_sum(sys.A.T, sys.C.T @ sys.C, 4), atol=1e-10)
    unstable = control.ss(np.diag([1.2, 0.5]), [[1.0], [1.0]], [[1.0, 1.0]], 0, 1.0)
    with pytest.raises(ValueError, match="horizon"):
        dc.observability_gramian_factor(unstable)
