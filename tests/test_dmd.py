import warnings

import control
import numpy as np
import pytest
import scipy.linalg

import dmdctrl as dc
from dmdctrl import dmd as dmd_module


# ---------------------------------------------------------------- helpers
def simulate_lti(A, B, u, z0):
    z = np.empty((A.shape[0], u.shape[1] + 1))
    z[:, 0] = z0
    for k in range(u.shape[1]):
        z[:, k + 1] = A @ z[:, k] + B @ u[:, k]
    return z


def random_stable_system(rng, order, q, radius=0.9):
    A = rng.standard_normal((order, order))
    A *= radius / np.max(np.abs(np.linalg.eigvals(A)))
    return A, rng.standard_normal((order, q))


def low_rank_data(rng, n=300, order=4, q=2, steps=400, radius=0.9):
    """Snapshots x = C z of a random (A, B) of order `order` lifted to R^n."""
    A, B = random_stable_system(rng, order, q, radius)
    C = rng.standard_normal((n, order))
    u = rng.standard_normal((q, steps))
    z = simulate_lti(A, B, u, rng.standard_normal(order))
    return A, B, C, C @ z, u


def markov(A, B, C, count=8):
    out, block = [], B
    for _ in range(count):
        out.append(C @ block)
        block = A @ block
    return np.array(out)


def assert_markov_close(model, expected, tol):
    np.testing.assert_allclose(model.markov_parameters(len(expected)), expected,
                               atol=tol * np.abs(expected).max(), rtol=0)


@pytest.fixture(scope="module")
def small_experiment():
    """A 24 x 24 plate with 4 heaters, a 20 x 20 window: n = 400, m = 600."""
    plant = dc.HeatPlant2D(grid_shape=24, length=40 * 23 / 70,
                           heater_positions=[[6, 6], [6, 16], [16, 6], [15, 15]],
                           window=((2, 22), (2, 22)))
    u = dc.random_steps(4, 600, hold=20, seed=3)
    return plant, u, plant.observe(plant.simulate(u))


# ---------------------------------------------------------------- accuracy
@pytest.mark.parametrize("method", ["exact", "randomized"])
def test_exact_recovery_of_low_rank_system(rng, method):
    A, B, C, X, u = low_rank_data(rng)
    model = dc.fit_dmdc(X, u, r=4, s=6, svd_method=method)
    assert model.svd_methods == (method, method)
    assert (model.r, model.s, model.n_states_full, model.n_inputs) == (4, 6, 300, 2)
    assert_markov_close(model, markov(A, B, C), 1e-10)
    np.testing.assert_allclose(np.sort_complex(model.eigs),
                               np.sort_complex(np.linalg.eigvals(A)), atol=1e-10)
    # exact modes are eigenvectors of the true full operator C A C^+ on range(C)
    full_operator_modes = C @ (A @ (np.linalg.pinv(C) @ model.exact_modes))
    np.testing.assert_allclose(full_operator_modes, model.exact_modes * model.eigs,
                               atol=1e-9 * np.abs(model.exact_modes).max())
    # projected modes: U_r W with A W = W Lambda
    W = model.basis.T @ model.modes
    np.testing.assert_allclose(model.A @ W, W * model.eigs, atol=1e-10)


def test_agrees_with_dense_least_squares(rng):
    n, m, q, r = 40, 90, 3, 12
    X = rng.standard_normal((n, m + 1))
    u = rng.standard_normal((q, m))
    model = dc.fit_dmdc(X, u, r=r, s=n + q)
    omega = np.vstack([X[:, :-1], u])
    Y = X[:, 1:]
    # the unique least-squares [A B] = Y pinv(Omega), by an independent solver
    G = np.linalg.lstsq(omega.T, Y.T, rcond=None)[0].T
    A_full, B_full = G[:, :n], G[:, n:]
    Ur = np.linalg.svd(Y)[0][:, :r]
    projector = Ur @ Ur.T
    np.testing.assert_allclose(model.basis @ model.A @ model.basis.T,
                               projector @ A_full @ projector, atol=1e-10)
    np.testing.assert_allclose(model.basis @ model.B, projector @ B_full, atol=1e-10)


