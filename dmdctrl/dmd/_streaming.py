"""Streaming identification: fold new frames into a DMDc model.

:class:`StreamingState` is what a :class:`~dmdctrl.DMDcModel` carries to be
updatable: thin SVD factors of ``Omega = [X; U]`` (with ``Y V``) and of
``Y``, the last frame seen and the update settings.  An update adds the new
snapshot pairs as columns by Brand's incremental SVD (Brand 2002, 2006):
project onto the kept left vectors, QR of the residual, SVD of the small
core, rotate.  The right vectors ``V`` (one row per pair seen) are never
kept: ``Omega``'s update carries ``Y V`` along, which is all projected DMDc
needs (``A~ = U_r' (Y V S^-1) U_1' U_r``, ``B~ = U_r' (Y V S^-1) U_2'``).
:class:`StreamingDMDc` is the user-facing front; the equations and the
approximation are on the theory page ("Streaming identification").
"""

import dataclasses
import numbers
import warnings

import numpy as np
import scipy.linalg
import scipy.linalg.blas
import scipy.linalg.lapack

from .._validation import integer_argument
from ._fit import _projected_operators
from ._model import DMDcModel, UnstableModelWarning, _frozen, _item
from ._snapshots import (Snapshots, _input_matrix, _snapshot_matrix,
                         _with_constant_input)
from ._svd import (SVDOptions, _check_numerical_rank, _numerical_rank_tolerance,
                   truncated_svds)

#: How far (relative to its norm) a segment's first frame may be from the
#: last frame seen and still count as the same frame (float32 round trips).
_SAME_FRAME_TOLERANCE = 1e-6

_ARRAY_FIELDS = ("omega_basis", "omega_values", "y_times_v", "y_basis",
                 "y_values", "last_frame", "squared_norms")
_SCALAR_FIELDS = ("n_pairs", "r", "s", "buffer_rank", "forgetting", "affine")


