"""The two truncated SVDs of DMDc (of ``Omega = [X; U]`` and of ``Y``) and their ranks.

Two engines: LAPACK's thin SVD, and a seeded block Krylov iteration with an
a-posteriori acceptance test.  What they compute, when 'auto' picks which and
what the test accepts (and why) is stated once, on the theory page of the
documentation ("The two truncated SVDs"); the functions here say how.
:func:`truncated_svds` is the entry point; it takes an :class:`SVDOptions`
and returns an :class:`SVDResult`.
"""

import contextlib
import contextvars
import dataclasses
import numbers

import numpy as np
import scipy.linalg
from threadpoolctl import ThreadpoolController

from .._validation import integer_argument

#: Cumulative-energy threshold used when a rank is None.
DEFAULT_ENERGY = 0.9999

_SVD_METHODS = ("auto", "exact", "randomized", "gram")
_ENERGY_CONVENTIONS = ("squared", "plain")


@dataclasses.dataclass(frozen=True)
class SVDOptions:
    """How :func:`truncated_svds` finds the leading singular triplets.

    `method`, `energy`, `tolerance`, `noise_tolerance`, `oversampling`,
    `max_iterations` and `seed` are the ``svd_method``, ``energy``,
    ``svd_tolerance``, ``svd_noise_tolerance``, ``oversampling``,
    ``max_iterations`` and ``seed`` of :func:`~dmdctrl.fit_dmdc` (checked
    here, in that function's order; ``noise_tolerance=None`` switches the
    noise-floor test off).
    `initial_rank` is the Krylov block size (before oversampling) when a rank
    is an energy threshold, and 'auto' uses the Krylov engine when
    ``min(n, m) >= auto_min_size``.
    """

    method: str = "auto"
    energy: str = "squared"
    tolerance: float = 1e-6
    oversampling: int = 20
    max_iterations: int = 30
    seed: object = 0
    initial_rank: int = 32
    auto_min_size: int = 200
    noise_tolerance: object = 0.1

    def __post_init__(self):
        if self.energy not in _ENERGY_CONVENTIONS:
            raise ValueError(f"energy must be one of {_ENERGY_CONVENTIONS}, got "
                             f"{self.energy!r}")
        if self.method not in _SVD_METHODS:
            raise ValueError(f"svd_method must be one of {_SVD_METHODS}, got "
                             f"{self.method!r}")
        if not (isinstance(self.tolerance, numbers.Real) and self.tolerance > 0):
            raise ValueError(f"svd_tolerance must be a positive number, got "
                             f"{self.tolerance!r}")
        if self.noise_tolerance is not None:
            if isinstance(self.noise_tolerance, bool) or not (
                    isinstance(self.noise_tolerance, numbers.Real)
                    and 0 < self.noise_tolerance < np.inf):
                raise ValueError(f"svd_noise_tolerance must be a positive "
                                 f"number or None, got "
                                 f"{self.noise_tolerance!r}")
            object.__setattr__(self, "noise_tolerance",
                               float(self.noise_tolerance))
        for name, smallest in (("oversampling", 0), ("max_iterations", 1)):
            object.__setattr__(self, name, integer_argument(
                getattr(self, name), name, minimum=smallest))
        object.__setattr__(self, "tolerance", float(self.tolerance))


@dataclasses.dataclass(frozen=True)
class _TruncatedSVD:
    """Singular triplets ``M ~ U diag(s) Vt`` and how they were found."""

    U: np.ndarray
    s: np.ndarray
    Vt: np.ndarray
    method: str
    complete: bool          # s holds every singular value of M


@dataclasses.dataclass(frozen=True, eq=False)
class SVDResult:
    """Both truncated SVDs of a fit, their chosen ranks and ``Y V_s``.

    ``omega.U`` / ``omega.Vt`` hold the leading `s` vectors of ``Omega``
    and ``y.U`` the leading `r` left vectors of ``Y``; ``omega.s`` and
    ``y.s`` may hold more values than that (all of them when ``complete``).
    """

    omega: _TruncatedSVD
    s: int
    y: _TruncatedSVD
    r: int
    Y_V: np.ndarray


# ------------------------------------------------------------------ ranks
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


def optimal_hard_threshold_rank(M):
    """Gavish-Donoho optimal hard-threshold rank of `M` (noise level unknown).

    Keeps the singular values above ``omega(beta) * median(sigma)`` with
    ``beta = min(M.shape) / max(M.shape)`` and ``omega(beta) ~ 0.56 beta^3 -
    0.95 beta^2 + 1.82 beta + 1.43`` (Gavish & Donoho 2014, their
    approximation for white noise of unknown level); at least 1.  Costs
    one values-only SVD of `M`.
    """
    values = scipy.linalg.svd(M, compute_uv=False, check_finite=False)
    return _hard_threshold_rank(values, M.shape)


