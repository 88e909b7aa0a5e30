"""Streaming identification (StreamingDMDc, DMDcModel.update) against the batch fit."""

import numpy as np
import pytest

import dmdctrl as dc
from dmd_helpers import random_stable_system

N_PIXELS, N_INPUTS, N_PAIRS = 30, 2, 240


@pytest.fixture(scope="module")
def recording():
    """A noisy affine LTI recording with full-rank Omega and Y (n = 30)."""
    rng = np.random.default_rng(12)
    A, B = random_stable_system(rng, N_PIXELS, N_INPUTS)
    u = rng.standard_normal((N_INPUTS, N_PAIRS))
    X = np.empty((N_PIXELS, N_PAIRS + 1))
    X[:, 0] = rng.standard_normal(N_PIXELS)
    for k in range(N_PAIRS):
        X[:, k + 1] = (A @ X[:, k] + B @ u[:, k] + 0.3
                       + 0.1 * rng.standard_normal(N_PIXELS))
    return X, u


@pytest.fixture(scope="module")
def plate():
    plant = dc.HeatPlant2D(grid_shape=12, heater_positions=[[3, 3], [7, 8]],
                           window=((1, 11), (1, 11)))
    u = dc.random_steps(2, 300, hold=10, seed=0)
    return plant.observe(plant.simulate(u)), u


def _streamed(stream, X, u, edges):
    """Update `stream` with the segments ``edges[i]..edges[i + 1]`` (frames)."""
    for start, stop in zip(edges[:-1], edges[1:]):
        model = stream.update(X[..., start:stop + 1] if X.ndim == 2
                              else X[start:stop + 1], u[:, start:stop])
    return model


def _relative_gap(model, reference, count=6):
    expected = reference.markov_parameters(count)
    gap = model.markov_parameters(count) - expected
    return float(np.abs(gap).max() / np.abs(expected).max())


SPLITS = {"two halves": [0, 120, 240], "uneven": [0, 40, 41, 42, 150, 240],
          "single frames": [0, 40] + list(range(41, 241))}


@pytest.mark.parametrize("affine", [False, True])
@pytest.mark.parametrize("split", sorted(SPLITS))
def test_equals_batch_fit_without_truncation(recording, affine, split):
    X, u = recording
    s = N_PIXELS + N_INPUTS + int(affine)
    batch = dc.fit_dmdc(X, u, r=N_PIXELS, s=s, svd_method="exact",
                        affine=affine, warn_unstable=False)
    stream = dc.StreamingDMDc(r=N_PIXELS, s=s, affine=affine,
                              warn_unstable=False)
    model = _streamed(stream, X, u, SPLITS[split])
    assert stream.n_pairs == N_PAIRS and model.streaming.n_pairs == N_PAIRS
    assert _relative_gap(model, batch) <= 1e-8
    if affine:
        np.testing.assert_allclose(model.basis @ model.offset,
                                   batch.basis @ batch.offset, atol=1e-8, rtol=0)
    np.testing.assert_allclose(model.singular_values_omega,
                               batch.singular_values_omega, rtol=1e-10)
    np.testing.assert_allclose(model.cumulative_energy("y"),
                               batch.cumulative_energy("y"), rtol=1e-10)


def test_update_continues_a_recording_and_keeps_the_old_model(recording):
    X, u = recording
    first = dc.StreamingDMDc(r=N_PIXELS, s=32, warn_unstable=False).update(
        X[:, :101], u[:, :100])
    later = first.update(X[:, 100:], u[:, 100:], warn_unstable=False)
    batch = dc.fit_dmdc(X, u, r=N_PIXELS, s=32, svd_method="exact",
                        warn_unstable=False)
    assert _relative_gap(later, batch) <= 1e-8
    assert first.streaming.n_pairs == 100          # frozen: not moved
    assert later.streaming.n_pairs == N_PAIRS


def test_new_trajectory_equals_a_fit_of_the_trajectory_list(recording):
    X, u = recording
    stream = dc.StreamingDMDc(r=N_PIXELS, s=32, warn_unstable=False)
    stream.update(X[:, :101], u[:, :100])
    model = stream.update(X[:, 150:], u[:, 150:], new_trajectory=True)
    batch = dc.fit_dmdc([(X[:, :101], u[:, :100]), (X[:, 150:], u[:, 150:])],
                        r=N_PIXELS, s=32, svd_method="exact", warn_unstable=False)
    assert model.streaming.n_pairs == 100 + 90
    assert _relative_gap(model, batch) <= 1e-8