@dataclasses.dataclass(frozen=True, eq=False)
class StreamingState:
    """The thin factors that let a :class:`DMDcModel` take new frames.

    Built by :class:`StreamingDMDc` (never needed by hand); a model carries
    it as :attr:`DMDcModel.streaming` and :meth:`DMDcModel.update` folds a
    new segment into it.  With ``N = n + q`` rows of ``Omega`` (``+ 1``
    when affine) and ``k_o``, ``k_y`` kept singular triplets (the model's
    ``s`` and ``r`` plus `buffer_rank`, fewer while the data have lower
    rank):

    Parameters
    ----------
    omega_basis : numpy.ndarray, shape (N, k_o)
        Leading left singular vectors of the (weighted) ``Omega``.
    omega_values : numpy.ndarray, shape (k_o,)
        Its singular values, descending.
    y_times_v : numpy.ndarray, shape (n, k_o)
        ``Y V`` for the right singular vectors ``V`` of ``Omega`` (``V``
        itself, one row per pair, is not kept).
    y_basis : numpy.ndarray, shape (n, k_y)
        Leading left singular vectors of ``Y``.
    y_values : numpy.ndarray, shape (k_y,)
        Its singular values, descending.
    last_frame : numpy.ndarray, shape (n,)
        The last frame seen: where the next segment must start.
    squared_norms : numpy.ndarray, shape (2,)
        ``(||Omega||_F^2, ||Y||_F^2)`` of all data seen (weighted), the
        denominators of :meth:`DMDcModel.cumulative_energy`.
    n_pairs : int
        Snapshot pairs seen.
    r, s : int
        Ranks of the models built from this state.
    buffer_rank : int
        Extra triplets kept beyond ``s`` and ``r``.
    forgetting : float
        Forgetting factor ``lambda`` in (0, 1].
    affine : bool
        Whether ``Omega`` has the row of ones of an affine model.

    Examples
    --------
    >>> import numpy as np
    >>> import dmdctrl as dc
    >>> rng = np.random.default_rng(0)
    >>> model = dc.StreamingDMDc(r=3, s=5).update(rng.standard_normal((3, 30)),
    ...                                          rng.standard_normal((2, 29)))
    >>> state = model.streaming
    >>> state.n_pairs, state.omega_basis.shape, state.y_basis.shape
    (29, (5, 5), (3, 3))
    """

    omega_basis: np.ndarray
    omega_values: np.ndarray
    y_times_v: np.ndarray
    y_basis: np.ndarray
    y_values: np.ndarray
    last_frame: np.ndarray
    squared_norms: np.ndarray
    n_pairs: int
    r: int
    s: int
    buffer_rank: int = 0
    forgetting: float = 1.0
    affine: bool = False

    def __post_init__(self):
        set_ = object.__setattr__
        for name in _ARRAY_FIELDS:
            set_(self, name, _frozen(getattr(self, name), name))
        for name, smallest in (("n_pairs", 0), ("r", 1), ("s", 1),
                               ("buffer_rank", 0)):
            set_(self, name, integer_argument(_item(getattr(self, name)),
                                              name, minimum=smallest))
        set_(self, "forgetting", _forgetting(_item(self.forgetting)))
        set_(self, "affine", _flag(_item(self.affine), "affine"))
        n, k_o = self.y_times_v.shape if self.y_times_v.ndim == 2 else (0, -1)
        expected = {"omega_basis": (self.omega_basis.shape[0], k_o),
                    "omega_values": (k_o,), "y_values": (self.y_basis.shape[-1],),
                    "y_basis": (n, self.y_basis.shape[-1]), "last_frame": (n,),
                    "squared_norms": (2,)}
        for name, shape in expected.items():
            if getattr(self, name).shape != shape or k_o < 0:
                raise ValueError(f"{name} must have shape {shape} (from "
                                 f"y_times_v {self.y_times_v.shape}), got "
                                 f"{getattr(self, name).shape}")

    @property
    def n_states(self):
        """Pixels ``n``."""
        return self.last_frame.shape[0]

    @property
    def n_inputs(self):
        """Physical inputs ``q`` (the affine bias row not counted)."""
        return self.omega_basis.shape[0] - self.n_states - int(self.affine)

    def _file_fields(self):
        """``{'streaming_<field>': array}`` for :meth:`DMDcModel.save`."""
        fields = {f"streaming_{name}": np.asarray(getattr(self, name), dtype=float)
                  for name in _ARRAY_FIELDS}
        fields.update({f"streaming_{name}": np.asarray(getattr(self, name))
                       for name in _SCALAR_FIELDS})
        return fields


def _forgetting(value):
    if (isinstance(value, bool) or not isinstance(value, numbers.Real)
            or not 0.0 < value <= 1.0):
        raise ValueError(f"forgetting must be a number in (0, 1], got {value!r}")
    return float(value)


def _flag(value, name):
    if not isinstance(value, (bool, np.bool_)):
        raise TypeError(f"{name} must be True or False, got {value!r}")
    return bool(value)


def _state_from_file(data, name):
    """The :class:`StreamingState` stored in model file `data`, or None."""
    keys = [f"streaming_{field}" for field in _ARRAY_FIELDS + _SCALAR_FIELDS]
    present = [key for key in keys if key in data]
    if not present:
        return None
    if len(present) != len(keys):
        missing = sorted(set(keys) - set(present))
        raise ValueError(f"incomplete streaming state (lacks "
                         f"{', '.join(missing)})")
    return StreamingState(**{key[len("streaming_"):]: data[key] for key in keys})


# --------------------------------------------------------- Brand's update
#: Up to this many rows the residual's QR is NumPy's (LAPACK geqrf/orgqr).
_QR_SMALL_ROWS = 4096
#: Panel width of the blocked (compact-WY) Householder QR of tall residuals.
_QR_PANEL = 32


