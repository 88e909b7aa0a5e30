"""DMD with control: identify a reduced ``control.StateSpace`` from snapshots.

Projected DMDc (Proctor, Brunton and Kutz 2016; the paper's Section 2).  From
snapshot pairs ``Y = A X + B U`` the stacked data ``Omega = [X; U]`` is
truncated to its leading ``s`` singular triplets ``U_s S_s V_s'``
(``U_s = [U_1s; U_2s]`` split at the state rows) and ``Y`` to its leading
``r`` left singular vectors ``U_r``; the reduced model is::

    A~ = U_r' Y V_s S_s^-1 U_1s' U_r        (r x r)
    B~ = U_r' Y V_s S_s^-1 U_2s'            (r x q)

with the full field approximated by ``x ~ U_r z``.  No ``n x n`` matrix is ever
formed: everything is a product of thin factors.

The two truncated SVDs dominate the cost.  Only their leading singular
triplets are needed, so by default (``svd_method='auto'``) large problems use a
seeded block Krylov iteration with an a-posteriori accuracy check and fall
back to LAPACK's full thin SVD when the check fails (see :func:`fit_dmdc`).
"""

import dataclasses
import functools
import numbers
import warnings

import numpy as np
import scipy.linalg

from ._validation import integer_argument

__all__ = ["fit_dmdc", "DMDcModel", "UnstableModelWarning", "DEFAULT_ENERGY"]

#: Cumulative-energy threshold used when a rank is None.
DEFAULT_ENERGY = 0.9999

_SVD_METHODS = ("auto", "exact", "randomized")
_ENERGY_CONVENTIONS = ("squared", "plain")
_FORMAT_VERSION = 1


class UnstableModelWarning(RuntimeWarning):
    """The identified reduced model has spectral radius above one.

    Emitted (not raised) by :func:`fit_dmdc`: the model is still returned,
    but the paper's prediction-error analysis assumes a stable plant.

    Examples
    --------
    >>> import warnings
    >>> import numpy as np
    >>> import dmdctrl as dc
    >>> growing = np.array([[1.0, 1.1, 1.21, 1.331]])      # x+ = 1.1 x
    >>> with warnings.catch_warnings(record=True) as caught:
    ...     warnings.simplefilter("always")
    ...     model = dc.fit_dmdc(growing, np.zeros((1, 3)), r=1, s=1)
    >>> caught[0].category.__name__, round(model.spectral_radius, 6)
    ('UnstableModelWarning', 1.1)
    """


# --------------------------------------------------------------------- inputs
def _real_finite_array(value, name):
    array = np.asarray(value)
    if np.iscomplexobj(array):
        raise ValueError(f"{name} must be real, got complex data "
                         f"(dtype {array.dtype})")
    if array.dtype == object or not (np.issubdtype(array.dtype, np.number)
                                     or array.dtype == bool):
        raise ValueError(f"{name} must be a real numeric array, got dtype "
                         f"{array.dtype}")
    array = array.astype(float, copy=False)
    if not np.all(np.isfinite(array)):
        raise ValueError(f"{name} contains NaN or inf values")
    return array


def _snapshot_matrix(X, name):
    """``(n, m)`` snapshots or an ``(m, H, W)`` stack -> ((n, m), image_shape)."""
    X = _real_finite_array(X, name)
    if X.ndim == 2:
        return X, None
    if X.ndim == 3:
        m, height, width = X.shape
        # (m, H, W) C-order -> (m, n) rows; the transpose is a free view.
        return X.reshape(m, height * width).T, (height, width)
    raise ValueError(f"{name} must be a 2-D (n, m) snapshot matrix or a 3-D "
                     f"(m, H, W) image stack, got an array of shape {X.shape}")


def _input_matrix(U, pairs, name):
    U = _real_finite_array(U, name)
    if U.ndim != 2:
        raise ValueError(f"{name} must be a 2-D (q, m - 1) input array, got "
                         f"shape {U.shape}; reshape a single input to (1, -1)")
    if U.shape[1] != pairs:
        raise ValueError(f"{name} must have one column per snapshot pair: "
                         f"expected {pairs} columns (snapshots - 1), got "
                         f"{U.shape[1]}")
    return U


def _trajectory_data(X, U):
    """``(X, Y, U, image_shape)`` stacked over one or several trajectories.

    The snapshot pairs of :func:`fit_dmdc` as explicit matrices (copies for
    several trajectories); used where the pairs themselves are needed.
    """
    D, x_columns, y_columns, inputs, image_shape = _trajectory_snapshots(X, U)
    return D[:, x_columns], D[:, y_columns], inputs, image_shape


def _trajectory_snapshots(X, U):
    """Snapshots of one or several trajectories and where the pairs are.

    Returns ``(D, x_columns, y_columns, inputs, image_shape)``: all snapshots
    ``D`` side by side, and column selections with ``X = D[:, x_columns]``,
    ``Y = D[:, y_columns]`` so that no pair straddles two trajectories.
    """
    if U is None:
        if not isinstance(X, (list, tuple)) or len(X) == 0:
            raise ValueError("U is required unless X is a non-empty list of "
                             "(X_i, U_i) trajectories")
        trajectories = list(X)
    else:
        trajectories = [(X, U)]
    snapshots, inputs, lengths = [], [], []
    image_shape = n_states = n_inputs = None
    for index, item in enumerate(trajectories):
        label = "X" if U is not None else f"X[{index}]"
        try:
            X_i, U_i = item
        except (TypeError, ValueError):
            raise ValueError(f"{label} must be an (X_i, U_i) pair") from None
        D_i, shape = _snapshot_matrix(X_i, label)
        if D_i.shape[1] < 2:
            raise ValueError(f"{label} must hold at least 2 snapshots, got "
                             f"{D_i.shape[1]}")
        u_label = "U" if U is not None else f"X[{index}][1] (inputs)"
        U_i = _input_matrix(U_i, D_i.shape[1] - 1, u_label)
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
        # slices keep X and Y views of the caller's array
        return (snapshots[0], slice(0, lengths[0] - 1), slice(1, lengths[0]),
                inputs[0], image_shape)
    starts = np.cumsum([0] + lengths[:-1])
    x_columns = np.concatenate([np.arange(a, a + l - 1)
                                for a, l in zip(starts, lengths)])
    return (np.hstack(snapshots), x_columns, x_columns + 1, np.hstack(inputs),
            image_shape)


