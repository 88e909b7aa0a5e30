"""The blocked Gram matrix (in-place dsyrk) against a plain product."""

import numpy as np
import pytest

from dmdctrl.dmd import _blocked


@pytest.mark.parametrize("dtype", [np.float32, np.float64])
def test_gram_matrix_equals_the_product(dtype, monkeypatch):
    # Small row blocks: several in-place updates, a partial last block.
    monkeypatch.setattr(_blocked, "_row_blocks",
                        lambda rows: [slice(i, min(i + 7, rows)) for i in range(0, rows, 7)])
    D = np.random.default_rng(3).standard_normal((40, 13)).astype(dtype)
    exact = D.astype(np.float64).T @ D.astype(np.float64)
    gram = _blocked.gram_matrix(D)
    assert gram.dtype == np.float64
    assert np.array_equal(gram, gram.T)
    assert np.abs(gram - exact).max() <= 1e-13 * np.abs(exact).max()


def test_dask_gram_matrix_equals_the_product():
    da = pytest.importorskip("dask.array")
    D = np.random.default_rng(4).standard_normal((50, 9))
    gram = _blocked.gram_matrix(da.from_array(D, chunks=(11, 9)))
    assert np.array_equal(gram, gram.T)
    assert np.abs(gram - D.T @ D).max() <= 1e-13 * np.abs(D.T @ D).max()


def test_mirror_upper_copies_the_upper_triangle():
    matrix = np.arange(49.0).reshape(7, 7)
    expected = np.triu(matrix) + np.triu(matrix, 1).T
    assert np.array_equal(_blocked._mirror_upper(matrix.copy(), block=3), expected)