def _thin_qr(W):
    """``Q, R`` of the tall ``W`` (``N x k``, ``N >= k``) by Householder QR.

    Tall ``W``: LAPACK's ``geqrt`` (Householder reflectors in blocks of
    ``_QR_PANEL`` columns, compact WY form, each block applied as level-3
    products), and ``Q`` from ``gemqrt`` applied to ``[I; 0]``.  As stable
    as the classic ``geqrf``/``orgqr`` pair (the same reflectors), which on
    the skinny residuals of an update at 65,536 pixels is level-2 bound
    and about 1.6 times slower (a one-level TSQR of 2,048-row blocks,
    used before, about 1.5 times).  ``Q`` is Fortran-ordered.
    """
    rows, k = W.shape
    if rows <= _QR_SMALL_ROWS or k == 0:
        return np.linalg.qr(W)
    reflectors, factor, info = scipy.linalg.lapack.dgeqrt(
        min(_QR_PANEL, k), np.asfortranarray(W))
    if info:
        raise ValueError(f"dgeqrt: illegal argument {-info}")
    R = np.triu(reflectors[:k])
    Q = np.zeros((rows, k), order="F")
    Q[np.arange(k), np.arange(k)] = 1.0
    Q, info = scipy.linalg.lapack.dgemqrt(reflectors, factor, Q, overwrite_c=1)
    if info:
        raise ValueError(f"dgemqrt: illegal argument {-info}")
    return Q, R


def _add_columns(basis, values, columns, keep, products=()):
    """Brand's update of a thin SVD ``M ~ basis diag(values) V'`` by `columns`.

    Returns the new ``(basis, values)`` truncated to at most `keep` triplets
    (and to the numerical rank), and each ``(Z V, Z_new)`` of `products`
    rotated to ``[Z, Z_new] V_new``.  Cost ``O(rows (t + k)^2)`` for ``t``
    kept triplets and ``k`` columns; ``V`` is never formed.
    """
    t = values.shape[0]
    P = basis.T @ columns
    # Fortran-ordered, as the QR takes it (no copy there) and as the
    # frames' columns are (a view of the (m, H, W) stack)
    residual = np.matmul(P.T, basis.T).T
    np.subtract(columns, residual, out=residual)
    # A second Gram-Schmidt pass: the residual of nearly dependent columns
    # is mostly round-off, which one pass leaves far from orthogonal.
    again = basis.T @ residual
    residual -= np.matmul(again.T, basis.T).T
    P += again
    Q, R = _thin_qr(residual)
    del residual
    core = np.zeros((t + R.shape[0], t + columns.shape[1]))
    core[:t, :t] = np.diag(values)
    core[:t, t:] = P
    core[t:, t:] = R
    left, new_values, right_t = np.linalg.svd(core, full_matrices=False)
    tol = _numerical_rank_tolerance(new_values, core.shape) if new_values.size else 0
    kept = min(keep, int(np.count_nonzero(new_values > tol)))
    left, right = left[:, :kept], right_t[:kept].T
    return (_rotated(basis, Q, left, t), new_values[:kept],
            [_rotated(product, new, right, t) for product, new in products])


def _rotated(old, new, rotation, t):
    """``[old, new] @ rotation`` without forming ``[old, new]``.

    The second product accumulates into the first in place (BLAS ``gemm``
    with ``beta = 1`` on the transposes, which are Fortran-ordered views):
    at 65,536 pixels each avoided ``n x s`` temporary saves tens of ms.
    """
    out = old @ rotation[:t]
    if new.shape[1]:
        new = np.asarray(new)
        # a Fortran-ordered `new` (the QR's Q) enters transposed, uncopied
        fortran = new.flags.f_contiguous and not new.flags.c_contiguous
        total = scipy.linalg.blas.dgemm(1.0, rotation[t:].T,
                                        new if fortran else new.T,
                                        trans_b=int(fortran), beta=1.0,
                                        c=out.T, overwrite_c=True)
        out = total.T          # out itself, unless the wrapper had to copy
    return out


def _segment(state_n, images, inputs, n_inputs, image_shape):
    """``(D, U)``: the segment's ``(n, m)`` frames and ``(q, m - 1)`` inputs."""
    D, shape = _snapshot_matrix(images, "images")
    if D.shape[1] < 2:
        raise ValueError(f"images must hold at least 2 frames (the last frame "
                         f"seen and a new one), got {D.shape[1]}")
    if state_n is not None and D.shape[0] != state_n:
        raise ValueError(f"images have {D.shape[0]} pixels per frame; the "
                         f"model has {state_n}")
    if image_shape is not None and shape is not None and shape != image_shape:
        raise ValueError(f"images have frames of shape {shape}; the model's "
                         f"are {image_shape}")
    U = _input_matrix(inputs, D.shape[1] - 1, "inputs")
    if n_inputs is not None and U.shape[0] != n_inputs:
        raise ValueError(f"inputs has {U.shape[0]} rows (inputs); the model "
                         f"has {n_inputs}")
    return D, U, shape


