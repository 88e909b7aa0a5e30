"""Every data layout fit_dmdc accepts: image stacks, flat snapshots, lists of
trajectories, and the errors bad data raise (dmdctrl.dmd._snapshots)."""

import warnings

import numpy as np
import pytest

import dmdctrl as dc
from dmdctrl import dmd as dmd_module
from dmd_helpers import simulate_lti, random_stable_system, markov, assert_markov_close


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
    # issue 13: a 1-D U of the right length is one input now; a wrong one
    # is refused
    (lambda X, U: (X, U[0, :-1]), "U as a 1-D array is a single input"),
    (lambda X, U: (X, U[None]), "U must be a 2-D"),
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


# ------------------------------------------- 1-D inputs, time-major data
def test_one_dimensional_u_is_a_single_input(good_data):
    X, U = good_data
    flat = dc.fit_dmdc(X, U[0], r=2, s=3)
    column = dc.fit_dmdc(X, U[:1], r=2, s=3)
    np.testing.assert_array_equal(flat.A, column.A)
    np.testing.assert_array_equal(flat.B, column.B)
    assert flat.B.shape == (2, 1)


def test_time_major_data_is_flagged(rng):
    A = np.array([[0.9, 0.1], [0.0, 0.7]])
    B = np.array([[1.0], [0.5]])
    u = rng.standard_normal((1, 9))
    X = simulate_lti(A, B, u, np.zeros(2))          # (2, 10), snapshots as columns
    # pykoopman's layout: X (10, 2), u (9, 1); both readings fit the shapes
    with pytest.warns(UserWarning, match="time-major"):
        dc.fit_dmdc(X.T, u.T, r=1, s=1)
    # the warning's advice is right: transposed, the system is identified
    model = dc.fit_dmdc(X, u, r=2, s=3)
    np.testing.assert_allclose(np.sort(np.linalg.eigvals(model.A)), [0.7, 0.9],
                               atol=1e-8)
    # only the transposed reading fits: the error says so
    with pytest.raises(ValueError, match="look time-major.*X.T and U.T"):
        dc.fit_dmdc(X.T, u[0, :], r=1, s=2)
    with pytest.raises(ValueError, match="U looks time-major"):
        dc.fit_dmdc(X, np.vstack([u, u]).T, r=1, s=2)
    # ordinary data (many pixels, fewer inputs than pairs) does not warn
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        dc.fit_dmdc(rng.standard_normal((30, 12)), rng.standard_normal((2, 11)),
                    r=2, s=3)
