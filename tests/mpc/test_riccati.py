"""The Riccati factorisation against the dense KKT solve of the same LQ."""

import numpy as np
import pytest
import scipy.linalg

from dmdctrl.mpc._riccati import RiccatiFactor


def random_lq(seed, N=5, r=4, q=3):
    rng = np.random.default_rng(seed)
    A = rng.standard_normal((r, r)) / np.sqrt(r)
    B = rng.standard_normal((r, q))
    Q = []
    for _ in range(N):
        F = rng.standard_normal((r, r))
        Q.append(F @ F.T / r)
    R = []
    for _ in range(N):
        F = rng.standard_normal((q, q))
        R.append(F @ F.T / q + 0.5 * np.eye(q))
    return rng, A, B, np.array(Q), np.array(R)


def condensed(A, B, Q, R, x0, sigma, rho, c):
    """x = D + Gamma v: the Hessian H and gradient g at v = 0 of the LQ
    objective in the stacked inputs, and Gamma, D."""
    N, r, q = Q.shape[0], A.shape[0], B.shape[1]
    Gamma = np.zeros((N * r, N * q))
    D = np.zeros(N * r)
    x = x0.copy()
    for k in range(N):
        x = A @ x + c[k]
        D[k * r:(k + 1) * r] = x
        for j in range(k + 1):
            Gamma[k * r:(k + 1) * r, j * q:(j + 1) * q] = (
                np.linalg.matrix_power(A, k - j) @ B)
    Qbar = scipy.linalg.block_diag(*Q)
    Rbar = scipy.linalg.block_diag(*R)
    H = Gamma.T @ Qbar @ Gamma + Rbar
    g = Gamma.T @ (Qbar @ D + sigma.ravel()) + rho.ravel()
    return H, g, Gamma, D


def dense_minimiser(A, B, Q, R, free, x0, sigma, rho, c):
    """Condense x = Phi x0 + Gamma v + D and solve the normal equations."""
    N, r, q = Q.shape[0], A.shape[0], B.shape[1]
    H, g, Gamma, D = condensed(A, B, Q, R, x0, sigma, rho, c)
    mask = free.ravel()
    v = np.zeros(N * q)
    v[mask] = np.linalg.solve(H[np.ix_(mask, mask)], -g[mask])
    return (D + Gamma @ v).reshape(N, r), v.reshape(N, q)


@pytest.mark.parametrize("seed", range(4))
def test_solve_equals_the_dense_condensed_solve(seed):
    rng, A, B, Q, R = random_lq(seed)
    N, r, q = Q.shape[0], A.shape[0], B.shape[1]
    free = rng.random((N, q)) > 0.3
    free[seed % N] = False                  # a stage with every input fixed
    x0, sigma = rng.standard_normal(r), rng.standard_normal((N, r))
    rho, c = rng.standard_normal((N, q)), rng.standard_normal((N, r))
    states, inputs = RiccatiFactor(A, B, Q, R, free).solve(x0, sigma, rho, c)
    want_states, want_inputs = dense_minimiser(A, B, Q, R, free, x0, sigma,
                                               rho, c)
    np.testing.assert_allclose(states, want_states, rtol=1e-10, atol=1e-10)
    np.testing.assert_allclose(inputs, want_inputs, rtol=1e-10, atol=1e-10)
    assert np.all(inputs[~free] == 0)


def test_several_right_hand_sides_are_the_columns_solved_alone():
    rng, A, B, Q, R = random_lq(7)
    N, r, q = Q.shape[0], A.shape[0], B.shape[1]
    factor = RiccatiFactor(A, B, Q, R)
    m = 3
    sigma = rng.standard_normal((N, r, m))
    rho = rng.standard_normal((N, q, m))
    states, inputs = factor.solve(state_terms=sigma, input_terms=rho)
    for j in range(m):
        alone = factor.solve(state_terms=sigma[..., j], input_terms=rho[..., j])
        np.testing.assert_allclose(states[..., j], alone[0], atol=1e-12)
        np.testing.assert_allclose(inputs[..., j], alone[1], atol=1e-12)


