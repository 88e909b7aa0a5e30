"""The separable, blocked window Gramian against the dense route and a Lyapunov solve."""

import numpy as np
import pytest
import scipy.linalg
import scipy.sparse as sp

import dmdctrl as dc
from dmdctrl.analysis import gramians
from _analysis_helpers import explicit_sum, relative


def _plates():
    # A window reaching the boundary (zero rows), a non-square grid, one inside.
    return [dc.HeatPlant2D(grid_shape=15, heater_positions=[[3, 3], [7, 9]],
                           window=((0, 9), (2, 15))),
            dc.HeatPlant2D(grid_shape=(13, 17), heater_positions=[[3, 3], [7, 9], [9, 4]],
                           window=((2, 9), (3, 15))),
            dc.HeatPlant2D(grid_shape=12, heater_positions=[[5, 5]],
                           window=((3, 9), (3, 9)))]


@pytest.mark.parametrize("index", range(3))
@pytest.mark.parametrize("horizon", [None, 7])
def test_window_gramian_equals_a_dense_lyapunov_solve(index, horizon):
    plant = _plates()[index]
    assert gramians._window_selection(plant.modal_form()) is not None
    sys = plant.to_statespace()
    if horizon is None:
        state = scipy.linalg.solve_discrete_lyapunov(sys.A, sys.B @ sys.B.T)
    else:
        state = explicit_sum(sys.A, sys.B @ sys.B.T, horizon)
    reference = sys.C @ state @ sys.C.T
    gramian = dc.output_controllability_gramian(plant, horizon=horizon)
    assert gramian.shape == reference.shape
    assert relative(gramian, reference) < 1e-12
    assert np.array_equal(gramian, gramian.T)


@pytest.mark.parametrize("horizon", [None, 3])
@pytest.mark.parametrize("block_bytes", [1, 10 ** 5, 10 ** 9])
def test_blocks_and_the_previous_route_agree(horizon, block_bytes):
    plant = _plates()[1]
    modal = plant.modal_form()
    previous = gramians._modal_gramian_of(modal, "c", horizon, True, separable=False)
    blocked = gramians._window_output_gramian(modal, horizon,
                                              *gramians._window_selection(modal),
                                              block_bytes=block_bytes)
    assert relative(blocked, previous) < 1e-12


def test_scaled_window_and_non_window_selections():
    plant = _plates()[0]
    modal = plant.modal_form()
    selection = sp.csr_array(modal.output_matrix)
    weights = np.linspace(0.5, 2.0, selection.shape[0])
    scaled = modal.__class__(modal.eigenvalues, modal.input_modal,
                             sp.diags_array(weights) @ selection, modal.dt,
                             sine_grid=modal.sine_grid, image_shape=modal.image_shape)
    assert gramians._window_selection(scaled) is not None
    assert relative(dc.output_controllability_gramian(scaled),
                    gramians._modal_gramian_of(scaled, "c", None, True,
                                               separable=False)) < 1e-12
    # A permuted selection is no window: the general route, the same matrix.
    order = np.random.default_rng(0).permutation(selection.shape[0])
    shuffled = modal.__class__(modal.eigenvalues, modal.input_modal, selection[order],
                               modal.dt, sine_grid=modal.sine_grid,
                               image_shape=modal.image_shape)
    assert gramians._window_selection(shuffled) is None
    full = dc.output_controllability_gramian(plant)
    assert relative(dc.output_controllability_gramian(shuffled),
                    full[np.ix_(order, order)]) < 1e-12
