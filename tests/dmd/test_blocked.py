"""The out-of-core fit (dask arrays, image files) against the in-memory fit."""

import subprocess
import sys

import numpy as np
import pytest

import dmdctrl as dc

da = pytest.importorskip("dask.array")

from dmd_helpers import low_rank_data, markov  # noqa: E402


def relative(a, b):
    return float(np.abs(a - b).max() / np.abs(b).max())


def subspace_distance(P, Q):
    """Largest sine of the principal angles between range(P) and range(Q)."""
    P, Q = np.linalg.qr(P)[0], np.linalg.qr(Q)[0]
    return float(np.linalg.norm(Q - P @ (P.T @ Q), 2))


@pytest.fixture(scope="module")
def exact_fit(small_experiment):
    _, u, images = small_experiment
    return dc.fit_dmdc(images, u, r=8, s=12, svd_method="exact")


def test_dask_stack_equals_in_memory_exact_fit(small_experiment, exact_fit):
    _, u, images = small_experiment
    lazy = da.from_array(images, chunks=(200, 5, -1))     # 4 bands of rows
    model = dc.fit_dmdc(lazy, u, r=8, s=12)
    assert model.svd_methods[0].startswith("gram-")
    assert model.image_shape == exact_fit.image_shape
    assert relative(model.markov_parameters(10),
                    exact_fit.markov_parameters(10)) < 1e-8
    assert subspace_distance(model.basis, exact_fit.basis) < 1e-8
    np.testing.assert_allclose(model.singular_values_omega[:12],
                               exact_fit.singular_values_omega[:12], rtol=1e-9)
    assert model.total_energy_y[0] == pytest.approx(exact_fit.total_energy_y[0],
                                                    rel=1e-12)


def test_dask_snapshot_matrix_and_trajectories_match(rng):
    A, B, C, X, u = low_rank_data(rng, n=300, order=4, q=2, steps=400)
    halves = [(X[:, :201], u[:, :200]), (X[:, 200:], u[:, 200:])]
    lazy = [(da.from_array(Xi, chunks=(75, -1)), Ui) for Xi, Ui in halves]
    model = dc.fit_dmdc(lazy, r=4, s=6)
    reference = dc.fit_dmdc(halves, r=4, s=6, svd_method="exact")
    assert relative(model.markov_parameters(8),
                    reference.markov_parameters(8)) < 1e-8
    # and the true system (the data are exact)
    assert relative(model.markov_parameters(8), markov(A, B, C)) < 1e-8


@pytest.mark.slow
def test_affine_and_auto_rank_match(small_experiment, rng):
    _, u, images = small_experiment
    noisy = images + 1e-3 * rng.standard_normal(images.shape)  # for r='auto'
    for data, kwargs in ((images + 0.3, {"r": 8, "s": 12, "affine": True}),
                         (noisy, {"r": "auto", "s": 12})):
        # 'exact' on both sides: the lazy fit's small-factor SVD by LAPACK
        model = dc.fit_dmdc(da.from_array(data, chunks=(-1, 4, -1)), u,
                            svd_method="exact", **kwargs)
        reference = dc.fit_dmdc(data, u, svd_method="exact", **kwargs)
        assert model.svd_methods == ("gram-exact", "gram-exact")
        assert model.A.shape == reference.A.shape
        assert relative(model.markov_parameters(6),
                        reference.markov_parameters(6)) < 1e-8
        if kwargs.get("affine"):
            assert relative(model.basis @ model.offset,
                            reference.basis @ reference.offset) < 1e-8


@pytest.fixture(scope="module")
def plate_stack():
    plant = dc.HeatPlant2D(grid_shape=66, length=40 * 65 / 70,
                           heater_positions=[[16, 16], [16, 48], [48, 16],
                                             [48, 48]],
                           window=((1, 65), (1, 65)))
    u = dc.random_steps(4, 300, hold=15, seed=1)
    return u, plant.observe(plant.simulate(u)).astype(np.float32)


@pytest.mark.parametrize("suffix", [".zarr", ".h5"])
def test_image_file_fit_equals_in_memory(tmp_path, suffix, plate_stack):
    pytest.importorskip("zarr" if suffix == ".zarr" else "h5py")
    u, images = plate_stack                           # 64 x 64, float32
    path = dc.write_images(tmp_path / f"run{suffix}", images)
    stack = dc.read_images(path)
    model = dc.fit_dmdc(stack, u, r=10, s=14)
    reference = dc.fit_dmdc(images, u, r=10, s=14, svd_method="exact")
    assert model.image_shape == (64, 64)
    assert relative(model.markov_parameters(8),
                    reference.markov_parameters(8)) < 1e-8


class _GuardedStack:
    """A stack that refuses reads larger than a band of rows, and counts bytes."""

    def __init__(self, images, limit):
        self.images, self.limit, self.read = images, limit, 0
        self.shape, self.dtype, self.ndim = images.shape, images.dtype, 3

    def __getitem__(self, key):
        block = self.images[key]
        if block.size > self.limit:
            raise MemoryError(f"asked for {block.size} values at once")
        self.read += block.nbytes
        return block