def test_truncated_omega_agrees_with_truncated_pinv(rng):
    n, m, q, r, s = 30, 80, 2, 8, 15
    X = rng.standard_normal((n, m + 1)) * np.logspace(0, -3, n)[:, None]
    u = rng.standard_normal((q, m))
    model = dc.fit_dmdc(X, u, r=r, s=s)
    omega = np.vstack([X[:, :-1], u])
    sigma = np.linalg.svd(omega, compute_uv=False)
    # numpy's pinv with the cut between sigma_s and sigma_s+1 = rank-s pinv
    cut = 0.5 * (sigma[s - 1] + sigma[s]) / sigma[0]
    G = X[:, 1:] @ np.linalg.pinv(omega, rtol=cut)
    Ur = np.linalg.svd(X[:, 1:])[0][:, :r]
    np.testing.assert_allclose(model.basis @ model.A @ model.basis.T,
                               Ur @ Ur.T @ G[:, :n] @ Ur @ Ur.T, atol=1e-10)
    np.testing.assert_allclose(model.basis @ model.B, Ur @ Ur.T @ G[:, n:],
                               atol=1e-10)


def test_agrees_with_pydmd(small_experiment):
    pydmd = pytest.importorskip("pydmd")
    _, u, images = small_experiment
    snapshots = images.reshape(len(images), -1).T
    model = dc.fit_dmdc(images, u, r=10, s=14)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        peer = pydmd.DMDc(svd_rank=10, svd_rank_omega=14).fit(snapshots, u)
    A_peer = peer.operator.as_numpy_array
    B_peer = peer.basis.T @ peer.B          # PyDMD's B is U_r B~
    expected = markov(A_peer, B_peer, peer.basis, 12)
    assert_markov_close(model, expected, 1e-10)
    np.testing.assert_allclose(np.sort_complex(model.eigs),
                               np.sort_complex(peer.eigs), atol=1e-10)
    np.testing.assert_allclose(model.basis @ model.A @ model.basis.T,
                               peer.basis @ A_peer @ peer.basis.T, atol=1e-10)


def test_randomized_agrees_with_exact_svd(small_experiment):
    _, u, images = small_experiment
    exact = dc.fit_dmdc(images, u, r=10, s=12, svd_method="exact")
    fast = dc.fit_dmdc(images, u, r=10, s=12, svd_method="randomized")
    assert fast.svd_methods == ("randomized", "randomized")
    assert_markov_close(fast, exact.markov_parameters(10), 1e-8)
    np.testing.assert_allclose(fast.singular_values_omega[:12],
                               exact.singular_values_omega[:12], rtol=1e-10)
    # deterministic: same seed, same model
    again = dc.fit_dmdc(images, u, r=10, s=12, svd_method="randomized")
    np.testing.assert_array_equal(again.A, fast.A)


def test_invariant_under_singular_vector_sign_flips(rng):
    A, B, C, X, u = low_rank_data(rng, n=50, order=5, q=2, steps=120)
    omega = np.vstack([X[:, :-1], u])
    Y = X[:, 1:]
    Uo, so, Vto = np.linalg.svd(omega, full_matrices=False)
    Ur = np.linalg.svd(Y, full_matrices=False)[0][:, :5]
    s = 7
    reference = dmd_module._projected_operators(50, Uo[:, :s], so[:s],
                                                Y @ Vto[:s].T, Ur)
    flip_s = rng.choice([-1.0, 1.0], s)
    flip_r = rng.choice([-1.0, 1.0], 5)
    flipped = dmd_module._projected_operators(
        50, Uo[:, :s] * flip_s, so[:s], Y @ (Vto[:s].T * flip_s), Ur * flip_r)
    np.testing.assert_allclose(flipped[0], flip_r[:, None] * reference[0] * flip_r,
                               atol=1e-12)
    for A_, B_, basis in ((reference[0], reference[1], Ur),
                          (flipped[0], flipped[1], Ur * flip_r)):
        np.testing.assert_allclose(markov(A_, B_, basis), markov(A, B, C),
                                   atol=1e-10 * np.abs(markov(A, B, C)).max())
    # and the fit itself does not depend on the random start of the Krylov basis
    a = dc.fit_dmdc(X, u, r=5, s=7, svd_method="randomized", seed=1)
    b = dc.fit_dmdc(X, u, r=5, s=7, svd_method="randomized", seed=2)
    np.testing.assert_allclose(a.markov_parameters(6), b.markov_parameters(6),
                               atol=1e-10 * np.abs(a.markov_parameters(6)).max())