def _check_continues(state, first):
    """Refuse a segment that does not start at the last frame seen."""
    last = state.last_frame
    gap = np.linalg.norm(first - last)
    scale = max(np.linalg.norm(last), np.finfo(float).tiny)
    if gap > _SAME_FRAME_TOLERANCE * scale:
        raise ValueError(
            f"images must start at the last frame already seen (its frame 0 "
            f"differs from it by {gap / scale:.3g} relative); to add a separate "
            "trajectory pass new_trajectory=True")


def _folded(state, D, U):
    """`state` with the pairs of segment ``(D, U)`` added (a new state)."""
    k = U.shape[1]
    weights = state.forgetting ** np.arange(k - 1, -1, -1.0)
    aged = state.forgetting ** k             # every old column ages k pairs
    X, Y = D[:, :-1], D[:, 1:]
    # [X; U (; 1)] in the frames' (Fortran) order: one copy of X, made
    # where the residual's layout wants it
    omega_new = np.empty((X.shape[0] + U.shape[0] + int(state.affine), k),
                         order="F")
    omega_new[:X.shape[0]] = X
    omega_new[X.shape[0]:X.shape[0] + U.shape[0]] = U
    if state.affine:
        omega_new[-1] = 1.0
    if state.forgetting < 1.0:
        omega_new *= weights
        Y = Y * weights
    omega_basis, omega_values, (y_times_v,) = _add_columns(
        state.omega_basis, aged * state.omega_values, omega_new,
        state.s + state.buffer_rank, [(aged * state.y_times_v, Y)])
    y_basis, y_values, _ = _add_columns(
        state.y_basis, aged * state.y_values, Y, state.r + state.buffer_rank)
    squared = aged ** 2 * state.squared_norms + [
        np.einsum("ij,ij->", omega_new, omega_new), np.einsum("ij,ij->", Y, Y)]
    return _trusted_state(
        state, omega_basis=omega_basis, omega_values=omega_values,
        y_times_v=y_times_v, y_basis=y_basis, y_values=y_values,
        last_frame=D[:, -1].copy(), squared_norms=squared,
        n_pairs=state.n_pairs + k)


def _trusted_state(state, **changes):
    """``dataclasses.replace(state, **changes)`` for arrays computed here.

    They are new, finite and of the right shapes, so they are made read-only
    in place rather than checked and copied (at 65,536 pixels the copies of
    the ``n x s`` factors would cost about a tenth of an update).
    """
    new = object.__new__(StreamingState)
    for field in dataclasses.fields(StreamingState):
        value = changes.get(field.name, getattr(state, field.name))
        if isinstance(value, np.ndarray):
            value = np.asarray(value, dtype=float)
            value.flags.writeable = False
        object.__setattr__(new, field.name, value)
    return new


def _empty_state(n, q, r, s, buffer_rank, forgetting, affine):
    rows = n + q + int(affine)
    for name, value, limit in (("s", s, rows), ("r", r, n)):
        if value > limit:
            raise ValueError(f"{name} = {value} is outside what the data allow: "
                             f"expected 1 <= {name} <= {limit}")
    return StreamingState(
        omega_basis=np.empty((rows, 0)), omega_values=np.empty(0),
        y_times_v=np.empty((n, 0)), y_basis=np.empty((n, 0)),
        y_values=np.empty(0), last_frame=np.zeros(n), squared_norms=np.zeros(2),
        n_pairs=0, r=r, s=s, buffer_rank=buffer_rank, forgetting=forgetting,
        affine=affine)


