"""The randomized SVD's noise-floor acceptance test (dmdctrl.dmd._svd) on
noisy image data, against the exact SVD."""

import numpy as np
import pytest

import dmdctrl as dc


def relative_markov_difference(model, reference):
    markov = model.markov_parameters(10)
    return float(np.abs(markov - reference).max() / np.abs(reference).max())


@pytest.fixture(scope="module")
def noisy_experiment(small_experiment):
    _, u, images = small_experiment
    noise = 0.02 * np.random.default_rng(5).standard_normal(images.shape)
    return u, images, images + noise


def test_noisy_fit_stays_on_the_fast_path(noisy_experiment):
    u, clean, noisy = noisy_experiment
    exact = dc.fit_dmdc(noisy, u, r=10, s=12, svd_method="exact")
    reference = exact.markov_parameters(10)
    # the noise-level tolerance: how far the noise moves the exact fit itself
    truth = dc.fit_dmdc(clean, u, r=10, s=12, svd_method="exact")
    noise_effect = relative_markov_difference(truth, reference)
    assert noise_effect > 0.05          # the noise matters at this size
    fast = dc.fit_dmdc(noisy, u, r=10, s=12, svd_method="randomized")
    assert fast.svd_methods == ("randomized", "randomized")
    assert relative_markov_difference(fast, reference) <= 0.25 * noise_effect
    # without the noise-floor test the Krylov path never passes
    with pytest.raises(ValueError, match="accuracy check"):
        dc.fit_dmdc(noisy, u, r=10, s=12, svd_method="randomized",
                    svd_noise_tolerance=None)


def test_noise_floor_test_leaves_clean_fits_unchanged(small_experiment):
    _, u, images = small_experiment
    default = dc.fit_dmdc(images, u, r=10, s=12, svd_method="randomized")
    without = dc.fit_dmdc(images, u, r=10, s=12, svd_method="randomized",
                          svd_noise_tolerance=None)
    np.testing.assert_array_equal(default.A, without.A)
    np.testing.assert_array_equal(default.basis, without.basis)


@pytest.mark.parametrize("value", [0.0, -1.0, np.inf, True, "0.1"])
def test_bad_noise_tolerance(good_data, value):
    X, u = good_data
    with pytest.raises(ValueError, match="svd_noise_tolerance"):
        dc.fit_dmdc(X, u, r=2, s=3, svd_noise_tolerance=value)


def test_auto_rank_is_the_optimal_hard_threshold(rng):
    """r='auto' finds the rank of a noisy low-rank trajectory and equals the
    Gavish-Donoho rule evaluated on the exact singular values."""
    A = np.diag([0.95, 0.9, 0.8, 0.7, 0.6])
    B = rng.standard_normal((5, 2))
    C = np.linalg.qr(rng.standard_normal((150, 5)))[0]
    u = rng.standard_normal((2, 300))
    z = np.zeros((5, 301))
    for k in range(300):
        z[:, k + 1] = A @ z[:, k] + B @ u[:, k]
    X = C @ z + 0.01 * rng.standard_normal((150, 301))
    model = dc.fit_dmdc(X, u, r="auto", s=7)
    sigma = np.linalg.svd(X[:, 1:], compute_uv=False)
    beta = 150 / 300
    omega = 0.56 * beta ** 3 - 0.95 * beta ** 2 + 1.82 * beta + 1.43
    assert model.r == np.count_nonzero(sigma > omega * np.median(sigma)) == 5
    with pytest.raises(ValueError, match="'auto'"):
        dc.fit_dmdc(X, u, r="best", s=7)
