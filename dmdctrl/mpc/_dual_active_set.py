"""A dual active-set (Goldfarb-Idnani) solver of the condensed tracking QP.

The tracking QP in the stacked input deviations ``v = [du_0 .. du_{N-1}]``
(``X = Phi dx_0 + Gamma v + D``, the condensed matrices of
:class:`~dmdctrl.mpc._active_set._ActiveSetPredictor`) is

    min 1/2 v' H v + g' v + rho * sum_rows max(0, a_i' v - b_i)
    s.t. du_min <= v <= du_max

with one row per pixel, stage and side; ``rho = inf`` is the hard QP.  Why a
dual method: the theory page, :ref:`mpc-dual-active-set`.  In short, the
active set of a dual active-set method is linearly independent by
construction (a row that depends on it enters only by pushing another out),
so it never holds more than ``N q`` constraints however many of the 2 N p
rows touch their bounds, and the factorisation it updates is that of the
``N q`` variables.  The pixel rows are never stored as a rows x variables
matrix: each full check evaluates every row with one product ``C X_k``, and
only a small pool of the most violated rows gets its normal
``C_i Gamma_k`` formed.

Soft rows are the exact L1 penalty in the dual: a row's multiplier lies in
``[0, rho]``; one that reaches ``rho`` leaves the active set and its
``rho a_i`` moves into the linear term (the row is *saturated*, priced
linearly); a saturated row that turns out to hold re-enters with the
reversed normal, its multiplier ``rho - lambda`` growing from 0.
"""

import dataclasses

import numpy as np
import scipy.linalg

from . import _penalty_newton
from ._layout import (_SINGLE_RANGE, _SINGLE_UNIT, SingleRows,
                      _all_rows_product, _checked_stage_excess,
                      _gathered_outputs, _largest_excess,
                      _largest_masked_excess, _mask_rows,
                      _masked_total, _most_of, _row_blocks, _row_excess,
                      _signed_row_sums, _stage_counts, _stage_excess,
                      _wrong_side)
from ._penalty_newton import penalty_newton_guess
from ._working_set import first_stage_reach

#: Most violated rows per stage and side whose normals join the pool.
_POOL_PER_STAGE = 16

#: Updates of a row set's sums between two products with every row
#: (:meth:`_DualActiveSetQP._cached_sums`).
_SUMS_UPDATES = 32

#: Recent row masks whose sums are kept for updates.
_SUMS_KEPT = 3

#: Cost of a gathered entry of the ``|G|`` table against one read by a
#: product, by which a pinning test's undecided rows are followed by
#: gathers of their own entries instead of updating the whole tables of
#: centres and spreads (:meth:`_UndecidedRows._gathers_cheaper`).
_GATHER_COST = 4

#: Pixel blocks of the first pinning round's price bound
#: (:func:`_gain_tables`): the block holds the least power of two of
#: pixels that makes at most this many blocks (8 pixels at 10,000).
_PIXEL_BLOCKS = 2048

#: Pixels per block of the ``|G|`` table in its products (the table is
#: single precision: a block is converted, or summed in single precision
#: with the error bound of this many terms).
_TABLE_BLOCK = 4096

#: Largest ``|G|`` table (bytes) also kept column by column (the
#: columns of a few inputs' delays read contiguously).
_COLUMN_TABLE_BYTES = 2 ** 26

#: Share of the table's columns below which a product with some of them
#: gathers theirs (:func:`_table_bound`; above, the whole table with zero
#: weights is cheaper: at 10,000 pixels 40 / 150 / 300 of 360 columns
#: took 0.17 / 0.69 / 2.03 ms gathered, 1.5-1.8 ms whole).
_COLUMN_SHARE = 0.6

#: Most inputs held or released by updating the factorisation when a
#: warm start is made dual feasible (more: the sets are factored afresh;
#: measured on seven reference hot starts, 2 took the fewest pivots).
_UPDATED_INPUTS = 2

#: Tolerances from a bound within which a row of a single-precision check
#: is recomputed exactly (:meth:`_DualActiveSetQP._checked`): the widest
#: threshold any use of a check applies (the touching rows of
#: :meth:`~._active_set._ActiveSetPredictor.predict_from`).
_EXACT_BAND = 1e3

#: Memory for the cached factorised bases of free input sets.
_BASIS_BYTES = 48 * 2**20

#: A new normal whose component outside the active span is below this
#: fraction of its length counts as linearly dependent on the active set.
_DEPENDENT = 1e-9


@dataclasses.dataclass(frozen=True)
class DualSolution:
    """The optimum found by :class:`_DualActiveSetQP` (deviation variables)."""

    inputs: np.ndarray        # (N, q)
    states: np.ndarray        # (N, r)
    outputs: np.ndarray       # (p, N); None: relaxed after pinning
    objective: float
    max_violation: float
    slack: float
    relaxed: bool
    rows: int                 # pixel rows in the active set
    iterations: int           # pivots: additions, removals, saturations
    checks: int               # evaluations of every pixel row


_TRTRS = scipy.linalg.get_lapack_funcs("trtrs", (np.zeros((1, 1)),))


def _upper_solve(R, b, transpose=False):
    """``R^-1 b`` (or ``R^-T b``) for upper triangular `R`: LAPACK trtrs
    directly, as `scipy.linalg.solve_triangular`'s checks cost ten times
    the solve at the sizes of a pivot (tens of rows)."""
    if not R.shape[0]:
        return np.zeros(0)
    x, info = _TRTRS(R, b, lower=0, trans=int(transpose))
    if info != 0:
        raise np.linalg.LinAlgError(f"singular active-set factor (trtrs {info})")
    return x


def _rank_one(alpha, x, y, a):
    """``a += alpha x y'`` in place (BLAS ger on the F-ordered block)."""
    scipy.linalg.blas.dger(alpha, x, y, a=a, overwrite_a=True)


class _Factor:
    """Goldfarb-Idnani's factorisation ``J = L^-T Q``, ``L^-1 N_A = Q [R; 0]``
    of the active normals ``N_A`` (``H = L L'``), updated as rows come and go."""

    def __init__(self, inverse_transpose):
        # Column-major: the updates work on trailing column blocks.
        self.J = np.array(inverse_transpose, order="F")
        n = self.J.shape[0]
        self.R = np.zeros((n, n))
        self.m = 0

    def project(self, normal, unit=None, sign=1.0):
        """``J' a`` (for ``a = sign e_unit`` a row of J, no product)."""
        if unit is not None:
            return sign * self.J[unit]
        return self.J.T @ normal

    def add(self, d):
        """Append the normal with ``J' a = d`` (must be independent)."""
        m = self.m
        tail = d[m:]
        alpha = -np.copysign(np.linalg.norm(tail), tail[0])
        w = tail.copy()
        w[0] -= alpha
        beta = w @ w
        if beta > 0:
            # Householder reflection of the trailing columns: J' a becomes
            # (d_1, alpha, 0, ...), the new column of R.
            block = self.J[:, m:]                   # F-contiguous view
            _rank_one(-2.0 / beta, block @ w, w, block)
        self.R[:m, m] = d[:m]
        self.R[m, m] = alpha
        self.m = m + 1

    def add_block(self, D):
        """Append the independent normals with ``J' A = D`` (n x k) at once,
        on an empty active set: ``D = Q [R; 0]`` (LAPACK geqrf), ``J <- J Q``
        (ormqr, blocked).  Returns the columns kept: a column whose R
        diagonal is below `_DEPENDENT` of its length is dropped and the
        rest re-factored."""
        assert self.m == 0
        keep = np.arange(D.shape[1])
        lengths = np.sqrt((D ** 2).sum(axis=0))
        n = D.shape[0]
        while keep.size:
            qr, tau, _, _ = scipy.linalg.lapack.dgeqrf(D[:, keep])
            leading = min(keep.size, n)
            diagonal = np.abs(np.diag(qr[:leading, :leading]))
            weak = diagonal <= _DEPENDENT * np.maximum(lengths[keep[:leading]],
                                                       1e-300)
            if weak.any():
                keep = np.delete(keep, np.flatnonzero(weak)[0])
            elif keep.size > n:
                keep = keep[:n]         # the rest lie in the span of these
            else:
                break
        if not keep.size:
            return keep
        k = keep.size
        J, _, info = scipy.linalg.lapack.dormqr(
            b"R", b"N", qr, tau, self.J, max(1, 64 * self.J.shape[0]),
            overwrite_c=1)
        if info != 0:
            raise np.linalg.LinAlgError(f"dormqr info {info}")
        self.J = np.asfortranarray(J)
        self.R[:k, :k] = np.triu(qr[:k, :k])
        self.m = k
        return keep

    def remove(self, j):
        """Drop active column `j` and re-triangularise (Givens rotations
        of ``R``, applied to the columns of ``J`` as to an orthogonal Q)."""
        m = self.m
        self.J, R = scipy.linalg.qr_delete(self.J, self.R[:, :m], j, 1, "col",
                                           overwrite_qr=True, check_finite=False)
        self.R[:, :m - 1] = R
        self.R[:, m - 1] = 0.0
        self.m = m - 1

    def add_variable(self, coupling, diagonal, normal_entries):
        """Append a variable (a fixed input released): the factor of the
        Hessian and active normals grown by one row and column, in
        O(n^2 + n m^2) instead of a new factorisation.

        With ``H_new = [[H, h], [h', h_jj]]`` and ``t = J' h``, the
        Cholesky factor of ``H_new`` grows by ``delta = sqrt(h_jj - t't)``
        and ``J_ext = [[J, -J t / delta], [0, 1 / delta]]`` satisfies
        ``J_ext' H_new J_ext = I``.  The active normals gain their entries
        ``n_j`` in the new variable: ``J_ext' N_new = [R; 0; rho']`` with
        ``rho = (n_j - R' t_1) / delta``, and a QR of the small ``[R; rho']``
        (``m + 1`` rows) re-triangularises it, applied to the ``m + 1``
        columns of ``J_ext`` it mixes.

        Parameters
        ----------
        coupling : numpy.ndarray, (n,)
            ``h``: the Hessian's entries between the new and the current
            variables (in the factor's row order).
        diagonal : float
            ``h_jj``.
        normal_entries : numpy.ndarray, (m,)
            The active normals' entries in the new variable.
        """
        n, m = self.J.shape[0], self.m
        t = self.J.T @ coupling
        schur = diagonal - t @ t
        if not schur > 1e-12 * abs(diagonal):
            raise np.linalg.LinAlgError(
                "released input: Hessian not positive definite in the factor")
        delta = np.sqrt(schur)
        J = np.zeros((n + 1, n + 1), order="F")
        J[:n, :n] = self.J
        J[:n, n] = (self.J @ t) / -delta
        J[n, n] = 1.0 / delta
        R = np.zeros((n + 1, n + 1))
        if m:
            small = np.empty((m + 1, m))
            small[:m] = self.R[:m, :m]
            small[m] = (normal_entries - t[:m] @ self.R[:m, :m]) / delta
            rotation, triangle = scipy.linalg.qr(small, mode="full",
                                                 check_finite=False)
            columns = np.append(np.arange(m), n)
            J[:, columns] = J[:, columns] @ rotation
            R[:m, :m] = triangle[:m]
        self.J, self.R = J, R

    def split(self, d, primal=True):
        """Primal direction ``z`` and multiplier change ``r`` of a normal
        with ``J' a = d`` (GI's step: ``z = -J_2 d_2``, ``r = -R^-1 d_1``);
        ``z = 0`` without `primal` (a normal in the active span)."""
        m = self.m
        z = (-(self.J[:, m:] @ d[m:]) if primal
             else np.zeros(self.J.shape[0]))
        return z, -_upper_solve(self.R[:m, :m], d[:m])

    def equality_solution(self, g, b):
        """Minimiser of ``1/2 v'Hv + g'v`` with ``N_A' v = b`` and its
        multipliers."""
        m = self.m
        R = self.R[:m, :m]
        y1 = _upper_solve(R, b, transpose=True)
        J1, J2 = self.J[:, :m], self.J[:, m:]
        v = J1 @ y1 - J2 @ (J2.T @ g)
        return v, -_upper_solve(R, y1 + J1.T @ g)


