"""The Krylov SVD on float32 snapshots (the in-memory route for tall float32 data)."""

import numpy as np
import pytest

import dmdctrl as dc
from dmdctrl.dmd import _svd
from dmdctrl.dmd._snapshots import _trajectory_snapshots

#: 400 pixels x 300 frames (299 pairs): tall, and 'auto' takes the Krylov
#: route at r = 6, s = 8 with 10 columns of oversampling (block 18, 299 >=
#: 16 x 18 pairs).
FRAMES, R, S = 300, 6, 8
KRYLOV = {"oversampling": 10}


def relative(a, b):
    return float(np.abs(a - b).max() / np.abs(b).max())


@pytest.fixture(scope="module")
def tall(small_experiment):
    _, u, images = small_experiment
    return images[:FRAMES].astype(np.float32), u[:, :FRAMES - 1]


@pytest.fixture(scope="module")
def exact32(tall):
    """The exact SVD fit of the same float32 values (cast to float64)."""
    images, u = tall
    return dc.fit_dmdc(images.astype(float), u, r=R, s=S, svd_method="exact")


def test_auto_takes_float32_krylov_and_matches_exact_fit(tall, exact32,
                                                         monkeypatch):
    images, u = tall
    big = []
    product = _svd._product
    monkeypatch.setattr(_svd, "_product", lambda A, M: big.append(A.dtype)
                        or product(A, M))
    model = dc.fit_dmdc(images, u, r=R, s=S, **KRYLOV)
    assert model.svd_methods == ("randomized", "randomized")
    # every product with the snapshots ran on float32 (never a float64 copy)
    assert big and set(big) == {np.dtype(np.float32)}
    assert model.A.dtype == model.basis.dtype == np.float64
    # float32 products: the Markov parameters agree to the data's precision
    assert relative(model.markov_parameters(10),
                    exact32.markov_parameters(10)) < 1e-5
    np.testing.assert_allclose(model.singular_values_omega[:S],
                               exact32.singular_values_omega[:S], rtol=1e-6)
    # the Gram engine, asked for, is the near-exact float32 route
    gram = dc.fit_dmdc(images, u, r=R, s=S, svd_method="gram")
    assert relative(gram.markov_parameters(10),
                    exact32.markov_parameters(10)) < 1e-8
    # 'randomized' on float32 keeps float32 too
    assert relative(dc.fit_dmdc(images, u, r=R, s=S, svd_method="randomized",
                                **KRYLOV).markov_parameters(10), model.markov_parameters(10)) < 1e-12


def test_accepted_triplets_are_at_the_float32_precision(tall):
    """The acceptance test's claim, checked in float64 on the same values."""
    images, u = tall
    data = _trajectory_snapshots(images, u, keep_float32=True)
    requests = (("rank", S), ("rank", R))
    result = _svd._krylov_svds(data, requests, _svd.SVDOptions(**KRYLOV),
                               np.random.default_rng(0))
    assert result is not None
    X, Y = data.X.astype(float), data.Y.astype(float)
    omega = np.vstack([X, data.inputs])
    for M, svd, k in ((omega, result.omega, S), (Y, result.y, R)):
        R_k = M @ svd.Vt[:k].T - svd.U[:, :k] * svd.s[:k]
        bound = 10 * 2.0 ** -24 * np.linalg.norm(M)    # u ||M||_F / 0.1
        assert np.linalg.norm(R_k, 2) <= 1.5 * bound   # float32 residuals
        assert np.allclose(svd.U[:, :k].T @ svd.U[:, :k], np.eye(k),
                           atol=1e-10)


def test_too_small_basis_is_rejected_and_auto_falls_back(tall, exact32):
    images, u = tall
    data = _trajectory_snapshots(images, u, keep_float32=True)
    # two thin Krylov blocks (5 extra columns): not accepted (the residual
    # is above the float32 floor), so 'randomized' refuses and 'auto' takes
    # the Gram engine; one step more is accepted
    thin = {"oversampling": 5, "max_iterations": 1}
    requests = (("rank", S), ("rank", R))
    assert _svd._krylov_svds(data, requests, _svd.SVDOptions(**thin),
                             np.random.default_rng(0)) is None
    assert _svd._krylov_svds(data, requests, _svd.SVDOptions(
        oversampling=5, max_iterations=2), np.random.default_rng(0)) is not None
    with pytest.raises(ValueError, match="did not pass its accuracy check"):
        dc.fit_dmdc(images, u, r=R, s=S, svd_method="randomized", **thin)
    auto = dc.fit_dmdc(images, u, r=R, s=S, **thin)
    assert auto.svd_methods[0].startswith("gram-")
    assert relative(auto.markov_parameters(10),
                    exact32.markov_parameters(10)) < 1e-8
    # without the noise-floor tests nothing accepts float32 products either
    off = dc.fit_dmdc(images, u, r=R, s=S, svd_noise_tolerance=None, **KRYLOV)
    assert off.svd_methods[0].startswith("gram-")


def test_auto_keeps_the_gram_route_where_it_is_cheaper(tall):
    images, u = tall
    # r = 'auto' and plain-energy thresholds need every singular value
    assert dc.fit_dmdc(images, u, r="auto", s=S, **KRYLOV
                       ).svd_methods[0].startswith("gram-")
    assert dc.fit_dmdc(images, u, r=0.99, s=S, energy="plain", **KRYLOV
                       ).svd_methods[0].startswith("gram-")
    # too few pairs per Krylov column (block 12 + 20 > 299 / 16)
    assert dc.fit_dmdc(images, u, r=8, s=12).svd_methods[0].startswith("gram-")
    # float64 data: untouched by the float32 route
    assert dc.fit_dmdc(images.astype(float), u, r=R, s=S,
                       **KRYLOV).svd_methods == (
        "randomized", "randomized")
