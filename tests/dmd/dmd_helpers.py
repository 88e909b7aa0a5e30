"""Data generators and comparisons shared by the tests of dmdctrl.dmd."""

import numpy as np


def simulate_lti(A, B, u, z0):
    z = np.empty((A.shape[0], u.shape[1] + 1))
    z[:, 0] = z0
    for k in range(u.shape[1]):
        z[:, k + 1] = A @ z[:, k] + B @ u[:, k]
    return z


def random_stable_system(rng, order, q, radius=0.9):
    A = rng.standard_normal((order, order))
    A *= radius / np.max(np.abs(np.linalg.eigvals(A)))
    return A, rng.standard_normal((order, q))


def low_rank_data(rng, n=300, order=4, q=2, steps=400, radius=0.9):
    """Snapshots x = C z of a random (A, B) of order `order` lifted to R^n."""
    A, B = random_stable_system(rng, order, q, radius)
    C = rng.standard_normal((n, order))
    u = rng.standard_normal((q, steps))
    z = simulate_lti(A, B, u, rng.standard_normal(order))
    return A, B, C, C @ z, u


def markov(A, B, C, count=8):
    out, block = [], B
    for _ in range(count):
        out.append(C @ block)
        block = A @ block
    return np.array(out)


def assert_markov_close(model, expected, tol):
    np.testing.assert_allclose(model.markov_parameters(len(expected)), expected,
                               atol=tol * np.abs(expected).max(), rtol=0)


def decaying_data(rng, n=60, m=150, q=3):
    X = rng.standard_normal((n, m + 1)) * np.logspace(0, -4, n)[:, None]
    return X, rng.standard_normal((q, m)) * 1e-2
