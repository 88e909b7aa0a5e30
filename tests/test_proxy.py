"""The proxy's own pieces: argument checks, the script's target weights."""

import numpy as np
import pytest

import dmdctrl as dc
from dmdctrl.proxy import script_target_weight


@pytest.fixture
def small_grid_plant():
    return dc.HeatPlant2D(grid_shape=12, length=40 * 11 / 70,
                          heater_rows=[4, 7], heater_cols=[4, 7],
                          window=((1, 11), (1, 11)))


def test_proxy_model_accepts_numpy_integers(small_grid_plant):
    a = dc.proxy_model(small_grid_plant, steps=400, training_pairs=300)
    b = dc.proxy_model(small_grid_plant, steps=np.int64(400),
                       training_pairs=np.int64(300))
    np.testing.assert_array_equal(a.A, b.A)
    for bad in (0, 401, 2.5, True):
        with pytest.raises(ValueError, match="training_pairs"):
            dc.proxy_model(small_grid_plant, steps=400, training_pairs=bad)


def test_script_target_weight():
    np.testing.assert_array_equal(script_target_weight(3), [1.0, 1.0, 0.0])
    with pytest.raises(ValueError, match="n_states"):
        script_target_weight(0)