def _hard_threshold_rank(values, shape):
    """:func:`optimal_hard_threshold_rank` from all singular `values` of a `shape` matrix."""
    beta = min(shape) / max(shape)
    omega = 0.56 * beta ** 3 - 0.95 * beta ** 2 + 1.82 * beta + 1.43
    return max(1, int(np.count_nonzero(values > omega * np.median(values))))


def _numerical_rank_tolerance(singular_values, shape):
    # numpy.linalg.matrix_rank's default threshold
    return singular_values[0] * max(shape) * np.finfo(float).eps


def _check_numerical_rank(values, rank, name, label, shape, hint=""):
    """Raise unless the `rank`-th singular value of `label` is above round-off."""
    tol = _numerical_rank_tolerance(values, shape)
    if values[rank - 1] <= tol:
        raise ValueError(f"{name} = {rank} exceeds the numerical rank of {label} "
                         f"({int(np.count_nonzero(values > tol))}){hint}")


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


# ---------------------------------------------------------- entry point
def truncated_svds(data, requests, options, fallback=True):
    """Truncated SVDs of Omega and Y of `data` (a :class:`Snapshots`).

    `requests` are the ``(kind, value)`` of :func:`_rank_request` for ``s``
    and ``r``; `options` an :class:`SVDOptions`.  Returns an
    :class:`SVDResult`; None instead of the exact SVDs when 'auto's Krylov
    SVD is not accepted and `fallback` is False (float32 data fall back
    on the Gram engine instead).
    """
    rng = np.random.default_rng(options.seed)
    plain_threshold = any(kind == "energy" and options.energy == "plain"
                          for kind, _ in requests)
    if options.method != "exact":
        if plain_threshold and options.method == "randomized":
            raise ValueError("svd_method='randomized' cannot select r or s by "
                             "a plain-energy threshold (it needs every "
                             "singular value); use svd_method='exact' or 'auto'")
        if not plain_threshold and (options.method == "randomized" or min(
                data.n_states, data.n_pairs) >= options.auto_min_size):
            result = _krylov_svds(data, requests, options, rng)
            if result is not None or not fallback:
                return result
            if options.method == "randomized":
                raise ValueError("the randomized SVD did not pass its accuracy "
                                 "check; use svd_method='auto' or 'exact', or "
                                 "loosen svd_tolerance")
    return _exact_svds(data, requests, options.energy)


# ---------------------------------------------------------------- exact
def _exact_svd(M):
    U, s, Vt = scipy.linalg.svd(M, full_matrices=False, check_finite=False)
    return _TruncatedSVD(U, s, Vt, "exact", True)


def _exact_svds(data, requests, convention):
    ranks, svds = [], []
    for request, M in zip(requests, (data.omega(), data.Y)):
        svd = _exact_svd(M)
        ranks.append(_select_rank(request, svd.s, True, M.shape, convention,
                                  None, len(svd.s)))
        svds.append(svd)
    (omega_svd, y_svd), (s_rank, r_rank) = svds, ranks
    y_svd = dataclasses.replace(y_svd, U=y_svd.U[:, :r_rank])
    omega_svd = dataclasses.replace(omega_svd, U=omega_svd.U[:, :s_rank],
                                    Vt=omega_svd.Vt[:s_rank])
    return SVDResult(omega_svd, s_rank, y_svd, r_rank,
                     data.Y @ omega_svd.Vt.T)


# ---------------------------------------------------------------- Krylov
def _orthonormal_columns(W, drop_below):
    """Orthonormal basis of range(W), without directions of norm < drop_below."""
    Uw, sw, _ = np.linalg.svd(W, full_matrices=False)
    return Uw[:, sw > drop_below]


def _orthonormal_columns_by_gram(W, drop_below):
    """:func:`_orthonormal_columns` for the float32 route, from ``W' W``.

    Twice (as CholeskyQR2): ``W = U S V'`` with ``S^2, V`` from the small
    Gram matrix, ``U = W V S^-1``, then the same on ``U``, which restores
    orthonormality to round-off.  The Gram matrix cannot resolve directions
    below ``sqrt(eps)`` times the largest, which are dropped too: far below
    the float32 data's precision.  Tens of times faster than LAPACK's SVD
    or QR of a tall ``W`` (those are bound by level-2 panel work).
    """
    for first in (True, False):
        values, vectors = np.linalg.eigh(W.T @ W)
        norms = np.sqrt(np.clip(values, 0.0, None))
        keep = norms > (max(drop_below, np.sqrt(np.finfo(float).eps)
                            * norms[-1]) if first else 0.0)
        W = (W @ vectors[:, keep]) / norms[keep]
    return W


