"""as_linear_system: every accepted input becomes the same kind of view."""

import pickle

import control
import numpy as np
import pytest
import scipy.sparse as sp
import scipy.sparse.linalg as spla

import dmdctrl as dc
from dmdctrl._validation import (SYMMETRY_TOL, check_symmetric, is_dmd_model,
                                 is_symmetric)


@pytest.fixture(scope="module")
def plate():
    return dc.HeatPlant2D(grid_shape=(8, 10), heater_positions=[[2, 3], [5, 7]],
                          window=((1, 7), (2, 9)))


def test_transfer_function_is_converted_with_control_ss():
    # 1 / (z - 0.5): realisation-independent quantities of the converted system.
    tf = control.tf([1.0], [1.0, -0.5], 1.0)
    view = dc.as_linear_system(tf)
    assert (view.n_states, view.n_inputs, view.n_outputs, view.dt) == (1, 1, 1, 1.0)
    assert view.spectral_radius == pytest.approx(0.5)
    np.testing.assert_allclose(dc.steady_state_gain(tf), [[2.0]])
    np.testing.assert_allclose(dc.hankel_singular_values(tf), [4 / 3])
    np.testing.assert_allclose(dc.output_controllability_gramian(tf), [[4 / 3]])
    with pytest.raises(ValueError, match="discrete-time"):
        dc.as_linear_system(control.tf([1.0], [1.0, 0.5]))


def test_plate_view_uses_its_modal_form(plate):
    view = dc.as_linear_system(plate)
    state_space = plate.to_statespace()
    assert view.modal is not None and view.symmetric
    assert view.state_shape == plate.interior_shape
    assert view.image_shape == plate.image_shape
    assert not view.outputs_are_states
    np.testing.assert_allclose(view.A, state_space.A, atol=1e-14)
    np.testing.assert_allclose(view.B, state_space.B, atol=1e-14)
    x = np.random.default_rng(0).standard_normal((plate.n_states, 3))
    np.testing.assert_allclose(view.apply_A(x), state_space.A @ x, atol=1e-13)
    np.testing.assert_allclose(view.apply_At(x[:, 0]), state_space.A.T @ x[:, 0],
                               atol=1e-13)
    assert view.spectral_radius == pytest.approx(
        np.abs(np.linalg.eigvals(state_space.A)).max(), rel=1e-12)
    np.testing.assert_allclose(view.steady_state_gain(), plate.steady_state_gain(),
                               rtol=1e-10, atol=1e-14)
    full = dc.as_linear_system(plate, output="full")
    assert full.outputs_are_states and full.image_shape == plate.interior_shape


def test_dmd_model_and_statespace_views():
    model = dc.DMDcModel(A=[[0.5, 0.1], [0.0, 0.2]], B=[[1.0], [0.5]],
                         basis=np.eye(4)[:, :2], image_shape=(2, 2))
    assert is_dmd_model(model)
    view = dc.as_linear_system(model)
    assert view.reduced_basis is model.basis or np.array_equal(view.reduced_basis,
                                                               model.basis)
    assert (view.n_states, view.n_outputs, view.image_shape) == (2, 4, (2, 2))
    assert view.to_statespace() is model.ss
    assert not view.symmetric and view.modal is None
    assert dc.as_linear_system(view) is view
    state_space = control.ss([[0.5]], [[1.0]], [[2.0]], [[0.5]], True)
    plain = dc.as_linear_system(state_space)
    assert plain.dt == 1.0 and plain.reduced_basis is None
    np.testing.assert_allclose(plain.steady_state_gain(), [[4.5]])


def test_matrices_and_operators_need_B():
    a = np.diag([0.9, 0.5, 0.2])
    b = np.ones((3, 1))
    for operator in (a, sp.csr_array(a), spla.aslinearoperator(a)):
        view = dc.as_linear_system(operator, B=b)
        assert view.outputs_are_states and view.n_inputs == 1
        assert view.spectral_radius == pytest.approx(0.9)
        np.testing.assert_allclose(view.apply_A(b), a @ b)
        np.testing.assert_allclose(view.apply_At(b), a @ b)
        np.testing.assert_allclose(view.A, a)
    assert dc.as_linear_system(a, B=b).symmetric
    assert not dc.as_linear_system(spla.aslinearoperator(a), B=b).symmetric
    with pytest.raises(TypeError, match="control.StateSpace.*only together with B"):
        dc.as_linear_system(a)
    with pytest.raises(ValueError, match="square"):
        dc.as_linear_system(np.ones((2, 3)), B=b)
    with pytest.raises(ValueError, match="B must have shape"):
        dc.as_linear_system(a, B=np.ones((2, 1)))
    with pytest.raises(ValueError, match="B must be None"):
        dc.as_linear_system(dc.HeatPlant2D(grid_shape=5, heater_positions=[[2, 2]],
                                           window=((1, 4), (1, 4))), B=b)
    with pytest.raises(TypeError, match="control.StateSpace"):
        dc.as_linear_system("a plate")


def test_view_pickles(plate):
    view = dc.as_linear_system(plate)
    view.A  # noqa: B018  (cache the dense matrix too)
    again = pickle.loads(pickle.dumps(view))
    x = np.arange(plate.n_states, dtype=float)
    np.testing.assert_array_equal(again.apply_A(x), view.apply_A(x))
    np.testing.assert_array_equal(again.A, view.A)


def test_one_symmetry_tolerance():
    a = np.array([[1.0, 2.0], [2.0, 3.0]])
    assert is_symmetric(a) and is_symmetric(sp.csr_array(a))
    nearly = a + np.array([[0.0, 0.1 * SYMMETRY_TOL], [0.0, 0.0]])
    assert is_symmetric(nearly)
    skew = a + np.array([[0.0, 10 * SYMMETRY_TOL * 3.0], [0.0, 0.0]])
    assert not is_symmetric(skew)
    with pytest.raises(ValueError, match="sys: A is not symmetric"):
        check_symmetric(skew, "sys")
    assert is_symmetric(np.zeros((0, 0)))
