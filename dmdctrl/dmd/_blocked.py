"""Out-of-core DMDc: the two truncated SVDs of a snapshot matrix on Dask.

A ``dask.array`` snapshot matrix ``D`` (``n x M``, or an image stack; an
:class:`~dmdctrl.ImageStack` through :meth:`~dmdctrl.ImageStack.to_dask`),
chunked along pixels, is read twice, one block of pixels per task:

1. the Gram pass: ``G = D' D`` (``M x M``, float64 whatever the data's
   dtype), one product per block, summed in a tree of tasks.  Every small
   matrix follows from it: ``Omega' Omega = G[x, x] + U' U`` and ``Y' Y =
   G[y, y]``, whose eigendecompositions (NumPy) give the singular values
   and right singular vectors of ``Omega = [X; U]`` and ``Y``;
2. the left-vector pass: ``D W`` for the small ``M x (2 s + r)`` matrix
   ``W`` of ``V_s S_s^-1``, ``V_r S_r^-1`` and ``V_s`` (rows placed on the
   ``X`` or ``Y`` columns of ``D``): the left singular vectors of
   ``Omega`` and ``Y`` and ``Y V_s``, ``n x (2 s + r)`` in memory.

The model is then built by the in-memory fit's own code
(:func:`~dmdctrl.dmd._fit._model_from_svds`).  The tasks are plain
``dask.delayed`` calls computed by :func:`dask.compute`, so they run on the
default threaded scheduler or, unchanged, on a ``dask.distributed`` client.
A Gram matrix squares the condition number: the accuracy of this route and
when it suffices are on the theory page ("Out-of-core identification").
dask is imported only here, and only when a fit receives lazy data.
"""

import dataclasses
import warnings

import numpy as np
import scipy.linalg
import scipy.linalg.blas
import scipy.linalg.lapack

from ._snapshots import _row_blocks
from ._svd import SVDResult, _hard_threshold_rank, truncated_svds

#: Partial Gram matrices summed per task (a binary tree: few m x m alive).
_FAN_IN = 2
#: Pixel blocks per compute of the left-vector pass (bounds its memory).
_BATCH = 16


def is_lazy(X):
    """Whether `X` is a dask array or an :class:`~dmdctrl.ImageStack`."""
    from ..io import ImageStack

    return isinstance(X, ImageStack) or _is_dask_array(X)


def _is_dask_array(X):
    return (type(X).__module__.split(".")[0] == "dask"
            and hasattr(X, "chunks") and hasattr(X, "numblocks"))


def lazy_snapshot_matrix(X, name):
    """``(n, m)`` dask snapshots chunked along pixels only, and the image shape.

    `X` is an :class:`~dmdctrl.ImageStack`, a dask ``(m, H, W)`` stack or a
    dask ``(n, m)`` matrix.  Blocks are merged along time (each task then
    holds one block of pixels over every frame), never along pixels; data
    chunked along time only are refused, since every block would then be
    the whole stack.
    """
    from ..io import ImageStack

    if isinstance(X, ImageStack):
        X = X.to_dask()
    dtype = np.dtype(X.dtype)
    if dtype.kind not in "biuf":
        raise ValueError(f"{name} must be a real numeric array, got dtype "
                         f"{dtype}")
    if X.ndim not in (2, 3):
        raise ValueError(f"{name} must be a 2-D (n, m) snapshot matrix or a "
                         f"3-D (m, H, W) image stack, got an array of shape "
                         f"{X.shape}")
    pixel_blocks = int(np.prod(X.numblocks[1:] if X.ndim == 3 else X.numblocks[:1]))
    time_blocks = X.numblocks[0] if X.ndim == 3 else X.numblocks[1]
    if pixel_blocks == 1 and time_blocks > 1:
        along = "rows/columns (axes 1, 2)" if X.ndim == 3 else "pixels (axis 0)"
        raise ValueError(
            f"{name} is chunked along time only (chunks {X.chunks}): the "
            f"out-of-core fit reads blocks of pixels over all frames, so each "
            f"block would be the whole stack; rechunk it along {along}, e.g. "
            f"{name}.rechunk({_suggested_chunks(X)})")
    if X.ndim == 2:
        return X.rechunk({1: -1}), None
    m, height, width = X.shape
    # Whole frames in time and whole image rows: a block is then a run of
    # consecutive pixels (row-major), so the reshape keeps the blocks.
    X = X.rechunk({0: -1, 2: -1})
    return X.reshape(m, height * width).T, (height, width)


def _suggested_chunks(X):
    if X.ndim == 2:
        return f"({max(1, X.shape[0] // 16)}, -1)"
    return f"(-1, {max(1, X.shape[1] // 16)}, -1)"