def test_reference_open_loop_prediction(reference_experiment, reference_model):
    images, inputs = reference_experiment.images, reference_experiment.inputs
    m = reference_experiment.training_pairs
    validation = images[m + 1:]
    assert validation.shape == (1000, 50, 50)
    prediction = reference_model.predict(validation[0], inputs[:, m + 1:])
    assert prediction.shape == (2500, 1000)
    errors = np.abs(prediction.T.reshape(validation.shape)
                    - validation).max(axis=(1, 2))
    assert np.median(errors) < 1e-2          # REFERENCE.md: about 4.3e-3
    assert errors.max() < 0.2                # peaks after input switches ~0.09
    assert 0.92 < reference_model.spectral_radius < 0.94
    assert reference_model.image_shape == (50, 50)
    assert reference_model.svd_methods == ("randomized", "randomized")
    # the paper's energy criterion (squared): about 99.99 % for both SVDs
    assert reference_model.cumulative_energy("omega")[49] > 0.9998
    assert reference_model.cumulative_energy("y")[39] > 0.9998


# ---------------------------------------------------------------- data forms
def test_image_stack_equals_flat_snapshots(small_experiment):
    _, u, images = small_experiment
    flat = images.reshape(len(images), -1).T
    from_images = dc.fit_dmdc(images, u, r=6, s=9)
    from_flat = dc.fit_dmdc(flat, u, r=6, s=9)
    assert from_images.image_shape == (20, 20) and from_flat.image_shape is None
    np.testing.assert_allclose(from_images.markov_parameters(5),
                               from_flat.markov_parameters(5), atol=1e-12)
    z = from_images.project(images[5])
    np.testing.assert_allclose(z, from_images.basis.T @ images[5].ravel())
    np.testing.assert_allclose(from_images.project(images[:3]),
                               from_images.basis.T @ flat[:, :3])
    assert from_images.reconstruct(z).shape == (20, 20)
    assert from_images.reconstruct(np.c_[z, z]).shape == (2, 20, 20)
    np.testing.assert_allclose(from_flat.reconstruct(z), from_images.basis @ z)
    np.testing.assert_allclose(from_images.predict(images[0], u[:, :4]),
                               from_flat.predict(flat[:, 0], u[:, :4]), atol=1e-12)


def test_list_of_trajectories_never_straddles(rng):
    A, B = random_stable_system(rng, 4, 2)
    C = rng.standard_normal((60, 4))
    trajectories = []
    for length in (50, 70, 30):
        u = rng.standard_normal((2, length))
        trajectories.append((C @ simulate_lti(A, B, u, 5 * rng.standard_normal(4)), u))
    model = dc.fit_dmdc(trajectories, r=4, s=6)
    assert_markov_close(model, markov(A, B, C), 1e-10)
    states, successors, inputs, _ = dmd_module._trajectory_data(trajectories, None)
    np.testing.assert_array_equal(states, np.hstack([X[:, :-1] for X, _ in trajectories]))
    np.testing.assert_array_equal(successors, np.hstack([X[:, 1:] for X, _ in trajectories]))
    np.testing.assert_array_equal(inputs, np.hstack([u for _, u in trajectories]))
    # gluing the trajectories into one creates two false pairs: not exact
    glued = dc.fit_dmdc(np.hstack([X for X, _ in trajectories]),
                        np.hstack([np.c_[u, np.zeros((2, 1))] for _, u in trajectories])[:, :-1],
                        r=4, s=6)
    assert not np.allclose(glued.markov_parameters(8), markov(A, B, C), atol=1e-6)
    # image-stack trajectories work as well
    stacks = [(X.T.reshape(-1, 6, 10), u) for X, u in trajectories]
    from_stacks = dc.fit_dmdc(stacks, r=4, s=6)
    assert from_stacks.image_shape == (6, 10)
    np.testing.assert_allclose(from_stacks.markov_parameters(4),
                               model.markov_parameters(4), atol=1e-10)


def test_randomized_list_of_trajectories(rng):
    A, B = random_stable_system(rng, 6, 3)
    C = rng.standard_normal((250, 6))
    trajectories = []
    for length in (220, 260):
        u = rng.standard_normal((3, length))
        trajectories.append((C @ simulate_lti(A, B, u, rng.standard_normal(6)), u))
    model = dc.fit_dmdc(trajectories, r=6, s=9, svd_method="randomized")
    assert_markov_close(model, markov(A, B, C), 1e-10)


# ---------------------------------------------------------------- ranks
def decaying_data(rng, n=60, m=150, q=3):
    X = rng.standard_normal((n, m + 1)) * np.logspace(0, -4, n)[:, None]
    return X, rng.standard_normal((q, m)) * 1e-2


