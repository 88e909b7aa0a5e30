"""fit_dmdc and dmdc_factors against independent solvers and PyDMD
(dmdctrl.dmd._fit)."""

import warnings

import numpy as np
import pytest

import dmdctrl as dc
from dmdctrl import dmd as dmd_module
from dmd_helpers import low_rank_data, markov, assert_markov_close


@pytest.mark.parametrize("method", ["exact", "randomized"])
def test_exact_recovery_of_low_rank_system(rng, method):
    A, B, C, X, u = low_rank_data(rng)
    model = dc.fit_dmdc(X, u, r=4, s=6, svd_method=method)
    assert model.svd_methods == (method, method)
    assert (model.r, model.s, model.n_states_full, model.n_inputs) == (4, 6, 300, 2)
    assert_markov_close(model, markov(A, B, C), 1e-10)
    np.testing.assert_allclose(np.sort_complex(model.eigs),
                               np.sort_complex(np.linalg.eigvals(A)), atol=1e-10)
    # exact modes are eigenvectors of the true full operator C A C^+ on range(C)
    full_operator_modes = C @ (A @ (np.linalg.pinv(C) @ model.exact_modes))
    np.testing.assert_allclose(full_operator_modes, model.exact_modes * model.eigs,
                               atol=1e-9 * np.abs(model.exact_modes).max())
    # projected modes: U_r W with A W = W Lambda
    W = model.basis.T @ model.modes
    np.testing.assert_allclose(model.A @ W, W * model.eigs, atol=1e-10)


def test_agrees_with_dense_least_squares(rng):
    n, m, q, r = 40, 90, 3, 12
    X = rng.standard_normal((n, m + 1))
    u = rng.standard_normal((q, m))
    model = dc.fit_dmdc(X, u, r=r, s=n + q)
    omega = np.vstack([X[:, :-1], u])
    Y = X[:, 1:]
    # the unique least-squares [A B] = Y pinv(Omega), by an independent solver
    G = np.linalg.lstsq(omega.T, Y.T, rcond=None)[0].T
    A_full, B_full = G[:, :n], G[:, n:]
    Ur = np.linalg.svd(Y)[0][:, :r]
    projector = Ur @ Ur.T
    np.testing.assert_allclose(model.basis @ model.A @ model.basis.T,
                               projector @ A_full @ projector, atol=1e-10)
    np.testing.assert_allclose(model.basis @ model.B, projector @ B_full, atol=1e-10)


def test_truncated_omega_agrees_with_truncated_pinv(rng):
    n, m, q, r, s = 30, 80, 2, 8, 15
    X = rng.standard_normal((n, m + 1)) * np.logspace(0, -3, n)[:, None]
    u = rng.standard_normal((q, m))
    model = dc.fit_dmdc(X, u, r=r, s=s)
    omega = np.vstack([X[:, :-1], u])
    sigma = np.linalg.svd(omega, compute_uv=False)
    # numpy's pinv with the cut between sigma_s and sigma_s+1 = rank-s pinv
    cut = 0.5 * (sigma[s - 1] + sigma[s]) / sigma[0]
    G = X[:, 1:] @ np.linalg.pinv(omega, rtol=cut)
    Ur = np.linalg.svd(X[:, 1:])[0][:, :r]
    np.testing.assert_allclose(model.basis @ model.A @ model.basis.T,
                               Ur @ Ur.T @ G[:, :n] @ Ur @ Ur.T, atol=1e-10)
    np.testing.assert_allclose(model.basis @ model.B, Ur @ Ur.T @ G[:, n:],
                               atol=1e-10)


def test_agrees_with_pydmd(small_experiment):
    pydmd = pytest.importorskip("pydmd")
    _, u, images = small_experiment
    snapshots = images.reshape(len(images), -1).T
    model = dc.fit_dmdc(images, u, r=10, s=14)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        peer = pydmd.DMDc(svd_rank=10, svd_rank_omega=14).fit(snapshots, u)
    A_peer = peer.operator.as_numpy_array
    B_peer = peer.basis.T @ peer.B          # PyDMD's B is U_r B~
    expected = markov(A_peer, B_peer, peer.basis, 12)
    assert_markov_close(model, expected, 1e-10)
    np.testing.assert_allclose(np.sort_complex(model.eigs),
                               np.sort_complex(peer.eigs), atol=1e-10)
    np.testing.assert_allclose(model.basis @ model.A @ model.basis.T,
                               peer.basis @ A_peer @ peer.basis.T, atol=1e-10)