class _DualActiveSetQP:
    """The condensed tracking QP, solved by the dual active-set method.

    `condensed` (an ``_ActiveSetPredictor``) provides ``Phi``, ``Gamma``,
    ``D``, ``H``, ``G``, ``Q``, ``C``, the stage cost and the deviation
    bounds (read at every solve, so a re-centred predictor is followed).

    The inputs fixed at a bound by the warm start are eliminated: the
    factorisation lives in the free inputs (``H_ff = U'U``, ``J_0 = U^-1``,
    cached per free set), the other active constraints (pixel rows, input
    bounds met during the solve) are its general constraints, and a fixed
    input whose multiplier reaches 0 is released (the factor grows by its
    row and column, :meth:`_Factor.add_variable`).  The active set of the
    last solve, shifted one stage, starts the next one.
    """

    def __init__(self, condensed, tolerance, max_iterations, bases=None,
                 tables=None):
        self.cond = condensed
        self.tolerance = tolerance
        self.max_iterations = max_iterations
        self.N, self.r, self.q = condensed.N, condensed.r, condensed.q
        self.p = condensed.C.shape[0]
        self.nv = self.N * self.q
        self.bases = {} if bases is None else bases
        # The model's tables (Markov parameters, the box's spread): the
        # controller keeps them across targets while the model is the same.
        self.tables = {} if tables is None else tables
        self._sums = []        # recent row masks' sums (_cached_sums)
        self._centre = None    # the last box's centre response
        self.forget()
        self.reason = None

    def forget(self):
        """Drop the warm start (the cached factorisations stay)."""
        self._warm_side = np.zeros(self.nv, dtype=np.int8)
        self._warm_rows = []
        self._saturated = np.zeros((self.N, 2 * self.p), dtype=bool)
        # The problem the sets are the optimum of: (dx0, rho), or None.
        self._solved = None
        self._locked_last = 0           # the rows its solve locked
        self._last_inputs = None        # its optimal inputs (N q,)

    # ----------------------------------------------------- factorisation
    def _basis(self, want, required=None):
        """A factorised basis whose fixed inputs are a subset of those of
        `want` (and include the `required` ones, nonzero entries):
        ``(mask, free, fixed, J_0, H[fixed])``.

        The others of `want` then enter as general constraints (each an
        O(n_free^2) update); a new basis for `want` itself (a Cholesky
        factor and its inverse, O(n_free^3)) is made when that is cheaper.
        The bases depend on the model and weights only: they are kept
        across targets (:attr:`bases`, at most `_BASIS_BYTES` of them).
        """
        wanted = want != 0
        best = self.bases.get(wanted.tobytes())
        if best is not None:
            return best
        needed = None if required is None else required != 0
        for mask, basis in self.bases.items():
            fixed = np.frombuffer(mask, dtype=bool)
            if needed is not None and (needed & ~fixed).any():
                continue
            if not (fixed & ~wanted).any() and (
                    best is None or basis[2].size > best[2].size):
                best = basis
        n_free = self.nv - np.count_nonzero(wanted)
        if best is not None:
            extra = np.count_nonzero(wanted) - best[2].size
            if 3 * extra * best[1].size ** 2 <= n_free ** 3:
                return best
        free, fixed = np.flatnonzero(~wanted), np.flatnonzero(wanted)
        H = self.cond.H
        U = scipy.linalg.cholesky(H[np.ix_(free, free)], lower=False,
                                  check_finite=False)
        J0 = scipy.linalg.solve_triangular(U, np.eye(free.size),
                                           check_finite=False)
        basis = (wanted.copy(), free, fixed, J0, H[fixed])
        size = J0.nbytes + basis[4].nbytes
        while self.bases and size + sum(
                item[3].nbytes + item[4].nbytes
                for item in self.bases.values()) > _BASIS_BYTES:
            del self.bases[next(iter(self.bases))]     # the oldest
        self.bases[wanted.tobytes()] = basis
        return basis

    @property
    def is_cold(self):
        """True without sets to start from (none solved since
        :meth:`forget`)."""
        return not (self._warm_rows or self._warm_side.any()
                    or self._saturated.any())

    def warm_from(self, side, active, saturated, same_step=False):
        """Start a solve from another solver's optimum: its inputs at a
        bound `side` (N, q: -1 / +1 lower / upper), its `active` rows at
        their bound and its `saturated` rows (violated, priced), each
        (N, 2 p) bool.

        By default the sets are kept as if this QP had solved the step:
        the next solve shifts them one stage.  With `same_step` they start
        a solve of the same step (a crossover from an approximate optimum
        to the exact one; the last stage's rows are not carried).
        """
        N, q = self.N, self.q
        side = np.asarray(side, dtype=np.int8).reshape(N, q)
        saturated = np.array(saturated, dtype=bool)
        rows = np.argwhere(active & ~saturated)
        if same_step:
            # One stage back, so that the solve's shift restores them.
            side = np.concatenate([side[:1], side[:-1]])
            saturated = np.concatenate([saturated[:1], saturated[:-1]])
            rows[:, 0] += 1
        self._warm_side = side.ravel().copy()
        self._warm_rows = [(int(k), int(i), 1.0) for k, i in rows if k < N]
        self._saturated = saturated
        self._solved = None
        self._last_inputs = None

    # -------------------------------------------------------------- rows
    def _excess(self, X):
        """Row values ``s C_i x_k - b_i`` of every row, (N, 2 p), and the
        outputs (p, N), of the stacked states `X` (those of the first
        stages only: rows and outputs of these); :meth:`_checked`."""
        excess, outputs, _ = self._checked(X)
        return excess, outputs

    def _checked(self, X):
        """``(excess, outputs, error)`` of :meth:`_excess`, `error` (N, p)
        the bound on each output's error (None: exact).

        A large image's rows are multiplied in single precision
        (:class:`~._layout.SingleRows`), those within their error bound
        and :data:`_EXACT_BAND` tolerances of their bound recomputed
        exactly: every decision taken on a row (violated by more than the
        tolerance, back inside its bound, touching it) is the exact one,
        only the values of the rows farther from their bounds are
        approximate (within `error`; :meth:`_SolveState.result` makes its
        maxima and sums exact).
        """
        c = self.cond
        states = X.reshape(-1, self.r)
        single = self._single_rows()
        if single is None:
            # Stage-major and contiguous, as the predictor's (its C' rows):
            # the checks' masks and per-stage partitions then read contiguous
            # rows (10,000 pixels: 1.4 -> 0.3 ms a check against the
            # transposed layout).
            outputs, excess = _stage_excess(states, c._C_rows, c.y_min,
                                            c.y_max, c.row_threads.threads)
            return excess, outputs.T, None
        outputs, excess, error = _checked_stage_excess(
            states, c.C, single, c.y_min, c.y_max,
            _EXACT_BAND * self.tolerance, c.row_threads.threads, c._C_rows)
        return excess, outputs.T, error

    def _finite_bounds(self):
        """Each row's bound ``b_i`` of ``s C_i x - b_i`` (2 p,), 0 where
        infinite (no row there is ever saturated)."""
        c = self.cond
        bounds = np.concatenate([c.y_max, -c.y_min])
        return np.where(np.isfinite(bounds), bounds, 0.0)

    def _single_rows(self):
        """The model's :class:`~._layout.SingleRows` (None: a small image,
        its products in double precision), formed once per model (the
        controller's, when it gave them in :attr:`tables`)."""
        if "single" not in self.tables:
            self.tables["single"] = SingleRows.of(self.cond.C)
        return self.tables["single"]

    def _row_normals(self, stage, index, sign, base):
        """Normals and right-hand sides ``a' v <= b`` of pixel rows."""
        c, r, p = self.cond, self.r, self.p
        normals = np.empty((stage.size, self.nv))
        offsets = np.empty(stage.size)
        pixel = index % p
        for k in np.unique(stage):
            at = np.flatnonzero(stage == k)
            rows = c.C[pixel[at]]
            normals[at] = rows @ c.Gamma[k * r:(k + 1) * r]
            offsets[at] = rows @ base[k * r:(k + 1) * r]
        side = np.where(index < p, 1.0, -1.0)
        bound = np.where(index < p, c.y_max[pixel], -c.y_min[pixel])
        factor = side * sign
        return normals * factor[:, None], sign * (bound - side * offsets)

    def _least(self, stage, index):
        """Least value over the input box of the part ``s C_i Gamma_k v``
        of rows (stage, mask index): the gains ``C_i Gamma_k`` are formed
        for these rows only, stage by stage in blocks (memory
        O(block N q))."""
        c, r, q, p = self.cond, self.r, self.q, self.p
        least = np.empty(stage.size)
        sign = np.where(index < p, 1.0, -1.0)
        block = max(1, 2**22 // max(1, self.nv))
        for k in np.unique(stage):
            at = np.flatnonzero(stage == k)
            width = (k + 1) * q
            gain = c.Gamma[k * r:(k + 1) * r, :width]
            for start in range(0, at.size, block):
                part = at[start:start + block]
                rows = sign[part, None] * c.C[index[part] % p]
                least[part] = first_stage_reach(rows @ gain, c.du_min[:width],
                                                c.du_max[:width])[0]
        return least

    def _excess_range(self, base, lower=None, upper=None):
        """Least and largest excess ``s C_i x_k - b_i`` of every row over
        the input box (default the QP's), each (N, 2 p), from the free
        response `base`; None for an infinite input bound.

        With ``m``, ``h`` the centre and half-width of the box, a row's
        range is its value at ``m`` plus or minus its spread
        ``sum_{d<=k} |C_i A^d B| h_{k-d}``: one product of the absolute
        Markov parameters with the half-widths stacked per stage
        (O(N^2 p q) for every row of every stage).
        """
        c = self.cond
        lower = c.du_min if lower is None else lower
        upper = c.du_max if upper is None else upper
        if not (np.isfinite(lower).all() and np.isfinite(upper).all()):
            return None
        return _RowRanges(self, base, lower, upper).ranges()

    def _markov_gains(self):
        """The pixel Markov parameters ``G_d = C A^d B`` in the layouts the
        row ranges and the pinning test multiply with, formed once per
        model and weights (:attr:`tables`): 'absolute' ``|G_d|`` as
        (p, N q) -- pixel-major, so that the rows of some pixels are read
        contiguously --, up to :data:`_COLUMN_TABLE_BYTES` also as
        'columns' (N q, p) -- so that the columns of some inputs' delays
        are --, 'markov' ``A^d B`` as (r, N q) (``G`` itself is never
        stored: ``C`` times it), and the positive and negative parts of
        the Hessian ``H``.

        'absolute' is single precision, each entry rounded up
        (:func:`_gain_tables`): every use of it bounds a row's range or
        an input's price from the outside, so an entry no smaller than
        ``|G_d|`` keeps every decision of the pinning test exact (a row or
        input within a relative 1e-7 of a decision is left undecided), and
        its passes read half the bytes (at 65,536 pixels it is 95 MB)."""
        if self.tables.get("gains") is None:
            c, N, r, q = self.cond, self.N, self.r, self.q
            # Gamma's first block column holds A^d B: one product with C.
            markov = np.ascontiguousarray(
                c.Gamma[:, :q].reshape(N, r, q).transpose(1, 0, 2)
            ).reshape(r, N * q)
            self.tables["gains"] = dict(
                _gain_tables(c.C, markov, _pixel_block(self.p)),
                markov=markov, H_positive=np.maximum(c.H, 0.0),
                H_negative=np.minimum(c.H, 0.0))
        return self.tables["gains"]

    def _box_spread(self, width):
        """The rows' spread over an input box of `width`, (N, p): half of
        ``sum_d |G_d| width_{k-d}``, bounded from above as every spread
        (:func:`_table_bound`; read-only, shared: no copy of 5 MB a step
        at 65,536 pixels).  The last width's is kept
        (in :attr:`tables`): the QP's own box has the same width every step
        and every target (a target or an offset-free re-centring moves
        it)."""
        last = self.tables.get("spread")
        if last is None or not np.array_equal(last[0], width):
            spread = _table_bound(_stacked_widths(width, self.N, self.q),
                                  self._markov_gains(),
                                  threads=self.cond.row_threads.threads) / 2
            spread.setflags(write=False)
            last = self.tables["spread"] = (width.copy(), spread)
        return last[1]

    def prepare(self):
        """Form the model's tables now (the Markov parameters', the spread
        over the input box, the single-precision rows) and the basis with
        every input free: the first hot or large-image step would (at
        65,536 pixels about 0.5 s and 0.1 s for the single rows; the
        basis, where a step without sets starts, 1.6-2 ms at N q = 360)."""
        self._single_rows()
        c = self.cond
        if np.isfinite(c.du_min).all() and np.isfinite(c.du_max).all():
            self._box_spread(c.du_max - c.du_min)
        self._basis(np.zeros(self.nv, dtype=np.int8))

    def _pinned(self, base, g, rho):
        """Inputs at a bound at the optimum whatever the others do, and
        the rows violated everywhere (or somewhere) in the box with them
        fixed.

        Input ``j``'s subgradient is ``(H v + g)_j + sum_i lambda_i a_ij``
        with ``lambda_i = rho`` for a row violated everywhere in the box,
        ``lambda_i`` in ``[0, rho]`` for one that may reach its bound, 0
        for the others.  When its least value over the box and the
        multipliers is positive, no optimality condition holds with ``v_j``
        above its lower bound: it sits there (and symmetrically at the
        upper).  With ``rho`` large, the rows violated everywhere pin most
        inputs that raise them (a hot start).  Fixing those shrinks the box,
        which may make more rows certain, so the test repeats until nothing
        changes.  Exact: a pinned input is at that bound at the unique
        optimum, the dual method may eliminate it for good.

        A smaller box only narrows a row's range: a row violated
        everywhere stays so, one satisfied everywhere too.  After the first
        round only the rows in between are followed (a tenth of the rows
        from the 100 x 100 pixel hot start, under a hundredth after the
        second round), their values and spreads updated by the inputs just
        fixed.

        Returns
        -------
        side : numpy.ndarray of int8, (N q,)
            -1 / +1 for the inputs pinned at their lower / upper bound.
        rows : PinnedRows or None
            The rows violated everywhere and somewhere in the box with the
            pinned inputs fixed (None for an infinite input bound: nothing
            pinned).
        """
        c, tol = self.cond, self.tolerance
        side = np.zeros(self.nv, dtype=np.int8)
        lower, upper = c.du_min.copy(), c.du_max.copy()
        if not (np.isfinite(lower).all() and np.isfinite(upper).all()):
            return side, None
        parts = _RowRanges(self, base, lower, upper)
        certain, undecided = parts.decided(tol)
        weights = self._cached_sums(certain)
        if not np.isfinite(rho):
            return side, PinnedRows(certain, certain | undecided, weights)
        undecided = _UndecidedRows(self, parts, _mask_rows(undecided))
        gains = self._markov_gains()
        # A row of stage k on side s (+1 upper, -1 lower) has a_ij =
        # s G_i for input j of stage b <= k (G = C A^(k-b) B), so
        # min(0, a_ij) = (s G_i - |G_i|) / 2 and max(0, a_ij) =
        # (s G_i + |G_i|) / 2: over a set of rows, the signed sum is
        # (w C) A^d B with w the rows' signs per pixel (O(N p r), low
        # rank), and only the absolute part needs the pixels' table, once
        # for both sides (the upper and lower rows' |a_ij| are equal).
        H_positive, H_negative = gains["H_positive"], gains["H_negative"]
        H_absolute = H_positive - H_negative
        # Each round pins an input or forms the undecided rows' sums (once):
        # a bound pins no input the sums would not, and fixing inputs only
        # raises the others' least prices (the test is monotone), so the
        # rounds end at the same pins either way.
        for _ in range(self.nv + 2):
            least_price, most_price = undecided.prices()
            linear = rho * (c.Gamma.T @ weights.ravel())
            low_gradient = (g + H_positive @ lower + H_negative @ upper + linear
                            + rho * least_price)
            # A margin for round-off in the sums (relative to their terms).
            size = (np.abs(g) + H_absolute
                    @ np.maximum(np.abs(lower), np.abs(upper))
                    + np.abs(linear) + rho * np.abs(least_price))
            open_ = (side == 0) & (lower < upper)
            if most_price is None:
                margin = 1e-9 * size + tol
                at_upper = np.zeros_like(open_)
            else:
                margin = 1e-9 * (size + rho * np.abs(most_price)) + tol
                high_gradient = (g + H_positive @ upper + H_negative @ lower
                                 + linear + rho * most_price)
                at_upper = open_ & (high_gradient < -margin)
            at_lower = open_ & (low_gradient > margin)
            at_upper &= ~at_lower
            if not (at_lower.any() or at_upper.any()):
                if undecided.tighten():
                    continue
                break
            side[at_lower], side[at_upper] = -1, 1
            upper[at_lower], lower[at_upper] = lower[at_lower], upper[at_upper]
            stage, column = undecided.narrow(lower, upper)
            certain[stage, column] = True
            weights = weights + self._row_sums(stage, column)
        possible = certain.copy()
        possible[undecided.stage, undecided.column] = undecided.most() > 0
        return side, PinnedRows(certain, possible, weights)

    def _mask_sums(self, mask):
        """:meth:`_row_sums` of the rows of an (N, 2 p) `mask`."""
        p = self.p
        if 16 * np.count_nonzero(mask) > self.N * p:
            # (No index arrays of half a million rows.)
            c = self.cond
            return _signed_row_sums(mask, c.C, c.row_threads.threads,
                                    C_rows=c._C_rows)
        return self._row_sums(*_mask_rows(mask))

    def _row_sums(self, stage, column, weight=None):
        """``sum w_i s_i C_i`` over rows (stage, column) of each stage,
        (N, r): the signed output rows (``s = +1`` upper, ``-1`` lower
        side), weighted by `weight` (default 1)."""
        p = self.p
        sign = np.where(column < p, 1.0, -1.0)
        if weight is not None:
            sign *= weight
        return _stage_sums(self.cond.C, stage, column % p, sign, self.N, 16,
                           threads=self.cond.row_threads.threads)

    def _linear_term(self, g, saturated, rho):
        """``g + rho * sum_saturated a_i``: the saturated rows' price."""
        if not saturated.any():
            return g.copy()
        return g + rho * (self.cond.Gamma.T @ self._cached_sums(saturated)
                          .ravel())

    def _cached_sums(self, rows):
        """:meth:`_row_sums` of the rows of an (N, 2 p) mask `rows` (the
        saturated ones, the certain ones), (N, r), from a recent mask's
        sums by the rows that changed when few did.

        The recent masks (:data:`_SUMS_KEPT`) are compared as they are and
        shifted one stage (a warm start's sets are the last solve's shifted,
        the last stage empty; a hot step's certain rows the last step's,
        its last stage much like the one before).  Consecutive calls' sets
        differ by a few rows, and the product with every row costs a full
        check.  At most `_SUMS_UPDATES` updates follow one product, so that
        their round-off stays at that of a few sums.
        """
        counts = _stage_counts(rows)
        # An update pays when it needs no product with every row.
        limit = rows.size // 32
        # (A stage changes by at least the change of its count: a lower
        # bound on each candidate's changed rows, by which most are ruled
        # out and the others compared in turn, until none can change fewer
        # than the best so far.  The first candidate under the limit is not
        # the best: at 65,536 pixels a hot step's certain rows are the last
        # step's with 11,900 rows changed, shifted one stage with 2,500.)
        candidates = []
        for index, (before, _, updates, before_counts) in enumerate(
                self._sums):
            if updates >= _SUMS_UPDATES:
                continue
            for shift, copy_last in ((0, False), (1, False), (1, True)):
                if shift and self.N == 1:
                    continue
                expected = before_counts
                if shift:
                    expected = np.append(before_counts[1:], before_counts[-1]
                                         if copy_last else 0)
                least = int(np.abs(counts - expected).sum())
                if least <= limit:
                    candidates.append((least, index, shift, copy_last))
        best = None
        for least, index, shift, copy_last in sorted(candidates):
            if best is not None and least >= best[0]:
                break
            before, sums, updates, _ = self._sums[index]
            mask, base = before, sums
            if shift:
                last = before[-1:] if copy_last else np.zeros_like(before[:1])
                mask = np.concatenate([before[1:], last])
                base = np.concatenate([sums[1:], sums[-1:] if copy_last
                                       else np.zeros_like(sums[:1])])
            changed = rows != mask
            count = np.count_nonzero(changed)
            if count <= limit and (best is None or count < best[0]):
                best = (count, changed, base, updates, index)
        if best is not None:
            _, changed, base, updates, index = best
            stage, column = _mask_rows(changed)
            joining = rows[stage, column]
            result = base + self._row_sums(stage, column,
                                           np.where(joining, 1.0, -1.0))
            self._remember_sums(rows, result, updates + 1, index)
            return result
        result = self._mask_sums(rows)
        self._remember_sums(rows, result, 0)
        return result

    def _remember_sums(self, rows, sums, updates=0, replaces=None):
        """Keep `sums` of the mask `rows` among the recent ones (in place of
        entry `replaces`, whose update they are, else of the oldest)."""
        entry = (rows.copy(), sums, updates, _stage_counts(rows))
        if replaces is not None:
            del self._sums[replaces]
        self._sums.insert(0, entry)
        del self._sums[_SUMS_KEPT:]

    # ------------------------------------------------------------- solve
    def solve(self, dx0, rho=np.inf, hot=False):
        """The optimum from `dx0` (hard QP for ``rho = inf``), or None
        (:attr:`reason` says why: 'infeasible', 'iterations').

        `hot`: the first stage misses a bound whatever ``u_0`` does (the
        caller knows).  After a solve that locked ten times the rows that
        count as many (:meth:`_SolveState.many_violated`), a hot step locks
        and guesses without counting them first (a check of every row
        fewer: 13 ms at 65,536 pixels).  Fewer locked rows (the reference
        plate's hot start) are counted: forcing the lock there as the plate
        leaves its bound cost 300-900 pivots a step.

        Such a step's guess factors sets of its own, so the last sets are
        not made dual feasible first: the guess starts from the last
        optimum's inputs, shifted one stage (:meth:`_SolveState.warm_start`
        with `inputs`), not from the exact solution of its shifted sets
        (whose factorisation, 2.1 ms a step at 65,536 pixels, only gave that
        start).  Measured on the hot start, fresh controllers in one
        process in alternating order, medians of 15 steps: 65,536 pixels
        35.3-40.7 -> 33.6-37.5 ms, the same pivots; 10,000 pixels
        17.1-20.8 -> 15.7-16.0 ms in one run, 16.9-17.5 -> 16.5-17.1 ms in
        another, its later steps 175 pivots against 211.  Objectives equal
        to 9e-16."""
        self.reason = None
        try:
            return self._solve(dx0, rho, hot)
        except np.linalg.LinAlgError as error:
            self.reason = f"numerical: {error}"
            self.forget()
            return None

    def free_response(self, dx0):
        """The stacked states ``Phi dx_0 + D`` with every input at its
        target value (N r,)."""
        c = self.cond
        return c.Phi @ dx0 + c.D

    def box_centre_states(self, base, lower=None, upper=None):
        """The states (N, r) with the inputs at the centre of the box
        ``[lower, upper]`` (default the input bounds') from the free
        response `base`: the pinning test's first centres."""
        c = self.cond
        lower = c.du_min if lower is None else lower
        upper = c.du_max if upper is None else upper
        return (base + self._centre_response(lower, upper)).reshape(self.N,
                                                                   self.r)

    def _centre_response(self, lower, upper):
        """``Gamma (lower + upper) / 2``, remembered for the last box (the
        input bounds': the same every step of a target; each step forms
        the centres twice, for the prefetch and the test, 0.25 ms each at
        N q = 360 and r = 205)."""
        c, last = self.cond, self._centre
        if (last is None or last[0] is not c.Gamma
                or not np.array_equal(last[1], lower)
                or not np.array_equal(last[2], upper)):
            last = self._centre = (c.Gamma, lower.copy(), upper.copy(),
                                   c.Gamma @ ((lower + upper) / 2))
        return last[3]

    def _solve(self, dx0, rho, hot=False):
        c = self.cond
        base = self.free_response(dx0)
        g = c.G @ base
        s = _SolveState(self, base, g, rho)
        forced = s.soft and hot and self._locked_last > 10 * s.many_rows
        s.warm_start(self._warm_side, self._warm_rows, self._saturated,
                     shift=not self._repeats(dx0, rho),
                     inputs=self._last_inputs if forced else None)
        bulk = forced or (s.soft and s.many_violated())
        self._locked_last = 0
        if bulk:
            changed = s.lock_certain()
            self._locked_last = int(np.count_nonzero(s.locked))
            if s.locked.any() and _penalty_newton.ROUNDS > 0:
                # Rows violated whatever the inputs do: a hot start, whose
                # optimum saturates thousands more (the guess finds them
                # at once, and its sets are factored once, here).  Far
                # from a target but feasible, most violated rows end on
                # their bound, not saturated: no guess there.
                s.presaturate()
            elif changed:
                s.lock_certain_factor()
        s.factor_warm_sets()
        checks = 0
        iterations = 0
        while True:
            entry = s.most_violated()
            if entry is None:
                # Every row checked; when none is violated, once more from
                # the exact solution of the sets (no drift of the updates).
                checks += 1
                if s.fill_pool():
                    continue
                if s.is_exact:
                    break
                s.exact()
                checks += 1
                if not s.fill_pool():
                    break
                continue
            s.is_exact = False
            used = self._pivot(s, entry, rho, self.max_iterations - iterations)
            if used is None:
                return None
            iterations += used
        solution = s.result(dx0, iterations, checks)
        self._warm_side, self._warm_rows = s.warm_sets()
        self._saturated = s.saturated.copy()
        self._last_inputs = s.v.copy()
        self._solved = (np.array(dx0, dtype=float), rho)
        return solution

    def _repeats(self, dx0, rho):
        """True when `dx0` is the last solve's initial state to within
        1e3 tolerances (and `rho` its penalty): its sets, unshifted, are
        then the optimum's or next to it.

        A loop whose state does not move (its optimal plan is no input at
        all: measured on the reference physics at 160 x 160 pixels from the
        zero field, whose model's heater responses dip below the ambient
        lower bound) solves the same QP every step; the sets shifted one
        stage are another plan's and took 13,000-20,000 pivots a step
        (2.4-5 s), unshifted none.
        """
        if self._solved is None or self._solved[1] != rho:
            return False
        return bool(np.max(np.abs(dx0 - self._solved[0]), initial=0.0)
                    <= 1e3 * self.tolerance)

    def _pivot(self, s, entry, rho, budget):
        """Goldfarb-Idnani's step for one violated constraint: raise its
        multiplier until it holds (full step: it joins), it saturates (soft
        rows), or an active multiplier reaches 0 or its cap (that
        constraint leaves, and the raise goes on).  Returns the iterations
        used, None on failure (:attr:`reason`)."""
        kind, normal, rhs, violation = entry
        cap_new = rho if kind[0] == 1 else np.inf
        mu_new = 0.0
        normal_free, normal_fixed = normal[s.free], normal[s.fixed]
        for iteration in range(1, budget + 1):
            factor, m = s.factor, s.factor.m
            d = factor.project(normal_free)
            tail_squared = float(d[m:] @ d[m:])
            dependent = tail_squared <= _DEPENDENT ** 2 * max(float(d @ d), 1e-300)
            # Dependent: no primal move, only the multipliers shift.
            z_free, step = factor.split(d, primal=not dependent)
            full = np.inf if dependent else violation / tail_squared
            fixed_step = -s.fixed_sign * (
                (normal_fixed if dependent
                 else s.H_fixed_free @ z_free + normal_fixed)
                + s.normals_fixed[:m].T @ step)
            # The step lengths at which a multiplier reaches 0 or its cap
            # (general constraints) or 0 (fixed inputs; pinned ones stay).
            dual = release = np.inf
            general = released = -1
            # (Masked divisions in place: a pivot is tens of small array
            # operations, each gather and scatter costs a few microseconds.)
            if m:
                limits = np.full(m, np.inf)
                np.divide(s.mu, -step, out=limits, where=step < 0)
                np.divide(s.caps - s.mu, step, out=limits, where=step > 0)
                general = int(np.argmin(limits))
                dual = limits[general]
            falling = (fixed_step < 0) & ~s.fixed_pinned
            if falling.any():
                fixed_limits = np.full(fixed_step.size, np.inf)
                np.divide(s.mu_fixed, -fixed_step, out=fixed_limits, where=falling)
                released = int(np.argmin(fixed_limits))
                release = fixed_limits[released]
            saturation = cap_new - mu_new
            t = min(full, dual, release, saturation)
            if not np.isfinite(t):
                # A violated row in the span of the active set, no
                # multiplier to lower: the hard QP has no solution.
                self.reason = "infeasible"
                return None
            t = max(t, 0.0)
            s.v[s.free] += t * z_free
            if not dependent:
                violation -= t * tail_squared
            s.mu = s.mu + t * step
            s.mu_fixed = s.mu_fixed + t * fixed_step
            mu_new += t
            if t == full:
                s.add(kind, normal, rhs, mu_new, d)
                return iteration
            if saturation < min(dual, release):
                s.saturate(kind, normal)
                return iteration
            if release <= dual:
                s.release(released)
                normal_free, normal_fixed = normal[s.free], normal[s.fixed]
            else:
                s.remove(general, at_cap=step[general] > 0)
        self.reason = "iterations"
        return None


def _stage_sums(table, stage, pixel, weight, N, dense_from, delays=None,
                upper=True, threads=None):
    """``sum_i w_i table[pixel_i]`` over the rows i of each stage, (N,
    columns of `table`): `table` holds a row per pixel (``C``, ``|G|``),
    `weight` the rows' weights (None: 1).

    From ``1 / dense_from`` of the N p rows on, one dense product of the
    counts per stage and pixel (a gather copies a table row per row; with
    a double `table`, ``C``, on the caller's `threads` when large); else a
    gather per stage.  With `delays` (``q``: the table's columns are N
    blocks of q, ``G_d`` for the delays d = 0 .. N - 1), stage k's sums
    are formed for its delays ``d <= k`` only, the others left 0: a stage-k
    row is reached by the inputs of stages ``k - d >= 0`` alone (55 % of
    the products at N = 10).

    A single-precision `table` (the nonnegative ``|G|``, no weights) is
    summed in double precision along a gather; its dense product is in
    single precision (half the bytes read, the pass that dominates a hot
    step at 25,600 pixels and more), by blocks of ``_TABLE_BLOCK`` pixels
    whose sums of nonnegative terms are within ``gamma = n u / (1 - n u)``
    relative of their exact values in any order of summation: the result
    is the bound above (`upper`) or below by that much, never the
    rounded sum."""
    p = table.shape[0]
    sums = np.zeros((N, table.shape[1]))
    if not stage.size:
        return sums
    if dense_from * stage.size > N * p:
        counts = np.bincount(stage * p + pixel, weights=weight,
                             minlength=N * p).reshape(N, p)
        if delays is None:
            # (A product with every row of the table: on `threads` when
            # large, :func:`~._layout._all_rows_product`.)
            return _all_rows_product(counts.astype(float, copy=False), table,
                                     threads)
        # (Counts of rows per pixel for the |G| table: small integers,
        # exact in single precision too.)
        return _counts_times_table(counts.astype(table.dtype), table, delays,
                                   upper)
    if (np.diff(stage) < 0).any():
        order = np.argsort(stage, kind="stable")
        stage, pixel = stage[order], pixel[order]
        weight = None if weight is None else weight[order]
    # Stage-major rows (a mask's order): each stage's are a slice.
    bounds = np.searchsorted(stage, np.arange(N + 1))
    for k in np.flatnonzero(np.diff(bounds)):
        width = table.shape[1] if delays is None else (k + 1) * delays
        columns = slice(width)
        for part in _row_blocks(bounds[k + 1] - bounds[k],
                                width * table.itemsize):
            at = slice(bounds[k] + part.start, bounds[k] + part.stop)
            rows = table[pixel[at], columns]
            sums[k, columns] += (rows.sum(axis=0, dtype=np.float64)
                                 if weight is None else weight[at] @ rows)
    return sums


def _counts_times_table(counts, table, delays, upper):
    """``counts @ table`` over the delays each stage reaches
    (:func:`_stage_sums`' dense product, both of the table's precision,
    nonnegative): in single precision a bound above (`upper`) or below."""
    N, p = counts.shape
    sums = np.zeros((N, table.shape[1]))
    for start in range(0, p, _TABLE_BLOCK):
        part = table[start:start + _TABLE_BLOCK]
        weights = counts[:, start:start + _TABLE_BLOCK]
        for d in range(N):
            block = slice(d * delays, (d + 1) * delays)
            sums[d:, block] += weights[d:] @ part[:, block]
    if table.dtype != np.float32:
        return sums          # (double: its round-off, as every product here)
    terms = min(p, _TABLE_BLOCK)
    gamma = terms * _SINGLE_UNIT / (1.0 - terms * _SINGLE_UNIT)
    # (The blocks' double-precision total adds round-off of 1e-16 relative,
    # as every double product here.)
    return sums / (1.0 - gamma) if upper else sums / (1.0 + gamma)


def _pixel_block(p):
    """Pixels per block of :func:`_gain_tables`' block bound: the least
    power of two making at most :data:`_PIXEL_BLOCKS` blocks (it divides
    :data:`_TABLE_BLOCK`, the table's own blocks)."""
    block = 1
    while block * _PIXEL_BLOCKS < p and block < _TABLE_BLOCK:
        block *= 2
    return block


def _gain_tables(C, markov, block):
    """The pixel Markov parameters ``G = C markov`` (p, N q) as the pinning
    test reads them, from one pass by blocks of pixels (no double
    temporary of the table's size):

    - 'absolute': ``|G|`` in single precision, every entry rounded up to
      the next representable value (no smaller than the double one); in
      double precision when an entry is beyond single precision's range
      (an unstable model over a long horizon: its bounds would be
      infinite, and an infinite entry times a zero width is not a bound);
    - 'block_negative': over blocks of `block` consecutive pixels (the
      last one shorter), the least ``min(0, G)`` of each column, a row per
      column (N q, ceil(p / block)), double.  A sum of rows' ``min(0, G)``
      is no less than their blocks' entries summed: images' pixels are
      numbered row by row, and neighbours' Markov parameters are close.
      (A row per column: its product with the blocks' counts of the N
      stages took 0.52 against 0.93 ms the other way round at 2,048
      blocks, 0.32 against 0.47 at 1,250);
    - 'largest': the largest entry of 'absolute' (the range test of
      :func:`_table_bound`), 'row_sum' the largest sum of a row's
      (:meth:`_SolveState._in_box`: how far a row moves when the inputs
      leave a box by round-off);
    - 'columns': 'absolute' column-major (N q, p), when single precision
      and at most :data:`_COLUMN_TABLE_BYTES` (at 65,536 pixels and
      N q = 360 it is 94 MB: not kept).
    """
    p = C.shape[0]
    table = np.empty((p, markov.shape[1]), dtype=np.float32)
    block_negative = np.empty((-(-p // block), markov.shape[1]))
    largest = float(np.finfo(np.float32).max)
    single, most, row_sum = True, 0.0, 0.0
    for start in range(0, p, _TABLE_BLOCK):
        gains = C[start:start + _TABLE_BLOCK] @ markov
        # Whole blocks by the least of their pixels at each offset (a
        # reduceat along the pixels took ten times as long); a chunk holds
        # whole blocks but for the last.
        whole = gains.shape[0] // block
        first = start // block
        blocks = gains[:whole * block].reshape(whole, block, gains.shape[1])
        least = np.minimum(blocks[:, 0], 0.0)
        for offset in range(1, block):
            np.minimum(least, blocks[:, offset], out=least)
        block_negative[first:first + whole] = least
        if whole * block < gains.shape[0]:
            block_negative[first + whole] = np.minimum(
                gains[whole * block:].min(axis=0), 0.0)
        exact = np.abs(gains)
        most = max(most, float(exact.max(initial=0.0)))
        row_sum = max(row_sum, float(exact.sum(axis=1).max(initial=0.0)))
        single = single and most < largest
        if single:
            rounded = exact.astype(np.float32)
            # Up to the next float where rounding went below: for these
            # nonnegative finite values the next bit pattern (np.nextafter
            # on the masked entries took 25 times as long: 11.6 against
            # 0.44 ms for 2,500 pixels).
            bits = rounded.view(np.uint32)
            bits += rounded < exact
            table[start:start + _TABLE_BLOCK] = rounded
    if not single:
        table = np.abs(C @ markov)
    gains = {"absolute": table,
             "block_negative": np.ascontiguousarray(block_negative.T),
             "largest": most, "row_sum": row_sum}
    if table.dtype == np.float32 and table.nbytes <= _COLUMN_TABLE_BYTES:
        gains["columns"] = np.ascontiguousarray(table.T)
    return gains


def _table_times(left, table):
    """``left @ table.T`` in double precision, (rows of `left`, p), a
    single-precision `table` converted block by block (a block of pixels
    at a time: no double copy of the table)."""
    p = table.shape[0]
    out = np.empty((left.shape[0], p))
    for start in range(0, p, _TABLE_BLOCK):
        part = table[start:start + _TABLE_BLOCK]
        out[:, start:start + _TABLE_BLOCK] = left @ part.astype(
            np.float64, copy=False).T
    return out


def _table_bound(weights, gains, up=True, columns=None, threads=None):
    """A bound from above (`up`) or below on ``weights @ table.T``,
    (rows of `weights`, p), for nonnegative `weights` and the
    nonnegative ``|G|`` table of `gains` (:func:`_gain_tables`: its
    'absolute' and 'largest' entry), by one single-precision product
    (with `columns`, of those columns only: the weights are zero in the
    others).

    With the weights rounded to single precision, a sum of ``K``
    nonnegative products is within ``gamma_{K+1}`` of its exact value
    relative to itself, in any order (BLAS' blocking and FMA included;
    ``gamma_n = n u / (1 - n u)``, u = 2^-24), plus ``2^-150 (1 + g)`` a
    term for underflow (g the largest entry).  So ``1 + 2 gamma_{K+2}``
    times the computed sum (one more term for the double product's
    rounding), plus ``K 2^-149 (1 + g)``, bounds it
    from above, ``1 - 2 gamma_{K+2}`` times it less those from below (at
    K = 360 a relative 8.6e-5: a spread that much wider leaves a row
    undecided that sat within it of a decision).  A column whose weights
    are all zero adds nothing, so the column-major copy of the table
    (its 'columns', when kept) serves a subset by contiguous rows: the
    spreads' updates from a 10,000-pixel hot start took 11-12 ms by
    converting the pixel-major table's blocks to double, and 1.6-3 ms so.
    A double table (entries beyond single precision) or a product that
    could leave single precision's range is the double product.  On
    `threads` when large (:func:`~._layout._all_rows_product`).
    """
    table = gains["absolute"]
    K = table.shape[1]
    largest = float(weights.max(initial=0.0))
    if (table.dtype != np.float32 or not largest < _SINGLE_RANGE
            or largest * K * gains["largest"] >= _SINGLE_RANGE):
        return _table_times(weights, table)
    if (columns is not None and "columns" in gains
            and columns.size < _COLUMN_SHARE * K):
        K = columns.size
        single = _all_rows_product(weights[:, columns].astype(np.float32),
                                   gains["columns"][columns], threads)
    else:
        single = _all_rows_product(weights.astype(np.float32), table.T,
                                   threads)
    terms = K + 2
    gamma = 2 * terms * _SINGLE_UNIT / (1.0 - terms * _SINGLE_UNIT)
    # (A weight below single precision's range is lost by at most
    # 2^-150, times an entry.)
    underflow = K * 2.0 ** -149 * (1.0 + gains["largest"])
    # (In double precision: a Python float times a float32 array stays
    # float32 and would round the bound.)
    bound = np.multiply(single, 1.0 + gamma if up else 1.0 - gamma,
                        dtype=np.float64)
    if up:
        bound += underflow
        return bound
    bound -= underflow
    return np.maximum(bound, 0.0, out=bound)


def _stacked_widths(width, N, q):
    """``S[k, (d, j)] = width_{k-d, j}`` (zero for d > k), (N, N q): the
    input widths that reach stage ``k`` through ``G_d``."""
    width = width.reshape(N, q)
    shifted = np.zeros((N, N, q))
    for k in range(N):
        shifted[k, :k + 1] = width[k::-1]
    return shifted.reshape(N, N * q)


def _by_input_stage(part, N, q):
    """Sum a per-(row stage k, delay d) table (N, N q) onto the input
    stages ``b = k - d``: entry ``(b, j)`` of the result (flattened N q)."""
    part = part.reshape(N, N, q)
    total = np.zeros((N, q))
    for k in range(N):
        total[:k + 1] += part[k, k::-1]
    return total.ravel()


@dataclasses.dataclass
class PinnedRows:
    """The rows of :meth:`_DualActiveSetQP._pinned`'s box (pinned inputs
    fixed), each (N, 2 p) bool: `certain` violated everywhere in it,
    `possible` somewhere; `weights` (N, r) the certain rows' signed output
    rows summed per stage (their penalty's linear part)."""

    certain: np.ndarray
    possible: np.ndarray
    weights: np.ndarray


class _UndecidedRows:
    """The rows of a pinning test neither violated nor satisfied everywhere
    in its box (stage, column of (N, 2 p)), their values at the box's
    centre and spreads, and their sums in the input prices: the signed
    output rows (N, r) and the absolute Markov parameters (N, N q).

    A narrower box decides some of them; only the rest are followed.
    While they are many, the whole table of centres and spreads is
    updated (one product each); once few, only theirs (gathers).

    The first box's rows are many (20,000 of the 200,000 at 10,000 pixels
    from a hot start) and the first narrowing decides most (all but 750):
    their sums (3 ms there) would serve one round.  So while more than the
    pixel blocks, the first round prices them by their blocks' bound
    (:meth:`prices`), and the sums are formed for the rows the narrowing
    leaves.
    """

    def __init__(self, qp, parts, rows):
        self.qp, self.parts = qp, parts
        self.stage, self.column = rows
        if (np.diff(self.stage) < 0).any():
            # (Stage-major, as a mask's entries come: narrow slices them.)
            order = np.argsort(self.stage, kind="stable")
            self.stage, self.column = self.stage[order], self.column[order]
        p = qp.p
        self.pixel = self.column % p
        c = qp.cond
        upper = self.column < p
        self.sign = np.where(upper, 1.0, -1.0)
        self.bound = np.where(upper, c.y_max[self.pixel], -c.y_min[self.pixel])
        self.centre = parts.centre[self.stage, self.pixel].astype(np.float64)
        # The centres' error bound (single precision), part of their
        # spreads: added again to a spread formed afresh.
        self.error = (np.zeros(self.stage.size) if parts.error is None
                      else parts.error.at(self.stage, self.pixel))
        self.spread = parts.spread[self.stage, self.pixel] + self.error
        self.whole = True            # parts' tables are kept up to date
        self.gains = qp._markov_gains()
        self.block = _pixel_block(p)
        self.blocks = self.gains["block_negative"].shape[1]
        self.sums = None             # (signed, absolute) once formed
        if self.stage.size <= self.blocks:
            self.tighten()

    def tighten(self):
        """Price them by their own sums from now on; False if they already
        were."""
        if self.sums is not None:
            return False
        self.sums = (self.qp._row_sums(self.stage, self.column),
                     self._absolute_sums(self.stage, self.pixel))
        return True

    def prices(self):
        """Bounds on their parts of the input prices, each (N q):
        ``sum_i min(0, a_ij)`` from below and ``sum_i max(0, a_ij)`` from
        above.  Before their sums are formed (:meth:`tighten`) the second
        is None (no input is tested at its upper bound then: a hot start's
        inputs go to their lower one) and the first is bounded by blocks:
        ``min(0, s G) = G^-`` on an upper row (s = +1) and ``G^- - G`` on a
        lower one (``G^- = min(0, G)``), the negative parts no less than
        their blocks' least, the lower rows' ``G`` summed exactly, low rank
        (their output rows times ``A^d B``)."""
        qp = self.qp
        N, q = qp.N, qp.q
        markov = self.gains["markov"]
        if self.sums is None:
            counts = np.bincount(
                self.stage * self.blocks + self.pixel // self.block,
                minlength=N * self.blocks)
            least = (self.gains["block_negative"]
                     @ counts.reshape(N, self.blocks).T.astype(float)).T
            lower = self.column >= qp.p
            if lower.any():
                # (_row_sums signs a lower row -1: this adds -sum_L G.)
                least += qp._row_sums(self.stage[lower],
                                      self.column[lower]) @ markov
            return _by_input_stage(least, N, q), None
        signed, absolute = self.sums
        signed = signed @ markov
        return (_by_input_stage((signed - absolute) / 2, N, q),
                _by_input_stage((signed + absolute) / 2, N, q))

    def _absolute_sums(self, stage, pixel, upper=True):
        """``sum |G_i|`` per stage over rows at (stage, pixel), (N, N q):
        a bound above (`upper`) or below (:func:`_stage_sums`)."""
        qp = self.qp
        return _stage_sums(self.gains["absolute"], stage, pixel, None, qp.N,
                           8, delays=qp.q, upper=upper)

    def values(self):
        """Their excess at the box's centre."""
        return self.sign * self.centre - self.bound

    def most(self):
        """Their largest excess over the box."""
        return self.values() + self.spread

    def narrow(self, lower, upper):
        """Move to the box ``[lower, upper]`` inside the current one; the
        rows it decides leave.  Returns the (stage, column) of those now
        violated everywhere."""
        qp, parts = self.qp, self.parts
        N, q = qp.N, qp.q
        shrink = _stacked_widths((upper - lower) - (parts.upper - parts.lower),
                                 N, q)
        widths = _stacked_widths(upper - lower, N, q)
        if self.whole and self._gathers_cheaper(shrink, widths):
            self.whole = False
        if self.whole:
            parts.narrow(lower, upper)
            self.centre = parts.centre[self.stage, self.pixel]
            self.spread = parts.spread[self.stage, self.pixel] + self.error
        else:
            self._narrow_spreads(shrink, widths)
            self._move_centres(lower, upper)
            parts.lower, parts.upper = lower.copy(), upper.copy()
        return self._leave(self.spread)

    def _gathers_cheaper(self, shrink, widths):
        """True when their own entries of ``|G|`` (a gather each, per
        stage those of the inputs just fixed or, afresh, of those still
        free) cost less than the whole tables' update: a product with the
        table's columns of those inputs (:func:`_table_bound`; all of
        them without the column-major copy) and one with ``C`` for the
        centres.  A gathered entry costs about four of a product's (at
        10,000 pixels from a hot start the first narrowing's 0.8-2.3
        million entries took 5.8-10 ms gathered, 3-5 ms as the tables'
        update, and later ones' thousands 0.2-0.8 ms against 1-1.4 ms)."""
        qp = self.qp
        bounds = np.searchsorted(self.stage, np.arange(qp.N + 1))
        needed = np.minimum(np.count_nonzero(shrink, axis=1),
                            np.count_nonzero(widths, axis=1))
        gathered = int(np.diff(bounds) @ needed)
        columns = min(np.count_nonzero(shrink.any(axis=0)),
                      np.count_nonzero(widths.any(axis=0)))
        if "columns" not in self.gains:
            columns = shrink.shape[1]
        return _GATHER_COST * gathered < qp.p * (columns + qp.r)

    def _move_centres(self, lower, upper):
        """Their values at the centre of the box ``[lower, upper]`` (from
        that of the box followed, :attr:`parts`' bounds)."""
        qp, parts = self.qp, self.parts
        N, r, p = qp.N, qp.r, qp.p
        move = ((lower + upper) - (parts.lower + parts.upper)) / 2
        moved = (qp.cond.Gamma @ move).reshape(N, r)
        if 8 * self.stage.size > N * p:
            # Many rows: every pixel's move (one product), theirs taken.
            self.centre = self.centre + _all_rows_product(
                moved, qp.cond._C_rows, qp.cond.row_threads.threads)[
                    self.stage, self.pixel]
            return
        # (The rows are stage-major, a mask's order kept by the subsets
        # taken since.)
        self.centre = self.centre + _gathered_outputs(qp.cond.C, self.stage,
                                                      self.pixel, moved)

    def _narrow_spreads(self, shrink, widths):
        """Their spreads over the box narrowed by `shrink` (stacked per
        stage, :func:`_stacked_widths`; at most 0) to `widths`, from their
        own entries of |G| (flat (p, N q): its entries at (pixel, column)
        by one take, half the time of an open-mesh index)."""
        absolute = self.gains["absolute"].reshape(-1)
        width = widths.shape[1]
        self.spread = self.spread.copy()
        bounds = np.searchsorted(self.stage, np.arange(self.qp.N + 1))
        for k in np.flatnonzero(shrink.any(axis=1)):
            at = slice(bounds[k], bounds[k + 1])
            if at.start == at.stop:
                continue
            update = np.flatnonzero(shrink[k])
            free = np.flatnonzero(widths[k])
            # Afresh over the free inputs when they are fewer (exact).
            columns, afresh = ((free, True) if free.size < update.size
                               else (update, False))
            entries = np.take(absolute, self.pixel[at, None] * width
                              + columns[None, :])
            if afresh:
                self.spread[at] = (entries @ widths[k, columns] / 2
                                   + self.error[at])
            else:
                self.spread[at] += entries @ shrink[k, columns] / 2

    def _leave(self, spread):
        """Drop the rows their `spread` decides; returns the (stage,
        column) of those violated everywhere."""
        qp, tol = self.qp, self.qp.tolerance
        values = self.values()
        certain = values - spread > tol
        leaving = certain | (values + spread <= -tol)
        decided = (self.stage[certain], self.column[certain])
        if not leaving.any():
            return decided
        keep = ~leaving
        # Most rows left: the sums of the rest afresh (cheaper, exact).
        afresh = (self.sums is None
                  or 2 * np.count_nonzero(leaving) > leaving.size)
        if not afresh:
            gone = (self.stage[leaving], self.column[leaving])
            signed, absolute = self.sums
            # (Less a bound below: the rest's sums stay bounded above.)
            self.sums = (signed - qp._row_sums(*gone),
                         absolute - self._absolute_sums(
                             gone[0], self.pixel[leaving], upper=False))
        for name in ("stage", "column", "pixel", "sign", "bound", "centre",
                     "spread", "error"):
            setattr(self, name, getattr(self, name)[keep])
        if afresh:
            self.sums = None
            self.tighten()
        return decided


class _RowRanges:
    """Every row's value at the centre of an input box and its spread
    over the box (:meth:`_DualActiveSetQP._excess_range`), narrowed in
    place when inputs get fixed (only their columns are multiplied
    again).

    A large image's centres are a single-precision product
    (:class:`~._layout.SingleRows`, kept in single precision): their
    error bound (`error`, a :class:`~._layout.SingleError`; None: exact)
    is added to every spread where it is read (:meth:`decided`,
    :meth:`ranges`, the undecided rows' own), so the ranges stay outer
    bounds (a row is decided only when it is decided whatever the error);
    `spread` itself is the box's (no table of the bound: two passes over
    the rows and 5 MB a step at 65,536 pixels)."""

    def __init__(self, qp, base, lower, upper):
        self.qp, self.base = qp, base
        self.lower, self.upper = lower.copy(), upper.copy()
        c = qp.cond
        self.spread = qp._box_spread(self.upper - self.lower)
        states = qp.box_centre_states(base, lower, upper)
        single = qp._single_rows()
        pair = (None if single is None
                else single.outputs(states, c.row_threads.threads))
        if pair is None:
            self.centre = _all_rows_product(states, c._C_rows,      # (N, p)
                                            c.row_threads.threads)
            self.error = None
        else:
            self.centre, self.error = pair

    def narrow(self, lower, upper):
        """Move to the box ``[lower, upper]`` inside the current one."""
        qp, c = self.qp, self.qp.cond
        N, r = qp.N, qp.r
        shrink = _stacked_widths((upper - lower) - (self.upper - self.lower),
                                 N, qp.q)
        widths = _stacked_widths(upper - lower, N, qp.q)
        columns = np.flatnonzero(shrink.any(axis=0))
        free = np.flatnonzero(widths.any(axis=0))
        gains = qp._markov_gains()
        # Bounds of single-precision products (:func:`_table_bound`), so
        # the spreads stay outer bounds: afresh from above, a shrink from
        # below.
        if free.size < columns.size:
            # Afresh over the inputs still free when they are fewer than
            # those just fixed (a hot start's first round fixes most
            # inputs: at 10,000 pixels 150 columns of 360, not 345).
            self.spread = _table_bound(widths, gains, columns=free,
                                       threads=c.row_threads.threads) / 2
        elif columns.size:
            # (Not in place: the spread may be the box's, kept.)
            self.spread = self.spread - _table_bound(
                -shrink, gains, up=False, columns=columns,
                threads=c.row_threads.threads) / 2
        move = ((lower + upper) - (self.lower + self.upper)) / 2
        # (Not in place: a single-precision centre becomes double.)
        self.centre = self.centre + _all_rows_product(
            (c.Gamma @ move).reshape(N, r), c._C_rows, c.row_threads.threads)
        self.lower, self.upper = lower.copy(), upper.copy()

    def ranges(self):
        """``(least, most)`` excess of every row, each (N, 2 p)."""
        c, p = self.qp.cond, self.qp.p
        shape = (self.centre.shape[0], 2 * p)
        least, most = np.empty(shape), np.empty(shape)
        # In place (no temporaries of the tables' size).
        with np.errstate(invalid="ignore"):      # inf - inf: no bound
            np.subtract(self.centre, c.y_max, out=most[:, :p])
            np.subtract(c.y_min, self.centre, out=most[:, p:])
        spread = (self.spread if self.error is None
                  else self.spread + self.error.table())
        np.subtract(most[:, :p], spread, out=least[:, :p])
        np.subtract(most[:, p:], spread, out=least[:, p:])
        most[:, :p] += spread
        most[:, p:] += spread
        return least, most

    def decided(self, tol):
        """``(certain, undecided)`` (N, 2 p) masks: the rows whose least
        excess exceeds `tol` (violated everywhere), and the others whose
        largest exceeds ``-tol`` -- :meth:`ranges` compared, by fewer passes
        over the rows: the value at the centre against ``spread + tol``,
        and its magnitude (a row with no bound is -inf: neither).

        Stage by stage into two reused rows: an (N, p) temporary is
        written to fresh pages every time, and at 65,536 pixels the masks
        took 7.1 ms from whole tables against 1.4 ms by stages (micro-
        benchmark; 2.3 ms in a hot step, where the allocator reused
        some)."""
        c, p = self.qp.cond, self.qp.p
        shape = (self.centre.shape[0], 2 * p)
        certain, undecided = np.empty(shape, bool), np.empty(shape, bool)
        value, limit = np.empty(p), np.empty(p)
        with np.errstate(invalid="ignore"):      # inf - inf: no bound
            for k in range(shape[0]):
                if self.error is None:
                    np.add(self.spread[k], tol, out=limit)
                else:
                    # (The centres' bound, stage k's row of the table.)
                    np.multiply(self.error.pixel, self.error.stage[k],
                                out=limit)
                    limit += self.spread[k]
                    limit += tol
                centre = self.centre[k]
                for side, minuend, subtrahend in (
                        (slice(None, p), centre, c.y_max),
                        (slice(p, None), c.y_min, centre)):
                    np.subtract(minuend, subtrahend, out=value)
                    np.greater(value, limit, out=certain[k, side])
                    np.abs(value, out=value)
                    np.less_equal(value, limit, out=undecided[k, side])
        return certain, undecided


class _SolveState:
    """The sets and iterates of one :meth:`_DualActiveSetQP.solve`."""

    def __init__(self, qp, base, g, rho):
        self.qp, self.base, self.g, self.rho = qp, base, g, rho
        c = qp.cond
        self.N, self.p, self.nv = qp.N, qp.p, qp.nv
        self.upper, self.lower = c.du_max, c.du_min
        bounds = np.concatenate([c.y_max, -c.y_min])
        self.finite = np.broadcast_to(np.isfinite(bounds), (self.N, 2 * self.p))
        self.soft = bool(np.isfinite(rho))
        self.pool = None
        self.locked = np.zeros((self.N, 2 * self.p), dtype=bool)
        self.row_subset = None
        # Inputs at a bound at the optimum for certain (`_pinned`): fixed in
        # every basis, never released.
        self.pinned = np.zeros(self.nv, dtype=np.int8)
        self.box = None
        self._price = None
        self.is_exact, self.checked = False, None
        # A warm start's sets not factored yet (warm_start with inputs).
        self._unfactored = None

    def rows_at_v(self):
        """``(X, excess, outputs)`` at the current ``v``."""
        return self.rows_at(self.v)

    def rows_at(self, v):
        """``(X, excess, outputs)`` at `v` (one product with every row,
        remembered for the last `v`: the guess's last iterate is often the
        point its sets' exact solution returns to)."""
        if not self._checked_at(v):
            X = self.base + self.qp.cond.Gamma @ v
            excess, outputs, error = self.qp._checked(X)
            self.checked = (np.array(v, dtype=float), X, excess, outputs,
                            error)
        return self.checked[1:4]

    def _checked_at(self, v):
        """Whether the remembered check of every row is at `v`."""
        return self.checked is not None and np.array_equal(self.checked[0], v)

    def many_violated(self):
        """More violated rows at the warm point than a few per stage.

        The first stage's rows are counted first, from its own product (a
        tenth of a check): from a hot start they alone are many, and they
        are no more than all rows."""
        if not self._checked_at(self.v):
            qp, r = self.qp, self.qp.r
            excess, _ = qp._excess(self.base[:r] + qp.cond.Gamma[:r] @ self.v)
            if self._wrong(excess, 1) > self.many_rows:
                return True
        _, excess, _ = self.rows_at_v()
        return self._wrong(excess, self.N) > self.many_rows

    def _wrong(self, excess, stages):
        """How many rows of the first `stages` are on the wrong side
        (:meth:`_wrong_rows`)."""
        return np.count_nonzero(self._wrong_rows(excess, stages))

    def _wrong_rows(self, excess, stages):
        """The mask of the rows of the first `stages` of `excess` on the
        wrong side: a saturated one back inside its bound, another beyond
        it."""
        return _wrong_side(excess, self.saturated[:stages],
                           self.finite[:stages], self.qp.tolerance)

    @property
    def many_rows(self):
        """More wrong rows than this are many (:meth:`many_violated`)."""
        return 4 * _POOL_PER_STAGE * self.N

    # -- sets
    def warm_start(self, side, rows, saturated, shift=True, inputs=None):
        """The last solve's sets, shifted one stage (unless not `shift`:
        the same step again), made dual feasible.

        With the last optimum's `inputs` (N q,) the sets are kept but not
        factored: ``v`` is those inputs, shifted likewise and clipped to
        the box (the start of a guess, which factors sets of its own,
        :meth:`presaturate`), and :meth:`factor_warm_sets` makes them dual
        feasible if nothing has been factored by then."""
        q, N = self.qp.q, self.N
        side = side.reshape(N, q)
        lag = 1 if shift else 0
        if shift:
            side = np.concatenate([side[1:], side[-1:]])
            saturated = np.concatenate([saturated[1:],
                                        np.zeros_like(saturated[:1])])
        want = side.ravel().copy()
        # An input cannot be fixed at an infinite bound.
        want[(want > 0) & ~np.isfinite(self.upper)] = 0
        want[(want < 0) & ~np.isfinite(self.lower)] = 0
        self.saturated = (saturated & self.finite) if self.soft else np.zeros(
            (N, 2 * self.p), dtype=bool)
        kept = [(1, k - lag, i, sign) for k, i, sign in rows
                if k >= lag and self.finite[0, i]
                and (sign < 0) == bool(self.saturated[k - lag, i])]
        if inputs is None:
            self._dual_feasible(want, kept, guess_bounds=shift)
            return
        self._unfactored = (want, kept, shift)
        # What the pinning test and the guess read of the sets: the rows
        # (in the set, priced by their multiplier) and a start.
        self.kinds = list(kept)
        self.in_set = np.zeros((N, 2 * self.p), dtype=bool)
        for _, k, i, _ in kept:
            self.in_set[k, i] = True
        if shift:
            inputs = inputs.reshape(N, q)
            inputs = np.concatenate([inputs[1:], inputs[-1:]]).ravel()
        self.v = np.clip(inputs, self.lower, self.upper)

    def factor_warm_sets(self):
        """Make the sets of a :meth:`warm_start` with inputs dual feasible,
        its locked rows left out, unless they have been factored since (a
        guess's sets replace them)."""
        if self._unfactored is None:
            return
        want, kept, shift = self._unfactored
        self._dual_feasible(
            want, [kind for kind in kept if not self.locked[kind[1], kind[2]]],
            guess_bounds=shift)

    def _dual_feasible(self, want, kept, guess_bounds=True):
        """Factor the inputs fixed in `want` and the pixel rows `kept`;
        drop constraints whose multipliers leave ``[0, cap]`` until none
        does.  With `guess_bounds`, free inputs beyond a bound are first
        fixed there (a guess for a shifted or cold start; the sets of the
        same QP's optimum are not second-guessed: their free inputs are
        beyond a bound by round-off only).

        The rounds after the first factorisation update it when few inputs
        change (up to ``_UPDATED_INPUTS`` held or released; dropped
        constraints leave as in a pivot), else factor the new sets afresh:
        a rebuild costs 1.1-2 ms at the reference size, where a hot step's
        warm start took three; at 10,000 pixels a round releases some thirty
        inputs, cheaper in one rebuild.  (Updates and a rebuild differ in
        round-off, and so may the sets the rounds reach: with up to eight
        updated inputs one reference hot step took 521 pivots, not 126.)"""
        tol = self.qp.tolerance
        want = np.where(self.pinned != 0, self.pinned, want).astype(np.int8)
        self._rebuild(want, kept)
        for attempt in range(8):
            self.exact()
            bad = (self.mu < 0) | (self.mu > self.caps)
            bad_fixed = (self.mu_fixed < 0) & ~self.fixed_pinned
            if guess_bounds and attempt < 2 and not (bad.any()
                                                     or bad_fixed.any()):
                beyond = np.flatnonzero(
                    (self.wanted() == 0) & ((self.v > self.upper + tol)
                                            | (self.v < self.lower - tol)))
                if beyond.size:
                    # Free inputs beyond a bound (a cold start, the new last
                    # stage): held there as a guess, released if wrong.
                    if beyond.size <= _UPDATED_INPUTS:
                        self._hold(beyond)
                    else:
                        want = self.wanted()
                        want[beyond] = np.where(
                            self.v[beyond] > self.upper[beyond], 1, -1)
                        self._rebuild(want, [kind for kind in self.kinds
                                             if kind[0] == 1])
                    continue
            if not bad.any() and not bad_fixed.any():
                return
            if np.count_nonzero(bad_fixed) <= _UPDATED_INPUTS:
                # (From the last: the earlier positions stay valid.)
                for j in np.flatnonzero(bad)[::-1]:
                    self.remove(j, at_cap=bool(self.mu[j] > self.caps[j]))
                for j in np.flatnonzero(bad_fixed)[::-1]:
                    self.release(j)
                continue
            for j in np.flatnonzero(bad & (self.mu > self.caps)):
                self._toggle(self.kinds[j])
            want = self.wanted()
            for kind in (kind for kind, drop in zip(self.kinds, bad)
                         if drop and kind[0] == 0):
                want[kind[1]] = 0
            want[self.fixed[bad_fixed]] = 0
            self._rebuild(want, [kind for kind, drop in zip(self.kinds, bad)
                                 if not drop and kind[0] == 1])
        # No dual feasible warm set in a few rounds: start cold.
        self._rebuild(self.pinned.copy(), [])
        self.exact()

    def _hold(self, inputs):
        """The free `inputs` held at the bound they are beyond, as general
        constraints on the current factor (a dependent one is skipped)."""
        for j in inputs.tolist():
            sign = 1.0 if self.v[j] > self.upper[j] else -1.0
            kind = (0, j, sign)
            normal, rhs = self._entries([kind])
            d = self.factor.project(normal[0, self.free])
            tail = np.linalg.norm(d[self.factor.m:])
            if tail > _DEPENDENT * max(np.linalg.norm(d), 1e-300):
                self._append(kind, normal[0], rhs[0], 0.0, d)

    def wanted(self):
        """The inputs at a bound: fixed ones and general input bounds."""
        want = self.side.copy()
        for kind in self.kinds:
            if kind[0] == 0:
                want[kind[1]] = 1 if kind[2] > 0 else -1
        return want

    def lock_certain(self):
        """Saturate, for good, the rows violated whatever the inputs do.

        A row whose least value over the input box still exceeds its bound
        is violated at every feasible point, so its multiplier is the
        penalty at the optimum: on the feasible set its penalty is the
        linear term it becomes here, and the dual method never looks at it
        again.  From a hot start these are most of the violated rows
        (thousands), which would otherwise saturate one by one.

        Inputs pinned at a bound for certain (:meth:`_DualActiveSetQP._pinned`)
        are fixed for the rest of the solve.  Returns whether anything was
        locked or pinned: then the sets must be made dual feasible again
        (:meth:`lock_certain_factor`, or the guess).
        """
        qp, tol = self.qp, self.qp.tolerance
        pinned, rows = qp._pinned(self.base, self.g, self.rho)
        if rows is not None:
            # (The active rows stay in the set, priced by their multiplier.)
            certain = rows.certain & ~self.in_set
            held = _mask_rows(rows.certain & self.in_set)
            # The guess's line search evaluates only the rows in between,
            # in the box with the pinned inputs fixed.
            self.row_subset = _penalty_newton.RowSubset(
                qp, certain, rows.possible,
                weights=rows.weights - qp._row_sums(*held))
            self.pinned = pinned
            at = pinned != 0
            self.box = (np.where(at & (pinned > 0), self.upper, self.lower),
                        np.where(at & (pinned < 0), self.lower, self.upper))
        else:
            # Only a row violated here can be violated everywhere.
            _, excess, _ = self.rows_at_v()
            stage, index = _mask_rows(self.finite & ~self.in_set & (excess > tol))
            # (Their values at the free response exactly, by gathers: the
            # sum decides, and these rows are a part of all.)
            c = qp.cond
            at_base = _row_excess(c.C, stage, index,
                                  self.base.reshape(self.N, qp.r), c.y_min,
                                  c.y_max)
            sure = at_base + qp._least(stage, index) > tol
            certain = np.zeros_like(self.saturated)
            certain[stage[sure], index[sure]] = True
        if not certain.any() and not self.pinned.any():
            return False
        self.locked = certain
        self.saturated |= certain
        if rows is not None:
            # The pinning test's certain rows are most of the saturated
            # ones now: their price is an update of its sums.
            qp._remember_sums(rows.certain, rows.weights)
        return True

    def lock_certain_factor(self):
        """The sets made dual feasible after :meth:`lock_certain`."""
        if self._unfactored is not None:
            self.factor_warm_sets()
            return
        rows = [kind for kind in self.kinds
                if kind[0] == 1 and not self.locked[kind[1], kind[2]]]
        self._dual_feasible(self.wanted(), rows)

    def presaturate(self):
        """Start from the saturated rows and held inputs of a few projected
        Newton steps on the exact-penalty objective
        (:func:`~._penalty_newton.penalty_newton_guess`): thousands of rows
        saturate at once instead of one pivot each.  Any saturated set is
        dual feasible; the pivots correct the guess."""
        saturated, side, v = penalty_newton_guess(
            self.qp, self.base, self.g, self.rho, self.v, rows=self.row_subset,
            box=self.box, excess_at=lambda v: self.rows_at(v)[1])
        self.saturated = (saturated & self.finite) | self.locked
        kept = [kind for kind in self.kinds if kind[0] == 1
                and (kind[3] < 0) == bool(self.saturated[kind[1], kind[2]])]
        self._dual_feasible(side, kept)

    def _rebuild(self, want, kinds):
        """Factor a basis for the fixed inputs `want` and the general
        constraints `kinds` (the fixed inputs the basis lacks first, zero
        multipliers); a dependent constraint is skipped."""
        self._unfactored = None
        mask, self.free, self.fixed, J0, self.H_fixed = self.qp._basis(
            want, self.pinned)
        self.fixed_pinned = self.pinned[self.fixed] != 0
        # The fixed inputs' parts, formed once per basis (a pivot reads them
        # every iteration; fancy-indexing there would copy them each time).
        self.H_fixed_free = self.H_fixed[:, self.free]
        self.side = np.where(mask, want, 0).astype(np.int8)
        self.fixed_sign = self.side[self.fixed].astype(float)
        extra = [(0, int(j), float(want[j]))
                 for j in np.flatnonzero((want != 0) & ~mask)]
        kinds = extra + list(kinds)
        normals, rhs = self._entries(kinds)
        self.normals = np.empty((self.free.size + 1, self.nv))
        self.normals_fixed = np.empty((self.free.size + 1, self.fixed.size))
        self.rhs, self.kinds = np.empty(self.free.size + 1), []
        self.mu, self.caps = np.zeros(0), np.zeros(0)
        self.in_set = np.zeros((self.N, 2 * self.p), dtype=bool)
        self.input_set = np.zeros((2, self.nv), dtype=bool)
        if len(kinds) > 4 and self.free.size:
            # Many constraints: one blocked QR instead of rank-one updates
            # (a tenth of the time of adding them one by one).
            self.factor = _Factor(J0)
            D = self.factor.J.T @ normals[:, self.free].T
            added = self.factor.add_block(D).tolist()
            for j in added:
                self.normals[len(self.kinds)] = normals[j]
                self.normals_fixed[len(self.kinds)] = normals[j, self.fixed]
                self.rhs[len(self.kinds)] = rhs[j]
                self.kinds.append(kinds[j])
                self._mark(kinds[j], True)
            self.mu = np.zeros(len(added))
            self.caps = np.array([self.rho if kinds[j][0] == 1 else np.inf
                                  for j in added])
        else:
            self.factor = _Factor(J0)
            for kind, normal, b in zip(kinds, normals, rhs):
                d = self.factor.project(normal[self.free])
                tail = np.linalg.norm(d[self.factor.m:])
                if tail > _DEPENDENT * max(np.linalg.norm(d), 1e-300):
                    self._append(kind, normal, b, 0.0, d)
        self.g_eff = self._priced()
        self.v = np.zeros(self.nv)
        self.mu_fixed = np.zeros(self.fixed.size)

    def _priced(self):
        """``g`` plus the saturated rows' price (a copy: the pivots update
        it in place), remembered for the last saturated set (rebuilds and
        exact solutions between pivots mostly share it)."""
        if (self._price is None
                or not np.array_equal(self._price[0], self.saturated)):
            self._price = (self.saturated.copy(), self.qp._linear_term(
                self.g, self.saturated, self.rho))
        return self._price[1].copy()

    def _entries(self, kinds):
        """Normals and right-hand sides of constraints `kinds`."""
        normals = np.zeros((len(kinds), self.nv))
        rhs = np.zeros(len(kinds))
        rows = [j for j, kind in enumerate(kinds) if kind[0] == 1]
        for j, kind in enumerate(kinds):
            if kind[0] == 0:
                normals[j, kind[1]] = kind[2]
                rhs[j] = self.upper[kind[1]] if kind[2] > 0 else -self.lower[kind[1]]
        if rows:
            stage, index, sign = (np.array(column) for column in
                                  zip(*[kinds[j][1:] for j in rows]))
            normals[rows], rhs[rows] = self.qp._row_normals(
                stage, index, sign.astype(float), self.base)
        return normals, rhs

    @property
    def m(self):
        return len(self.kinds)

    def _append(self, kind, normal, rhs, mu, d):
        m = self.m
        self.factor.add(d)
        self.normals[m] = normal
        self.normals_fixed[m] = normal[self.fixed]
        self.rhs[m] = rhs
        self.kinds.append(kind)
        self.mu = np.append(self.mu, mu)
        self.caps = np.append(self.caps, self.rho if kind[0] == 1 else np.inf)
        self._mark(kind, True)

    def _mark(self, kind, value):
        if kind[0] == 1:
            self.in_set[kind[1], kind[2]] = value
        else:
            self.input_set[int(kind[2] < 0), kind[1]] = value

    def _toggle(self, kind):
        if kind[0] == 1:
            self.saturated[kind[1], kind[2]] ^= True

    def add(self, kind, normal, rhs, mu, d):
        """The new constraint joins (full step)."""
        self._append(kind, normal, rhs, mu, d)

    def saturate(self, kind, normal):
        """The new row reached its cap: priced linearly from now on."""
        self._toggle(kind)
        self.g_eff += self.rho * normal

    def remove(self, j, at_cap):
        """Active constraint `j` leaves (at its cap: saturated)."""
        kind = self.kinds[j]
        if at_cap:
            self._toggle(kind)
            self.g_eff += self.caps[j] * self.normals[j]
        self.factor.remove(j)
        m = self.m
        self.normals[j:m - 1] = self.normals[j + 1:m]
        self.normals_fixed[j:m - 1] = self.normals_fixed[j + 1:m]
        self.rhs[j:m - 1] = self.rhs[j + 1:m]
        del self.kinds[j]
        self.mu = np.delete(self.mu, j)
        self.caps = np.delete(self.caps, j)
        self._mark(kind, False)

    def release(self, j):
        """Fixed input `j` (its multiplier reached 0) becomes free; the
        iterates, the active set and its multipliers stay (the input's
        multiplier is 0).  The factor grows by the input's row and column
        (:meth:`_Factor.add_variable`) instead of being re-factored: the
        free set's Cholesky factor and the active normals' QR would
        otherwise be formed anew at every release."""
        index = int(self.fixed[j])
        m = self.m
        self.factor.add_variable(self.H_fixed_free[j], self.qp.cond.H[index, index],
                                 self.normals_fixed[:m, j])
        self.free = np.append(self.free, index)
        self.fixed = np.delete(self.fixed, j)
        self.H_fixed = np.delete(self.H_fixed, j, axis=0)
        self.H_fixed_free = self.H_fixed[:, self.free]
        self.fixed_pinned = np.delete(self.fixed_pinned, j)
        self.fixed_sign = np.delete(self.fixed_sign, j)
        self.side[index] = 0
        self.mu_fixed = np.delete(self.mu_fixed, j)
        # One more free variable: room for one more general constraint.
        normals = np.empty((self.free.size + 1, self.nv))
        normals[:m] = self.normals[:m]
        normals_fixed = np.empty((self.free.size + 1, self.fixed.size))
        normals_fixed[:m] = np.delete(self.normals_fixed[:m], j, axis=1)
        rhs = np.empty(self.free.size + 1)
        rhs[:m] = self.rhs[:m]
        self.normals, self.normals_fixed, self.rhs = normals, normals_fixed, rhs

    # -- iterates
    def exact(self):
        """``v`` and the multipliers from the sets (no drift)."""
        self.is_exact = True
        self.g_eff = self._priced()
        m = self.m
        fixed_values = np.where(self.fixed_sign > 0, self.upper[self.fixed],
                                self.lower[self.fixed])
        v = np.zeros(self.nv)
        v[self.fixed] = fixed_values
        gradient = self.g_eff[self.free] + (self.H_fixed_free.T
                                            @ fixed_values)
        b = self.rhs[:m] - self.normals_fixed[:m] @ fixed_values
        v[self.free], self.mu = self.factor.equality_solution(gradient, b)
        self.v = v
        full_gradient = (self.H_fixed @ v + self.g_eff[self.fixed]
                         + self.normals_fixed[:m].T @ self.mu)
        self.mu_fixed = -self.fixed_sign * full_gradient

    # -- violated constraints
    def most_violated(self):
        """The violated constraint to add next, or None: among the input
        bounds that are not active and the pool's rows, the one farthest
        away by steepest edge -- the violation over the length of the
        normal's part outside the active span, in the metric of ``H``.

        Nearly parallel rows of neighbouring pixels then do not push each
        other out in turn, and an input bound competes with the rows on
        the same scale: taken first whenever violated, input bounds were
        added and dropped again as the rows entered (measured on the
        reference plate's hot start: 377 -> 298 pivots in its slowest
        step, 338 -> 161 in another)."""
        tol = self.qp.tolerance
        factor = self.factor
        over = self.v - self.upper
        under = self.lower - self.v
        over[self.side != 0] = under[self.side != 0] = -np.inf
        over[self.input_set[0]] = under[self.input_set[1]] = -np.inf
        worst = np.maximum(over, under)
        inputs = np.flatnonzero(worst > tol)
        input_score = -np.inf
        if inputs.size:
            # A free input's bound normal is a unit vector: its projection
            # is the input's row of J.
            position = np.empty(self.nv, dtype=np.intp)
            position[self.free] = np.arange(self.free.size)
            tails = factor.J[position[inputs], factor.m:]
            scores = worst[inputs] / np.maximum(
                np.sqrt(np.einsum("ij,ij->i", tails, tails)), 1e-300)
            best_input = int(np.argmax(scores))
            input_score = scores[best_input]
        if self.pool is not None:
            kinds, normals, rhs, used = self.pool
            values = normals @ self.v - rhs
            values[used] = -np.inf
            open_ = np.flatnonzero(values > tol)
            if open_.size:
                tails = factor.J[:, factor.m:].T @ normals[open_][:, self.free].T
                scores = values[open_] / np.maximum(
                    np.sqrt(np.einsum("ij,ij->j", tails, tails)), 1e-300)
                best_row = int(np.argmax(scores))
                if scores[best_row] > input_score:
                    best = int(open_[best_row])
                    used[best] = True
                    return kinds[best], normals[best], rhs[best], values[best]
        if not inputs.size:
            return None
        j = int(inputs[best_input])
        sign = 1.0 if over[j] >= under[j] else -1.0
        normal = np.zeros(self.nv)
        normal[j] = sign
        rhs = self.upper[j] if sign > 0 else -self.lower[j]
        return (0, j, sign), normal, rhs, worst[j]

    def fill_pool(self):
        """Check every row; the most violated of each stage and side form
        the pool.  False when no row is violated.

        With ``v`` in the pinning test's box only the rows it left
        undecided and the saturated rows it did not lock can be on the
        wrong side (:meth:`_wrong_in_box`): their values alone are formed,
        exactly, with no product with every row (the result forms that
        once, for its maxima)."""
        qp, p = self.qp, self.p
        if self._in_box(round_off=True):
            flat, values = self._wrong_in_box()
        else:
            _, excess, _ = self.rows_at_v()
            # A saturated row is "violated" when it is back inside its
            # bound; only those rows' values are read (no copy of every
            # row's).
            wrong = self._wrong_rows(excess, self.N)
            wrong &= ~(self.in_set | self.locked)
            flat = np.flatnonzero(wrong)
            values = excess.ravel()[flat]
        values[self.saturated.ravel()[flat]] *= -1.0
        stage, index = _most_of(flat, values, p, min(_POOL_PER_STAGE, p))
        if not stage.size:
            self.pool = None
            return False
        sign = np.where(self.saturated[stage, index], -1.0, 1.0)
        normals, rhs = qp._row_normals(stage, index, sign, self.base)
        kinds = [(1, int(k), int(i), float(s_))
                 for k, i, s_ in zip(stage, index, sign)]
        self.pool = (kinds, normals, rhs, np.zeros(stage.size, dtype=bool))
        return True

    def _wrong_in_box(self):
        """The flat indices and exact excess of the rows on the wrong side
        (:meth:`_wrong_rows`, not in the set nor locked) with ``v`` in the
        pinning test's box: only a row it left undecided or a saturated
        row it did not lock can be (a row violated everywhere in the box
        is locked, one satisfied everywhere is not violated), so only
        theirs are formed -- by their own output rows, tens to a few
        thousand, not a product with 1.3 million at 65,536 pixels."""
        qp, width = self.qp, 2 * self.p
        c = qp.cond
        states = (self.base + c.Gamma @ self.v).reshape(self.N, qp.r)
        flat, values = [], []
        for k, index, excess in self.row_subset.stage_excess(states):
            flat.append(k * width + index)
            values.append(excess)
        others = np.flatnonzero(self.saturated & ~self.locked)
        if others.size:
            # (A saturated row it did not lock and also left undecided is
            # formed once: both ascending, membership by a search.)
            undecided = (np.concatenate(flat) if flat
                         else np.zeros(1, dtype=np.intp) - 1)
            at = np.minimum(np.searchsorted(undecided, others),
                            undecided.size - 1)
            others = others[undecided[at] != others]
            stage, column = np.divmod(others, width)
            flat.append(others)
            values.append(_row_excess(c.C, stage, column, states, c.y_min,
                                      c.y_max))
        if not flat:
            return np.zeros(0, dtype=np.intp), np.zeros(0)
        flat, values = np.concatenate(flat), np.concatenate(values)
        # (`finite` is one row broadcast over the stages: indexed by column.)
        wrong = _wrong_side(values, self.saturated.ravel()[flat],
                            self.finite[0][flat % width], qp.tolerance)
        wrong &= ~(self.in_set.ravel()[flat] | self.locked.ravel()[flat])
        order = np.argsort(flat[wrong], kind="stable")
        return flat[wrong][order], values[wrong][order]

    # -- the answer
    def warm_sets(self):
        """Fixed sides (general input bounds included) and pixel rows."""
        return self.wanted(), [kind[1:] for kind in self.kinds if kind[0] == 1]

    def result(self, dx0, iterations, checks):
        """The :class:`DualSolution` at ``v``: its objective, largest
        violation and slack exact."""
        if (self.locked.any() and self._in_box()
                and not self._checked_at(self.v)):
            return self._locked_result(dx0, iterations, checks)
        return self._checked_result(dx0, iterations, checks)

    def _checked_result(self, dx0, iterations, checks):
        """:meth:`result` from a check of every row at ``v``."""
        qp, c = self.qp, self.qp.cond
        v = self.v
        X, excess, outputs = self.rows_at_v()     # the last check's
        error = self.checked[4]
        cost = float(c._cost(dx0, X.reshape(c.N, c.r), v.reshape(c.N, c.q)))
        # The L1 price of the saturated rows (an active row sits on its
        # bound: its round-off excess times rho is no cost).  Relaxed: some
        # row needs slack (a saturated row may also sit at its kink).  (An
        # infinite bound's excess is -inf; masked reductions, not
        # np.where with the broadcast `finite`: five times as long.)
        saturated = self.saturated
        if error is None:
            largest = max(float(excess.max(initial=0.0)), 0.0)
            most_slack = float(np.max(excess, where=saturated, initial=0.0))
            total = float(np.sum(np.maximum(excess, 0.0), where=saturated))
        else:
            # Single precision: the maxima and the total exact (the rows'
            # decisions already are, :meth:`_DualActiveSetQP._checked`).
            states = X.reshape(qp.N, qp.r)
            most_slack = _largest_excess(excess, error, states, c.C, c.y_min,
                                         c.y_max, saturated)
            if self._in_box():
                # A row violated at v is locked (saturated) or one the
                # pinning test left undecided (evaluated row by row): the
                # largest violation needs no second pass over the rows.
                largest = max(most_slack,
                              self.row_subset.largest_excess(X), 0.0)
            else:
                largest = _largest_excess(excess, error, states, c.C,
                                          c.y_min, c.y_max)
            total = self._exact_slack_total(excess, X)
        relaxed = most_slack > qp.tolerance
        if saturated.any():
            cost += self.rho * total
        return DualSolution(
            inputs=v.reshape(qp.N, qp.q), states=X.reshape(qp.N, qp.r),
            outputs=outputs, objective=cost, max_violation=largest,
            slack=most_slack, relaxed=relaxed,
            rows=np.count_nonzero(self.in_set), iterations=iterations,
            checks=checks)

    def _locked_result(self, dx0, iterations, checks):
        """:meth:`result` with ``v`` in the pinning test's box and rows
        locked: they are violated by more than the tolerance (the optimum
        is relaxed, no prediction is made from its outputs: None), and the
        largest slack is the saturated rows' largest excess, the locked
        ones' from one product (:func:`~._layout._largest_masked_excess`)
        and the others' gathered; no check of every row."""
        qp, c = self.qp, self.qp.cond
        N, r = self.N, qp.r
        X = self.base + c.Gamma @ self.v
        states = X.reshape(N, r)
        single = qp._single_rows()
        pair = (None if single is None
                else single.outputs(states, c.row_threads.threads))
        if pair is None:
            pair = (_all_rows_product(states, c._C_rows,
                                      c.row_threads.threads), None)
        most_slack = _largest_masked_excess(*pair, self.locked, states, c.C,
                                            c.y_min, c.y_max)
        others = self._unlocked_saturated_excess(states)
        most_slack = max(most_slack, float(others.max(initial=-np.inf)))
        cost = float(c._cost(dx0, states, self.v.reshape(N, qp.q)))
        cost += self.rho * self._in_box_slack_total(X, others)
        return DualSolution(
            inputs=self.v.reshape(N, qp.q), states=states, outputs=None,
            objective=cost,
            max_violation=max(most_slack, self.row_subset.largest_excess(X),
                              0.0),
            slack=most_slack, relaxed=True,
            rows=np.count_nonzero(self.in_set), iterations=iterations,
            checks=checks)

    def _exact_slack_total(self, excess, X):
        """``sum max(0, excess)`` over the saturated rows, exactly: their
        excess summed as their signed output rows' sums (those of the
        price, :meth:`_DualActiveSetQP._cached_sums`) times the states, less
        their bounds, and the saturated rows inside their bound (few, at
        the kink; exactly so, :meth:`_DualActiveSetQP._checked`) taken
        out.

        After a pinning test, with ``v`` in its box, the locked rows are
        violated (their least excess over the box exceeds the tolerance):
        their total is the guess's row subset's linear part at ``X`` (no
        pass over the rows), and only the other saturated rows (tens at
        65,536 pixels) are gathered."""
        qp, N, r = self.qp, self.N, self.qp.r
        saturated, states = self.saturated, X.reshape(N, r)
        c = qp.cond
        if self._in_box():
            return self._in_box_slack_total(
                X, self._unlocked_saturated_excess(states))
        total = float(np.sum(qp._cached_sums(saturated) * states))
        total -= _masked_total(saturated, qp._finite_bounds())
        stage, column = _mask_rows(saturated & (excess < 0.0))
        if stage.size:
            total -= float(_row_excess(c.C, stage, column, states, c.y_min,
                                       c.y_max).sum())
        return total

    def _unlocked_saturated_excess(self, states):
        """The exact excess at the `states` (N, r) of the saturated rows
        the pinning test did not lock (tens at 65,536 pixels), gathered."""
        c = self.qp.cond
        stage, column = _mask_rows(self.saturated & ~self.locked)
        if not stage.size:
            return np.zeros(0)
        return _row_excess(c.C, stage, column, states, c.y_min, c.y_max)

    def _in_box_slack_total(self, X, others):
        """:meth:`_exact_slack_total` with ``v`` in the pinning test's box:
        the row subset's linear part at ``X`` for the locked rows, and the
        positive part of the others' excess `others`."""
        rows = self.row_subset
        return (float(rows.linear @ X + rows.constant)
                + float(np.maximum(others, 0.0).sum()))

    def _in_box(self, round_off=False):
        """Whether ``v`` lies in the pinning test's box (its pinned inputs
        fixed, the others within their bounds): then every row the test
        decided is decided at ``v`` (False: no test, or ``v`` outside).

        With `round_off`, also a ``v`` beyond the free inputs' bounds by
        so little that no row moves by half the tolerance (the largest
        row sum of ``|G|`` times the excursion): a row violated everywhere
        in the box stays violated by more than it, one satisfied
        everywhere does not exceed it, so the rows on the wrong side are
        still among the undecided and unlocked ones.  (After pivots the
        dual method's free inputs end up to 6e-15 beyond a bound, at
        10,000 pixels in most of the later hot steps' checks.)"""
        if self.row_subset is None or self.box is None:
            return False
        lower, upper = self.box
        outside = max(float(np.max(lower - self.v, initial=0.0)),
                      float(np.max(self.v - upper, initial=0.0)))
        if outside == 0.0:
            return True
        return (round_off and outside * self.qp._markov_gains()["row_sum"]
                <= self.qp.tolerance / 2)