@pytest.mark.parametrize("convention", ["squared", "plain"])
def test_energy_thresholds(rng, convention):
    X, u = decaying_data(rng)
    model = dc.fit_dmdc(X, u, r=0.99, s=0.999, energy=convention)
    power = 2 if convention == "squared" else 1
    for matrix, threshold, rank in ((np.vstack([X[:, :-1], u]), 0.999, model.s),
                                    (X[:, 1:], 0.99, model.r)):
        sigma = np.linalg.svd(matrix, compute_uv=False) ** power
        energy = np.cumsum(sigma) / sigma.sum()
        assert rank == np.argmax(energy >= threshold) + 1
    curve = model.cumulative_energy("omega", convention)
    assert curve[model.s - 1] >= 0.999 > curve[model.s - 2]


def test_default_and_full_ranks(rng):
    X, u = decaying_data(rng)
    model = dc.fit_dmdc(X, u)
    sigma = np.linalg.svd(X[:, 1:], compute_uv=False)
    energy = np.cumsum(sigma ** 2) / np.sum(sigma ** 2)
    assert model.r == np.argmax(energy >= dc.DEFAULT_ENERGY) + 1
    full = dc.fit_dmdc(X, u, r=1.0, s=1.0)
    assert (full.r, full.s) == (60, 63)


def test_randomized_energy_threshold_matches_exact(small_experiment):
    _, u, images = small_experiment
    exact = dc.fit_dmdc(images, u, r=0.99999, s=0.99999, svd_method="exact")
    fast = dc.fit_dmdc(images, u, r=0.99999, s=0.99999, svd_method="randomized")
    assert (fast.r, fast.s) == (exact.r, exact.s)
    assert fast.svd_methods == ("randomized", "randomized")
    assert_markov_close(fast, exact.markov_parameters(6), 1e-8)
    np.testing.assert_allclose(fast.cumulative_energy("y")[:exact.r],
                               exact.cumulative_energy("y")[:exact.r], rtol=1e-10)
    with pytest.raises(ValueError, match="full_spectrum"):
        fast.cumulative_energy("y", "plain")
    full = dc.fit_dmdc(images, u, r=10, s=14, svd_method="randomized",
                       full_spectrum=True)
    np.testing.assert_allclose(full.cumulative_energy("omega", "plain"),
                               exact.cumulative_energy("omega", "plain"), rtol=1e-10)
    # plain thresholds need every singular value: auto falls back to exact
    plain = dc.fit_dmdc(images, u, r=0.99, s=0.99, energy="plain")
    assert plain.svd_methods == ("exact", "exact")
    with pytest.raises(ValueError, match="plain-energy"):
        dc.fit_dmdc(images, u, r=0.99, s=0.99, energy="plain",
                    svd_method="randomized")


# ---------------------------------------------------------------- model API
def test_predict_any_initial_field_and_length(rng):
    A, B, C, X, u = low_rank_data(rng, n=40, order=3, q=2, steps=80)
    model = dc.fit_dmdc(X, u, r=3, s=5)
    x0 = C @ rng.standard_normal(3)
    v = rng.standard_normal((2, 237))
    expected = C @ simulate_lti(A, B, v, np.linalg.lstsq(C, x0, rcond=None)[0])
    np.testing.assert_allclose(model.predict(x0, v), expected,
                               atol=1e-9 * np.abs(expected).max())
    assert model.predict(x0, np.zeros((2, 0))).shape == (40, 1)
    z = model.predict_reduced(model.project(x0), v)
    np.testing.assert_allclose(model.basis @ z, expected, atol=1e-9 * np.abs(expected).max())
    with pytest.raises(ValueError, match="U must have shape"):
        model.predict(x0, np.zeros((3, 5)))
    with pytest.raises(ValueError, match="x0"):
        model.predict(np.zeros(41), v)


def test_save_load_round_trip(tmp_path, small_experiment):
    _, u, images = small_experiment
    model = dc.fit_dmdc(images, u, r=8, s=10, dt=0.5)
    path = tmp_path / "model.npz"
    model.save(path)
    with np.load(path, allow_pickle=False) as data:
        assert "A" in data
    loaded = dc.DMDcModel.load(path)
    for name in ("A", "B", "basis", "exact_mode_basis", "singular_values_omega",
                 "singular_values_y"):
        np.testing.assert_array_equal(getattr(loaded, name), getattr(model, name))
    assert (loaded.dt, loaded.s, loaded.image_shape, loaded.svd_methods) == (
        0.5, 10, (20, 20), model.svd_methods)
    np.testing.assert_equal(loaded.total_energy_y, model.total_energy_y)
    np.testing.assert_allclose(loaded.predict(images[0], u[:, :5]),
                               model.predict(images[0], u[:, :5]))
    bare = dc.DMDcModel(A=[[0.5]], B=[[1.0]], basis=[[1.0]])
    bare.save(tmp_path / "bare.npz")
    again = dc.DMDcModel.load(tmp_path / "bare.npz")
    assert again.image_shape is None and again.exact_mode_basis is None
    assert again.s is None
    np.savez(tmp_path / "other.npz", A=np.eye(2))
    with pytest.raises(ValueError, match="path"):
        dc.DMDcModel.load(tmp_path / "other.npz")