def _rank_request(value, name, limit):
    """int rank, float energy threshold, or None -> ('rank'|'energy', value)."""
    if value is None:
        return "energy", DEFAULT_ENERGY
    if isinstance(value, bool):
        raise TypeError(f"{name} must be an int, a float in (0, 1] or None, "
                        f"got {value!r}")
    if isinstance(value, numbers.Integral):
        if not 1 <= value <= limit:
            raise ValueError(f"{name} = {value} is outside what the data allow: "
                             f"expected 1 <= {name} <= {limit}")
        return "rank", int(value)
    if isinstance(value, numbers.Real):
        if not 0.0 < value <= 1.0:
            raise ValueError(f"{name} as an energy threshold must be in (0, 1], "
                             f"got {value!r}")
        return "energy", float(value)
    raise TypeError(f"{name} must be an int, a float in (0, 1] or None, got "
                    f"{type(value).__name__}")


# ----------------------------------------------------------------- numerics
@dataclasses.dataclass(frozen=True)
class _TruncatedSVD:
    """Singular triplets ``M ~ U diag(s) Vt`` and how they were found."""

    U: np.ndarray
    s: np.ndarray
    Vt: np.ndarray
    method: str
    complete: bool          # s holds every singular value of M


def _numerical_rank_tolerance(singular_values, shape):
    # numpy.linalg.matrix_rank's default threshold
    return singular_values[0] * max(shape) * np.finfo(float).eps


def _cumulative_energy(singular_values, convention, total):
    weights = singular_values ** 2 if convention == "squared" else singular_values
    return np.cumsum(weights) / (weights.sum() if total is None else total)


def _select_rank(request, values, complete, shape, convention, total_squared,
                 trusted):
    """Rank meeting `request` from singular `values`, or None.

    `complete` says whether `values` are all singular values of a matrix of
    `shape`; else they are leading ones and `total_squared` is the squared
    Frobenius norm.  None means the answer lies beyond the `trusted` leading
    values.
    """
    kind, value = request
    if kind == "rank":
        return value if value <= trusted else None
    tol = _numerical_rank_tolerance(values, shape)
    numerical_rank = int(np.count_nonzero(values > tol))
    total = None if complete else total_squared
    needed = 1 + int(np.count_nonzero(
        _cumulative_energy(values, convention, total) < value))
    rank = min(needed, numerical_rank) if complete else needed
    return rank if rank <= trusted else None


def _exact_svd(M):
    U, s, Vt = scipy.linalg.svd(M, full_matrices=False, check_finite=False)
    return _TruncatedSVD(U, s, Vt, "exact", True)


def _orthonormal_columns(W, drop_below):
    """Orthonormal basis of range(W), without directions of norm < drop_below."""
    Uw, sw, _ = np.linalg.svd(W, full_matrices=False)
    return Uw[:, sw > drop_below]


def _krylov_bases(D, block, rng):
    """Grow an orthonormal basis of the block Krylov space of ``D D'``.

    Yields ``(P, P' D)`` with ``range(P) = span[D G, (D D') D G, ...]`` for
    a Gaussian ``G`` of `block` columns, one block per step.  The space is
    built by block Golub-Kahan (Lanczos) bidiagonalization with full
    reorthogonalization, alternating ``D'`` and ``D``, so new directions are
    scaled by singular values, not their squares, and survive round-off far
    down the spectrum.  Stops when the space becomes invariant.  ``P' D`` is
    the transpose of the ``D' P`` products that build the next block.
    """
    tiny = 1e3 * np.finfo(float).eps
    Q = _orthonormal_columns(D @ rng.standard_normal((D.shape[1], block)), 0.0)
    P, PD = Q, (D.T @ Q).T
    scale = np.linalg.norm(PD, 2)
    right = np.empty((D.shape[1], 0))
    while True:
        yield P, PD
        Z = PD[-Q.shape[1]:].T                  # D' Q, Q the newest block
        for _ in range(2):                      # two Gram-Schmidt passes
            Z = Z - right @ (right.T @ Z)
        V = _orthonormal_columns(Z, tiny * scale)
        if V.shape[1] == 0:
            return
        right = np.hstack([right, V])
        W = D @ V
        for _ in range(2):
            W -= P @ (P.T @ W)
        Q = _orthonormal_columns(W, tiny * scale)
        if Q.shape[1] == 0:
            return
        P = np.hstack([P, Q])
        PD = np.vstack([PD, (D.T @ Q).T])


def _ritz_from_gram(gram):
    """Singular values (descending) and left vectors of ``C`` from ``C C'``.

    Squaring the condition number makes the small values inaccurate; they are
    only used to monitor convergence, choose ranks and pick the directions
    that an exact SVD then refines.
    """
    values, vectors = np.linalg.eigh(gram)
    return np.sqrt(np.clip(values[::-1], 0.0, None)), vectors[:, ::-1]


def _krylov_svds(D, x_columns, y_columns, inputs, requests, convention,
                 options, squared_totals, rng):
    """Leading SVDs of ``Omega = [X; U]`` and ``Y`` from one Krylov basis.

    ``X = D[:, x_columns]`` and ``Y = D[:, y_columns]`` share the snapshot
    matrix ``D``, so an orthonormal ``P`` with ``range(P)`` close to the
    dominant left subspace of ``D`` compresses both: ``Omega ~ diag(P, I) C``
    with ``C = [P' X; U]``, and ``Y ~ P (P' Y)``.  Each Krylov step monitors
    the Ritz values from the small Gram matrices ``C C'`` (updated, not
    recomputed); once the ones in use change by less than `tolerance`
    (relative), the leading ``k + oversampling`` directions of ``C`` are
    refined by an exact SVD, which gives Ritz triplets with ``M' u_i = s_i
    v_i`` exactly.  They are accepted when, for both matrices, the residual
    ``R = M V_k - U_k S_k`` passes the subspace-angle estimate of
    :func:`_residual_estimate` at `tolerance`.  Returns
    ``(omega_svd, s, y_svd, r, Y V_s)`` or None when the basis would exceed
    half of ``min(D.shape)`` or ``max_iterations`` steps first.
    """
    oversampling, tolerance = options["oversampling"], options["tolerance"]
    wanted = max(value if kind == "rank" else options["initial_rank"]
                 for kind, value in requests)
    limit = min(D.shape) // 2
    block = min(wanted + oversampling, limit)
    X, Y = D[:, x_columns], D[:, y_columns]
    shapes = ((X.shape[0] + inputs.shape[0], X.shape[1]), Y.shape)
    # columns of D that are not in X (not in Y): ends (starts) of trajectories
    every = np.arange(D.shape[1])
    not_x = np.setdiff1d(every, every[x_columns])
    not_y = np.setdiff1d(every, every[y_columns])
    inputs_gram = inputs @ inputs.T
    gram = np.empty((0, 0))
    previous = pending = None
    for step, (P, PD) in enumerate(_krylov_bases(D, block, rng)):
        if P.shape[1] > limit or step > options["max_iterations"]:
            return None
        old, new = gram.shape[0], PD[gram.shape[0]:]
        cross = PD[:old] @ new.T
        gram = np.block([[gram, cross], [cross.T, new @ new.T]])
        ends, starts = PD[:, not_x], PD[:, not_y]
        PX_inputs = PD[:, x_columns] @ inputs.T
        ritz = (_ritz_from_gram(np.block([[gram - ends @ ends.T, PX_inputs],
                                          [PX_inputs.T, inputs_gram]])),
                _ritz_from_gram(gram - starts @ starts.T))
        ranks = [_select_rank(request, values, False, shape, convention, total,
                              len(values) - oversampling)
                 for request, (values, _), shape, total
                 in zip(requests, ritz, shapes, squared_totals)]
        current = [values for values, _ in ritz]
        converged = previous is not None and None not in ranks and all(
            np.max(np.abs(now[:k] - before[:k]) / now[:k]) <= tolerance
            for now, before, k in zip(current, previous, ranks))
        previous, pending = current, (P, PD, ritz, ranks)
        if converged:
            result = _checked_ritz_triplets(X, Y, inputs, x_columns, y_columns,
                                            *pending, oversampling, tolerance)
            if result is not None:
                return result
            pending = None
    # The Krylov space became invariant: its last basis holds range(D).
    if pending is not None and None not in pending[3]:
        return _checked_ritz_triplets(X, Y, inputs, x_columns, y_columns,
                                      *pending, oversampling, tolerance)
    return None