def test_invariant_under_singular_vector_sign_flips(rng):
    A, B, C, X, u = low_rank_data(rng, n=50, order=5, q=2, steps=120)
    omega = np.vstack([X[:, :-1], u])
    Y = X[:, 1:]
    Uo, so, Vto = np.linalg.svd(omega, full_matrices=False)
    Ur = np.linalg.svd(Y, full_matrices=False)[0][:, :5]
    s = 7
    reference = dmd_module._projected_operators(50, Uo[:, :s], so[:s],
                                                Y @ Vto[:s].T, Ur)
    flip_s = rng.choice([-1.0, 1.0], s)
    flip_r = rng.choice([-1.0, 1.0], 5)
    flipped = dmd_module._projected_operators(
        50, Uo[:, :s] * flip_s, so[:s], Y @ (Vto[:s].T * flip_s), Ur * flip_r)
    np.testing.assert_allclose(flipped[0], flip_r[:, None] * reference[0] * flip_r,
                               atol=1e-12)
    for A_, B_, basis in ((reference[0], reference[1], Ur),
                          (flipped[0], flipped[1], Ur * flip_r)):
        np.testing.assert_allclose(markov(A_, B_, basis), markov(A, B, C),
                                   atol=1e-10 * np.abs(markov(A, B, C)).max())
    # and the fit itself does not depend on the random start of the Krylov basis
    a = dc.fit_dmdc(X, u, r=5, s=7, svd_method="randomized", seed=1)
    b = dc.fit_dmdc(X, u, r=5, s=7, svd_method="randomized", seed=2)
    np.testing.assert_allclose(a.markov_parameters(6), b.markov_parameters(6),
                               atol=1e-10 * np.abs(a.markov_parameters(6)).max())


@pytest.mark.parametrize("kwargs, message", [
    (dict(r=21), r"r = 21 .* 1 <= r <= 20"),
    (dict(s=23), r"s = 23 .* 1 <= s <= 22"),
    (dict(r=0), "r = 0"),
    (dict(s=0.0), r"s as an energy threshold must be in \(0, 1\]"),
    (dict(r=1.5), r"r as an energy threshold must be in \(0, 1\]"),
    (dict(s=-0.2), r"s as an energy threshold"),
    (dict(energy="cubed"), "energy must be one of"),
    (dict(svd_method="fast"), "svd_method must be one of"),
    (dict(svd_tolerance=0.0), "svd_tolerance"),
    (dict(oversampling=-1), "oversampling"),
    (dict(max_iterations=0), "max_iterations"),
    (dict(dt=0.0), "dt must be"),
])
def test_bad_options(good_data, kwargs, message):
    with pytest.raises(ValueError, match=message):
        dc.fit_dmdc(*good_data, **{"r": 2, "s": 3, **kwargs})


def test_dmdc_factors_match_truncated_pseudoinverse(rng):
    # A_hat, B_hat = Y pinv_s(Omega), the rank-s pseudo-inverse formed densely
    X = rng.standard_normal((6, 31))
    U = rng.standard_normal((2, 30))
    omega = np.vstack([X[:, :-1], U])
    u, sv, vt = np.linalg.svd(omega, full_matrices=False)
    s = 5
    dense = X[:, 1:] @ (vt[:s].T / sv[:s]) @ u[:, :s].T
    factors = dc.dmdc_factors(X, U, s=s)
    np.testing.assert_allclose(factors.apply_A_hat(np.eye(6)), dense[:, :6], atol=1e-12)
    np.testing.assert_allclose(factors.B_hat, dense[:, 6:], atol=1e-12)
    assert (factors.s, factors.n_states, factors.n_inputs, factors.n_pairs) == (5, 6, 2, 30)
    with pytest.raises(ValueError, match="s must be at most"):
        dc.dmdc_factors(X, U, s=9)
    with pytest.raises(ValueError, match="s must be"):
        dc.dmdc_factors(X, U, s=0)
