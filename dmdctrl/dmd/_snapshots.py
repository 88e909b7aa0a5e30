"""Every data layout :func:`~dmdctrl.fit_dmdc` accepts, turned into snapshot pairs.

A snapshot matrix ``(n, m)``, an image stack ``(m, H, W)`` or a list of
trajectories ``[(X_1, U_1), ...]`` all become one :class:`Snapshots`: the
snapshots side by side and the columns that form the pairs ``(X, Y)``, so that
no pair straddles two trajectories.
"""

import dataclasses
import functools
import warnings

import numpy as np

from .._validation import check_real
from . import _blocked
from ._svd import squared_norm


def _real_finite_array(value, name, keep_float32=False):
    """`value` as a finite real float64 array (float32 kept with `keep_float32`).

    Kept float32 data are checked one block of rows at a time, so neither
    a float64 copy nor a full array of flags is made.
    """
    array = np.asarray(value)
    check_real(array, name)
    if array.dtype == object or not (np.issubdtype(array.dtype, np.number)
                                     or array.dtype == bool):
        raise ValueError(f"{name} must be a real numeric array, got dtype "
                         f"{array.dtype}")
    if keep_float32 and array.dtype == np.float32 and array.ndim > 0:
        per_block = max(1, 2 ** 24 // max(1, array[0].size))
        finite = all(np.isfinite(array[rows]).all()
                     for rows in _row_blocks(array.shape[0], per_block))
    else:
        array = array.astype(float, copy=False)
        finite = np.all(np.isfinite(array))
    if not finite:
        raise ValueError(f"{name} contains NaN or inf values")
    return array


#: Rows (frames, or pixels) per block when data are read piecewise.
_BLOCK_ROWS = 2048


def _row_blocks(rows, size=_BLOCK_ROWS):
    return [slice(i, min(i + size, rows)) for i in range(0, rows, size)]


def _as_image_shape(value):
    if value is None:
        return None
    value = tuple(int(v) for v in np.ravel(value))
    return value or None


def _snapshot_matrix(X, name, keep_float32=False):
    """``(n, m)`` snapshots or an ``(m, H, W)`` stack -> ((n, m), image_shape).

    Lazy data (a dask array or an image stack read from a file) stay lazy:
    a dask ``(n, m)`` matrix chunked along pixels (``_blocked``).
    """
    if _blocked.is_lazy(X):
        return _blocked.lazy_snapshot_matrix(X, name)
    X = _real_finite_array(X, name, keep_float32)
    if X.ndim == 2:
        return X, None
    if X.ndim == 3:
        m, height, width = X.shape
        # (m, H, W) C-order -> (m, n) rows; the transpose is a free view.
        return X.reshape(m, height * width).T, (height, width)
    raise ValueError(f"{name} must be a 2-D (n, m) snapshot matrix or a 3-D "
                     f"(m, H, W) image stack, got an array of shape {X.shape}")


def _input_matrix(U, pairs, name, time_major_pairs=None):
    """``(q, pairs)`` inputs; a 1-D `U` is one input (as PyDMD's ``u``).

    `time_major_pairs` (``X.shape[0] - 1`` for a 2-D ``X``) is the pair count
    of the transposed reading, named in the error when only it would fit.
    """
    U = _real_finite_array(U, name)
    if U.ndim == 1 and U.size == pairs:
        return U.reshape(1, pairs)
    hint = ""
    if U.ndim in (1, 2) and (U.shape[0] == time_major_pairs
                             or (U.ndim == 1 and U.size == time_major_pairs)):
        hint = ("; X and U look time-major ((m, n) and (m - 1, q), as in "
                "pykoopman): pass X.T and U.T")
    elif U.ndim == 2 and U.shape[0] == pairs:
        hint = "; U looks time-major (m - 1, q): pass U.T"
    if U.ndim == 1:
        raise ValueError(f"{name} as a 1-D array is a single input and needs "
                         f"{pairs} entries (snapshots - 1), got {U.size}{hint}")
    if U.ndim != 2:
        raise ValueError(f"{name} must be a 2-D (q, m - 1) input array (or 1-D "
                         f"for a single input), got shape {U.shape}")
    if U.shape[1] != pairs:
        raise ValueError(f"{name} must have one column per snapshot pair: "
                         f"expected {pairs} columns (snapshots - 1), got "
                         f"{U.shape[1]}{hint}")
    return U


def _warn_if_time_major(D, U, label):
    """Both readings fit but the standard one has more inputs than pairs."""
    n, m = D.shape
    q, pairs = U.shape
    if q == n - 1 and q > pairs:
        warnings.warn(
            f"{label}: read as {n} states x {m} snapshots with {q} inputs over "
            f"{pairs} pairs (more inputs than pairs, nothing identifiable); the "
            f"shapes also fit time-major data ({n} snapshots of {m} states, as "
            "in pykoopman): if so, pass X.T and U.T", UserWarning, stacklevel=4)


@dataclasses.dataclass(frozen=True, eq=False)
class Snapshots:
    """Snapshots of one or several trajectories and where the pairs are.

    ``D`` holds all snapshots side by side; ``X = D[:, x_columns]`` and
    ``Y = D[:, y_columns]`` are the pairs.  For one trajectory the columns
    are slices, so ``X`` and ``Y`` are views of the caller's array.
    """

    D: np.ndarray
    x_columns: object
    y_columns: object
    inputs: np.ndarray
    image_shape: tuple = None

    @property
    def n_states(self):
        return self.D.shape[0]

    @property
    def n_inputs(self):
        return self.inputs.shape[0]

    @property
    def n_pairs(self):
        return self.inputs.shape[1]

    @property
    def shapes(self):
        """``(Omega.shape, Y.shape)`` without forming either."""
        return ((self.n_states + self.n_inputs, self.n_pairs),
                (self.n_states, self.n_pairs))

    @functools.cached_property
    def X(self):
        return self.D[:, self.x_columns]

    @functools.cached_property
    def Y(self):
        return self.D[:, self.y_columns]

    def omega(self):
        """``Omega = [X; U]`` (a new array; not kept, it is as large as ``D``)."""
        return np.vstack([self.X, self.inputs])

    @functools.cached_property
    def squared_norms(self):
        """``(||Omega||_F^2, ||Y||_F^2)``: the squared-energy denominators."""
        X, Y, inputs = self.X, self.Y, self.inputs
        if self.D.dtype != np.float32:
            return (squared_norm(X) + squared_norm(inputs), squared_norm(Y))
        # float32 (kept large): one pass over the pixels, X and Y are D
        # without the trajectories' last / first columns
        every = np.arange(self.D.shape[1])
        ends = [np.setdiff1d(every, every[columns])
                for columns in (self.x_columns, self.y_columns)]
        x_norm, y_norm = (self.squared_norm - squared_norm(self.D[:, columns])
                          for columns in ends)
        return x_norm + squared_norm(inputs), y_norm

    @functools.cached_property
    def squared_norm(self):
        """``||D||_F^2``."""
        return squared_norm(self.D)


def _trajectories(X, U):
    if U is not None:
        return [(X, U)]
    if not isinstance(X, (list, tuple)) or len(X) == 0:
        raise ValueError("U is required unless X is a non-empty list of "
                         "(X_i, U_i) trajectories")
    return list(X)


def _trajectory_snapshots(X, U, keep_float32=False):
    """:class:`Snapshots` of ``(X, U)`` or of a list of trajectories ``X``.

    With `keep_float32`, float32 snapshots stay float32 (for the Gram
    engine, which casts them block by block).
    """
    trajectories = _trajectories(X, U)
    snapshots, inputs, lengths = [], [], []
    image_shape = n_states = n_inputs = None
    for index, item in enumerate(trajectories):
        label = "X" if U is not None else f"X[{index}]"
        try:
            X_i, U_i = item
        except (TypeError, ValueError):
            raise ValueError(f"{label} must be an (X_i, U_i) pair") from None
        D_i, shape = _snapshot_matrix(X_i, label, keep_float32)
        if D_i.shape[1] < 2:
            raise ValueError(f"{label} must hold at least 2 snapshots, got "
                             f"{D_i.shape[1]}")
        u_label = "U" if U is not None else f"X[{index}][1] (inputs)"
        flat = shape is None
        U_i = _input_matrix(U_i, D_i.shape[1] - 1, u_label,
                            D_i.shape[0] - 1 if flat else None)
        if flat:
            _warn_if_time_major(D_i, U_i, label)
        if index == 0:
            image_shape, n_states, n_inputs = shape, D_i.shape[0], U_i.shape[0]
        elif D_i.shape[0] != n_states or shape != image_shape:
            raise ValueError(f"{label} has {D_i.shape[0]} states (image "
                             f"shape {shape}); the first trajectory has "
                             f"{n_states} (image shape {image_shape})")
        elif U_i.shape[0] != n_inputs:
            raise ValueError(f"{u_label} has {U_i.shape[0]} inputs; the first "
                             f"trajectory has {n_inputs}")
        snapshots.append(D_i)
        inputs.append(U_i)
        lengths.append(D_i.shape[1])
    if len(snapshots) == 1:
        return Snapshots(snapshots[0], slice(0, lengths[0] - 1),
                         slice(1, lengths[0]), inputs[0], image_shape)
    starts = np.cumsum([0] + lengths[:-1])
    x_columns = np.concatenate([np.arange(a, a + l - 1)
                                for a, l in zip(starts, lengths)])
    lazy = any(_blocked.is_lazy(D_i) for D_i in snapshots)
    D = (_blocked.concatenate_snapshots if lazy else np.hstack)(snapshots)
    return Snapshots(D, x_columns, x_columns + 1, np.hstack(inputs),
                     image_shape)


def _with_constant_input(data):
    """`data` with one more input row pinned to 1 (the affine DMDc bias)."""
    ones = np.ones((1, data.n_pairs))
    return dataclasses.replace(data, inputs=np.vstack([data.inputs, ones]))


def _trajectory_data(X, U):
    """``(X, Y, U, image_shape)`` stacked over one or several trajectories.

    The snapshot pairs as explicit matrices (copies for several
    trajectories); used where the pairs themselves are needed.
    """
    data = _trajectory_snapshots(X, U)
    return data.X, data.Y, data.inputs, data.image_shape