def _checked_ritz_triplets(X, Y, inputs, x_columns, y_columns, P, PD, ritz,
                           ranks, oversampling, tolerance):
    """Refined Ritz triplets of Omega and Y from basis `P`, if accurate enough."""
    compressed = (np.vstack([PD[:, x_columns], inputs]), PD[:, y_columns])
    svds = []
    for C, (_, vectors), k in zip(compressed, ritz, ranks):
        leading = vectors[:, :min(k + oversampling, vectors.shape[1])]
        Uc, values, Vt = np.linalg.svd(leading.T @ C, full_matrices=False)
        svds.append((leading @ Uc, values, Vt))
    (Uo, so, Vto), (Uy, sy, Vty) = svds
    s_rank, r_rank = ranks
    Vs, Vr = Vto[:s_rank].T, Vty[:r_rank].T
    p = P.shape[1]
    omega_U = np.vstack([P @ Uo[:p, :s_rank], Uo[p:, :s_rank]])
    y_U = P @ Uy[:, :r_rank]
    YV = Y @ np.hstack([Vs, Vr])
    residual_omega = np.vstack([X @ Vs, inputs @ Vs]) - omega_U * so[:s_rank]
    residual_y = YV[:, s_rank:] - y_U * sy[:r_rank]
    if all(_residual_estimate(R, values, k) <= tolerance
           for R, values, k in ((residual_omega, so, s_rank),
                                (residual_y, sy, r_rank))):
        return (_TruncatedSVD(omega_U, so, Vto[:s_rank], "randomized", False),
                s_rank, _TruncatedSVD(y_U, sy, Vty[:r_rank], "randomized", False),
                r_rank, YV[:, :s_rank])
    return None


def _residual_estimate(R, values, k):
    """Error estimate of the leading `k` Ritz triplets with residuals `R`.

    For a Ritz triplet with residual ``r_i`` and value ``s_i`` the sine of
    the angle between its vectors and the exact leading-``k`` singular
    subspaces is at most ``||r_i|| / (s_i - s_(k+1))`` (the Davis-Kahan
    bound on the Jordan-Wielandt matrix ``[[0, M], [M', 0]]``); the
    estimate is the root sum of squares over ``i <= k``, with the Ritz value
    standing in for ``s_(k+1)``, together with ``max ||r_i|| / s_i``.
    """
    norms = np.linalg.norm(R, axis=0)
    gaps = values[:k] - (values[k] if len(values) > k else 0.0)
    if not np.all(gaps > 0.0):
        return np.inf
    return max(float(np.linalg.norm(norms / gaps)),
               float(np.max(norms / values[:k])))


def _svds(D, x_columns, y_columns, inputs, requests, convention, method,
          options, squared_totals, rng):
    """Truncated SVDs of Omega and Y by `method`, see :func:`fit_dmdc`."""
    plain_threshold = any(kind == "energy" and convention == "plain"
                          for kind, _ in requests)
    if method != "exact":
        if plain_threshold and method == "randomized":
            raise ValueError("svd_method='randomized' cannot select r or s by "
                             "a plain-energy threshold (it needs every "
                             "singular value); use svd_method='exact' or 'auto'")
        if not plain_threshold and (method == "randomized" or min(
                D.shape[0], inputs.shape[1]) >= options["auto_min_size"]):
            result = _krylov_svds(D, x_columns, y_columns, inputs, requests,
                                  convention, options, squared_totals, rng)
            if result is not None:
                return result
            if method == "randomized":
                raise ValueError("the randomized SVD did not pass its accuracy "
                                 "check; use svd_method='auto' or 'exact', or "
                                 "loosen svd_tolerance")
    ranks, svds = [], []
    Y = D[:, y_columns]
    for request, M in zip(requests, (np.vstack([D[:, x_columns], inputs]), Y)):
        svd = _exact_svd(M)
        ranks.append(_select_rank(request, svd.s, True, M.shape, convention,
                                  None, len(svd.s)))
        svds.append(svd)
    (omega_svd, y_svd), (s_rank, r_rank) = svds, ranks
    y_svd = dataclasses.replace(y_svd, U=y_svd.U[:, :r_rank])
    omega_svd = dataclasses.replace(omega_svd, U=omega_svd.U[:, :s_rank],
                                    Vt=omega_svd.Vt[:s_rank])
    return omega_svd, s_rank, y_svd, r_rank, Y @ omega_svd.Vt.T


def _projected_operators(n_states, omega_U, omega_s, Y_V, basis):
    """``(A~, B~, Y V_s S_s^-1 U_1s' U_r)`` of projected DMDc, from thin factors.

    `omega_U`, `omega_s` are the leading ``s`` left singular vectors and values
    of ``Omega = [X; U]``, `Y_V` is ``Y V_s`` and `basis` the ``n x r``
    matrix ``U_r``.
    """
    lifted = Y_V / omega_s                      # Y V_s S_s^-1, (n, s)
    exact_mode_basis = lifted @ (omega_U[:n_states].T @ basis)
    A = basis.T @ exact_mode_basis
    B = (basis.T @ lifted) @ omega_U[n_states:].T
    return A, B, exact_mode_basis


