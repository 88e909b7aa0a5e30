"""Fixtures shared by the tests of dmdctrl.dmd."""

import pytest

import dmdctrl as dc


@pytest.fixture(scope="module")
def small_experiment():
    """A 24 x 24 plate with 4 heaters, a 20 x 20 window: n = 400, m = 600."""
    plant = dc.HeatPlant2D(grid_shape=24, length=40 * 23 / 70,
                           heater_positions=[[6, 6], [6, 16], [16, 6], [15, 15]],
                           window=((2, 22), (2, 22)))
    u = dc.random_steps(4, 600, hold=20, seed=3)
    return plant, u, plant.observe(plant.simulate(u))


@pytest.fixture
def good_data(rng):
    return rng.standard_normal((20, 31)), rng.standard_normal((2, 30))
