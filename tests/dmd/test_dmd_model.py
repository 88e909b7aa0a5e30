"""DMDcModel: prediction, storage, python-control systems, validation
(dmdctrl.dmd._model)."""

import warnings

import control
import numpy as np
import pytest
import scipy.linalg

import dmdctrl as dc
from dmd_helpers import simulate_lti, low_rank_data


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
