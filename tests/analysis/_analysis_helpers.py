"""Helpers and fixtures shared by the tests of dmdctrl.analysis.

A test module uses a fixture by importing it (a second ``conftest.py`` would
clash with ``tests/conftest.py`` under ``--doctest-modules``).
"""

import control
import numpy as np
import pytest

import dmdctrl as dc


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


@pytest.fixture(scope="module")
def plate15():
    """A 15 x 15 grid (169 states) with an off-centre window and 4 heaters."""
    return dc.HeatPlant2D(grid_shape=15, length=40 * 14 / 70,
                          heater_positions=[[3, 4], [6, 10], [10, 5], [12, 12]],
                          window=((2, 13), (3, 13)))


@pytest.fixture(scope="module")
def plate15_ss(plate15):
    return plate15.to_statespace()
