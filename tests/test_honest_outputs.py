"""Bad input that used to give a silent wrong answer now raises, naming the
argument (analysis, closed_loop, sensors, CaseStudyConfig, simulate)."""

import warnings

import control
import numpy as np
import pytest

import dmdctrl as dc


@pytest.fixture
def tiny_plant():
    return dc.HeatPlant2D(grid_shape=(12, 12), heater_positions=[[3, 3], [8, 8]],
                          window=((1, 11), (1, 11)))


class Zero:
    """A controller that always applies zero input."""

    def control(self, image):
        return np.zeros(2)


def test_minimum_energy_refuses_a_nan_target():
    sys = control.ss([[0.5]], [[1.0]], [[1.0]], 0, 1.0)
    with pytest.raises(ValueError, match="target"):
        dc.minimum_energy(sys, [np.nan], horizon=2)
    with pytest.raises(ValueError, match="x0"):
        dc.minimum_energy(sys, [1.0], horizon=2, x0=[np.inf])


def test_steady_state_limit_blames_the_reference():
    gain = np.array([[1.0, 0.0], [1.0, 1.0]])
    with pytest.raises(ValueError, match="y_ref"):
        dc.steady_state_limit(gain, [np.nan, 1.0], u_min=0, u_max=10)
    with pytest.raises(ValueError, match="y_ref must be real"):
        dc.steady_state_limit(gain, [1j, 1.0], u_min=0, u_max=10)
    with pytest.raises(ValueError, match="sys_or_gain"):
        dc.steady_state_limit([[np.nan, 0.0]], [1.0], u_min=0, u_max=10)


def test_steady_state_gain_of_an_unstable_system_warns():
    unstable = control.ss([[2.0]], [[1.0]], [[1.0]], 0, 1.0)
    with pytest.warns(dc.UnstableModelWarning, match="spectral radius 2"):
        gain = dc.steady_state_gain(unstable)
    assert gain[0, 0] == pytest.approx(-1.0)       # C (I - A)^-1 B, still returned
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        dc.steady_state_gain(control.ss([[0.5]], [[1.0]], [[1.0]], 0, 1.0))


def test_closed_loop_refuses_nan_and_misshaped_references(tiny_plant):
    good = np.zeros(tiny_plant.image_shape)
    assert dc.closed_loop(tiny_plant, Zero(), steps=1, reference=good).final_error == 0
    dc.closed_loop(tiny_plant, Zero(), steps=1, reference=good.ravel())
    with pytest.raises(ValueError, match="reference"):
        dc.closed_loop(tiny_plant, Zero(), steps=1, reference=np.full((10, 10), np.nan))
    with pytest.raises(ValueError, match=r"reference must be an image \(10, 10\)"):
        dc.closed_loop(tiny_plant, Zero(), steps=1, reference=np.zeros((4, 25)))


@pytest.mark.parametrize("positions", [[[-1, -1]], [[0, 12]], [[12, 0]],
                                       [[1.5, 2.0]], [[1, 2, 3]]])
def test_sensor_positions_off_the_grid_raise(tiny_plant, positions):
    fields = np.zeros(tiny_plant.grid_shape)
    with pytest.raises(ValueError, match="positions"):
        tiny_plant.read_sensors(fields, positions)
    with pytest.raises(ValueError, match="positions"):
        dc.proxy_model(tiny_plant, steps=20, hold=2, training_pairs=10,
                       positions=positions)


def test_sensor_positions_on_the_grid_read_the_field(tiny_plant):
    fields = np.arange(144.0).reshape(12, 12)
    np.testing.assert_array_equal(
        tiny_plant.read_sensors(fields, [[0, 0], [11, 11], [3, 7]]),
        [0.0, 143.0, 3 * 12 + 7])


@pytest.mark.parametrize("changes, name", [
    (dict(u_min=5.0, u_max=1.0), "u_min"),
    (dict(y_max=np.nan), "y_max"),
    (dict(y_min=2.0, y_max=1.0), "y_min"),
    (dict(orders=(0,)), "orders"),
    (dict(orders=(10.5,)), "orders"),
    (dict(orders=(5000,)), "orders"),
    (dict(r=60, s=50), "r"),
    (dict(data_lengths=(1.5,)), "data_lengths"),
])
def test_case_study_config_refuses_at_construction(changes, name):
    with pytest.raises(ValueError, match=name):
        dc.CaseStudyConfig(**changes)


def test_simulate_overflow_raises(tiny_plant):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        with pytest.raises(ValueError, match="overflow"):
            tiny_plant.simulate(np.full((2, 3), 1e308))
    fields = tiny_plant.simulate(np.full((2, 3), 1e300))   # large but finite
    assert np.isfinite(fields).all()
