"""Affine DMDc: fit_dmdc(..., affine=True) and DMDcModel.offset."""

import numpy as np
import pytest

import dmdctrl as dc


@pytest.fixture
def affine_data(rng):
    """x+ = A x + B u + c in 5 pixels with 3 states, 2 inputs, exact data."""
    A = np.diag([0.9, 0.6, 0.3])
    B = rng.standard_normal((3, 2))
    c = np.array([0.5, -0.2, 0.3])
    C = np.linalg.qr(rng.standard_normal((5, 3)))[0]
    u = rng.standard_normal((2, 60))
    z = np.zeros((3, 61))
    for k in range(60):
        z[:, k + 1] = A @ z[:, k] + B @ u[:, k] + c
    return A, B, c, C, u, C @ z


def test_affine_fit_is_exact_on_affine_data(affine_data):
    A, B, c, C, u, X = affine_data
    model = dc.fit_dmdc(X, u, r=3, s=6, affine=True)      # s = n + q + 1
    assert model.n_inputs == 2 and model.offset.shape == (3,)
    # basis-independent comparisons against the generating system
    T = model.basis.T @ C                                # z~ = T z
    np.testing.assert_allclose(model.A, T @ A @ np.linalg.inv(T), atol=1e-10)
    np.testing.assert_allclose(model.basis @ model.B, C @ B, atol=1e-10)
    np.testing.assert_allclose(model.basis @ model.offset, C @ c, atol=1e-10)
    np.testing.assert_allclose(model.predict(X[:, 0], u), X, atol=1e-9)
    # the plain fit cannot represent the constant term
    plain = dc.fit_dmdc(X, u, r=3, s=5)
    assert plain.offset is None
    assert np.abs(plain.predict(X[:, 0], u) - X).max() > 1e-2


def test_affine_offset_round_trips_and_defaults(affine_data, tmp_path):
    _, _, _, _, u, X = affine_data
    model = dc.fit_dmdc(X, u, r=3, s=6, affine=True)
    path = tmp_path / "affine.npz"
    model.save(path)
    loaded = dc.DMDcModel.load(path)
    np.testing.assert_array_equal(loaded.offset, model.offset)
    np.testing.assert_array_equal(loaded.predict(X[:, 0], u),
                                  model.predict(X[:, 0], u))
    plain = dc.fit_dmdc(X, u, r=3, s=5)
    plain.save(tmp_path / "plain.npz")
    assert dc.DMDcModel.load(tmp_path / "plain.npz").offset is None


def test_offset_in_predict_reduced():
    model = dc.DMDcModel(A=[[0.5]], B=[[1.0]], basis=[[1.0]], offset=[2.0])
    np.testing.assert_allclose(model.predict_reduced([0.0], [[1.0, 0.0]]),
                               [[0.0, 3.0, 3.5]])
    with pytest.raises(ValueError, match="offset"):
        dc.DMDcModel(A=[[0.5]], B=[[1.0]], basis=[[1.0]], offset=[1.0, 2.0])


def test_affine_argument_checked(affine_data):
    _, _, _, _, u, X = affine_data
    with pytest.raises(TypeError, match="affine"):
        dc.fit_dmdc(X, u, r=3, s=6, affine="yes")