#: ``(controller, threads)`` while :func:`float32_threading` is active, per
#: thread and context (a ``ContextVar``: a fit on one thread never sets the
#: threading of another).
_PRODUCT_THREADS = contextvars.ContextVar("dmdctrl_float32_products",
                                          default=None)


@contextlib.contextmanager
def float32_threading():
    """The float32 Krylov SVD's BLAS threading: one thread, but the passes.

    Only the passes over the pixels (:func:`_product`) are large enough to
    gain from threads; the thin orthonormalisations, Gram matrices and
    small SVDs run on one.  On a loaded machine OpenBLAS's threads on
    those small calls spin against other processes (measured 3x slower
    for the whole fit at load 2.4); the passes keep the caller's count.
    """
    controller = ThreadpoolController()
    threads = max([info["num_threads"] for info in controller.info()
                   if info["user_api"] == "blas"], default=None)
    with controller.limit(limits=1, user_api="blas"):
        token = _PRODUCT_THREADS.set((controller, threads))
        try:
            yield
        finally:
            _PRODUCT_THREADS.reset(token)


def _product(A, M):
    """``A @ M`` in float64; a float32 `A` in float32 arithmetic (``sgemm``).

    A float32 snapshot matrix (or a view of it) is never copied to float64:
    the thin factor `M` is cast instead and the thin product cast back, so
    the small factors are float64 while each pass over the pixels costs one
    single-precision product (theory page, "Float32 snapshots"), on the
    caller's BLAS threads (:func:`float32_threading`).
    """
    if A.dtype == np.float32:
        M = M.astype(np.float32)
        threading = _PRODUCT_THREADS.get()
        if threading is None or threading[1] in (None, 1):
            return (A @ M).astype(np.float64)
        controller, threads = threading
        with controller.limit(limits=threads, user_api="blas"):
            product = A @ M
        return product.astype(np.float64)
    return A @ M


def squared_norm(M):
    """``||M||_F^2`` as a float; float32 `M` summed in float64, without a copy
    (float32 sums of 1e8 terms lose four digits)."""
    exact = {"dtype": np.float64} if M.dtype == np.float32 else {}
    return float(np.einsum("ij,ij->", M, M, **exact))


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
    tall_columns = (_orthonormal_columns_by_gram if D.dtype == np.float32
                    else _orthonormal_columns)
    Q = tall_columns(_product(D, rng.standard_normal((D.shape[1], block))),
                     0.0)
    P, PD = Q, _product(D.T, Q).T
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
        W = _product(D, V)
        for _ in range(2):
            W -= P @ (P.T @ W)
        Q = tall_columns(W, tiny * scale)
        if Q.shape[1] == 0:
            return
        P = np.hstack([P, Q])
        PD = np.vstack([PD, _product(D.T, Q).T])


def _ritz_from_gram(gram):
    """Singular values (descending) and left vectors of ``C`` from ``C C'``.

    Squaring the condition number makes the small values inaccurate; they are
    only used to monitor convergence, choose ranks and pick the directions
    that an exact SVD then refines.
    """
    values, vectors = np.linalg.eigh(gram)
    return np.sqrt(np.clip(values[::-1], 0.0, None)), vectors[:, ::-1]