def concatenate_snapshots(matrices):
    """Several trajectories' snapshots side by side, chunked along pixels."""
    import dask.array as da

    return da.concatenate([da.asarray(D) for D in matrices],
                          axis=1).rechunk({1: -1})


# ---------------------------------------------------------------- pass 1
def _add_block_gram(gram, block):
    """``gram += block' block`` in place, upper triangle only (BLAS ``dsyrk``).

    `gram` is Fortran-ordered (dsyrk's C, updated without a copy); half the
    flops of a general product and no ``M x M`` temporary per block.
    """
    block = np.asarray(block, dtype=np.float64, order="C")
    # A C-ordered (b, M) block is the Fortran (M, b) matrix block'.
    scipy.linalg.blas.dsyrk(1.0, block.T, beta=1.0, c=gram, trans=0, lower=0,
                            overwrite_c=True)
    return gram


def _block_gram(block):
    """``block' block`` (upper triangle; the lower is mirrored at the end)."""
    size = block.shape[1]
    return _add_block_gram(np.zeros((size, size), order="F"), block)


def _mirror_upper(matrix, block=512):
    """Copy the upper triangle onto the lower, in place."""
    for start in range(0, matrix.shape[0], block):
        stop = min(start + block, matrix.shape[0])
        matrix[stop:, start:stop] = matrix[start:stop, stop:].T
        diagonal = matrix[start:stop, start:stop]
        diagonal[...] = np.triu(diagonal) + np.triu(diagonal, 1).T
    return matrix


def _sum(*terms):
    total = terms[0].copy()
    for term in terms[1:]:
        total += term
    return total


def _pixel_blocks(D):
    """The delayed ``(b_i, M)`` blocks of `D` (one block along time)."""
    return list(D.to_delayed().ravel())


def gram_matrix(D):
    """``D' D`` in float64, summed over the pixel blocks of `D`.

    A dask `D` as a tree of tasks; a NumPy `D` (``svd_method='gram'`` in
    memory) one block of rows at a time.
    """
    if not _is_dask_array(D):
        gram = np.zeros((D.shape[1], D.shape[1]), order="F")
        for rows in _row_blocks(D.shape[0]):
            _add_block_gram(gram, D[rows])
        return _mirror_upper(gram)
    import dask

    terms = [dask.delayed(_block_gram, pure=True)(block)
             for block in _pixel_blocks(D)]
    while len(terms) > 1:
        terms = [dask.delayed(_sum, pure=True)(*terms[i:i + _FAN_IN])
                 for i in range(0, len(terms), _FAN_IN)]
    (gram,) = dask.compute(terms[0])
    return _mirror_upper(gram)


@dataclasses.dataclass(frozen=True, eq=False)
class GramSnapshots:
    """A lazy :class:`~._snapshots.Snapshots` and its small Gram factor.

    `small` holds the snapshots ``C`` (``k x M``, ``k <= M`` the numerical
    rank) with ``C' C = D' D``, the pivoted Cholesky factor of the Gram
    matrix, and the same pairs and inputs: ``D = Q C`` for some ``Q`` with
    orthonormal columns, so ``Omega = diag(Q, I) [C_x; U]`` and ``Y = Q
    C_y`` have the singular values and right singular vectors of the small
    ``[C_x; U]`` and ``C_y``.  Offers what the fit reads from its data
    (shapes, squared norms, image shape, ``omega()`` and ``Y`` for their
    singular values) without touching the pixels again.
    """

    data: object
    small: object

    @classmethod
    def from_snapshots(cls, data, name="X"):
        gram = gram_matrix(data.D)
        if not np.all(np.isfinite(gram)):
            raise ValueError(f"{name} contains NaN or inf values")
        small = dataclasses.replace(data, D=_gram_factor(gram))
        return cls(data, small)

    n_states = property(lambda self: self.data.n_states)
    n_inputs = property(lambda self: self.data.n_inputs)
    n_pairs = property(lambda self: self.data.n_pairs)
    shapes = property(lambda self: self.data.shapes)
    image_shape = property(lambda self: self.data.image_shape)
    squared_norms = property(lambda self: self.small.squared_norms)
    Y = property(lambda self: self.small.Y)

    def omega(self):
        """``[C_x; U]``: the singular values of ``Omega``, ``(k + q, m)``."""
        return self.small.omega()

    def hard_threshold_rank(self):
        """``r='auto'``: the Gavish-Donoho rank of ``Y`` (its true shape)."""
        values = scipy.linalg.svd(self.small.Y, compute_uv=False,
                                  check_finite=False)
        return _hard_threshold_rank(values, self.shapes[1])