def _batch_state(D, U, shape, settings, svd_method):
    """The state of a first segment from ``fit_dmdc``'s truncated SVDs.

    Without forgetting the first segment is a batch fit: its ``s + b`` and
    ``r + b`` leading triplets (randomized or exact, as `svd_method` and
    fit_dmdc decide) seed the factors.  With forgetting its columns carry
    different weights, which the snapshot layout cannot express: then it
    is folded into empty factors (one Brand update, a QR and an SVD of the
    whole segment).
    """
    r, s, buffer_rank, forgetting, affine = settings
    state = _empty_state(D.shape[0], U.shape[0], r, s, buffer_rank, forgetting,
                         affine)
    if forgetting < 1.0:
        return _folded(state, D, U)
    data = Snapshots(D, slice(0, D.shape[1] - 1), slice(1, D.shape[1]), U, shape)
    if affine:
        data = _with_constant_input(data)
    requests = tuple(("rank", min(rank + buffer_rank, min(data_shape)))
                     for rank, data_shape in zip((s, r), data.shapes))
    svds = truncated_svds(data, requests, SVDOptions(method=svd_method))
    return _trusted_state(
        state, omega_basis=svds.omega.U, omega_values=svds.omega.s[:svds.s],
        y_times_v=svds.Y_V, y_basis=svds.y.U, y_values=svds.y.s[:svds.r],
        last_frame=D[:, -1].copy(), squared_norms=np.array(data.squared_norms),
        n_pairs=data.n_pairs)


def _model_of_state(state, dt, image_shape, labels, warn_unstable):
    """The :class:`DMDcModel` of `state` (ranks checked against the data)."""
    shapes = ((state.omega_basis.shape[0], state.n_pairs),
              (state.n_states, state.n_pairs))
    for name, rank, values, label, shape in (
            ("s", state.s, state.omega_values, "Omega", shapes[0]),
            ("r", state.r, state.y_values, "Y", shapes[1])):
        if values.size < rank:
            raise ValueError(f"{name} = {rank} exceeds the rank of {label} seen "
                             f"so far ({values.size}, from {state.n_pairs} "
                             f"pairs): start with a longer segment")
        _check_numerical_rank(values, rank, name, label, shape,
                              hint="; start with a longer segment")
    basis = state.y_basis[:, :state.r]
    A, B, exact = _projected_operators(
        state.n_states, state.omega_basis[:, :state.s],
        state.omega_values[:state.s], state.y_times_v[:, :state.s], basis)
    offset = None
    if state.affine:
        B, offset = B[:, :-1], B[:, -1]
    model = DMDcModel(
        A=A, B=B, offset=offset, basis=basis, dt=dt, s=state.s,
        image_shape=image_shape, exact_mode_basis=exact,
        singular_values_omega=state.omega_values,
        singular_values_y=state.y_values,
        total_energy_omega=(state.squared_norms[0], np.nan),
        total_energy_y=(state.squared_norms[1], np.nan),
        svd_methods=("incremental", "incremental"), streaming=state, **labels)
    if warn_unstable and model.spectral_radius > 1.0:
        warnings.warn(f"updated model is unstable: spectral radius "
                      f"{model.spectral_radius:.6g} > 1", UnstableModelWarning,
                      stacklevel=3)
    return model


def updated_model(model, images, inputs, new_trajectory=False,
                  warn_unstable=True):
    """:meth:`DMDcModel.update` (documented there)."""
    state = model.streaming
    if state is None:
        raise ValueError(
            "this model carries no streaming factors, so it cannot be updated: "
            "identify it with dmdctrl.StreamingDMDc(r=..., s=...).update("
            "images, inputs) (a model it returns, or one loaded from its file, "
            "is updatable)")
    D, U, _ = _segment(state.n_states, images, inputs, state.n_inputs,
                       model.image_shape)
    if not _flag(new_trajectory, "new_trajectory"):
        _check_continues(state, D[:, 0])
    labels = dict(inputs=model.inputs, outputs=model.outputs, name=model.name)
    return _model_of_state(_folded(state, D, U), model.dt, model.image_shape,
                           labels, warn_unstable)


