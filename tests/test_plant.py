import control
import numpy as np
import pytest
import scipy.sparse as sp
import scipy.sparse.linalg as spla

import dmdctrl as dc


def assemble_reference_operator(plant):
    """The backward-Euler matrix built node by node, independently of the plant."""
    ny, nx = plant.interior_shape
    fy, fx = plant.fourier_number
    index = np.arange(ny * nx).reshape(ny, nx)
    rows, cols, vals = [], [], []
    for i in range(ny):
        for j in range(nx):
            rows.append(index[i, j]); cols.append(index[i, j])
            vals.append(1 + 2 * fx + 2 * fy)
            for di, dj, f in ((-1, 0, fy), (1, 0, fy), (0, -1, fx), (0, 1, fx)):
                if 0 <= i + di < ny and 0 <= j + dj < nx:
                    rows.append(index[i, j]); cols.append(index[i + di, j + dj])
                    vals.append(-f)
    return sp.csc_matrix((vals, (rows, cols)), shape=(ny * nx, ny * nx))


def test_reference_defaults(reference_plant):
    plant = reference_plant
    assert plant.grid_shape == (71, 71)
    assert plant.n_states == 69 * 69 == 4761
    assert plant.image_shape == (50, 50)
    assert plant.n_inputs == 36
    np.testing.assert_allclose(plant.fourier_number, 5.95 / (40 / 70) ** 2)
    np.testing.assert_allclose(plant.fourier_number[0], 18.2219, atol=1e-4)
    lines = [15, 23, 31, 37, 45, 54]
    expected = np.array([(r, c) for r in lines for c in lines])
    np.testing.assert_array_equal(plant.heater_positions, expected)
    assert plant.window == (slice(10, 60), slice(10, 60))
    in_window = sorted(set(plant.heater_positions_in_window[:, 0]))
    assert in_window == [5, 13, 21, 27, 35, 44]


def test_operator_eigenvalues_closed_form(small_plant):
    """Spectrum of M (and of A = M^-1) against the closed-form 5-point Laplacian."""
    plant = small_plant
    ny, nx = plant.interior_shape
    fy, fx = plant.fourier_number
    i = np.arange(1, ny + 1)[:, None]
    j = np.arange(1, nx + 1)[None, :]
    closed_form = (1 + 4 * fy * np.sin(i * np.pi / (2 * (ny + 1))) ** 2
                   + 4 * fx * np.sin(j * np.pi / (2 * (nx + 1))) ** 2).ravel()
    dense = np.linalg.eigvalsh(assemble_reference_operator(plant).toarray())
    np.testing.assert_allclose(np.sort(closed_form), dense, rtol=1e-12)
    np.testing.assert_allclose(np.sort(plant.operator_eigenvalues()), dense,
                               rtol=1e-12)
    a_eigs = np.linalg.eigvalsh(plant.state_matrix())
    np.testing.assert_allclose(np.sort(a_eigs), np.sort(1 / closed_form), rtol=1e-12)


def test_reference_spectral_radius(reference_plant):
    rho = 1 / reference_plant.operator_eigenvalues().min()
    assert 0.93 < rho < 0.932  # REFERENCE.md: "about 0.93"


def test_system_matrix_matches_node_by_node_assembly(small_plant):
    difference = small_plant.implicit_euler_matrix() - assemble_reference_operator(small_plant)
    assert abs(difference).max() < 1e-14


def test_simulate_matches_stepwise_sparse_solves(small_plant, rng):
    plant = small_plant
    u = rng.standard_normal((plant.n_inputs, 25))
    x0 = plant.state_to_grid(rng.standard_normal(plant.n_states))
    fields = plant.simulate(u, x0=x0)
    matrix = assemble_reference_operator(plant)
    state = plant.grid_to_state(x0)
    heater_index = [(r - 1) * plant.interior_shape[1] + (c - 1)
                    for r, c in plant.heater_positions]
    for k in range(25):
        rhs = state.copy()
        rhs[heater_index] += u[:, k]
        state = spla.spsolve(matrix, rhs)
        np.testing.assert_allclose(plant.grid_to_state(fields[k + 1]), state,
                                   atol=1e-13)
    boundary = fields.copy()
    boundary[:, 1:-1, 1:-1] = 0
    assert not boundary.any()


def test_reference_plant_round_off_against_sparse_lu(reference_plant):
    plant = reference_plant
    u = dc.random_steps(plant.n_inputs, 120, hold=50, seed=3)
    fields = plant.simulate(u)
    lu = spla.splu(assemble_reference_operator(plant))
    state = np.zeros(plant.n_states)
    rhs_inputs = plant.implicit_euler_input_matrix()
    for k in range(120):
        state = lu.solve(state + rhs_inputs @ u[:, k])
    np.testing.assert_allclose(plant.grid_to_state(fields[-1]), state, atol=1e-13)


def test_step_equals_simulate(small_plant, rng):
    u = rng.standard_normal((small_plant.n_inputs, 3))
    fields = small_plant.simulate(u)
    x = fields[0]
    for k in range(3):
        x = small_plant.step(x, u[:, k])
        np.testing.assert_allclose(x, fields[k + 1], atol=1e-14)


def test_statespace_forced_response_matches_simulate(small_plant, rng):
    plant = small_plant
    sys = plant.to_statespace()
    assert isinstance(sys, control.StateSpace)
    assert sys.dt == plant.dt
    assert (sys.nstates, sys.ninputs, sys.noutputs) == (
        plant.n_states, plant.n_inputs, plant.image_shape[0] * plant.image_shape[1])
    u = rng.standard_normal((plant.n_inputs, 15))
    x0 = rng.standard_normal(plant.n_states)
    response = control.forced_response(sys, U=u, X0=x0)
    images = plant.observe(plant.simulate(u, x0=x0))
    # forced_response's y_k = C x_k with x_k after k inputs.
    np.testing.assert_allclose(response.outputs.T[:15],
                               images[:15].reshape(15, -1), atol=1e-12)
    full = plant.to_statespace(output="full")
    np.testing.assert_array_equal(full.C, np.eye(plant.n_states))