def test_unstable_model_warns(rng):
    A, B, C, X, u = low_rank_data(rng, n=30, order=3, q=1, steps=60, radius=1.05)
    with pytest.warns(dc.UnstableModelWarning, match="spectral radius"):
        model = dc.fit_dmdc(X, u, r=3, s=4)
    assert model.spectral_radius == pytest.approx(1.05, abs=1e-8)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        dc.fit_dmdc(X, u, r=3, s=4, warn_unstable=False)


def test_statespace_works_with_python_control(small_experiment):
    _, u, images = small_experiment
    model = dc.fit_dmdc(images, u, r=8, s=12, dt=1.0)
    sys = model.ss
    assert (sys.nstates, sys.ninputs, sys.noutputs, sys.dt) == (8, 4, 400, 1.0)
    assert model.reduced_ss.noutputs == 8
    steps = 40
    response = control.forced_response(sys, T=np.arange(steps), U=u[:, :steps],
                                       X0=model.project(images[0]))
    np.testing.assert_allclose(response.outputs,
                               model.predict(images[0], u[:, :steps - 1]),
                               atol=1e-12)
    np.testing.assert_allclose(np.sort_complex(control.poles(sys)),
                               np.sort_complex(model.eigs), atol=1e-12)
    Q, R = np.eye(8), 0.1 * np.eye(4)
    K, S, closed_loop = control.dlqr(sys, Q, R)
    riccati = scipy.linalg.solve_discrete_are(model.A, model.B, Q, R)
    np.testing.assert_allclose(S, riccati, rtol=1e-8, atol=1e-10)
    assert np.max(np.abs(closed_loop)) < 1.0


def test_model_from_parts_validates():
    with pytest.raises(ValueError, match="A must be square"):
        dc.DMDcModel(A=np.ones((2, 3)), B=np.ones((2, 1)), basis=np.ones((4, 2)))
    with pytest.raises(ValueError, match="B must have shape"):
        dc.DMDcModel(A=np.eye(2), B=np.ones((3, 1)), basis=np.ones((4, 2)))
    with pytest.raises(ValueError, match="basis must have shape"):
        dc.DMDcModel(A=np.eye(2), B=np.ones((2, 1)), basis=np.ones((4, 3)))
    with pytest.raises(ValueError, match="image_shape"):
        dc.DMDcModel(A=np.eye(2), B=np.ones((2, 1)), basis=np.ones((4, 2)),
                     image_shape=(3, 3))
    model = dc.DMDcModel(A=np.eye(2), B=np.ones((2, 1)), basis=np.ones((4, 2)))
    with pytest.raises(ValueError, match="exact_mode_basis"):
        model.exact_modes
    with pytest.raises(ValueError, match="matrix"):
        model.cumulative_energy("x")
    with pytest.raises(ValueError, match="count"):
        model.markov_parameters(0)
    with pytest.raises(ValueError, match="z must have shape"):
        model.reconstruct(np.ones(3))


# ---------------------------------------------------------------- bad input
@pytest.fixture
def good_data(rng):
    return rng.standard_normal((20, 31)), rng.standard_normal((2, 30))


def with_value(array, index, value):
    array = array.astype(complex if isinstance(value, complex) else float)
    array[index] = value
    return array


@pytest.mark.parametrize("change, message", [
    (lambda X, U: (with_value(X, (0, 0), np.nan), U), "X contains NaN"),
    (lambda X, U: (X, with_value(U, (1, 3), np.inf)), "U contains NaN"),
    (lambda X, U: (with_value(X, (0, 0), 1j), U), "X must be real"),
    (lambda X, U: (X, with_value(U, (0, 0), 1j)), "U must be real"),
    (lambda X, U: (X[0], U), "X must be a 2-D"),
    (lambda X, U: (X, U[0]), "U must be a 2-D"),
    (lambda X, U: (X, U[:, :-1]), "U must have one column per snapshot pair"),
    (lambda X, U: (X[:, :1], U[:, :0]), "X must hold at least 2"),
    (lambda X, U: ([(X, U), (X[:5], U)], None), r"X\[1\] has 5 states"),
    (lambda X, U: ([(X, U), (X, U[:1])], None), "inputs"),
    (lambda X, U: (X, None), "U is required"),
])
def test_bad_data(good_data, change, message):
    X, U = change(*good_data)
    with pytest.raises(ValueError, match=message):
        dc.fit_dmdc(X, U, r=2, s=3)