# -------------------------------------------------------------------- model
def _as_image_shape(value):
    if value is None:
        return None
    value = tuple(int(v) for v in np.ravel(value))
    return value or None


@dataclasses.dataclass(frozen=True, eq=False)
class DMDcModel:
    """A reduced linear model ``z+ = A z + B u``, ``x ~ basis z``, from DMDc.

    Built by :func:`fit_dmdc`; the fields are plain arrays so a model can be
    saved, loaded and rebuilt from its parts.

    Parameters
    ----------
    A : numpy.ndarray, shape (r, r)
        Reduced state matrix ``A~ = U_r' Y V_s S_s^-1 U_1s' U_r``.
    B : numpy.ndarray, shape (r, q)
        Reduced input matrix ``B~ = U_r' Y V_s S_s^-1 U_2s'``.
    basis : numpy.ndarray, shape (n, r)
        Orthonormal POD basis ``U_r`` (leading left singular vectors of ``Y``).
    dt : float
        Sampling time carried by :attr:`ss` and :attr:`reduced_ss`.
    s : int, optional
        Truncation rank of ``Omega = [X; U]`` (None if unknown).
    image_shape : tuple of int or None
        ``(H, W)`` when the snapshots were images (pixels flattened row-major).
    exact_mode_basis : numpy.ndarray, shape (n, r), optional
        ``Y V_s S_s^-1 U_1s' U_r``; :attr:`exact_modes` is this times the
        eigenvectors of ``A``.
    singular_values_omega, singular_values_y : numpy.ndarray, optional
        Leading (or all, see `full_spectrum`) singular values of ``Omega`` and
        ``Y``.
    total_energy_omega, total_energy_y : (float, float), optional
        ``(sum sigma_i^2, sum sigma_i)`` over *all* singular values (the
        denominators of the cumulative energy); the plain sum is NaN when only
        leading singular values were computed.
    svd_methods : (str, str), optional
        Method that produced the SVDs of ``Omega`` and ``Y`` ('exact' or
        'randomized').

    Attributes
    ----------
    r, n_states_full, n_inputs : int
        Reduced order, full (pixel) dimension ``n`` and number of inputs ``q``.
    ss, reduced_ss : control.StateSpace
        ``(A, B, basis, 0, dt)`` with full-field outputs, and ``(A, B, I, 0,
        dt)`` with reduced outputs.
    eigs, modes, exact_modes, spectral_radius
        Eigenvalues of ``A``, projected modes ``U_r W``, exact (Proctor / Tu)
        modes ``Y V_s S_s^-1 U_1s' U_r W``, and ``max |eigs|``.

    Methods
    -------
    project(x), reconstruct(z)
        Full fields (or images) to reduced coordinates and back.
    predict(x0, U), predict_reduced(z0, U)
        Open-loop simulation from any initial field, any input length.
    markov_parameters(count)
        Basis-independent ``U_r A^k B`` for comparing models.
    cumulative_energy(matrix, convention)
        Energy curves of the two SVDs.
    save(path), load(path)
        ``.npz`` storage without pickle.

    Examples
    --------
    >>> import numpy as np
    >>> import dmdctrl as dc
    >>> rng = np.random.default_rng(0)
    >>> A, B = np.diag([0.9, 0.5]), np.array([[1.0], [0.5]])
    >>> C = np.linalg.qr(rng.standard_normal((6, 2)))[0]
    >>> u = rng.standard_normal((1, 40))
    >>> z = np.zeros((2, 41))
    >>> for k in range(40):
    ...     z[:, k + 1] = A @ z[:, k] + B @ u[:, k]
    >>> model = dc.fit_dmdc(C @ z, u, r=2, s=3)
    >>> model.r, model.s, model.n_states_full, model.n_inputs
    (2, 3, 6, 1)
    >>> np.sort(model.eigs.real).round(6)
    array([0.5, 0.9])
    >>> np.allclose(model.predict(C @ z[:, 0], u), C @ z)
    True
    """

    A: np.ndarray
    B: np.ndarray
    basis: np.ndarray
    dt: float = 1.0
    s: int = None
    image_shape: tuple = None
    exact_mode_basis: np.ndarray = None
    singular_values_omega: np.ndarray = None
    singular_values_y: np.ndarray = None
    total_energy_omega: tuple = (np.nan, np.nan)
    total_energy_y: tuple = (np.nan, np.nan)
    svd_methods: tuple = ("exact", "exact")

    def __post_init__(self):
        A = np.asarray(self.A, dtype=float)
        basis = np.asarray(self.basis, dtype=float)
        B = np.asarray(self.B, dtype=float)
        if A.ndim != 2 or A.shape[0] != A.shape[1]:
            raise ValueError(f"A must be square (r, r), got shape {A.shape}")
        r = A.shape[0]
        if B.ndim != 2 or B.shape[0] != r:
            raise ValueError(f"B must have shape (r, q) = ({r}, q), got {B.shape}")
        if basis.ndim != 2 or basis.shape[1] != r:
            raise ValueError(f"basis must have shape (n, r) = (n, {r}), got "
                             f"{basis.shape}")
        image_shape = _as_image_shape(self.image_shape)
        if image_shape is not None and int(np.prod(image_shape)) != basis.shape[0]:
            raise ValueError(f"image_shape {image_shape} does not hold "
                             f"{basis.shape[0]} pixels")
        set_ = functools.partial(object.__setattr__, self)
        set_("A", A)
        set_("B", B)
        set_("basis", basis)
        set_("dt", float(self.dt))
        set_("s", None if self.s is None else int(self.s))
        set_("image_shape", image_shape)
        for name in ("singular_values_omega", "singular_values_y"):
            value = getattr(self, name)
            set_(name, np.empty(0) if value is None else np.asarray(value, float))
        for name in ("total_energy_omega", "total_energy_y"):
            set_(name, tuple(float(v) for v in getattr(self, name)))
        set_("svd_methods", tuple(str(v) for v in self.svd_methods))

    # ------------------------------------------------------------ sizes
    @property
    def r(self):
        """Reduced order ``r``."""
        return self.A.shape[0]

    @property
    def n_states_full(self):
        """Dimension ``n`` of the full (pixel) space."""
        return self.basis.shape[0]

    @property
    def n_inputs(self):
        """Number of inputs ``q``."""
        return self.B.shape[1]

    # ------------------------------------------------------------ systems
    @functools.cached_property
    def ss(self):
        """``control.StateSpace(A, B, basis, 0, dt)``: full-field outputs."""
        import control

        return control.StateSpace(self.A, self.B, self.basis,
                                  np.zeros((self.n_states_full, self.n_inputs)),
                                  self.dt)

    @functools.cached_property
    def reduced_ss(self):
        """``control.StateSpace(A, B, I, 0, dt)``: reduced-state outputs."""
        import control

        return control.StateSpace(self.A, self.B, np.eye(self.r),
                                  np.zeros((self.r, self.n_inputs)), self.dt)

    # ------------------------------------------------------------ spectrum
    @functools.cached_property
    def _eig(self):
        return np.linalg.eig(self.A)

    @property
    def eigs(self):
        """Eigenvalues of ``A`` (discrete-time), shape (r,)."""
        return self._eig[0]

    @property
    def spectral_radius(self):
        """``max |eigs|``; the paper's error bound assumes it is below one."""
        return float(np.max(np.abs(self.eigs)))

    @property
    def modes(self):
        """Projected DMD modes ``U_r W``, shape (n, r), complex."""
        return self.basis @ self._eig[1]

    @property
    def exact_modes(self):
        """Exact DMDc modes ``Y V_s S_s^-1 U_1s' U_r W`` (Tu et al.; Proctor et al.)."""
        if self.exact_mode_basis is None:
            raise ValueError("this model was built without exact_mode_basis")
        return np.asarray(self.exact_mode_basis) @ self._eig[1]

    def cumulative_energy(self, matrix="omega", convention="squared"):
        """Cumulative energy ``p_v`` of the singular values of ``Omega`` or ``Y``.

        ``p_v = sum_{i<=v} w_i / sum_i w_i`` with ``w = sigma^2`` (squared,
        the paper's criterion) or ``w = sigma`` (plain), for the singular
        values that were computed; the denominator always covers all of them.

        Parameters
        ----------
        matrix : {'omega', 'y'}
            Which SVD.
        convention : {'squared', 'plain'}
            Energy convention.

        Returns
        -------
        numpy.ndarray
            ``p_1, p_2, ...``; ``p[s - 1]`` (or ``p[r - 1]``) is the energy
            kept by the model.

        Examples
        --------
        >>> import numpy as np
        >>> import dmdctrl as dc
        >>> rng = np.random.default_rng(1)
        >>> model = dc.fit_dmdc(rng.standard_normal((5, 30)),
        ...                     rng.standard_normal((2, 29)), r=3, s=4)
        >>> p = model.cumulative_energy("y", "plain")
        >>> p.shape, round(float(p[-1]), 12)
        ((5,), 1.0)
        """
        if matrix not in ("omega", "y"):
            raise ValueError(f"matrix must be 'omega' or 'y', got {matrix!r}")
        if convention not in _ENERGY_CONVENTIONS:
            raise ValueError(f"convention must be one of {_ENERGY_CONVENTIONS}, "
                             f"got {convention!r}")
        values = getattr(self, f"singular_values_{matrix}")
        total = getattr(self, f"total_energy_{matrix}")[
            _ENERGY_CONVENTIONS.index(convention)]
        if not np.isfinite(total):
            raise ValueError(f"the plain-energy total of {matrix} is unknown: "
                             "only leading singular values were computed; refit "
                             "with full_spectrum=True")
        return _cumulative_energy(values, convention, total)

    # ------------------------------------------------------------ maps
    def _as_columns(self, x, name):
        """Full-space data -> ((n, k) matrix, whether it was one snapshot)."""
        x = _real_finite_array(x, name)
        n = self.n_states_full
        if x.ndim == 1 and x.shape[0] == n:
            return x[:, None], True
        if self.image_shape is not None:
            if x.shape == self.image_shape:
                return x.reshape(n, 1), True
            if x.ndim == 3 and x.shape[1:] == self.image_shape:
                return x.reshape(x.shape[0], n).T, False
        if x.ndim == 2 and x.shape[0] == n:
            return x, False
        expected = f"({n},) or ({n}, k)"
        if self.image_shape is not None:
            expected += f", an image {self.image_shape} or a stack (k, *{self.image_shape})"
        raise ValueError(f"{name} must have shape {expected}, got {x.shape}")

    def project(self, x):
        """Reduced coordinates ``z = U_r' x`` of full fields.

        Parameters
        ----------
        x : array_like
            One field ``(n,)`` or image ``(H, W)``, or several ``(n, k)`` /
            ``(k, H, W)``.

        Returns
        -------
        numpy.ndarray, shape (r,) or (r, k)

        Examples
        --------
        >>> import numpy as np
        >>> import dmdctrl as dc
        >>> model = dc.DMDcModel(A=np.eye(1), B=np.ones((1, 1)),
        ...                      basis=np.full((4, 1), 0.5), image_shape=(2, 2))
        >>> model.project(np.ones((2, 2)))
        array([2.])
        """
        columns, single = self._as_columns(x, "x")
        z = self.basis.T @ columns
        return z[:, 0] if single else z

    def reconstruct(self, z):
        """Full fields ``U_r z`` from reduced coordinates (images if shaped).

        Parameters
        ----------
        z : array_like, shape (r,) or (r, k)

        Returns
        -------
        numpy.ndarray
            ``(H, W)`` / ``(k, H, W)`` when the model knows its image shape,
            else ``(n,)`` / ``(n, k)``.

        Examples
        --------
        >>> import numpy as np
        >>> import dmdctrl as dc
        >>> model = dc.DMDcModel(A=np.eye(1), B=np.ones((1, 1)),
        ...                      basis=np.full((4, 1), 0.5), image_shape=(2, 2))
        >>> model.reconstruct([2.0])
        array([[1., 1.],
               [1., 1.]])
        """
        z = _real_finite_array(z, "z")
        if z.ndim not in (1, 2) or z.shape[0] != self.r:
            raise ValueError(f"z must have shape ({self.r},) or ({self.r}, k), "
                             f"got {z.shape}")
        x = self.basis @ z
        if self.image_shape is None:
            return x
        if z.ndim == 1:
            return x.reshape(self.image_shape)
        return x.T.reshape((z.shape[1],) + self.image_shape)

    def predict_reduced(self, z0, U):
        """Open-loop reduced trajectory ``z_(k+1) = A z_k + B u_k``.

        Parameters
        ----------
        z0 : array_like, shape (r,)
            Initial reduced state.
        U : array_like, shape (q, T)
            Inputs, any length ``T >= 0``.

        Returns
        -------
        numpy.ndarray, shape (r, T + 1)

        Examples
        --------
        >>> import numpy as np
        >>> import dmdctrl as dc
        >>> model = dc.DMDcModel(A=[[0.5]], B=[[1.0]], basis=[[1.0]])
        >>> model.predict_reduced([1.0], [[0.0, 1.0]])
        array([[1.  , 0.5 , 1.25]])
        """
        z0 = _real_finite_array(z0, "z0")
        if z0.shape != (self.r,):
            raise ValueError(f"z0 must have shape ({self.r},), got {z0.shape}")
        U = _real_finite_array(U, "U")
        if U.ndim != 2 or U.shape[0] != self.n_inputs:
            raise ValueError(f"U must have shape ({self.n_inputs}, T), got "
                             f"{U.shape}")
        forcing = self.B @ U
        z = np.empty((self.r, U.shape[1] + 1))
        z[:, 0] = z0
        for k in range(U.shape[1]):
            z[:, k + 1] = self.A @ z[:, k] + forcing[:, k]
        return z

    def predict(self, x0, U):
        """Open-loop full-field prediction from any initial field.

        The initial field is projected (``z0 = U_r' x0``), the reduced model
        is run with the inputs and lifted back with ``U_r``.

        Parameters
        ----------
        x0 : array_like
            Initial field ``(n,)`` or image ``(H, W)``.
        U : array_like, shape (q, T)
            Inputs, any length ``T >= 0``.

        Returns
        -------
        numpy.ndarray, shape (n, T + 1)
            Column 0 is the projection of `x0`.

        Examples
        --------
        >>> import numpy as np
        >>> import dmdctrl as dc
        >>> model = dc.DMDcModel(A=[[0.5]], B=[[1.0]], basis=[[0.6], [0.8]])
        >>> model.predict([0.6, 0.8], np.zeros((1, 2)))
        array([[0.6 , 0.3 , 0.15],
               [0.8 , 0.4 , 0.2 ]])
        """
        columns, single = self._as_columns(x0, "x0")
        if not single:
            raise ValueError("x0 must be one field (n,) or one image, got "
                             f"shape {np.shape(x0)}")
        return self.basis @ self.predict_reduced(self.basis.T @ columns[:, 0], U)

    def markov_parameters(self, count):
        """Full-space Markov parameters ``U_r A^k B``, ``k = 0 .. count-1``.

        Basis-independent (invariant under any orthogonal change of reduced
        coordinates), so two fits can be compared through them.

        Parameters
        ----------
        count : int
            Number of parameters.

        Returns
        -------
        numpy.ndarray, shape (count, n, q)

        Examples
        --------
        >>> import numpy as np
        >>> import dmdctrl as dc
        >>> model = dc.DMDcModel(A=[[0.5]], B=[[2.0]], basis=[[1.0]])
        >>> model.markov_parameters(3)[:, 0, 0]
        array([2. , 1. , 0.5])
        """
        count = integer_argument(count, "count")
        blocks = np.empty((count, self.r, self.n_inputs))
        blocks[0] = self.B
        for k in range(1, count):
            blocks[k] = self.A @ blocks[k - 1]
        return np.einsum("nr,krq->knq", self.basis, blocks)

    # ------------------------------------------------------------ storage
    def save(self, path):
        """Write the model to a ``.npz`` file (plain arrays, no pickle).

        Parameters
        ----------
        path : str or path-like
            Target file; NumPy appends ``.npz`` if missing.

        Examples
        --------
        >>> import os, tempfile
        >>> import numpy as np
        >>> import dmdctrl as dc
        >>> model = dc.DMDcModel(A=[[0.5]], B=[[2.0]], basis=[[1.0]], dt=0.1)
        >>> path = os.path.join(tempfile.mkdtemp(), "model.npz")
        >>> model.save(path)
        >>> dc.DMDcModel.load(path).dt
        0.1
        """
        fields = {}
        for field in dataclasses.fields(self):
            value = getattr(self, field.name)
            if field.name == "image_shape":
                value = np.asarray(value if value is not None else (), dtype=int)
            elif value is None:
                continue
            fields[field.name] = np.asarray(value)
        np.savez(path, format_version=_FORMAT_VERSION, **fields)

    @classmethod
    def load(cls, path):
        """Read a model written by :meth:`save` (``allow_pickle=False``).

        Parameters
        ----------
        path : str or path-like

        Returns
        -------
        DMDcModel

        Examples
        --------
        See :meth:`save`.
        """
        with np.load(path, allow_pickle=False) as data:
            version = int(data["format_version"]) if "format_version" in data else None
            if version != _FORMAT_VERSION:
                raise ValueError(f"path {path!r} is not a DMDcModel file of "
                                 f"format {_FORMAT_VERSION} (found {version})")
            kwargs = {f.name: data[f.name] for f in dataclasses.fields(cls)
                      if f.name in data}
        kwargs["dt"] = float(kwargs["dt"])
        if "s" in kwargs:
            kwargs["s"] = int(kwargs["s"])
        kwargs["svd_methods"] = tuple(kwargs.get("svd_methods", ("exact", "exact")))
        return cls(**kwargs)