def test_factors_stay_thin_whatever_the_length(plate):
    images, u = plate
    stream = dc.StreamingDMDc(r=6, s=8, buffer_rank=3, warn_unstable=False)
    model = _streamed(stream, images, u, [0, 40] + list(range(50, 301, 10)))
    state = model.streaming
    assert state.omega_basis.shape == (100 + 2, 11)
    assert state.y_times_v.shape == (100, 11) and state.y_basis.shape == (100, 9)
    # the kept left vectors stay orthonormal through 27 updates
    np.testing.assert_allclose(state.omega_basis.T @ state.omega_basis,
                               np.eye(11), atol=1e-12)


def test_truncated_update_is_within_the_truncation_error(plate):
    images, u = plate
    batch = dc.fit_dmdc(images, u, r=6, s=8, svd_method="exact")
    edges = [0, 50] + list(range(60, 301, 10))
    gaps = [_relative_gap(_streamed(dc.StreamingDMDc(
                r=6, s=8, buffer_rank=buffer, warn_unstable=False),
                images, u, edges), batch, 10) for buffer in (0, 4, 12)]
    # The discarded tail of Omega starts at sigma_9; what each update loses
    # is at most that, and more kept columns lose less.
    tail = batch.singular_values_omega[8] / batch.singular_values_omega[0]
    assert gaps[0] <= tail
    assert gaps[2] <= 1e-3 * gaps[0] and gaps[1] <= gaps[0]
    assert gaps[0] > 1e-8          # the approximation is real: not exact


def test_truncation_is_exact_on_data_of_low_rank():
    rng = np.random.default_rng(5)
    A, B = random_stable_system(rng, 4, 2)
    C = rng.standard_normal((60, 4))
    u = rng.standard_normal((2, 200))
    z = np.zeros((4, 201))
    for k in range(200):
        z[:, k + 1] = A @ z[:, k] + B @ u[:, k]
    X = C @ z                               # Omega has rank 6, Y rank 4
    batch = dc.fit_dmdc(X, u, r=4, s=6, svd_method="exact")
    model = _streamed(dc.StreamingDMDc(r=4, s=6), X, u, [0, 30, 31, 120, 200])
    assert _relative_gap(model, batch) <= 1e-8


@pytest.mark.parametrize("affine", [False, True])
def test_forgetting_equals_a_batch_fit_on_weighted_columns(recording, affine):
    X, u = recording
    lam = 0.98
    s = N_PIXELS + N_INPUTS + int(affine)
    stream = dc.StreamingDMDc(r=N_PIXELS, s=s, affine=affine, forgetting=lam,
                              warn_unstable=False)
    model = _streamed(stream, X, u, [0, 60, 61, 170, 240])
    # Independent check: pair j of age 239 - j, both columns times lam^age,
    # each pair its own trajectory; the affine bias as an explicit input
    # whose value is the weight.
    weights = lam ** np.arange(N_PAIRS - 1, -1, -1.0)
    inputs = np.vstack([u, np.ones((1, N_PAIRS))]) if affine else u
    pairs = [(np.column_stack([w * X[:, j], w * X[:, j + 1]]),
              w * inputs[:, j:j + 1]) for j, w in enumerate(weights)]
    batch = dc.fit_dmdc(pairs, r=N_PIXELS, s=s, svd_method="exact",
                        warn_unstable=False)
    reference = batch
    if affine:
        reference = dc.DMDcModel(A=batch.A, B=batch.B[:, :-1], basis=batch.basis)
        np.testing.assert_allclose(model.basis @ model.offset,
                                   batch.basis @ batch.B[:, -1], atol=1e-8)
    assert _relative_gap(model, reference) <= 1e-8
    unweighted = dc.fit_dmdc(X, u, r=N_PIXELS, s=s, svd_method="exact",
                             affine=affine, warn_unstable=False)
    assert _relative_gap(model, unweighted) > 1e-3     # the weights matter