def test_lazy_fit_never_materialises_the_stack(small_experiment, exact_fit):
    _, u, images = small_experiment
    guard = _GuardedStack(images, limit=images.size // 3)
    lazy = da.from_array(guard, chunks=(-1, 5, -1), asarray=True,
                         meta=np.empty((0, 0, 0)))
    with pytest.raises(MemoryError):
        da.from_array(guard, chunks=-1, asarray=True,
                      meta=np.empty((0, 0, 0))).compute()
    guard.read = 0
    model = dc.fit_dmdc(lazy, u, r=8, s=12)
    assert guard.read == 2 * images.nbytes        # two passes, nothing more
    assert relative(model.markov_parameters(10),
                    exact_fit.markov_parameters(10)) < 1e-8


def test_bad_lazy_input_is_refused(small_experiment):
    _, u, images = small_experiment
    by_time = da.from_array(images, chunks=(100, -1, -1))
    with pytest.raises(ValueError, match="X is chunked along time only"):
        dc.fit_dmdc(by_time, u, r=4, s=6)
    flat = da.from_array(images.reshape(len(images), -1).T, chunks=(-1, 100))
    with pytest.raises(ValueError, match="X is chunked along time only"):
        dc.fit_dmdc(flat, u, r=4, s=6)
    lazy = da.from_array(images, chunks=(-1, 5, -1))
    with pytest.raises(ValueError, match="U must have one column per snapshot"):
        dc.fit_dmdc(lazy, u[:, :-1], r=4, s=6)
    with pytest.raises(ValueError, match="X must be a real numeric array"):
        dc.fit_dmdc(lazy.astype(complex), u, r=4, s=6)
    broken = da.where(da.arange(images.shape[1])[None, :, None] == 3, np.nan,
                      lazy)
    with pytest.raises(ValueError, match="X contains NaN or inf"):
        dc.fit_dmdc(broken, u, r=4, s=6)
    with pytest.raises(ValueError, match="2-D .* or a 3-D"):
        dc.fit_dmdc(da.zeros((4, 4, 4, 4), chunks=2), u[:, :3], r=1, s=1)
    with pytest.raises(ValueError, match="s = 500"):
        dc.fit_dmdc(lazy, u, r=4, s=500)


def test_unresolved_singular_values_warn(rng):
    # singular values down to 1e-6 sigma_1: a Gram matrix resolves them to
    # eps * 1e12 ~ 2e-4 only, above the default svd_tolerance
    left = np.linalg.qr(rng.standard_normal((400, 6)))[0]
    right = np.linalg.qr(rng.standard_normal((60, 6)))[0]
    X = (left * np.logspace(0, -6, 6)) @ right.T
    lazy = da.from_array(X, chunks=(100, -1))
    u = rng.standard_normal((1, 59)) * 1e-8
    with pytest.warns(UserWarning, match="out-of-core .* relative error"):
        dc.fit_dmdc(lazy, u, r=6, s=6, warn_unstable=False)


def test_importing_dmdctrl_does_not_import_dask():
    code = "import sys, dmdctrl; print('dask' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True,
                         text=True, check=True)
    assert out.stdout.strip() == "False"


@pytest.mark.slow
def test_local_cluster_fit_equals_threaded(small_experiment, exact_fit, tmp_path):
    distributed = pytest.importorskip("distributed")
    _, u, images = small_experiment
    path = dc.write_images(tmp_path / "run.zarr", images)
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1,
                                  processes=True, dashboard_address=None) as cluster, \
            distributed.Client(cluster):
        model = dc.fit_dmdc(dc.read_images(path, dtype=np.float64),
                            u, r=8, s=12)
    assert relative(model.markov_parameters(10),
                    exact_fit.markov_parameters(10)) < 1e-8


def test_gram_method_in_memory_keeps_float32(small_experiment, exact_fit,
                                             monkeypatch):
    _, u, images = small_experiment
    from dmdctrl.dmd import _blocked

    seen = []
    add_block_gram = _blocked._add_block_gram
    monkeypatch.setattr(_blocked, "_add_block_gram",
                        lambda gram, block: seen.append(block.dtype)
                        or add_block_gram(gram, block))
    model = dc.fit_dmdc(images.astype(np.float32), u, r=8, s=12,
                        svd_method="gram")
    assert set(seen) == {np.dtype(np.float32)}     # never a float64 copy
    assert model.svd_methods[0].startswith("gram-")
    reference = dc.fit_dmdc(images.astype(np.float32).astype(float), u, r=8,
                            s=12, svd_method="exact")
    assert relative(model.markov_parameters(10),
                    reference.markov_parameters(10)) < 1e-8
    # float64 data: the same model as the exact fit of the data
    assert relative(dc.fit_dmdc(images, u, r=8, s=12, svd_method="gram")
                    .markov_parameters(10), exact_fit.markov_parameters(10)) < 1e-8
    bad = images.astype(np.float32)
    bad[5, 3, 3] = np.inf
    with pytest.raises(ValueError, match="X contains NaN or inf"):
        dc.fit_dmdc(bad, u, r=8, s=12, svd_method="gram")


def test_auto_fits_tall_float32_by_gram(small_experiment, rng):
    _, u, images = small_experiment                  # n = 400 < 601 frames
    tall = images[:300].astype(np.float32)           # 400 pixels, 300 frames
    auto = dc.fit_dmdc(tall, u[:, :299], r=8, s=12)
    assert auto.svd_methods[0].startswith("gram-")
    reference = dc.fit_dmdc(tall.astype(float), u[:, :299], r=8, s=12,
                            svd_method="exact")
    assert relative(auto.markov_parameters(8),
                    reference.markov_parameters(8)) < 1e-8
    wide = images.astype(np.float32)                 # as before: cast
    assert not dc.fit_dmdc(wide, u, r=8, s=12).svd_methods[0].startswith("gram")
    assert dc.fit_dmdc(tall, u[:, :299], r=8, s=12,
                       svd_method="exact").svd_methods == ("exact", "exact")