# --------------------------------------------------------------------- fit
def fit_dmdc(X, U=None, r=None, s=None, *, dt=1.0, energy="squared",
             svd_method="auto", svd_tolerance=1e-6, oversampling=20,
             max_iterations=30, full_spectrum=False, seed=0,
             warn_unstable=True):
    """Identify a reduced linear model from snapshots by projected DMDc.

    Parameters
    ----------
    X : array_like or list of (X_i, U_i)
        Snapshots ``(n, m)`` (time along the last axis) or an image stack
        ``(m, H, W)`` (pixels flattened row-major; the model remembers
        ``(H, W)``).  Or a list of trajectories ``[(X_1, U_1), ...]`` (then
        `U` is None): snapshot pairs are formed inside each trajectory only.
    U : array_like, shape (q, m - 1)
        Inputs; column ``k`` acts between snapshots ``k`` and ``k + 1``.
    r : int, float or None
        Order of the model = rank of the ``Y`` truncation.  An int is the
        rank, a float in (0, 1] the smallest rank whose cumulative energy
        ``p_v`` reaches it (1.0 = the numerical rank), None means the
        threshold :data:`DEFAULT_ENERGY` (0.9999) in the convention `energy`.
    s : int, float or None
        Truncation rank of ``Omega = [X; U]``, same conventions as `r`.
    dt : float, keyword-only
        Sampling time of the returned systems.
    energy : {'squared', 'plain'}
        Convention for energy thresholds: ``p_v = sum_{i<=v} sigma_i^2 /
        sum sigma_i^2`` (the paper's) or the same with plain ``sigma_i``.
    svd_method : {'auto', 'exact', 'randomized'}
        How the leading singular triplets are found.  'exact' is LAPACK's
        thin SVD (gesdd) of ``Omega`` and ``Y``.  'randomized' is an
        approximation: a seeded block Krylov (Golub-Kahan) iteration on the
        snapshot matrix, whose basis compresses both ``Omega`` and ``Y``
        (block size ``max(r, s) + oversampling``), followed by an exact SVD
        of the compressed matrices.  Its result is accepted only when an
        a-posteriori check passes: with the residuals ``r_i = M v_i - s_i
        u_i`` of the triplets in use (``M' u_i = s_i v_i`` holds exactly),
        ``sqrt(sum_i (||r_i|| / (s_i - s_(k+1)))^2)``, a Davis-Kahan estimate
        of the sine of the angle to the exact singular subspaces, and ``max_i
        ||r_i|| / s_i`` must both be at most `svd_tolerance`; if the check
        never passes it raises.  'auto' (default) uses the randomized method
        when the smaller side of ``Omega`` is at least 200 and falls back to
        the exact SVD when the check does not pass within `max_iterations`
        Krylov steps or half of ``min(n, m)`` basis vectors, and when a rank
        is a plain-energy threshold (that needs every singular value).
    svd_tolerance : float
        Accuracy required by the check of the randomized SVD (default 1e-6).
        The estimate is conservative: on the reference case the Markov
        parameters then agree with the exact-SVD model to about 1e-13.
    oversampling : int
        Extra columns in the Krylov block (default 20); also how many
        trailing Ritz values are not trusted for rank selection.
    max_iterations : int
        Krylov steps before giving up on the randomized SVD (default 30).
    full_spectrum : bool
        Also compute every singular value of ``Omega`` and ``Y`` (values only,
        costs about a thin SVD each) so that :meth:`DMDcModel.cumulative_energy`
        works in the plain convention after a randomized fit.
    seed : int or numpy.random.Generator
        Randomness of the randomized SVD (default 0: deterministic).
    warn_unstable : bool
        Emit :class:`UnstableModelWarning` when the spectral radius exceeds 1.

    Returns
    -------
    DMDcModel

    Raises
    ------
    ValueError
        NaN/inf or complex data, 1-D arrays, mismatched lengths, ranks beyond
        ``min(rows, columns)`` or beyond the numerical rank of ``Omega`` /
        ``Y``, thresholds outside (0, 1], unknown options; with
        ``svd_method='randomized'``, a failed accuracy check.
    TypeError
        `r` or `s` neither an int, a float nor None.

    Notes
    -----
    Cost: the two truncated SVDs plus products of the data with thin blocks;
    no ``n x n`` (or ``m x m``) matrix is formed.  On the reference case
    (``n = 2500``, ``m = 3000``, ``q = 36``, ``r = 40``, ``s = 50``) the
    randomized path agrees with the exact SVD to about 1e-13 in the Markov
    parameters ``U_r A~^k B~`` and is 20-40 times faster than the exact SVDs
    and PyDMD (see ``benchmarks/bench_dmdc.py``).

    Examples
    --------
    >>> import numpy as np
    >>> import dmdctrl as dc
    >>> plant = dc.HeatPlant2D(grid_shape=12, heater_positions=[[3, 3], [7, 8]],
    ...                        window=((1, 11), (1, 11)))
    >>> u = dc.random_steps(2, 300, hold=10, seed=0)
    >>> images = plant.observe(plant.simulate(u))
    >>> model = dc.fit_dmdc(images, u, r=6, s=8)
    >>> model.A.shape, model.B.shape, model.basis.shape, model.image_shape
    ((6, 6), (6, 2), (100, 6), (10, 10))
    >>> bool(model.spectral_radius < 1)
    True
    """
    if energy not in _ENERGY_CONVENTIONS:
        raise ValueError(f"energy must be one of {_ENERGY_CONVENTIONS}, got "
                         f"{energy!r}")
    if svd_method not in _SVD_METHODS:
        raise ValueError(f"svd_method must be one of {_SVD_METHODS}, got "
                         f"{svd_method!r}")
    if not (isinstance(svd_tolerance, numbers.Real) and svd_tolerance > 0):
        raise ValueError(f"svd_tolerance must be a positive number, got "
                         f"{svd_tolerance!r}")
    for name, value, smallest in (("oversampling", oversampling, 0),
                                  ("max_iterations", max_iterations, 1)):
        integer_argument(value, name, minimum=smallest)
    if not (isinstance(dt, numbers.Real) and np.isfinite(dt) and dt > 0):
        raise ValueError(f"dt must be a positive finite number, got {dt!r}")

    D, x_columns, y_columns, inputs, image_shape = _trajectory_snapshots(X, U)
    n_states, pairs = D.shape[0], inputs.shape[1]
    s_request = _rank_request(s, "s", min(n_states + inputs.shape[0], pairs))
    r_request = _rank_request(r, "r", min(n_states, pairs))
    X_pairs, Y_pairs = D[:, x_columns], D[:, y_columns]
    squared_totals = (float(np.einsum("ij,ij->", X_pairs, X_pairs)
                            + np.einsum("ij,ij->", inputs, inputs)),
                      float(np.einsum("ij,ij->", Y_pairs, Y_pairs)))
    options = dict(oversampling=int(oversampling),
                   max_iterations=int(max_iterations),
                   tolerance=float(svd_tolerance), initial_rank=32,
                   auto_min_size=200)
    omega_svd, s_rank, y_svd, r_rank, Y_V = _svds(
        D, x_columns, y_columns, inputs, (s_request, r_request), energy,
        svd_method, options, squared_totals, np.random.default_rng(seed))

    spectra = []
    for name, svd, rank, label, shape, squared in (
            ("s", omega_svd, s_rank, "Omega",
             (n_states + inputs.shape[0], pairs), squared_totals[0]),
            ("r", y_svd, r_rank, "Y", (n_states, pairs), squared_totals[1])):
        tol = _numerical_rank_tolerance(svd.s, shape)
        if svd.s[rank - 1] <= tol:
            raise ValueError(
                f"{name} = {rank} exceeds the numerical rank of {label} "
                f"({int(np.count_nonzero(svd.s > tol))}); choose a smaller "
                f"{name} or an energy threshold")
        values = svd.s
        if full_spectrum and not svd.complete:
            matrix = Y_pairs if name == "r" else np.vstack([X_pairs, inputs])
            values = scipy.linalg.svd(matrix, compute_uv=False,
                                      check_finite=False)
        complete = full_spectrum or svd.complete
        spectra.append((values, (squared, float(values.sum()) if complete
                                 else np.nan)))

    basis = np.ascontiguousarray(y_svd.U)
    A, B, exact_mode_basis = _projected_operators(
        n_states, omega_svd.U, omega_svd.s[:s_rank], Y_V, basis)
    model = DMDcModel(
        A=A, B=B, basis=basis, dt=dt, s=s_rank, image_shape=image_shape,
        exact_mode_basis=exact_mode_basis,
        singular_values_omega=spectra[0][0], singular_values_y=spectra[1][0],
        total_energy_omega=spectra[0][1], total_energy_y=spectra[1][1],
        svd_methods=(omega_svd.method, y_svd.method))
    if warn_unstable and model.spectral_radius > 1.0:
        warnings.warn(f"identified model is unstable: spectral radius "
                      f"{model.spectral_radius:.6g} > 1 (the DMD error bound "
                      "assumes a stable plant)", UnstableModelWarning,
                      stacklevel=2)
    return model


