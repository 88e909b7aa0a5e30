"""SymmetricModalSystem, the plate's modal form and the shared sine transform."""

import numpy as np
import pytest

import dmdctrl as dc
from dmdctrl._linalg import _dst_matrix, sine_transform


@pytest.fixture(scope="module")
def plate():
    return dc.HeatPlant2D(grid_shape=(9, 11), heater_positions=[[2, 3], [6, 8], [4, 5]],
                          window=((2, 8), (1, 10)))


def test_sine_transform_is_the_kronecker_dst_and_its_own_inverse():
    rng = np.random.default_rng(1)
    grid = (4, 6)
    x = rng.standard_normal((3, 24, 2))
    dense = np.kron(_dst_matrix(grid[0]), _dst_matrix(grid[1]))
    transformed = sine_transform(x, grid, axis=1)
    np.testing.assert_allclose(transformed, np.einsum("ij,ajb->aib", dense, x),
                               atol=1e-13)
    np.testing.assert_allclose(sine_transform(transformed, grid, axis=1), x, atol=1e-13)


@pytest.mark.parametrize("output", ["window", "full"])
def test_plate_modal_form_is_its_eigendecomposition(plate, output):
    modal = plate.modal_form(output)
    state_space = plate.to_statespace(output)
    assert modal.sine_grid == plate.interior_shape
    assert modal.image_shape == (plate.image_shape if output == "window"
                                 else plate.interior_shape)
    np.testing.assert_allclose(modal.congruence(np.diag(modal.eigenvalues)),
                               state_space.A, atol=1e-14)
    np.testing.assert_allclose(modal.to_state(modal.input_modal), state_space.B,
                               atol=1e-14)
    np.testing.assert_allclose(modal.output_matrix.toarray(), state_space.C)
    np.testing.assert_allclose(np.sort(modal.eigenvalues),
                               np.linalg.eigvalsh(state_space.A), atol=1e-13)
    assert dc.symmetric_modal_form(plate, output=output).n_outputs == modal.n_outputs
    assert modal.modal_form() is modal
    assert dc.symmetric_modal_form(modal) is modal


def test_dense_modal_form_of_a_symmetric_statespace(plate):
    state_space = plate.to_statespace()
    dense = dc.symmetric_modal_form(state_space)
    sine = plate.modal_form()
    assert dense.eigenvectors is not None
    np.testing.assert_allclose(np.sort(dense.eigenvalues), np.sort(sine.eigenvalues),
                               atol=1e-13)
    x = np.random.default_rng(2).standard_normal(plate.n_states)
    np.testing.assert_allclose(dense.apply_state_matrix(x), state_space.A @ x,
                               atol=1e-13)
    np.testing.assert_allclose(sine.apply_state_matrix(x), state_space.A @ x,
                               atol=1e-13)
    with pytest.raises(ValueError, match="not symmetric"):
        dc.SymmetricModalSystem.from_matrices([[0.5, 0.2], [0.0, 0.1]], np.ones((2, 1)),
                                              np.ones((1, 2)), 1.0)
    with pytest.raises(ValueError, match="exactly one"):
        dc.SymmetricModalSystem(sine.eigenvalues, sine.input_modal,
                                sine.output_matrix, 1.0)