@pytest.mark.parametrize("kwargs, message", [
    (dict(r=21), r"r = 21 .* 1 <= r <= 20"),
    (dict(s=23), r"s = 23 .* 1 <= s <= 22"),
    (dict(r=0), "r = 0"),
    (dict(s=0.0), r"s as an energy threshold must be in \(0, 1\]"),
    (dict(r=1.5), r"r as an energy threshold must be in \(0, 1\]"),
    (dict(s=-0.2), r"s as an energy threshold"),
    (dict(energy="cubed"), "energy must be one of"),
    (dict(svd_method="fast"), "svd_method must be one of"),
    (dict(svd_tolerance=0.0), "svd_tolerance"),
    (dict(oversampling=-1), "oversampling"),
    (dict(max_iterations=0), "max_iterations"),
    (dict(dt=0.0), "dt must be"),
])
def test_bad_options(good_data, kwargs, message):
    with pytest.raises(ValueError, match=message):
        dc.fit_dmdc(*good_data, **{"r": 2, "s": 3, **kwargs})


def test_ranks_beyond_numerical_rank(rng):
    _, _, _, X, u = low_rank_data(rng, n=30, order=3, q=1, steps=50)
    with pytest.raises(ValueError, match=r"s = 6 exceeds the numerical rank of Omega \(4\)"):
        dc.fit_dmdc(X, u, r=3, s=6)
    with pytest.raises(ValueError, match=r"r = 5 exceeds the numerical rank of Y \(3\)"):
        dc.fit_dmdc(X, u, r=5, s=4)
    with pytest.raises(TypeError, match="r must be an int"):
        dc.fit_dmdc(X, u, r=True, s=4)
    with pytest.raises(TypeError, match="s must be an int"):
        dc.fit_dmdc(X, u, r=3, s="4")


def test_auto_falls_back_to_exact_svd_when_the_check_fails(small_experiment):
    _, u, images = small_experiment
    exact = dc.fit_dmdc(images, u, r=10, s=12, svd_method="exact")
    auto = dc.fit_dmdc(images, u, r=10, s=12)
    assert auto.svd_methods == ("randomized", "randomized")
    # a tolerance below round-off can never pass: auto falls back, randomized raises
    fallback = dc.fit_dmdc(images, u, r=10, s=12, svd_tolerance=1e-18)
    assert fallback.svd_methods == ("exact", "exact")
    np.testing.assert_array_equal(fallback.A, exact.A)
    with pytest.raises(ValueError, match="accuracy check"):
        dc.fit_dmdc(images, u, r=10, s=12, svd_method="randomized",
                    svd_tolerance=1e-18)
    # small problems go straight to the exact SVD
    assert dc.fit_dmdc(images[:100], u[:, :99], r=5, s=7).svd_methods == (
        "exact", "exact")


def test_dmdc_factors_match_truncated_pseudoinverse(rng):
    # A_hat, B_hat = Y pinv_s(Omega), the rank-s pseudo-inverse formed densely
    X = rng.standard_normal((6, 31))
    U = rng.standard_normal((2, 30))
    omega = np.vstack([X[:, :-1], U])
    u, sv, vt = np.linalg.svd(omega, full_matrices=False)
    s = 5
    dense = X[:, 1:] @ (vt[:s].T / sv[:s]) @ u[:, :s].T
    factors = dc.dmdc_factors(X, U, s=s)
    np.testing.assert_allclose(factors.apply_A_hat(np.eye(6)), dense[:, :6], atol=1e-12)
    np.testing.assert_allclose(factors.B_hat, dense[:, 6:], atol=1e-12)
    assert (factors.s, factors.n_states, factors.n_inputs, factors.n_pairs) == (5, 6, 2, 30)
    with pytest.raises(ValueError, match="s must be at most"):
        dc.dmdc_factors(X, U, s=9)
    with pytest.raises(ValueError, match="s must be"):
        dc.dmdc_factors(X, U, s=0)