@dataclasses.dataclass(frozen=True, eq=False)
class DMDcFactors:
    """The full-order DMDc estimates of a fit, as their rank-``s`` factors.

    With the thin SVD ``Omega = [X; U] ~ U_s Sigma_s V_s'`` truncated at
    rank ``s`` and ``U_s = [U1; U2]`` split after the ``n`` state rows,
    ``A_hat = G U1'`` and ``B_hat = G U2'`` where ``G = Y V_s Sigma_s^-1``
    (the paper, Section 2).  ``A_hat`` is ``n x n`` and never formed.

    Attributes
    ----------
    G : ndarray, shape (n, s)
        ``Y V_s Sigma_s^-1``.
    U1 : ndarray, shape (n, s)
        State rows of the left singular vectors of ``Omega``.
    U2 : ndarray, shape (q, s)
        Input rows of the left singular vectors of ``Omega``.
    singular_values : ndarray, shape (s,)
        The retained singular values of ``Omega``.
    n_pairs : int
        Number of snapshot pairs ``m`` in the data.
    image_shape : tuple of int or None
        ``(H, W)`` when the data were an image stack.

    Examples
    --------
    >>> import numpy as np
    >>> import dmdctrl as dc
    >>> X, U = np.array([[1.0, 0.5, 0.25, 0.125]]), np.zeros((1, 3))
    >>> factors = dc.dmdc_factors(X, U, s=1)    # x+ = 0.5 x, no input effect
    >>> round(float(factors.apply_A_hat(np.ones(1))[0]), 12)
    0.5
    """

    G: np.ndarray
    U1: np.ndarray
    U2: np.ndarray
    singular_values: np.ndarray
    n_pairs: int
    image_shape: tuple = None

    @property
    def s(self):
        """Truncation rank of ``Omega``."""
        return self.G.shape[1]

    @property
    def n_states(self):
        """Rows of the snapshots ``n``."""
        return self.G.shape[0]

    @property
    def n_inputs(self):
        """Number of inputs ``q``."""
        return self.U2.shape[0]

    @property
    def B_hat(self):
        """The ``(n, q)`` input matrix estimate ``G U2'``."""
        return self.G @ self.U2.T

    def apply_A_hat(self, x):
        """``A_hat @ x`` through the factors, never forming ``A_hat``.

        Parameters
        ----------
        x : ndarray, shape (n,) or (n, k)
            Vector(s) to multiply.

        Returns
        -------
        ndarray
            ``G (U1' x)``, same shape as `x`.
        """
        return self.G @ (self.U1.T @ x)


