"""HeatPlant2D is immutable; its renamed matrices and Fourier number keep
their old names as deprecated aliases."""

import copy
import pickle
import warnings

import numpy as np
import pytest

import dmdctrl as dc


@pytest.fixture
def plant():
    return dc.HeatPlant2D(grid_shape=(9, 12), length=(4.0, 6.0), alpha=0.7,
                          dt=0.5, heater_positions=[[2, 3], [5, 7], [6, 2]],
                          window=((1, 8), (2, 11)))


def inputs(plant, steps=6):
    return np.random.default_rng(0).standard_normal((plant.n_inputs, steps))


# ------------------------------------------------------------ immutability
@pytest.mark.parametrize("name, value", [
    ("dt", 10.0), ("alpha", 1.0), ("grid_shape", (5, 5)), ("window", None),
    ("heater_positions", np.array([[1, 1]])), ("n_states", 3),
    ("fourier_number", (1.0, 1.0)), ("image_shape", (2, 2)),
    ("new_attribute", 1),
])
def test_setting_a_public_attribute_raises(plant, name, value):
    before = plant.simulate(inputs(plant))
    with pytest.raises(AttributeError, match="HeatPlant2D is immutable"):
        setattr(plant, name, value)
    np.testing.assert_array_equal(plant.simulate(inputs(plant)), before)


def test_message_names_the_way_out(plant):
    with pytest.raises(AttributeError, match=r"HeatPlant2D\(\.\.\., dt=10\)"):
        plant.dt = 10
    with pytest.raises(AttributeError, match="cannot set 'n_states'"):
        plant.n_states = 4
    with pytest.raises(AttributeError, match="cannot delete 'dt'"):
        del plant.dt
    assert plant.dt == 0.5


def test_arrays_are_read_only(plant):
    before = plant.simulate(inputs(plant))
    with pytest.raises(ValueError, match="read-only"):
        plant.heater_positions[0, 0] = 4
    with pytest.raises(ValueError, match="read-only"):
        plant.heater_positions += 1
    np.testing.assert_array_equal(plant.heater_positions,
                                  [[2, 3], [5, 7], [6, 2]])
    np.testing.assert_array_equal(plant.simulate(inputs(plant)), before)
    # results handed out are the caller's to change
    eigenvalues = plant.operator_eigenvalues()
    eigenvalues[0] = 0.0
    plant.heater_positions_in_window[0, 0] = -5
    np.testing.assert_array_equal(plant.simulate(inputs(plant)), before)


def test_the_callers_array_is_not_frozen():
    positions = np.array([[2, 2], [4, 5]])
    plant = dc.HeatPlant2D(grid_shape=8, heater_positions=positions,
                           window=((1, 7), (1, 7)))
    positions[0, 0] = 3                      # still writeable, and not aliased
    assert plant.heater_positions[0, 0] == 2


def test_private_caches_stay_settable(plant):
    plant._some_cache = {"key": 1}
    assert plant._some_cache == {"key": 1}
    del plant._some_cache


def test_a_new_plant_is_the_way_to_change_a_parameter(plant):
    faster = dc.HeatPlant2D(grid_shape=(9, 12), length=(4.0, 6.0), alpha=0.7,
                            dt=1.0, heater_positions=[[2, 3], [5, 7], [6, 2]],
                            window=((1, 8), (2, 11)))
    assert faster.fourier_number == pytest.approx(
        tuple(2 * f for f in plant.fourier_number))
    assert not np.allclose(faster.simulate(inputs(plant)),
                           plant.simulate(inputs(plant)))


@pytest.mark.parametrize("duplicate", [copy.copy, copy.deepcopy,
                                       lambda p: pickle.loads(pickle.dumps(p))])
def test_copies_are_equal_and_immutable(plant, duplicate):
    twin = duplicate(plant)
    assert repr(twin) == repr(plant)
    np.testing.assert_array_equal(twin.simulate(inputs(plant)),
                                  plant.simulate(inputs(plant)))
    np.testing.assert_array_equal(twin.heater_positions, plant.heater_positions)
    assert not twin.heater_positions.flags.writeable
    with pytest.raises(AttributeError, match="immutable"):
        twin.dt = 2.0


# ------------------------------------------------------ renamed, deprecated
def test_fourier_number(reference_plant):
    np.testing.assert_allclose(reference_plant.fourier_number,
                               5.95 / (40 / 70) ** 2)
    with pytest.warns(DeprecationWarning, match="fourier_number"):
        assert reference_plant.courant == reference_plant.fourier_number


@pytest.mark.parametrize("old, new", [
    ("system_matrix", "implicit_euler_matrix"),
    ("input_matrix", "implicit_euler_input_matrix"),
])
def test_deprecated_matrix_aliases(plant, old, new):
    with pytest.warns(DeprecationWarning, match=rf"{old}\(\) is deprecated.*{new}\(\)"):
        alias = getattr(plant, old)()
    current = getattr(plant, new)()
    assert alias.shape == current.shape
    assert (alias != current).nnz == 0


def test_implicit_euler_matrices_are_M_and_E(plant):
    """``A = M^-1`` and ``B = M^-1 E`` of the state space, densely."""
    sys = plant.to_statespace()
    M = plant.implicit_euler_matrix().toarray()
    E = plant.implicit_euler_input_matrix().toarray()
    np.testing.assert_allclose(M @ sys.A, np.eye(plant.n_states), atol=1e-12)
    np.testing.assert_allclose(M @ sys.B, E, atol=1e-12)


def test_library_functions_do_not_warn_about_old_names(plant):
    with warnings.catch_warnings():
        warnings.simplefilter("error", DeprecationWarning)
        dc.controllability_gramian_factor(plant, horizon=5)
        dc.symmetric_modal_form(plant)
        dc.steady_state_gain(plant)
        plant.steady_state_gain()