@pytest.mark.slow
def test_statespace_of_reference_plant_size(reference_plant):
    sys = reference_plant.to_statespace()
    assert (sys.nstates, sys.ninputs, sys.noutputs) == (4761, 36, 2500)
    np.testing.assert_allclose(sys.A, sys.A.T, atol=1e-15)


def test_superposition(small_plant, rng):
    plant = small_plant
    u1, u2 = rng.standard_normal((2, plant.n_inputs, 10))
    x1, x2 = rng.standard_normal((2, plant.n_states))
    combined = plant.simulate(2.0 * u1 - 3.0 * u2, x0=2.0 * x1 - 3.0 * x2)
    separate = 2.0 * plant.simulate(u1, x0=x1) - 3.0 * plant.simulate(u2, x0=x2)
    np.testing.assert_allclose(combined, separate, atol=1e-12)


def test_impulse_lands_at_heater(reference_plant):
    plant = reference_plant
    for k in (0, 17, 35):
        u = np.zeros((plant.n_inputs, 1))
        u[k] = 1.0
        field = plant.simulate(u)[1]
        row, col = plant.heater_positions[k]
        assert np.unravel_index(field.argmax(), field.shape) == (row, col)
        # M x = e_k has positive solution with the symmetric peak at the heater
        assert field[row, col] > 0 and field.min() >= -1e-15


def test_steady_state_matches_direct_sparse_solve(small_plant, rng):
    plant = small_plant
    u = rng.uniform(0, 3, plant.n_inputs)
    operator = assemble_reference_operator(plant) - sp.identity(plant.n_states)
    state = spla.spsolve(operator.tocsc(), plant.implicit_euler_input_matrix() @ u)
    image = plant.observe(plant.state_to_grid(state)).ravel()
    np.testing.assert_allclose(plant.steady_state_gain() @ u, image, atol=1e-12)
    np.testing.assert_allclose(plant.steady_state_gain("full") @ u, state, atol=1e-12)
    long_run = plant.simulate(np.repeat(u[:, None], 3000, axis=1))[-1]
    np.testing.assert_allclose(plant.grid_to_state(long_run), state, atol=1e-9)


def test_window_covering_whole_interior_and_boundary_pixels():
    plant = dc.HeatPlant2D(grid_shape=(13, 10), length=(12.0, 9.0),
                           heater_positions=[[4, 4]], window=((1, 12), (1, 9)))
    assert plant.image_shape == plant.interior_shape
    np.testing.assert_array_equal(plant.output_matrix().toarray(),
                                  np.eye(plant.n_states))
    whole = dc.HeatPlant2D(grid_shape=(7, 7), heater_positions=[[3, 3]],
                           window=(slice(None), slice(None)))
    gain = whole.steady_state_gain().reshape(7, 7)
    assert not gain[0].any() and not gain[:, -1].any()  # boundary pixels are 0


def test_units_round_trip():
    values = np.linspace(-1, 2, 7)
    np.testing.assert_allclose(dc.celsius_to_scaled(dc.scaled_to_celsius(values)),
                               values)
    assert dc.scaled_to_celsius(1.0) == 30.0


@pytest.mark.parametrize("kwargs, name", [
    (dict(grid_shape=2), "grid_shape"),
    (dict(grid_shape=(10, 2.5)), "grid_shape"),
    (dict(length=-1.0), "length"),
    (dict(length=(1.0, np.inf)), "length"),
    (dict(alpha=0.0), "alpha"),
    (dict(dt=float("nan")), "dt"),
    (dict(heater_rows=[0, 5]), "heater_rows"),
    (dict(heater_cols=[70]), "heater_rows/heater_cols"),
    (dict(heater_positions=[[3, 3], [3, 3]]), "heater_positions"),
    (dict(heater_positions=[[3, 3.5]]), "heater_positions"),
    (dict(heater_positions=[[3, 3]], heater_rows=[4]), "heater_positions"),
    (dict(window=(slice(10, 80), slice(10, 60))), "window[0]"),
    (dict(window=(slice(10, 60), slice(10, 60, 2))), "window[1]"),
    (dict(window=slice(0, 4)), "window"),
])
def test_bad_constructor_arguments(kwargs, name):
    with pytest.raises(ValueError, match=name.replace("[", r"\[").replace("]", r"\]")):
        dc.HeatPlant2D(**kwargs)


def test_bad_simulate_arguments(small_plant):
    with pytest.raises(ValueError, match="u must have shape"):
        small_plant.simulate(np.zeros((2, 4)))
    with pytest.raises(ValueError, match="u contains NaN"):
        small_plant.simulate(np.full((3, 4), np.nan))
    with pytest.raises(ValueError, match="x0 must be 0 on the boundary"):
        small_plant.simulate(np.zeros((3, 4)), x0=np.ones(small_plant.grid_shape))
    with pytest.raises(ValueError, match="x0 must be"):
        small_plant.simulate(np.zeros((3, 4)), x0=np.ones(5))
    with pytest.raises(ValueError, match="fields must have trailing shape"):
        small_plant.observe(np.zeros((4, 4)))
    with pytest.raises(ValueError, match="output must be"):
        small_plant.to_statespace(output="pixels")
