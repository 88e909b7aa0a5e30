"""Exact and randomized SVDs, their acceptance check and the rank selection
(dmdctrl.dmd._svd), seen through fit_dmdc."""

import numpy as np
import pytest

import dmdctrl as dc
from dmd_helpers import low_rank_data, assert_markov_close, decaying_data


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