def dmdc_factors(X, U=None, s=None):
    """Rank-``s`` factors of the full-order DMDc estimates ``A_hat``, ``B_hat``.

    The exact (LAPACK) thin SVD of ``Omega = [X; U]``, truncated at `s`:
    what :func:`fit_dmdc` projects onto its basis, kept at full order for
    analyses that need it (the error bound of :mod:`dmdctrl.bounds`).

    Parameters
    ----------
    X : array_like or list of (X_i, U_i)
        Snapshots, in any layout :func:`fit_dmdc` accepts.
    U : array_like, shape (q, m) or None
        Inputs (None when `X` is a list of trajectories).
    s : int
        Truncation rank of ``Omega``, ``1 <= s <= min(n + q, m)`` and at most
        its numerical rank.

    Returns
    -------
    DMDcFactors

    Raises
    ------
    ValueError
        Bad data (as :func:`fit_dmdc`) or `s` outside the valid range.

    Examples
    --------
    >>> import numpy as np
    >>> import dmdctrl as dc
    >>> rng = np.random.default_rng(0)
    >>> A, B = np.diag([0.9, 0.5, 0.2]), rng.standard_normal((3, 2))
    >>> U = rng.standard_normal((2, 40))
    >>> X = np.zeros((3, 41))
    >>> for k in range(40):
    ...     X[:, k + 1] = A @ X[:, k] + B @ U[:, k]
    >>> factors = dc.dmdc_factors(X, U, s=5)     # s = n + q: the data are exact
    >>> bool(np.allclose(factors.apply_A_hat(np.eye(3)), A))
    True
    >>> bool(np.allclose(factors.B_hat, B))
    True
    """
    D, x_columns, y_columns, inputs, image_shape = _trajectory_snapshots(X, U)
    n_states, pairs = D.shape[0], inputs.shape[1]
    rows = n_states + inputs.shape[0]
    s = integer_argument(s, "s", why=f" (the Omega rank, at most "
                         f"min(n + q, m) = {min(rows, pairs)})")
    if s > min(rows, pairs):
        raise ValueError(f"s must be at most min(n + q, m) = {min(rows, pairs)},"
                         f" got {s}")
    omega = _exact_svd(np.vstack([D[:, x_columns], inputs]))
    tol = _numerical_rank_tolerance(omega.s, (rows, pairs))
    if omega.s[s - 1] <= tol:
        raise ValueError(f"s = {s} exceeds the numerical rank of Omega "
                         f"({int(np.count_nonzero(omega.s > tol))})")
    G = (D[:, y_columns] @ omega.Vt[:s].T) / omega.s[:s]
    return DMDcFactors(G=G, U1=omega.U[:n_states, :s],
                       U2=omega.U[n_states:, :s],
                       singular_values=omega.s[:s].copy(), n_pairs=pairs,
                       image_shape=image_shape)