def test_input_terms_give_the_inverse_of_the_condensed_hessian():
    """With x0 = 0 and no drift, input terms h solve H v = -h."""
    rng, A, B, Q, R = random_lq(3, N=4)
    N, r, q = Q.shape[0], A.shape[0], B.shape[1]
    factor = RiccatiFactor(A, B, Q, R)
    h = rng.standard_normal((N, q, N * q))
    _, inputs = factor.solve(input_terms=h)
    columns = inputs.reshape(N * q, N * q)
    zero = np.zeros
    _, v0 = dense_minimiser(A, B, Q, R, np.ones((N, q), bool), zero(r),
                            zero((N, r)), h[..., 0], zero((N, r)))
    np.testing.assert_allclose(columns[:, 0], v0.ravel(), atol=1e-10)
    # H^-1 is symmetric: so is the matrix of the solves of -e_j.
    _, unit = factor.solve(input_terms=-np.eye(N * q).reshape(N, q, N * q))
    inverse = unit.reshape(N * q, N * q)
    np.testing.assert_allclose(inverse, inverse.T, atol=1e-10)


def test_indefinite_stage_raises():
    _, A, B, Q, R = random_lq(1)
    R[2] = -np.eye(R.shape[1]) * 1e3
    with pytest.raises(np.linalg.LinAlgError):
        RiccatiFactor(A, B, Q, R)


def test_wrong_shapes_name_the_argument():
    _, A, B, Q, R = random_lq(1)
    with pytest.raises(ValueError, match="free"):
        RiccatiFactor(A, B, Q, R, free=np.ones((2, 2), bool))
    with pytest.raises(ValueError, match="R_stages"):
        RiccatiFactor(A, B, Q, R[:, :2, :2])


@pytest.mark.parametrize("seed", range(3))
def test_gradient_is_the_condensed_gradient_at_the_fixed_inputs(seed):
    """The gradient of the objective through the dynamics, against the
    condensed H v + g, at the minimiser: nonzero only at the fixed inputs."""
    rng, A, B, Q, R = random_lq(seed)
    N, r, q = Q.shape[0], A.shape[0], B.shape[1]
    free = rng.random((N, q)) > 0.4
    x0, sigma = rng.standard_normal(r), rng.standard_normal((N, r))
    rho, c = rng.standard_normal((N, q)), rng.standard_normal((N, r))
    states, inputs, gradient = RiccatiFactor(A, B, Q, R, free).solve(
        x0, sigma, rho, c, gradient=True)
    H, g, _, _ = condensed(A, B, Q, R, x0, sigma, rho, c)
    expected = H @ inputs.ravel() + g
    np.testing.assert_allclose(gradient.ravel()[~free.ravel()],
                               expected[~free.ravel()], rtol=1e-10, atol=1e-10)
    np.testing.assert_allclose(expected[free.ravel()], 0, atol=1e-10)
    assert np.all(gradient[free] == 0)
    # Several right-hand sides: the columns' gradients.
    stacked = np.stack([rho, 2 * rho], axis=-1)
    _, _, both = RiccatiFactor(A, B, Q, R, free).solve(
        np.stack([x0, x0], -1), np.stack([sigma] * 2, -1), stacked,
        np.stack([c] * 2, -1), gradient=True)
    np.testing.assert_allclose(both[..., 0], gradient, atol=1e-12)


def test_explicit_inverse_gives_the_same_solve_when_well_conditioned():
    rng, A, B, Q, R = random_lq(11)
    N, r, q = Q.shape[0], A.shape[0], B.shape[1]
    free = rng.random((N, q)) > 0.3
    terms = dict(x0=rng.standard_normal((r, 2)),
                 state_terms=rng.standard_normal((N, r, 2)),
                 input_terms=rng.standard_normal((N, q, 2)),
                 drift=rng.standard_normal((N, r, 2)))
    solves = RiccatiFactor(A, B, Q, R, free).solve(**terms)
    products = RiccatiFactor(A, B, Q, R, free, explicit_inverse=True).solve(**terms)
    for ours, theirs in zip(products, solves):
        np.testing.assert_allclose(ours, theirs, rtol=1e-11, atol=1e-11)