class StreamingDMDc:
    """Identify a DMDc model from a recording that arrives in segments.

    Each :meth:`update` takes a trajectory segment exactly as
    :func:`fit_dmdc` does (``m`` frames, ``m - 1`` inputs) and returns the
    model of everything seen so far.  A segment continues the recording: it
    starts at the last frame already seen (checked), so updating with frames
    ``0..k`` and then ``k..m`` gives the model of frames ``0..m``; with
    ``new_trajectory=True`` it is a separate trajectory instead (as in
    fit_dmdc's list of trajectories).  The new pairs are folded into thin
    SVD factors by Brand's incremental SVD, ``O(n (s + k)^2)`` for ``k``
    new frames (``s`` kept triplets), whatever the length of the recording;
    no ``n x n`` matrix and no per-pair history is kept.

    Parameters
    ----------
    r : int
        Model order (rank of the ``Y`` truncation), ``1 <= r <= n``.
    s : int
        Truncation rank of ``Omega = [X; U]``, ``1 <= s <= n + q`` (``+ 1``
        when affine).
    dt : float, optional
        Sampling time of the models (default 1.0).
    affine : bool, optional
        Identify a constant term as :func:`fit_dmdc` does (default False).
    forgetting : float, optional
        Forgetting factor ``lambda`` in (0, 1] (default 1: none).  The
        snapshot pair of age ``a`` (``a = 0`` the newest) enters both SVDs
        as its columns times ``lambda^a``, i.e. its squared residual weighs
        ``lambda^(2 a)``: the model follows a slowly varying plant over
        about ``1 / (1 - lambda)`` pairs.
    buffer_rank : int, optional
        Singular triplets kept beyond ``s`` and ``r`` (default 0); see
        Notes.
    svd_method : {'auto', 'exact', 'randomized'}, optional
        How the first segment's truncated SVDs are found, as in
        :func:`fit_dmdc` (default 'auto'); the later updates are
        incremental.
    warn_unstable : bool, optional
        Emit :class:`UnstableModelWarning` when a model's spectral radius
        exceeds 1 (default True).
    inputs, outputs, name : optional
        Signal and system names, as in :func:`fit_dmdc`.

    Attributes
    ----------
    model : DMDcModel or None
        The model of all data seen (None before the first update).  It
        carries its :class:`StreamingState`, so :meth:`DMDcModel.update`
        continues from it too (and from a saved and reloaded copy).

    Notes
    -----
    Without truncation (``s`` and ``r`` the full ranks of ``Omega`` and
    ``Y``) the models equal the batch :func:`fit_dmdc` on the same frames
    up to round-off.  With truncation each update keeps ``s + buffer_rank``
    triplets of ``Omega`` and ``r + buffer_rank`` of ``Y`` and discards the
    rest: the discarded tail is lost at every update, so the factors are
    those of a slightly perturbed data matrix (the perturbation per update
    is at most the first discarded singular value).  This is an
    approximation of the batch fit, exact when the data have rank at most
    the kept one; a larger `buffer_rank` makes it closer at the cost of
    ``O(n (s + buffer_rank + k)^2)`` per update (theory page, "Streaming
    identification").  The first segment is a batch fit (the truncated SVDs
    of :func:`fit_dmdc`, at ranks ``s + buffer_rank`` and ``r +
    buffer_rank``; with forgetting, one incremental update of empty
    factors) and must hold at least ``s`` pairs of rank ``s``.

    Examples
    --------
    >>> import numpy as np
    >>> import dmdctrl as dc
    >>> plant = dc.HeatPlant2D(grid_shape=12, heater_positions=[[4, 4], [7, 7]],
    ...                        window=((2, 10), (2, 10)))
    >>> u = dc.random_steps(2, 300, hold=12, seed=1)
    >>> images = plant.observe(plant.simulate(u))        # 301 frames of 8 x 8
    >>> batch = dc.fit_dmdc(images, u, r=6, s=8, svd_method="exact")
    >>> def gap(model):                  # relative, in the Markov parameters
    ...     M = batch.markov_parameters(5)
    ...     return float(np.abs(model.markov_parameters(5) - M).max()
    ...                  / np.abs(M).max())
    >>> stream = dc.StreamingDMDc(r=6, s=8)
    >>> model = stream.update(images[:201], u[:, :200])
    >>> model = stream.update(images[200:], u[:, 200:])  # starts at frame 200
    >>> stream.n_pairs, bool(1e-8 < gap(model) < 1e-3)   # the lost tail
    (300, True)
    >>> stream = dc.StreamingDMDc(r=6, s=8, buffer_rank=10)
    >>> model = stream.update(images[:201], u[:, :200])
    >>> bool(gap(stream.update(images[200:], u[:, 200:])) < 1e-10)
    True
    """

    def __init__(self, r, s, *, dt=1.0, affine=False, forgetting=1.0,
                 buffer_rank=0, svd_method="auto", warn_unstable=True,
                 inputs=None, outputs=None, name=None):
        self.r = integer_argument(r, "r", why=" (the model order)")
        self.s = integer_argument(s, "s", why=" (the rank of Omega)")
        self.buffer_rank = integer_argument(buffer_rank, "buffer_rank", minimum=0)
        self.forgetting = _forgetting(forgetting)
        self.affine = _flag(affine, "affine")
        self.warn_unstable = _flag(warn_unstable, "warn_unstable")
        self.svd_method = SVDOptions(method=svd_method).method
        self.dt = dt
        self._labels = dict(inputs=inputs, outputs=outputs, name=name)
        self.model = None

    @classmethod
    def from_model(cls, model, *, warn_unstable=True):
        """Continue streaming from an updatable model (e.g. a loaded one).

        Parameters
        ----------
        model : DMDcModel
            A model with :attr:`DMDcModel.streaming` (made by this class).
        warn_unstable : bool, optional
            As in the constructor.

        Returns
        -------
        StreamingDMDc
            Its :attr:`model` is `model`; ranks and settings are its state's.

        Examples
        --------
        >>> import numpy as np
        >>> import dmdctrl as dc
        >>> X = np.random.default_rng(0).standard_normal((3, 41))
        >>> model = dc.StreamingDMDc(r=3, s=4).update(X[:, :21], np.ones(20))
        >>> stream = dc.StreamingDMDc.from_model(model)    # e.g. after load
        >>> stream.update(X[:, 20:], np.zeros(20)).streaming.n_pairs
        40
        """
        if not isinstance(model, DMDcModel):
            raise TypeError(f"model must be a DMDcModel, got "
                            f"{type(model).__name__}")
        state = model.streaming
        if state is None:
            updated_model(model, None, None)        # raises the explanation
        stream = cls(state.r, state.s, dt=model.dt, affine=state.affine,
                     forgetting=state.forgetting, buffer_rank=state.buffer_rank,
                     warn_unstable=warn_unstable, inputs=model.inputs,
                     outputs=model.outputs, name=model.name)
        stream.model = model
        return stream

    @property
    def n_pairs(self):
        """Snapshot pairs seen so far (0 before the first update)."""
        return 0 if self.model is None else self.model.streaming.n_pairs

    def update(self, images, inputs, *, new_trajectory=False):
        """Fold a trajectory segment in and return the model of all data seen.

        Parameters
        ----------
        images : array_like
            ``(m, H, W)`` image stack or ``(n, m)`` snapshots, ``m >= 2``;
            frame 0 is the last frame seen (unless `new_trajectory`).
        inputs : array_like, shape (q, m - 1) or (m - 1,)
            Inputs between the frames.
        new_trajectory : bool, optional
            The segment is a separate trajectory: no pair joins it to the
            data seen so far (default False).  Ignored by the first update.

        Returns
        -------
        DMDcModel
            Also stored as :attr:`model`.

        Raises
        ------
        ValueError
            A segment that does not start at the last frame seen, a pixel
            count, image shape or input count unlike the model's, ``m < 2``,
            bad data (as :func:`fit_dmdc`), or ranks beyond those of the
            data seen so far.

        Examples
        --------
        See :class:`StreamingDMDc`.
        """
        if self.model is not None:
            self.model = self.model.update(images, inputs,
                                           new_trajectory=new_trajectory,
                                           warn_unstable=self.warn_unstable)
            return self.model
        D, U, shape = _segment(None, images, inputs, None, None)
        settings = (self.r, self.s, self.buffer_rank, self.forgetting,
                    self.affine)
        self.model = _model_of_state(
            _batch_state(D, U, shape, settings, self.svd_method), self.dt,
            shape, self._labels, self.warn_unstable)
        return self.model
