"""Shared numerics: the 2D sine transform, spectral radius and operator norms.

A leaf module (imports nothing of dmdctrl).  The type-I discrete sine
transform (DST-I) diagonalises the 5-point Dirichlet Laplacian of the heated
plate; the plant simulates with it and :class:`~dmdctrl.modal.SymmetricModalSystem`
uses it as its eigenbasis.
"""

import numpy as np
import scipy.fft
import scipy.sparse as sp
import scipy.sparse.linalg as spla

#: Square matrices above this size get their spectral radius from ARPACK.
DENSE_EIGENVALUE_LIMIT = 1500


def _dirichlet_laplacian_eigenvalues(size):
    """``2 - 2 cos(k pi / (size + 1))``, k = 1..size: the 1D Dirichlet spectrum."""
    return 2.0 - 2.0 * np.cos(np.pi * np.arange(1, size + 1) / (size + 1))


def _dst2(array, overwrite=False, axes=(-2, -1)):
    """Orthonormal DST-I over two axes (its own inverse)."""
    return scipy.fft.dstn(array, type=1, axes=axes, norm="ortho",
                          workers=-1, overwrite_x=overwrite)


def _dst_matrix(size):
    """The orthonormal DST-I matrix ``sqrt(2/(N+1)) sin(pi (i+1)(j+1)/(N+1))``."""
    k = np.arange(1, size + 1)
    return np.sqrt(2.0 / (size + 1)) * np.sin(np.pi * np.outer(k, k) / (size + 1))


def sine_transform(array, grid_shape, axis=0, overwrite=False):
    """The 2D DST-I of `array` along one axis holding a row-major grid.

    Splitting the state axis into the two grid axes needs no copy; the
    transform is symmetric and orthogonal, so it is its own inverse.
    """
    array = np.asarray(array, dtype=float)
    axis = axis % array.ndim
    shape = array.shape
    grid = array.reshape(shape[:axis] + tuple(grid_shape) + shape[axis + 1:])
    return _dst2(grid, overwrite, axes=(axis, axis + 1)).reshape(shape)


def as_dense(matrix):
    """A dense float ``ndarray`` from a dense or sparse matrix."""
    if sp.issparse(matrix):
        return matrix.toarray()
    return np.asarray(matrix, dtype=float)


def spectral_radius(matrix, dense_limit=DENSE_EIGENVALUE_LIMIT):
    """``max |lambda_i|`` of a square dense, sparse or LinearOperator matrix.

    Dense matrices up to `dense_limit` rows use all eigenvalues; larger ones,
    sparse matrices and LinearOperators ARPACK with a fixed start vector (so
    the result is deterministic).
    """
    n = matrix.shape[0]
    if n == 0:
        return 0.0
    if isinstance(matrix, np.ndarray) and n <= dense_limit:
        return float(np.max(np.abs(np.linalg.eigvals(matrix))))
    if sp.issparse(matrix):
        matrix = matrix.astype(float)
    start = np.random.default_rng(0).standard_normal(n)
    return float(np.abs(spla.eigs(matrix, k=1, which="LM", v0=start,
                                  return_eigenvectors=False)[0]))


def operator_norm(matvec, rmatvec, shape, dense_limit):
    """Spectral norm of a linear operator given by its (adjoint) products.

    Exact (dense SVD of the operator applied to the identity) when the
    smaller side is at most `dense_limit`, else ARPACK ``svds`` (tolerance
    1e-12, fixed start vector).
    """
    rows, cols = shape
    if min(rows, cols) <= dense_limit:
        if cols <= rows:
            matrix = matvec(np.eye(cols))
        else:
            matrix = rmatvec(np.eye(rows)).T
        return float(np.linalg.norm(matrix, 2)) if matrix.size else 0.0
    operator = spla.LinearOperator(shape, matvec=matvec, rmatvec=rmatvec,
                                   matmat=matvec, rmatmat=rmatvec, dtype=float)
    start = np.random.default_rng(0).standard_normal(min(shape))
    return float(spla.svds(operator, k=1, return_singular_vectors=False,
                           v0=start, tol=1e-12)[0])


def low_rank_norm(left, right):
    """``||left @ right.T||_2`` from two thin QR factorisations."""
    if left.shape[1] == 0:
        return 0.0
    _, r_left = np.linalg.qr(left)
    _, r_right = np.linalg.qr(right)
    return float(np.linalg.norm(r_left @ r_right.T, 2))


def psd_factor(matrix):
    """``L`` with ``L L' = W`` from a symmetric eigendecomposition (PSD-safe)."""
    values, vectors = np.linalg.eigh(matrix)
    return vectors * np.sqrt(np.clip(values, 0.0, None))