def _gram_factor(gram):
    """``C`` (``k x M``) with ``C' C = gram``: pivoted, rank-revealing Cholesky.

    LAPACK's ``dpstrf`` stops at the first pivot below ``eps
    max(diag(gram))``: the Gram matrix holds no information on directions
    whose singular values are under about ``sqrt(eps) sigma_1``; they are
    dropped (``k`` is then below ``M``; the fit's numerical-rank check
    refuses ranks beyond).  On the reference plate a stricter ``M eps``
    stop moved the Markov parameters by 4e-11 instead of 6e-13.
    """
    tolerance = np.finfo(float).eps * float(np.max(np.diag(gram)))
    factor, pivots, rank, info = scipy.linalg.lapack.dpstrf(
        gram, lower=0, tol=tolerance)
    if info < 0:
        raise ValueError(f"dpstrf: illegal argument {-info}")
    rank = max(int(rank), 1)
    upper = np.triu(factor[:rank])
    C = np.empty_like(upper)
    C[:, pivots - 1] = upper
    return C


# ---------------------------------------------------------------- pass 2
def _block_product(block, W):
    return np.asarray(block, dtype=np.float64) @ W


def _left_products(D, W, widths):
    """``D W`` split into C-contiguous column groups of `widths` (float64)."""
    outputs = [np.empty((D.shape[0], width)) for width in widths]
    edges = np.cumsum([0] + list(widths))
    if not _is_dask_array(D):
        for rows in _row_blocks(D.shape[0]):
            product = _block_product(D[rows], W)
            for out, a, b in zip(outputs, edges[:-1], edges[1:]):
                out[rows] = product[:, a:b]
        return outputs
    import dask

    W_task = dask.delayed(W, pure=True)
    blocks = _pixel_blocks(D)
    starts = np.cumsum((0,) + D.chunks[0])
    for first in range(0, len(blocks), _BATCH):
        batch = range(first, min(first + _BATCH, len(blocks)))
        products = dask.compute(*[dask.delayed(_block_product, pure=True)(
            blocks[i], W_task) for i in batch])
        for i, product in zip(batch, products):
            for out, a, b in zip(outputs, edges[:-1], edges[1:]):
                out[starts[i]:starts[i + 1]] = product[:, a:b]
    return outputs


# ----------------------------------------------------------- entry point
def blocked_svds(gram_data, requests, options):
    """:class:`~._svd.SVDResult` of a :class:`GramSnapshots` (two passes in all).

    `requests` and `options` as for :func:`~._svd.truncated_svds`, which
    finds the singular values and right vectors on the small factor (any
    of its engines); the left vectors come from one more pass over the
    pixels.  Warns when a retained singular value lies where the Gram
    route's estimated relative error ``eps (sigma_1 / sigma_k)^2`` exceeds
    ``options.tolerance``.
    """
    if options.method == "gram":
        options = dataclasses.replace(options, method="auto")
    data, small = gram_data.data, truncated_svds(gram_data.small, requests,
                                                  options)
    s, r = small.s, small.r
    for values, rank, name in ((small.omega.s, s, "s"), (small.y.s, r, "r")):
        _warn_if_unresolved(values, rank, name, options.tolerance)
    Vs, Vr = small.omega.Vt[:s].T, small.y.Vt[:r].T
    inv_s, inv_r = _reciprocal(small.omega.s[:s]), _reciprocal(small.y.s[:r])
    W = np.zeros((data.D.shape[1], 2 * s + r))
    W[data.x_columns, :s] = Vs * inv_s
    W[data.y_columns, s:s + r] = Vr * inv_r
    W[data.y_columns, s + r:] = Vs
    state_U, y_U, Y_V = _left_products(data.D, W, (s, r, s))
    omega_U = np.vstack([state_U, (data.inputs @ Vs) * inv_s])
    del state_U
    return SVDResult(
        dataclasses.replace(small.omega, U=omega_U,
                            method=f"gram-{small.omega.method}"), s,
        dataclasses.replace(small.y, U=y_U, method=f"gram-{small.y.method}"),
        r, Y_V)


def _reciprocal(values):
    # Values at round-off fail the numerical-rank check later; keep the
    # division finite until then.
    usable = values > 0
    return np.where(usable, 1.0 / np.where(usable, values, 1.0), 0.0)


def _warn_if_unresolved(values, rank, name, tolerance):
    if values[rank - 1] <= 0:
        return          # refused by the numerical-rank check
    error = np.finfo(float).eps * (values[0] / values[rank - 1]) ** 2
    if error > tolerance:
        warnings.warn(
            f"{name} = {rank}: the out-of-core (Gram) fit resolves the "
            f"{rank}-th singular value only to a relative error of about "
            f"{error:.1e} (sigma_1 / sigma_{rank} = "
            f"{values[0] / values[rank - 1]:.3g}), above svd_tolerance = "
            f"{tolerance:g}; choose a smaller {name} or fit in memory",
            UserWarning, stacklevel=4)