def _krylov_svds(data, requests, options, rng):
    """Leading SVDs of ``Omega = [X; U]`` and ``Y`` from one Krylov basis.

    ``X`` and ``Y`` share the snapshot matrix ``D``, so an orthonormal ``P``
    with ``range(P)`` close to the dominant left subspace of ``D`` compresses
    both: ``Omega ~ diag(P, I) C`` with ``C = [P' X; U]``, and ``Y ~ P (P'
    Y)``.  Each Krylov step monitors the Ritz values from the small Gram
    matrices ``C C'`` (updated, not recomputed); once the ones in use change
    by less than the tolerance (relative), :func:`_checked_ritz_triplets`
    refines and tests them.  Returns an :class:`SVDResult`, or None when the
    basis would exceed half of ``min(D.shape)`` or ``max_iterations`` steps
    first.
    """
    D, x_columns, inputs = data.D, data.x_columns, data.inputs
    oversampling, tolerance = options.oversampling, options.tolerance
    wanted = max(value if kind == "rank" else options.initial_rank
                 for kind, value in requests)
    limit = min(D.shape) // 2
    block = min(wanted + oversampling, limit)
    # columns of D that are not in X (not in Y): ends (starts) of trajectories
    every = np.arange(D.shape[1])
    not_x = np.setdiff1d(every, every[x_columns])
    not_y = np.setdiff1d(every, every[data.y_columns])
    inputs_gram = inputs @ inputs.T
    gram = np.empty((0, 0))
    previous = pending = None
    floor = _NoiseFloor(D, options.noise_tolerance, data.squared_norm)
    for step, (P, PD) in enumerate(_krylov_bases(D, block, rng)):
        if P.shape[1] > limit or step > options.max_iterations:
            return None
        old, new = gram.shape[0], PD[gram.shape[0]:]
        floor.add_rows(new)
        cross = PD[:old] @ new.T
        gram = np.block([[gram, cross], [cross.T, new @ new.T]])
        ends, starts = PD[:, not_x], PD[:, not_y]
        PX_inputs = PD[:, x_columns] @ inputs.T
        ritz = (_ritz_from_gram(np.block([[gram - ends @ ends.T, PX_inputs],
                                          [PX_inputs.T, inputs_gram]])),
                _ritz_from_gram(gram - starts @ starts.T))
        ranks = [_select_rank(request, values, False, shape, options.energy,
                              total, len(values) - oversampling)
                 for request, (values, _), shape, total
                 in zip(requests, ritz, data.shapes, data.squared_norms)]
        current = [values for values, _ in ritz]
        converged = previous is not None and None not in ranks and all(
            np.max(np.abs(now[:k] - before[:k]) / now[:k]) <= tolerance
            for now, before, k in zip(current, previous, ranks))
        previous, pending = current, (P, PD, ritz, ranks)
        candidate = None
        if converged:
            candidate, residuals = _ritz_triplets(data, *pending, options)
            if (_accepted(residuals, options.tolerance)
                    or floor.at_precision(residuals, data.squared_norms)):
                return candidate
            pending = None
        if floor.is_white(P.shape[1]) and None not in ranks:
            if candidate is None:
                candidate, residuals = _ritz_triplets(data, P, PD, ritz,
                                                      ranks, options)
            if floor.accepts(residuals):
                return candidate
        else:
            floor.forget_residuals()
    # The Krylov space became invariant: its last basis holds range(D).
    if pending is not None and None not in pending[3]:
        return _checked_ritz_triplets(data, *pending, options)
    return None


def _checked_ritz_triplets(data, P, PD, ritz, ranks, options):
    """Refined Ritz triplets of Omega and Y from basis `P`, if accurate enough.

    :func:`_ritz_triplets`, accepted when for both matrices the residuals
    pass :func:`_residual_estimate` at the tolerance.  Returns an
    :class:`SVDResult` or None.
    """
    candidate, residuals = _ritz_triplets(data, P, PD, ritz, ranks, options)
    return candidate if _accepted(residuals, options.tolerance) else None


def _accepted(residuals, tolerance):
    return all(_residual_estimate(R, values, k) <= tolerance
               for R, values, k in residuals)


def _ritz_triplets(data, P, PD, ritz, ranks, options):
    """Refined Ritz triplets of Omega and Y from basis `P` and their residuals.

    The leading ``k + oversampling`` directions of each compressed matrix
    are refined by an exact SVD, which gives Ritz triplets with ``M' u_i =
    s_i v_i`` exactly; their residuals are ``R = M V_k - U_k S_k``.  Returns
    the candidate :class:`SVDResult` and ``((R, values, k), ...)`` for
    Omega and Y.
    """
    X, Y, inputs = data.X, data.Y, data.inputs
    compressed = (np.vstack([PD[:, data.x_columns], inputs]),
                  PD[:, data.y_columns])
    svds = []
    for C, (_, vectors), k in zip(compressed, ritz, ranks):
        leading = vectors[:, :min(k + options.oversampling, vectors.shape[1])]
        Uc, values, Vt = np.linalg.svd(leading.T @ C, full_matrices=False)
        svds.append((leading @ Uc, values, Vt))
    (Uo, so, Vto), (Uy, sy, Vty) = svds
    s_rank, r_rank = ranks
    Vs, Vr = Vto[:s_rank].T, Vty[:r_rank].T
    n, p = P.shape
    # filled in place, not stacked: no n x s temporaries beyond one
    omega_U = np.empty((n + inputs.shape[0], s_rank))
    np.matmul(P, Uo[:p, :s_rank], out=omega_U[:n])
    omega_U[n:] = Uo[p:, :s_rank]
    y_U = P @ Uy[:, :r_rank]
    YV = _product(Y, np.hstack([Vs, Vr]))
    residual_omega = np.empty_like(omega_U)
    residual_omega[:n] = _product(X, Vs)
    np.matmul(inputs, Vs, out=residual_omega[n:])
    residual_omega -= omega_U * so[:s_rank]
    residual_y = YV[:, s_rank:] - y_U * sy[:r_rank]
    candidate = SVDResult(
        _TruncatedSVD(omega_U, so, Vto[:s_rank], "randomized", False),
        s_rank, _TruncatedSVD(y_U, sy, Vty[:r_rank], "randomized", False),
        r_rank, YV[:, :s_rank])
    return candidate, ((residual_omega, so, s_rank), (residual_y, sy, r_rank))


