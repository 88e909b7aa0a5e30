"""HeatPlant2D(boundary=..., source=...): the affine plate, against a dense
implicit-Euler solve assembled by hand and a sparse steady-state solve."""

import pickle

import numpy as np
import pytest
import scipy.sparse as sp
import scipy.sparse.linalg as spla

import dmdctrl as dc

BOUNDARY = (0.3, -0.2, 0.5, 0.1)            # top, bottom, left, right


def affine_plant(**kwargs):
    return dc.HeatPlant2D(grid_shape=(7, 9), length=(3.0, 5.0), alpha=0.8,
                          dt=0.5, heater_positions=[[2, 3], [4, 6]],
                          window=((0, 7), (1, 8)), **kwargs)


def source_field(plant):
    return np.random.default_rng(2).uniform(0, 0.2, plant.interior_shape)


def dense_stencil(plant, boundary, source):
    """M and d of M x+ = x + E u + d, node by node from the 5-point stencil."""
    rows, cols = plant.grid_shape
    fy, fx = plant.fourier_number
    top, bottom, left, right = boundary
    interior = [(i, j) for i in range(1, rows - 1) for j in range(1, cols - 1)]
    index = {node: k for k, node in enumerate(interior)}
    M = np.zeros((len(interior), len(interior)))
    d = source.ravel().copy()
    for (i, j), k in index.items():
        M[k, k] = 1 + 2 * fx + 2 * fy
        for (a, b), weight in (((i - 1, j), fy), ((i + 1, j), fy),
                               ((i, j - 1), fx), ((i, j + 1), fx)):
            if (a, b) in index:
                M[k, index[a, b]] = -weight
            else:                       # a boundary node: its value to the rhs
                value = (top if a == 0 else bottom if a == rows - 1
                         else left if b == 0 else right)
                d[k] += weight * value
    E = np.zeros((len(interior), plant.n_inputs))
    for q, (i, j) in enumerate(plant.heater_positions):
        E[index[i, j], q] = 1.0
    return M, d, E


def test_simulate_matches_a_dense_implicit_euler_solve():
    plant0 = affine_plant()
    plant = affine_plant(boundary=BOUNDARY, source=source_field(plant0))
    M, d, E = dense_stencil(plant, BOUNDARY, source_field(plant0))
    u = np.random.default_rng(3).uniform(0, 2, (2, 8))
    x = np.random.default_rng(4).standard_normal(plant.n_states)
    fields = plant.simulate(u, x0=x)
    for k in range(u.shape[1]):
        x = np.linalg.solve(M, x + E @ u[:, k] + d)
        np.testing.assert_allclose(plant.grid_to_state(fields[k + 1]), x,
                                   atol=1e-12)
    top, bottom, left, right = BOUNDARY
    np.testing.assert_array_equal(fields[:, 0, :], top)
    np.testing.assert_array_equal(fields[:, -1, :], bottom)
    np.testing.assert_array_equal(fields[:, 1:-1, 0], left)
    np.testing.assert_array_equal(fields[:, 1:-1, -1], right)
    # x+ = A x + B u + c with (A, B) the exported LTI part
    sys = plant.to_statespace(output="full")
    x0 = plant.grid_to_state(fields[0])
    np.testing.assert_allclose(sys.A @ x0 + sys.B @ u[:, 0]
                               + plant.affine_term(),
                               plant.grid_to_state(fields[1]), atol=1e-12)


def test_steady_state_offset_matches_a_sparse_solve():
    plant = affine_plant(boundary={"top": 1.0, "right": -0.5}, source=0.05)
    _, d, _ = dense_stencil(plant, (1.0, 0.0, 0.0, -0.5),
                            np.full(plant.interior_shape, 0.05))
    M = plant.implicit_euler_matrix()
    steady = spla.spsolve((M - sp.eye_array(plant.n_states)).tocsc(), d)
    offset = plant.steady_state_offset
    np.testing.assert_allclose(plant.grid_to_state(offset), steady, atol=1e-12)
    assert offset[0, 4] == 1.0 and offset[3, -1] == -0.5
    # a long simulation at zero input settles there
    fields = plant.simulate(np.zeros((2, 400)))
    np.testing.assert_allclose(fields[-1], offset, atol=1e-8)


def test_default_plate_is_unchanged(small_plant):
    same = dc.HeatPlant2D(grid_shape=(9, 12), length=(4.0, 6.0), alpha=0.7,
                          dt=0.5, heater_positions=[[2, 3], [5, 7], [6, 2]],
                          window=((1, 8), (2, 11)), boundary=0.0)
    assert not small_plant.is_affine and small_plant.source is None
    u = np.random.default_rng(0).standard_normal((3, 5))
    np.testing.assert_array_equal(same.simulate(u), small_plant.simulate(u))
    np.testing.assert_array_equal(small_plant.affine_term(), 0.0)
    np.testing.assert_array_equal(small_plant.steady_state_offset, 0.0)


def test_boundary_forms_agree_and_pickle():
    as_tuple = affine_plant(boundary=(0.2, 0.0, 0.0, 0.4))
    as_dict = affine_plant(boundary={"top": 0.2, "right": 0.4})
    u = np.ones((2, 3))
    np.testing.assert_array_equal(as_tuple.simulate(u), as_dict.simulate(u))
    plant = affine_plant(boundary=0.3, source=np.ones((7, 9)) * np.pad(
        np.ones((5, 7)), 1))
    copy = pickle.loads(pickle.dumps(plant))
    assert copy.boundary == (0.3,) * 4
    np.testing.assert_array_equal(copy.source, plant.source)
    np.testing.assert_array_equal(copy.simulate(u), plant.simulate(u))
    with pytest.raises(ValueError):
        plant.source[0, 0] = 1.0                     # read-only
    with pytest.raises(AttributeError, match="immutable"):
        plant.boundary = 0.0
    # a full-grid x0 must carry the boundary values
    plant.simulate(u, x0=plant.steady_state_offset)
    with pytest.raises(ValueError, match="x0 must be the boundary values"):
        plant.simulate(u, x0=np.zeros(plant.grid_shape))


@pytest.mark.parametrize("kwargs, match", [
    (dict(boundary=(1.0, 2.0)), "boundary"),
    (dict(boundary={"north": 1.0}), "boundary keys"),
    (dict(boundary=np.nan), r"boundary \(top\)"),
    (dict(boundary=True), r"boundary \(top\)"),
    (dict(source=np.ones((3, 3))), "source must be a number or a field"),
    (dict(source=np.ones((7, 9))), "0 on the boundary"),
    (dict(source=np.inf), "source contains NaN"),
    (dict(source="hot"), "source must be a real"),
])
def test_bad_boundary_and_source(kwargs, match):
    with pytest.raises(ValueError, match=match):
        affine_plant(**kwargs)
