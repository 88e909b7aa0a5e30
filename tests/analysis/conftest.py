"""Fixtures shared by the tests of dmdctrl.analysis."""

import pytest

import dmdctrl as dc


@pytest.fixture(scope="module")
def plate15():
    """A 15 x 15 grid (169 states) with an off-centre window and 4 heaters."""
    return dc.HeatPlant2D(grid_shape=15, length=40 * 14 / 70,
                          heater_positions=[[3, 4], [6, 10], [10, 5], [12, 12]],
                          window=((2, 13), (3, 13)))


@pytest.fixture(scope="module")
def plate15_ss(plate15):
    return plate15.to_statespace()