class _NoiseFloor:
    """The noise-floor acceptance test of the Krylov SVD (theory page).

    Tracks the energy of the snapshot matrix ``D`` (``n x m``) outside the
    Krylov basis ``P`` (``p`` columns), ``E_p = ||D||_F^2 - ||P' D||_F^2``,
    its white-noise variance ``sigma_p^2 = E_p / ((n - p) m)`` and the norm
    ``nu_p = sigma_p (sqrt(n) + sqrt(m))`` that white noise of that variance
    has.  The tail is *white* (a noise floor) when one Krylov step left
    ``sigma_p`` above half its previous value; a decaying (signal) tail
    loses most of its energy per step.  At a white tail, triplets are
    accepted when neither residual norm ``||R||_2`` changed by more than
    ``noise_tolerance * nu_p`` over the last step.
    """

    def __init__(self, D, noise_tolerance, total):
        self.n, self.m = D.shape
        self.tolerance = noise_tolerance
        self.total = total          # ||D||_F^2
        # float32 data: their rounding (and that of single-precision
        # products) is a floor no basis gets below
        self.unit_roundoff = (np.finfo(np.float32).eps / 2
                              if D.dtype == np.float32 else None)
        self.captured = 0.0
        self.sigmas = []
        self.norms = None

    def add_rows(self, new_PD):
        self.captured += float(np.einsum("ij,ij->", new_PD, new_PD))

    def is_white(self, p):
        if self.tolerance is None or p >= self.n:
            return False
        tail = max(self.total - self.captured, 0.0)
        self.sigmas.append(np.sqrt(tail / ((self.n - p) * self.m)))
        return (len(self.sigmas) > 1 and self.sigmas[-1] > 0.0
                and self.sigmas[-1] >= 0.5 * self.sigmas[-2])

    def forget_residuals(self):
        self.norms = None

    def at_precision(self, residuals, squared_norms):
        """Float32 data: every ``||R||_2 <= u ||M||_F / noise_tolerance``.

        ``u = 2^-24``: rounding the data to float32 moves ``M`` by up to
        ``u ||M||_F``, and the Ritz triplets are exact for ``M - R V'``, so
        the accepted backward error is at most ``1 / noise_tolerance``
        times the data's own rounding.
        """
        if self.unit_roundoff is None or self.tolerance is None:
            return False
        return bool(np.all(_spectral_norms(residuals) <= self.unit_roundoff
                           * np.sqrt(squared_norms) / self.tolerance))

    def accepts(self, residuals):
        norms = _spectral_norms(residuals)
        previous, self.norms = self.norms, norms
        if previous is None:
            return False
        noise_norm = self.sigmas[-1] * (np.sqrt(self.n) + np.sqrt(self.m))
        return bool(np.max(np.abs(norms - previous))
                    <= self.tolerance * noise_norm)


def _spectral_norms(residuals):
    # ||R||_2 from the small k x k Gram matrix, not an SVD of R
    return np.array([np.sqrt(max(np.linalg.eigvalsh(R.T @ R)[-1], 0.0))
                     for R, _, _ in residuals])


def _residual_estimate(R, values, k):
    """The acceptance estimate of the leading `k` Ritz triplets with residuals `R`.

    The larger of the Davis-Kahan subspace-angle estimate and ``max ||r_i|| /
    s_i`` (theory page, "The two truncated SVDs"); infinite when a gap
    ``s_i - s_(k+1)`` is not positive.
    """
    norms = np.linalg.norm(R, axis=0)
    gaps = values[:k] - (values[k] if len(values) > k else 0.0)
    if not np.all(gaps > 0.0):
        return np.inf
    return max(float(np.linalg.norm(norms / gaps)),
               float(np.max(norms / values[:k])))
