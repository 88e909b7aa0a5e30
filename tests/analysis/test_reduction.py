"""Hankel singular values and balanced truncation of discrete systems."""

import numpy as np
import pytest
import scipy.linalg

import dmdctrl as dc
from _analysis_helpers import random_stable_system


# ---------------------------------------------------- balanced truncation
def test_hankel_singular_values_against_dense_and_slycot(rng):
    from slycot import ab09ad

    sys = random_stable_system(rng, n=8, q=2, p=3)
    hsv = dc.hankel_singular_values(sys)
    wc = scipy.linalg.solve_discrete_lyapunov(sys.A, sys.B @ sys.B.T)
    wo = scipy.linalg.solve_discrete_lyapunov(sys.A.T, sys.C.T @ sys.C)
    dense = np.sqrt(np.sort(np.linalg.eigvals(wc @ wo).real)[::-1])
    np.testing.assert_allclose(hsv, dense, rtol=1e-8)
    slycot_hsv = ab09ad("D", "B", "N", 8, 2, 3, sys.A, sys.B, sys.C, nr=8, tol=0.0)[4]
    np.testing.assert_allclose(hsv, slycot_hsv, rtol=1e-8)


def frequency_response_gap(full, reduced, samples=400):
    gaps = []
    for z in np.exp(1j * np.linspace(0, np.pi, samples)):
        g = full.C @ np.linalg.solve(z * np.eye(full.nstates) - full.A, full.B) + full.D
        gr = (reduced.C @ np.linalg.solve(z * np.eye(reduced.nstates) - reduced.A,
                                          reduced.B) + reduced.D)
        gaps.append(np.linalg.norm(g - gr, 2))
    return max(gaps)


@pytest.mark.parametrize("method", ["sqrt", "slycot"])
def test_balanced_truncation_error_bound(method, rng):
    sys = random_stable_system(rng, n=10, q=2, p=2, radius=0.95)
    for r in (2, 5, 8):
        result = dc.balanced_truncation(sys, r, method=method)
        reduced = result.system
        assert reduced.isdtime(strict=True) and reduced.dt == sys.dt
        assert reduced.nstates == r
        assert np.max(np.abs(np.linalg.eigvals(reduced.A))) < 1
        gap = frequency_response_gap(sys, reduced)
        np.testing.assert_allclose(result.error_bound,
                                   2 * result.hankel_singular_values[r:].sum())
        assert gap <= result.error_bound * (1 + 1e-9)
    # Square-root balancing at full order: both Gramians are diag(hsv), and
    # the projections are inverse to each other.  (Truncations of a balanced
    # discrete system are stable but in general no longer balanced.)
    if method == "sqrt":
        full = dc.balanced_truncation(sys, sys.nstates)
        hsv = np.diag(full.hankel_singular_values)
        np.testing.assert_allclose(dc.controllability_gramian(full.system), hsv,
                                   atol=1e-9 * hsv[0, 0])
        np.testing.assert_allclose(dc.observability_gramian(full.system), hsv,
                                   atol=1e-9 * hsv[0, 0])
        np.testing.assert_allclose(full.left_projection @ full.right_projection,
                                   np.eye(sys.nstates), atol=1e-9)


def test_balanced_truncation_matches_slycot_response(rng):
    sys = random_stable_system(rng, n=9, q=1, p=1)
    ours = dc.balanced_truncation(sys, 4).system
    theirs = dc.balanced_truncation(sys, 4, method="slycot").system
    # Same reduced model up to a state transformation: same Markov parameters.
    for k in range(6):
        np.testing.assert_allclose(ours.C @ np.linalg.matrix_power(ours.A, k) @ ours.B,
                                   theirs.C @ np.linalg.matrix_power(theirs.A, k) @ theirs.B,
                                   rtol=1e-7, atol=1e-10)
    with pytest.raises(ValueError, match="r must"):
        dc.balanced_truncation(sys, 10)
    with pytest.raises(ValueError, match="method"):
        dc.balanced_truncation(sys, 2, method="hankel")
