"""Fixtures of the MPC tests."""

import numpy as np
import pytest

from mpc_helpers import random_system


@pytest.fixture
def system():
    return random_system(3)


@pytest.fixture
def reference(system):
    """An output reference the bounds stop the model from reaching."""
    rng = np.random.default_rng(7)
    return system.C @ rng.uniform(0.5, 1.5, system.nstates) + 0.3