def test_save_load_round_trip_stays_updatable(recording, tmp_path):
    X, u = recording
    model = dc.StreamingDMDc(r=10, s=14, buffer_rank=2, forgetting=0.99,
                             affine=True, dt=0.5, inputs="heater",
                             warn_unstable=False).update(X[:, :121], u[:, :120])
    model.save(tmp_path / "stream")
    loaded = dc.DMDcModel.load(tmp_path / "stream")
    for name in ("omega_basis", "omega_values", "y_times_v", "y_basis",
                 "y_values", "last_frame", "squared_norms"):
        np.testing.assert_array_equal(getattr(loaded.streaming, name),
                                      getattr(model.streaming, name))
    for name in ("n_pairs", "r", "s", "buffer_rank", "forgetting", "affine"):
        assert getattr(loaded.streaming, name) == getattr(model.streaming, name)
    direct = model.update(X[:, 120:], u[:, 120:], warn_unstable=False)
    resumed = dc.StreamingDMDc.from_model(loaded, warn_unstable=False).update(
        X[:, 120:], u[:, 120:])
    np.testing.assert_array_equal(resumed.A, direct.A)
    np.testing.assert_array_equal(resumed.offset, direct.offset)
    assert resumed.dt == 0.5 and resumed.inputs == ("heater[0]", "heater[1]")


def test_a_model_without_factors_says_how_to_get_one(recording):
    X, u = recording
    model = dc.fit_dmdc(X, u, r=5, s=8, warn_unstable=False)
    with pytest.raises(ValueError, match="no streaming factors.*StreamingDMDc"):
        model.update(X[:, -3:], u[:, -2:])
    with pytest.raises(ValueError, match="no streaming factors"):
        dc.StreamingDMDc.from_model(model)


def test_bad_segments_name_the_argument(recording, plate):
    X, u = recording
    model = dc.StreamingDMDc(r=5, s=8, warn_unstable=False).update(
        X[:, :101], u[:, :100])
    with pytest.raises(ValueError, match="images must start at the last frame"):
        model.update(X[:, 101:120], u[:, 101:119])
    with pytest.raises(ValueError, match="images have 29 pixels"):
        model.update(X[1:, 100:120], u[:, 100:119])
    with pytest.raises(ValueError, match="inputs must have one column per"):
        model.update(X[:, 100:120], u[:, 100:120])
    with pytest.raises(ValueError, match="inputs has 1 rows"):
        model.update(X[:, 100:120], u[:1, 100:119])
    with pytest.raises(ValueError, match="images must hold at least 2 frames"):
        model.update(X[:, 100:101], u[:, 100:100])
    with pytest.raises(TypeError, match="new_trajectory"):
        model.update(X[:, 100:120], u[:, 100:119], new_trajectory=1)
    images, v = plate
    image_model = dc.StreamingDMDc(r=4, s=6).update(images[:100], v[:, :99])
    with pytest.raises(ValueError, match=r"images have frames of shape \(20, 5\)"):
        image_model.update(images[99:120].reshape(21, 20, 5), v[:, 99:119])


@pytest.mark.parametrize("keywords, match", [
    (dict(forgetting=0.0), "forgetting must be a number in"),
    (dict(forgetting=1.5), "forgetting must be a number in"),
    (dict(buffer_rank=-1), "buffer_rank must be an integer >= 0"),
    (dict(s=0), "s must be a positive integer"),
    (dict(affine="yes"), "affine must be True or False")])
def test_bad_settings_name_the_argument(keywords, match):
    settings = dict(r=3, s=4) | keywords
    with pytest.raises((ValueError, TypeError), match=match):
        dc.StreamingDMDc(**settings)


def test_ranks_beyond_the_data_seen(recording):
    X, u = recording
    with pytest.raises(ValueError, match="s = 20 exceeds the rank of Omega seen"):
        dc.StreamingDMDc(r=5, s=20).update(X[:, :11], u[:, :10])
    with pytest.raises(ValueError, match="r = 31 is outside"):
        dc.StreamingDMDc(r=31, s=20).update(X[:, :50], u[:, :49])


def test_state_of_another_model_is_refused(recording):
    X, u = recording
    model = dc.StreamingDMDc(r=5, s=8, warn_unstable=False).update(
        X[:, :101], u[:, :100])
    with pytest.raises(ValueError, match="streaming state is of another model"):
        dc.DMDcModel(A=np.eye(5), B=np.ones((5, 1)), basis=model.basis,
                     s=8, streaming=model.streaming)
