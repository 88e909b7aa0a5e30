"""Helpers shared by the tests of dmdctrl.analysis."""

import control
import numpy as np


def random_stable_system(rng, n=7, q=2, p=3, radius=0.9, symmetric=False):
    a = rng.standard_normal((n, n))
    if symmetric:
        a = a + a.T
    a *= radius / np.max(np.abs(np.linalg.eigvals(a)))
    return control.ss(a, rng.standard_normal((n, q)), rng.standard_normal((p, n)),
                      np.zeros((p, q)), 1.0)


def explicit_sum(a, q, horizon):
    total, power = np.zeros_like(q), np.eye(a.shape[0])
    for _ in range(horizon):
        total += power @ q @ power.T
        power = a @ power
    return total


def relative(x, y):
    return np.linalg.norm(x - y) / np.linalg.norm(y)
