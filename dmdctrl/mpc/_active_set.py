"""Certified active-set prediction for the tracking QP.

Near a steady operating point the binding constraints repeat from step to
step, shifted by one stage; :class:`_ActiveSetPredictor` solves the QP with
them as equalities and keeps the answer only when the KKT conditions
certify it (theory page, :ref:`mpc-active-set`).
"""

import dataclasses
import functools

import numpy as np
import scipy.linalg

from ._cold_start import cold_start_active_set
from ._layout import (RowThreads, _most_violated_rows, _stage_cost,
                      _stage_counts, _stage_excess)
from ._results import CertifiedSolution
from ._riccati import RiccatiFactor

#: Largest N q for the dense condensed matrices ((N q) x (N q) Hessian,
#: Gamma) that the dual active-set method reads; the prediction's Riccati
#: path has no limit.
_CONDENSED_LIMIT = 2000

#: Most violated rows joining the predicted active set per stage and round.
_ACTIVE_ROWS_PER_ROUND = 3

#: Most fixed inputs the Riccati path treats as equality constraints on
#: the factor with every input free; an active set with more has them
#: eliminated (a factor per such free-input set: its Schur complement would
#: otherwise outgrow the factorisation).
_INPUT_CONSTRAINTS_UP_TO = 256

#: Steps (a constraint joining or leaving) per stage that the cold start
#: of the prediction (no previous solution) may take after its warm start
#: before PIQP solves the step instead; the reference plate's first step
#: needs about 3 (the rows at the Gaussian's peak bind at every late stage).
_COLD_START_STEPS_PER_STAGE = 8

#: Smallest N q for which a step without a prediction (a first step) is
#: searched by the cold start rather than solved by PIQP: below it PIQP's
#: step takes a few milliseconds.
_COLD_START_FROM = 200

#: Primal-dual correction rounds (all-rows checks) of a step's prediction
#: before the dual search from the same guess takes over
#: (:meth:`_ActiveSetPredictor.solve_predicted`).  The rounds certify most
#: steps in the first or second; beyond it, where the plate recovers from
#: a hot start and heaters come on together, they cycle (six rounds and
#: thirty measured without a certificate), where the search does not.
_PREDICTION_ROUNDS = 2

#: Smallest N q for which the prediction's linear algebra is the Riccati
#: recursion (linear in the horizon) rather than the dense condensed
#: Hessian (see `_ActiveSetPredictor`: the measured crossover).
_RICCATI_FROM = 200

#: A fixed input the Riccati solve leaves farther than this many tolerances
#: (relative to the bounds' scale) from its bound was dropped as dependent
#: by an inconsistent set: that round is not certified.
_HELD_TOLERANCE = 1e3


@dataclasses.dataclass(frozen=True)
class _ActiveFactor:
    """Factorisations for one active set (inputs `fixed`, rows `E`)."""

    fixed: np.ndarray
    free: np.ndarray
    chol: tuple
    E: np.ndarray
    W: np.ndarray
    chol_S: object
    stage: np.ndarray
    pixel: np.ndarray
    sign: np.ndarray
    index: np.ndarray       # the rows' columns in the (N, 2 p) row mask


class _ConstraintStore:
    """The Riccati path's Schur complement entries ``S_ij = c_i' H^-1 c_j``
    of every constraint met so far, on one LQ factor (every input free, or
    those of many fixed inputs eliminated).

    A constraint is an output row ``a' x_k <= b`` (``a = sign C_pixel'``;
    ``c = Gamma_k' a``) or an input held at a bound, ``s u_j <= s
    bound_j`` (``c = s e_j``, ``s`` = +1 at the upper bound, -1 at the
    lower).  Its column is the LQ solve with the unit state term ``a`` at
    stage ``k`` or the unit input term ``s e_j``: inputs ``-H^-1 c``,
    states ``-Gamma H^-1 c``, so ``S_ij`` is minus the other constraint's
    normal applied to it.  The entries depend only on the two
    constraints, so a correction round's set and the next step's shifted
    set (mostly constraints met before) solve only their new ones; ``S``
    of an active set is a sub-block of the stored one.
    """

    def __init__(self, riccati, limit):
        self.riccati, self.limit = riccati, limit
        self.position = {}
        self._stage = np.empty(0, dtype=np.int64)     # -1: an input
        self._normals = np.empty((0, riccati.r))
        self._input = np.empty(0, dtype=np.int64)     # flat index (rows: -1)
        self._sign = np.empty(0)
        self._S = np.empty((0, 0))

    def schur(self, keys, stage, normals, input_index, sign):
        """Positions of the constraints `keys` and their ``S`` block.

        Per constraint: `stage` (-1 for an input), `normals` (rows: ``a``),
        `input_index` (inputs: the flat index ``k q + j``; rows: -1),
        `sign` (inputs: ``s``).
        """
        position = self.position
        new = [i for i, key in enumerate(keys) if key not in position]
        if new:
            if len(position) + len(new) > self.limit:
                position.clear()
                new = list(range(len(keys)))
            self._add(keys, np.asarray(new), stage, normals, input_index, sign)
        at = np.fromiter((position[key] for key in keys), dtype=np.int64,
                         count=len(keys))
        return at, self._S[np.ix_(at, at)]

    def _grow(self, start, end):
        """Room for `end` constraints (geometrically: a step's few new
        ones stay cheap)."""
        if end <= self._S.shape[0]:
            return
        capacity = max(end, min(max(2 * end, 64), self.limit))
        S = np.empty((capacity, capacity))
        S[:start, :start] = self._S[:start, :start]
        self._S = S
        for name in ("_stage", "_normals", "_input", "_sign"):
            old = getattr(self, name)
            grown = np.empty((capacity,) + old.shape[1:], dtype=old.dtype)
            grown[:start] = old[:start]
            setattr(self, name, grown)

    def _add(self, keys, new, stage, normals, input_index, sign):
        N, r, q = self.riccati.N, self.riccati.r, self.riccati.q
        start, count = len(self.position), new.size
        end = start + count
        self._grow(start, end)
        self._stage[start:end] = stage[new]
        self._normals[start:end] = normals[new]
        self._input[start:end] = input_index[new]
        self._sign[start:end] = sign[new]
        for j, i in enumerate(new.tolist()):
            self.position[keys[i]] = start + j
        # The new columns in one stacked solve.
        rows = stage[new] >= 0
        state_terms = input_terms = None
        if rows.any():
            state_terms = np.zeros((N, r, count))
            state_terms[stage[new][rows], :, np.flatnonzero(rows)] = (
                normals[new][rows])
        if not rows.all():
            input_terms = np.zeros((N * q, count))
            input_terms[input_index[new][~rows], np.flatnonzero(~rows)] = (
                sign[new][~rows])
            input_terms = input_terms.reshape(N, q, count)
        states, inputs = self.riccati.solve(
            x0=np.zeros((r, count)), state_terms=state_terms,
            input_terms=input_terms)
        inputs = inputs.reshape(N * q, count)
        # Every stored constraint's entries with the new columns: rows stage
        # by stage, inputs by index.
        block = np.empty((end, count))
        stored = self._stage[:end]
        is_input = stored < 0
        block[is_input] = -(self._sign[:end][is_input, None]
                            * inputs[self._input[:end][is_input]])
        order = np.argsort(stored, kind="stable")
        order = order[~is_input[order]]
        stages, starts = np.unique(stored[order], return_index=True)
        for k, a, b in zip(stages, starts, [*starts[1:], order.size]):
            at = order[a:b]
            block[at] = -(self._normals[at] @ states[k])
        self._S[:end, start:end] = block
        self._S[start:end, :end] = block.T
        new_block = block[start:end]
        self._S[start:end, start:end] = 0.5 * (new_block + new_block.T)


@dataclasses.dataclass(frozen=True)
class _RiccatiActiveFactor:
    """The Riccati path's factorisation for one active set: the Cholesky
    factor of the Schur complement of its kept constraints (the output
    rows, then the fixed inputs; see :class:`_ConstraintStore`)."""

    fixed: np.ndarray
    free: np.ndarray
    store: _ConstraintStore
    eliminated: np.ndarray  # the fixed inputs the store's factor eliminates
    chol_S: object
    stage: np.ndarray       # the kept rows
    pixel: np.ndarray
    sign: np.ndarray
    index: np.ndarray
    normals: np.ndarray     # (m, r): a_i = sign_i C_{pixel_i}'
    inputs: np.ndarray      # the kept fixed inputs (flat indices)
    input_sign: np.ndarray  # their s: +1 at the upper bound, -1 at the lower
    input_slot: np.ndarray  # their positions among np.flatnonzero(fixed)
                            # (without elimination: all fixed are inputs)


def _cho_solve(chol, b):
    """``scipy.linalg.cho_solve(chol, b, check_finite=False)`` without its
    argument handling (the same LAPACK ``potrs`` call, a few microseconds
    less on each of the several solves of a step)."""
    if b.size == 0:                     # every input fixed, or no rows
        return np.empty_like(b, dtype=float)
    x, info = scipy.linalg.lapack.dpotrs(chol[0], b, lower=chol[1])
    if info != 0:
        raise ValueError(f"illegal value in argument {-info} of LAPACK potrs")
    return x


def _rows_times(H, rows, v):
    """``H[rows] @ v``: by copying the rows when they are few, else from the
    whole product (a copy of most of H costs three products)."""
    if 2 * np.count_nonzero(rows) < rows.size:
        return H[rows] @ v
    return (H @ v)[rows]


def _well_conditioned_cholesky(S):
    """``cho_factor(S)``, None for an empty `S`, False when `S` is singular
    or its Cholesky diagonal spans more than 1e7 (multipliers not defined
    well enough to certify anything)."""
    if not S.size:
        return None
    try:
        chol_S = scipy.linalg.cho_factor(S, check_finite=False)
    except np.linalg.LinAlgError:
        return False
    diagonal = np.abs(np.diag(chol_S[0]))
    return chol_S if diagonal.min() > 1e-7 * diagonal.max() else False


def _independent_subset(S):
    """Rows of a well-conditioned independent subset of the active rows.

    Pivoted Cholesky of the Schur complement ``S = E_f H_ff^-1 E_f'`` (LAPACK
    ``pstrf``: the same pivots as a column-pivoted QR of ``H_ff^-1/2 E_f'``)
    stops when the remaining pivots fall below ``1e-12`` of the largest;
    returns the kept rows (in pivot order) and the Cholesky factor of their ``S``
    (None if none is kept).
    """
    if not S.size:
        return np.zeros(0, dtype=np.int64), None
    c, pivots, rank, _ = scipy.linalg.lapack.dpstrf(
        S, lower=0, tol=1e-12 * max(np.diag(S).max(), 0.0))
    if rank == 0 or not np.all(np.isfinite(c[:rank, :rank])):
        return np.zeros(0, dtype=np.int64), None
    # In pivot order, S[kept][:, kept] = c' c: c is its upper Cholesky factor.
    return pivots[:rank] - 1, (np.triu(c[:rank, :rank]), False)


class _ActiveSetPredictor:
    """Solve the tracking QP on a predicted active set and certify it.

    The idea and why a passed check is the QP optimum: :ref:`mpc-active-set`.
    Here the QP is condensed to the stacked input deviations ``v = [du_0 ..
    du_{N-1}]`` (``X = Phi dx_0 + Gamma v + D``); the predicted active set
    is ``(side, rows)``: per input -1/0/+1 (at the lower bound, free, at the
    upper bound), per stage a mask of the 2 p output rows.

    Two backends solve the same equality QP (same rounds, checks and
    certificate; results equal to ~1e-12 relative):

    * ``'riccati'`` (``N q >= 200``): the condensed Hessian ``H = 2
      (Gamma' Qbar Gamma + Rbar)`` is never formed.  Its solves are LQ
      solves by the Riccati recursion
      (:class:`~dmdctrl.mpc._riccati.RiccatiFactor`, factored once, every
      input free, ``O(N (r^3 + r^2 q + q^3))``; a solve is one backward and
      one forward sweep, ``O(N r (r + q))``).  The fixed inputs are
      equality constraints ``s u_j = s bound_j`` like the active rows
      ``a_i' x_{stage_i} = b_i`` (``a_i = sign C_pixel'``), so a new
      free-input set needs no new factorisation.  A constraint's column is
      the LQ solve with its unit term (state term ``a_i`` at its stage,
      input term ``s e_j``): inputs ``-H^-1 c``, states ``-Gamma H^-1 c``,
      so the Schur complement ``S = C H^-1 C'`` is read off the solves'
      states and inputs.  Its entries depend only on two constraints:
      :class:`_ConstraintStore` keeps those of every constraint met (at
      most 1536), so a correction round or the next step's shifted set
      solves only the constraints new to it.  A step is one LQ solve
      without constraints (the constraints' values ``C v_0 - b``), and per
      round ``S lambda = C v_0 - b``, one LQ solve with the constraints
      priced at ``lambda`` (the minimiser; the fixed inputs' multipliers
      are their ``lambda``) and the all-rows check.  Dependent constraints
      (rows of one stage beyond ``r``, rows whose inputs are all fixed)
      are reduced as on the dense path, the dropped ones with multiplier 0.
      An active set with more than 256 fixed inputs (heaters saturated
      over much of the horizon) has them eliminated instead: the factor of
      that free-input set (at most 8 kept, each with its own store), whose
      Schur complement then holds the rows only.
    * ``'dense'`` (``N q < 200``): the Cholesky factor of ``H_ff`` per
      free-input set and ``W = H_ff^-1 E_f'``; a new active set copies the
      rows of ``E`` and the columns of ``W`` it shares with the last factor
      (same free inputs).  ``Gamma``, ``H``, ``G`` are formed on first use
      (the dual active-set method reads them too).

    Measured on the README loop (reference plate, Gaussian target, zero
    initial field, 40 steps; 2 cores shared with other jobs, load 2-3):
    the dense path's median step grew from 1.45 ms at ``N = 10`` to 26 ms
    at ``N = 40`` (18x; the steps with a new active set 20-120 ms, the
    ``(N q)^2`` Cholesky factor and its solves); the Riccati path takes
    about 1.6-2.0 / 4.0-4.3 / 7.5-11 ms at ``N = 10 / 20 / 40``, the
    all-rows check (an ``(N x r)(r x p)`` product per round) now the
    largest part (with every touching row predicted; predicting the
    binding rows only, :meth:`_predict_from_multipliers`, the certified
    step needs 1.4-1.5 instead of 1.7-3.3 rounds and the median falls to
    1.3 / 1.9 / 4.8 ms).  The crossover, CPU median per step: at ``N q = 108``
    and ``180`` the dense path is as fast or up to 10 % faster (the sweeps'
    per-stage overhead against a small dense factor), at ``N q = 360`` the
    Riccati path is 10-15 % faster (1.7 against 2.0 ms).

    Factorizations depend only on the target and the active set, so they
    are cached per active set: a step whose active set repeats costs LQ
    solves (dense: triangular solves) and one all-rows product per round.
    The all-rows check is one ``(N x r)(r x p)`` product into the
    stage-major excess that the carried working set then reads (no second
    pass over the ``p x N`` outputs); `row_threads`
    (:class:`~dmdctrl.mpc._layout.RowThreads`, the controller's) gives a
    large one the caller's BLAS threads.
    """

    def __init__(self, A, B, C, Q, QN, R, horizon, du_min, du_max, y_min, y_max,
                 residual, tolerance, backend=None, row_threads=None,
                 C_rows=None):
        r, q, N = A.shape[0], B.shape[1], horizon
        if backend not in (None, "riccati", "dense"):
            raise ValueError(f"backend must be None, 'riccati' or 'dense', "
                             f"got {backend!r}")
        self.r, self.q, self.N, self.C = r, q, N, C
        # C' contiguous: the all-rows check X' C' is a plain (N x r)(r x p)
        # product (half the time of the transposed operand's); `C_rows`, if
        # given, is it (the controller's, shared across targets: at 65,536
        # pixels a 107 MB copy a target).
        self._C_rows = np.ascontiguousarray(C.T) if C_rows is None else C_rows
        self.row_threads = RowThreads() if row_threads is None else row_threads
        self.du_min, self.du_max = np.tile(du_min, N), np.tile(du_max, N)
        self.y_min, self.y_max = y_min, y_max
        self.tolerance = tolerance
        self._A, self._B = A, B
        powers = [np.eye(r)]
        for _ in range(N):
            powers.append(A @ powers[-1])
        self._powers = powers
        self.Phi = np.vstack(powers[1:])                           # (N r, r)
        # D = [sum_{i <= k} A^i] residual as one product: an offset-free MPC
        # re-centres every step, and N matrix-vector products cost more.
        self._drift_map = np.cumsum(np.stack(powers[:N]), axis=0).reshape(N * r, r)
        self.D = np.zeros(N * r)
        self._residual = None
        self._set_drift(residual)
        self.Q, self._QN, self._R = Q, QN, R
        self.riccati = (N * q >= _RICCATI_FROM if backend is None
                        else backend == "riccati")
        # Constraints whose Schur complement entries the Riccati path keeps
        # (an 18 MB matrix at most), and the store.
        self._constraint_limit = 1536
        self._stores = {}
        self.prediction = None
        # Rows the last certified solution touched without binding: checked
        # first (cheaply) when the prediction's first round is not certified.
        self._candidates = None
        self.rejection = None
        self._factors = {}
        self._hessians = {}
        self._recent = None     # the last factor, whose W columns may be reused

    # The condensed matrices: the dense path and the dual active-set method
    # read them; the Riccati path never forms them (O(N^2 r q) memory and
    # time), so they are formed on first use.
    @functools.cached_property
    def Gamma(self):
        """``(N r, N q)``: the states' response to the stacked inputs."""
        r, q, N = self.r, self.q, self.N
        # Block lower-triangular Toeplitz: N distinct blocks A^d B.
        markov = [power @ self._B for power in self._powers[:N]]
        Gamma = np.zeros((N * r, N * q))
        for k in range(N):
            for j in range(k + 1):
                Gamma[k * r:(k + 1) * r, j * q:(j + 1) * q] = markov[k - j]
        return Gamma

    @functools.cached_property
    def Rbar(self):
        return np.kron(np.eye(self.N), self._R)

    @functools.cached_property
    def _weighted_Gamma(self):
        """``Qbar Gamma``, block row by block row (``Qbar`` is block
        diagonal: ``N r^2 N q`` flops instead of ``(N r)^2 N q``)."""
        r, N = self.r, self.N
        weighted = np.empty_like(self.Gamma)
        for k in range(N):
            rows = slice(k * r, (k + 1) * r)
            weight = self.Q if k < N - 1 else self._QN
            weighted[rows] = weight @ self.Gamma[rows]
        return weighted

    @functools.cached_property
    def H(self):
        """The condensed Hessian ``2 (Gamma' Qbar Gamma + Rbar)``.

        By block rows of the upper triangle: block ``(i, j)``, ``j >= i``,
        sums over the stages ``k >= j`` only (``Gamma`` is block lower
        triangular), about a sixth of the flops of the dense products
        (measured at ``N = 40``, ``r = 40``, ``q = 36``: H and G 535 ms ->
        100 ms; at ``N = 10``: 9.4 -> 2.5 ms).
        """
        r, q, N = self.r, self.q, self.N
        Gamma, weighted = self.Gamma, self._weighted_Gamma
        H = np.empty((N * q, N * q))
        for i in range(N):
            columns = slice(i * q, (i + 1) * q)
            block = Gamma[i * r:, columns].T @ weighted[i * r:, i * q:]
            H[columns, i * q:] = block
            H[i * q:, columns] = block.T
        H += self.Rbar
        H += H.T
        return H

    @functools.cached_property
    def G(self):
        """``2 Gamma' Qbar``: the gradient is ``G (Phi dx_0 + D)`` at v = 0."""
        return 2 * np.ascontiguousarray(self._weighted_Gamma.T)

    def _set_drift(self, residual):
        """``D = [sum_{i <= k} A^i residual]_k`` (in place: readers keep it)."""
        self._residual = np.asarray(residual, dtype=float).copy()
        np.matmul(self._drift_map, self._residual, out=self.D)

    def move_bounds(self, du_min, du_max, y_min, y_max, residual):
        """Re-centre on a new target: new deviation bounds and drift.

        The condensed matrices and cached factors depend on the model only,
        so they stay; ``D`` is ``sum_{i <= k} A^i residual`` again.
        """
        self.du_min, self.du_max = np.tile(du_min, self.N), np.tile(du_max, self.N)
        self.y_min, self.y_max = y_min, y_max
        self._set_drift(residual)

    def predict_from(self, inputs, outputs, shift=True, candidates=None,
                     crowded_only=False):
        """Set the active-set prediction from a solution.

        Inputs within ``1e3 * tolerance`` of a bound and output rows within
        that of theirs count as active.  `inputs` (N, q) are the deviations
        ``u_0..u_{N-1}``, `outputs` (p, N) the deviations of ``C x_1..C x_N``.
        `candidates` (N, 2 p), if given, limits the rows to those the
        solution needed (PIQP's working set, or the rows with a positive
        multiplier): a field held on its bound touches every row, but
        thousands of touching, dependent rows are no active set.  With
        `crowded_only`, the limit applies only when some stage has more
        touching rows than states (else every touching row is predicted).
        With `shift`, stage ``k`` gets the set of stage ``k + 1`` (the last
        stage keeps its own): the guess for the next step.
        """
        tol = 1e3 * self.tolerance
        side = np.zeros((self.N, self.q), dtype=np.int8)
        side[inputs <= self.du_min.reshape(self.N, self.q) + tol] = -1
        side[inputs >= self.du_max.reshape(self.N, self.q) - tol] = 1
        # Stage-major (N, 2 p) directly: `outputs` is often the transpose
        # of contiguous (N, p) rows.
        stages = outputs.T
        rows = np.concatenate([stages >= self.y_max - tol,
                               stages <= self.y_min + tol], axis=1)
        if candidates is not None and (
                not crowded_only or (np.count_nonzero(rows) > self.r and (
                    _stage_counts(rows) > self.r).any())):
            rows &= candidates
        if shift:
            side = np.concatenate([side[1:], side[-1:]])
            rows = np.concatenate([rows[1:], rows[-1:]])
        self.prediction = (side, rows)
        self._candidates = None

    def _predict_from_multipliers(self, factor, side, lam, mu, scale, excess):
        """Set the next step's prediction from a certified solution: the
        constraints with a significant positive multiplier.

        Only those bind (``lam``, ``mu`` above ``1e3 * tolerance * scale``,
        relative to the largest multiplier); the rows that merely touch their
        bound with multiplier 0 are left out.  Predicted as equalities they
        would get negative multipliers and cost a correction round each
        (measured on the README loop at ``N = 40``: the near-terminal stages
        touch 4-5 rows each, of which none bind, every step).  A row of stage
        ``k + 1`` is predicted at stage ``k`` (the plan one step on) and also
        at its own stage ``k``: near the end of the horizon the binding
        pattern is fixed relative to the horizon's end rather than moving
        with it, and a row predicted twice is reduced like any dependent
        row.  Inputs are predicted shifted only (an input has one side).
        """
        significant = 1e3 * self.tolerance * scale
        rows = np.zeros((self.N, 2 * self.C.shape[0]), dtype=bool)
        binding = lam > significant
        rows[factor.stage[binding], factor.index[binding]] = True
        held = np.flatnonzero(factor.fixed)[mu > significant]
        input_side = np.zeros(self.N * self.q, dtype=np.int8)
        input_side[held] = side.ravel()[held]
        input_side = input_side.reshape(self.N, self.q)
        shifted_rows = np.concatenate([rows[1:], rows[-1:]])
        shifted_rows |= rows
        self.prediction = (np.concatenate([input_side[1:], input_side[-1:]]),
                           shifted_rows)
        touching = excess >= -1e3 * self.tolerance
        touching |= np.concatenate([touching[1:], touching[-1:]])
        touching &= ~shifted_rows
        candidates = np.flatnonzero(touching)
        # A field held on its bound touches thousands of (dependent) rows:
        # checking them costs more than it can save (at most N r of them
        # could join independently), so there are no candidates then.
        self._candidates = (candidates if candidates.size <= self.N * self.r
                            else None)

    def forget(self):
        """Drop the prediction (the factorisations stay cached)."""
        self.prediction = None
        self._candidates = None

    def _hessian_factor(self, side):
        """Cholesky factor of the free-input block of the condensed Hessian."""
        key = side.tobytes()
        if key not in self._hessians:
            if len(self._hessians) > 32:
                self._hessians.clear()
            free = side.ravel() == 0
            try:
                self._hessians[key] = scipy.linalg.cho_factor(
                    self.H[free][:, free], check_finite=False)
            except np.linalg.LinAlgError:
                self._hessians[key] = None
        return self._hessians[key]

    def _stage_rows(self, rows):
        """Active rows ``(stage, mask index)``, at most ``r`` per stage.

        A stage's rows ``sign C_i x_k`` live in the ``r`` coordinates of
        ``x_k``: more than ``r`` of them are linearly dependent (a plate
        held on its bound makes all 2500 pixels active for 40 coordinates).
        Of such a stage, the ``r`` rows that LU with partial pivoting picks
        (an independent set when the rows have rank ``r``) stand for all;
        the others get multiplier 0 and are checked like inactive rows.
        """
        p, r = self.C.shape
        # (np.nonzero of the 2-D mask costs ~90 us at (10, 5000); the flat
        # indices, the same pairs in the same order, ~8 us.)
        stage, index = np.divmod(np.flatnonzero(rows), rows.shape[1])
        keep = np.ones(stage.size, dtype=bool)
        crowded = (np.flatnonzero(np.bincount(stage, minlength=self.N) > r)
                   if stage.size > r else ())
        for k in crowded:
            at = np.flatnonzero(stage == k)
            lu, pivots, _ = scipy.linalg.lapack.dgetrf(self.C[index[at] % p])
            order = np.arange(at.size)
            for i, j in enumerate(pivots):
                order[i], order[j] = order[j], order[i]
            keep[at] = False
            keep[at[order[:r]]] = True
        return stage[keep], index[keep]

    def _known_rows(self, reuse, stage, index):
        """Which active rows ``(stage, index)`` the factor `reuse` has, and
        where: a mask over the rows and their positions in `reuse`."""
        if reuse is None or not reuse.stage.size:
            return np.zeros(stage.size, dtype=bool), np.zeros(0, dtype=np.int64)
        width = 2 * self.C.shape[0]
        known = reuse.stage * width + reuse.index
        order = np.argsort(known, kind="stable")
        known = known[order]
        wanted = stage * width + index
        at = np.minimum(np.searchsorted(known, wanted), known.size - 1)
        found = known[at] == wanted
        return found, order[at[found]]

    def _constraint_rows(self, stage, pixel, sign, found, source, reuse):
        """The active rows' ``E = sign C_pixel Gamma_stage`` (rows of `reuse`
        copied where `found`)."""
        r = self.r
        E = np.empty((stage.size, self.N * self.q))
        if source.size:
            E[found] = reuse.E[source]
        new = np.flatnonzero(~found)
        for k in np.unique(stage[new]):
            at = new[stage[new] == k]
            E[at] = sign[at, None] * (self.C[pixel[at]]
                                      @ self.Gamma[k * r:(k + 1) * r])
        return E

    def _factor(self, side, rows, reuse=None):
        """Everything the solve needs for one active set (cached), by this
        predictor's backend (:meth:`_riccati_factor` or
        :meth:`_dense_factor`, which reads `reuse`); None if singular."""
        # The active rows' flat indices: a key of a few bytes (hashing the
        # (N, 2 p) mask itself costs ~20 us a look-up).
        key = (side.tobytes(), np.flatnonzero(rows).tobytes())
        if key in self._factors:
            return self._factors[key]
        if len(self._factors) > 64:
            self._factors.clear()
        factor = (self._riccati_factor(side, rows) if self.riccati
                  else self._dense_factor(side, rows, reuse))
        self._factors[key] = factor
        return factor

    def _dense_factor(self, side, rows, reuse=None):
        """:meth:`_factor` on the dense path.

        `reuse`: the factor of the last round (of this step or an earlier
        one).  A correction round adds a few rows to the last set, and the
        next step's shifted set mostly repeats the rows of the last (a pixel
        active at stages k and k + 1): the rows of ``E`` and, with the same
        free inputs, the columns of ``W = H_ff^-1 E_f'`` that `reuse` has
        are copied (each column of the solve depends on its own row of
        ``E`` only), only the new rows need products and solves.
        """
        chol = self._hessian_factor(side)
        p = self.C.shape[0]
        fixed = side.ravel() != 0
        free = ~fixed
        stage, index = self._stage_rows(rows)
        sign = np.where(index < p, 1.0, -1.0)
        pixel = index % p
        found, source = self._known_rows(reuse, stage, index)
        E = self._constraint_rows(stage, pixel, sign, found, source, reuse)
        factor = None
        if chol is not None:
            E_f = E[:, free]
            if reuse is not None and reuse.chol is chol and source.size:
                W = np.empty((E_f.shape[1], E_f.shape[0]))   # H_ff^-1 E_f'
                W[:, found] = reuse.W[:, source]
                if not found.all():
                    W[:, ~found] = _cho_solve(chol, E_f[~found].T)
            else:
                W = _cho_solve(chol, E_f.T)
            S = E_f @ W
            chol_S = _well_conditioned_cholesky(S)
            if chol_S is False:
                # Dependent rows (across stages, or more rows than free
                # inputs): an independent subset carries the multipliers.
                keep, chol_S = _independent_subset(S)
                stage, index, sign, pixel = (stage[keep], index[keep],
                                             sign[keep], pixel[keep])
                E, W = E[keep], W[:, keep]
            factor = _ActiveFactor(fixed=fixed, free=free, chol=chol, E=E,
                                   W=W, chol_S=chol_S, stage=stage,
                                   pixel=pixel, sign=sign, index=index)
        return factor

    def _constraint_store(self, eliminated=None):
        """The Riccati path's LQ factor with the inputs `eliminated` (a flat
        mask; default none: every input free) held fixed, and its stored
        Schur entries (formed on first use; at most 8 kept)."""
        if eliminated is None:
            eliminated = np.zeros(self.N * self.q, dtype=bool)
        key = eliminated.tobytes()
        if key not in self._stores:
            if len(self._stores) >= 8:
                self._stores.clear()
            N = self.N
            try:
                riccati = RiccatiFactor(
                    self._A, self._B, [2 * self.Q] * (N - 1) + [2 * self._QN],
                    [2 * self._R] * N,
                    free=~eliminated.reshape(N, self.q), explicit_inverse=True)
            except np.linalg.LinAlgError:
                self._stores[key] = None
            else:
                self._stores[key] = _ConstraintStore(riccati,
                                                     self._constraint_limit)
        return self._stores[key]

    def _riccati_factor(self, side, rows):
        """:meth:`_factor` on the Riccati path.

        Up to ``_INPUT_CONSTRAINTS_UP_TO`` fixed inputs are equality
        constraints like the active rows (on the factor with every input
        free, which then never changes: a new free-input set costs only the
        columns of its newly fixed inputs); more are eliminated (the factor
        of that free-input set).  The Schur complement comes from the
        store's entries (constraints new to it cost one stacked LQ solve).
        No last factor to reuse: the stored entries serve every active set.
        """
        p, width = self.C.shape[0], 2 * self.C.shape[0]
        flat_side = side.ravel()
        fixed = flat_side != 0
        eliminated = (fixed if fixed.sum() > _INPUT_CONSTRAINTS_UP_TO
                      else np.zeros_like(fixed))
        store = self._constraint_store(eliminated)
        if store is None:
            return None
        stage, index = self._stage_rows(rows)
        sign = np.where(index < p, 1.0, -1.0)
        pixel = index % p
        normals = sign[:, None] * self.C[pixel]
        inputs = np.flatnonzero(fixed & ~eliminated)
        input_sign = flat_side[inputs].astype(float)
        m, n = stage.size, inputs.size
        # Keys: rows by (stage, mask index), inputs below them by (index, s).
        keys = (stage * width + index).tolist() + (
            -1 - 2 * inputs - (input_sign > 0)).tolist()
        _, S = store.schur(
            keys, np.concatenate([stage, np.full(n, -1)]),
            np.concatenate([normals, np.zeros((n, self.r))]),
            np.concatenate([np.full(m, -1), inputs]),
            np.concatenate([np.zeros(m), input_sign]))
        chol_S = _well_conditioned_cholesky(S)
        keep = np.arange(m + n)
        if chol_S is False:
            # Dependent constraints (rows of the same or other stages, or
            # rows with the inputs that reach them fixed): an independent
            # subset carries the multipliers, the others get 0.  Its factor
            # again in the constraints' order (rows, then inputs).
            keep = np.sort(_independent_subset(S)[0])
            try:
                chol_S = (scipy.linalg.cho_factor(S[np.ix_(keep, keep)],
                                                  check_finite=False)
                          if keep.size else None)
            except np.linalg.LinAlgError:
                return None
        kept_rows, kept_inputs = keep[keep < m], keep[keep >= m] - m
        factor = _RiccatiActiveFactor(
            fixed=fixed, free=~fixed, store=store, eliminated=eliminated,
            chol_S=chol_S, stage=stage[kept_rows],
            pixel=pixel[kept_rows], sign=sign[kept_rows],
            index=index[kept_rows], normals=normals[kept_rows],
            inputs=inputs[kept_inputs], input_sign=input_sign[kept_inputs],
            input_slot=kept_inputs)
        return factor

    def _riccati_unconstrained(self, dx0, factor=None, side=None):
        """The LQ minimiser without active constraints: every input free
        (the same for every round of a step), or with the inputs the
        `factor` eliminates held at their bounds of `side` (moved into the
        drift and the input terms); and the drift and input terms."""
        N, r, q = self.N, self.r, self.q
        drift = np.broadcast_to(self._residual, (N, r))
        input_terms = None
        if factor is not None and factor.eliminated.any():
            held = self._fixed_values(factor.eliminated, side).reshape(N, q)
            drift = drift + held @ self._B.T
            input_terms = 2 * held @ self._R.T
            riccati = factor.store.riccati
        else:
            riccati = self._constraint_store().riccati
        states, inputs = riccati.solve(dx0, input_terms=input_terms,
                                       drift=drift)
        return states, inputs, drift, input_terms

    def _fixed_values(self, mask, side):
        """The stacked inputs with those of `mask` at their bound of `side`,
        0 elsewhere."""
        flat_side = side.ravel()
        values = np.zeros(self.N * self.q)
        values[mask] = np.where(flat_side[mask] > 0, self.du_max[mask],
                                self.du_min[mask])
        return values

    def _riccati_equality_solution(self, factor, side, dx0, unconstrained):
        """:meth:`_equality_solution` on the Riccati path, with the states and
        whether every fixed input is at its bound in them.

        With the constraints' values at the unconstrained minimiser
        (`unconstrained`, :meth:`_riccati_unconstrained`), ``S lambda = C
        v_0 - b``; one LQ solve with the constraints priced at ``lambda``
        (state terms ``lambda_i a_i``, input terms ``lambda_j s_j``) is the
        minimiser.  The multipliers of fixed inputs that are constraints
        are their ``lambda``; of eliminated ones, minus the side times the
        objective's gradient there (what their bounds balance).
        """
        N, r, q = self.N, self.r, self.q
        if factor.eliminated.any():
            unconstrained = self._riccati_unconstrained(dx0, factor, side)
        states0, inputs0, drift, input_terms = unconstrained
        riccati = factor.store.riccati
        flat_side, fixed = side.ravel(), factor.fixed
        lam = np.zeros(factor.stage.size)
        mu = np.zeros(int(fixed.sum()))
        state_terms = None
        if factor.chol_S is not None:
            bound = np.where(factor.sign > 0, self.y_max[factor.pixel],
                             -self.y_min[factor.pixel])
            row_values = np.einsum("ar,ar->a", factor.normals,
                                   states0[factor.stage]) - bound
            limit = np.where(factor.input_sign > 0,
                             self.du_max[factor.inputs],
                             -self.du_min[factor.inputs])
            input_values = (factor.input_sign * inputs0.ravel()[factor.inputs]
                            - limit)
            multipliers = _cho_solve(
                factor.chol_S, np.concatenate([row_values, input_values]))
            m = factor.stage.size
            lam, mu_kept = multipliers[:m], multipliers[m:]
            mu[factor.input_slot] = mu_kept
            state_terms = np.zeros((N, r))
            np.add.at(state_terms, factor.stage, lam[:, None] * factor.normals)
            priced = np.zeros(N * q)
            priced[factor.inputs] = mu_kept * factor.input_sign
            input_terms = (priced.reshape(N, q) if input_terms is None
                           else input_terms + priced.reshape(N, q))
        elif not factor.eliminated.any():
            v = inputs0.ravel() + self._fixed_values(fixed, side)
            return v, lam, mu, states0, True
        eliminated = factor.eliminated.any()
        solved = riccati.solve(dx0, state_terms=state_terms,
                               input_terms=input_terms, drift=drift,
                               gradient=eliminated)
        states, inputs = solved[0], solved[1]
        if eliminated:
            # All fixed inputs are eliminated (never some of each).
            mu = -flat_side[fixed] * solved[2].ravel()[fixed]
        # The fixed inputs exactly at their bounds (the equality constraints
        # hold them there to round-off).  One the reduction dropped as
        # dependent is held there only if the dependent set is consistent:
        # else the states came from other inputs, and `consistent` (False)
        # keeps the round from being certified.
        v = inputs.ravel()
        held = self._fixed_values(fixed, side)[fixed]
        # (Eliminated inputs are not variables of the solve: exact as given.)
        consistent = eliminated or not held.size or np.abs(
            v[fixed] - held).max() <= (_HELD_TOLERANCE * self.tolerance
                                       * max(1.0, np.abs(held).max()))
        v[fixed] = held
        return v, lam, mu, states, consistent

    def _equality_solution(self, factor, side, g, base):
        """Minimiser with the active set as equalities, and its multipliers."""
        r = self.r
        free, fixed = factor.free, factor.fixed
        flat_side = side.ravel()
        v = self._fixed_values(fixed, side)
        E = factor.E
        stage, pixel, sign = factor.stage, factor.pixel, factor.sign
        bound = np.where(sign > 0, self.y_max[pixel], -self.y_min[pixel])
        base_rows = sign * np.einsum("ar,ar->a", self.C[pixel],
                                     base.reshape(self.N, r)[stage])
        e = bound - base_rows - E[:, fixed] @ v[fixed]
        rhs = g[free]
        if fixed.any():
            rhs += _rows_times(self.H, free, v)  # v is zero on the free inputs
        u_free = -_cho_solve(factor.chol, rhs)
        lam = np.zeros(0)
        if E.shape[0]:
            # E_f (u_free - W lam) = e  ->  S lam = E_f u_free - e
            lam = _cho_solve(factor.chol_S, E[:, free] @ u_free - e)
            u_free -= factor.W @ lam
        v[free] = u_free
        gradient = _rows_times(self.H, fixed, v) + g[fixed] + E[:, fixed].T @ lam
        mu = -flat_side[fixed] * gradient
        return v, lam, mu

    def _cost(self, dx0, states, inputs):
        """``dx0' Q dx0 + X' Qbar X + v' Rbar v``, stage by stage."""
        return dx0 @ self.Q @ dx0 + _stage_cost(states, inputs, self.Q,
                                                self._QN, self._R)

    def _excess(self, states):
        """:func:`~._layout._stage_excess` with this QP's bounds."""
        return _stage_excess(states, self._C_rows, self.y_min, self.y_max,
                             self.row_threads.threads)

    def _add_most_violated(self, rows, excess):
        """Set in `rows` the (up to) ``_ACTIVE_ROWS_PER_ROUND`` most violated
        rows of each stage and side that has a violated row."""
        p = self.C.shape[0]
        stage, column = _most_violated_rows(
            excess, p, min(_ACTIVE_ROWS_PER_ROUND, p), self.tolerance)
        rows[stage, column] = True

    def _violated_rows(self, candidates, states):
        """The flat (N, 2 p) indices among `candidates` of the rows that
        `states` violate by more than the tolerance."""
        p = self.C.shape[0]
        stage, index = np.divmod(candidates, 2 * p)
        upper = index < p
        pixel = index % p
        values = np.einsum("ar,ar->a", self.C[pixel], states[stage])
        excess = np.where(upper, values - self.y_max[pixel],
                          self.y_min[pixel] - values)
        return candidates[excess > self.tolerance]

    @staticmethod
    def _correct(side, rows, factor, low, high, negative_rows,
                 negative_inputs):
        """One primal-dual correction of the active set `side`, `rows` (in
        place): inputs beyond a bound are fixed at it, constraints with a
        negative multiplier leave."""
        flat = side.reshape(-1)             # a view: side is contiguous
        flat[low] = -1
        flat[high] = 1
        flat[np.flatnonzero(factor.fixed)[negative_inputs]] = 0
        rows[factor.stage[negative_rows], factor.index[negative_rows]] = False

    def prepare_cold_start(self, previous=None):
        """Form the LQ factor that the cold start (and the Riccati path)
        reads, if a first step will be searched.

        It depends on the model, the weights and the horizon only, not on
        the target or the bounds: it is built with the target rather than
        inside the first step, and the factors and stored Schur entries of
        `previous` (this controller's predictor for its last target) are
        taken over when it has the same sizes.
        """
        if previous is not None and (previous.N, previous.r, previous.q) == (
                self.N, self.r, self.q):
            self._stores = previous._stores
        if self.N * self.q >= _COLD_START_FROM:
            self._constraint_store()

    def solve_predicted(self, dx0):
        """Certified optimum from the prediction, or None.

        ``_PREDICTION_ROUNDS`` primal-dual rounds (:meth:`solve`), then,
        when they do not certify it, the dual search started from the same
        guess (:meth:`solve_cold` with `start`): Goldfarb and Idnani's
        method cannot cycle, where the rounds can.
        """
        guess = self.prediction
        solution = self.solve(dx0, rounds=_PREDICTION_ROUNDS)
        if solution is None and guess is not None:
            solution = self.solve_cold(dx0, start=guess)
        return solution

    def solve_cold(self, dx0, max_steps=None, start=None):
        """Certified optimum without a prediction (a first step), or None.

        The active set is searched from the empty set by the dual
        active-set method on this predictor's Riccati path and its stored
        Schur complement entries (:func:`~._cold_start.cold_start_active_set`,
        at most `max_steps` constraints joining or leaving after the warm
        start, default ``_COLD_START_STEPS_PER_STAGE * N``), then
        :meth:`solve` certifies it (two all-rows checks at most), which
        also sets the next step's prediction.  With `start` ``(side,
        rows)`` (a guess: inputs at a bound (N, q), rows (N, 2 p)), the
        search starts from its constraints instead, those with negative
        multipliers dropped.  Not below ``N q = _COLD_START_FROM`` (small
        problems, where PIQP's step is cheap): None there, as when the
        search or the check fails (the prediction is then forgotten).
        """
        self.rejection = "no prediction"
        if self.N * self.q < _COLD_START_FROM:
            return None
        if max_steps is None:
            max_steps = _COLD_START_STEPS_PER_STAGE * self.N
        found = cold_start_active_set(self, dx0, max_steps, start=start)
        if found is None:
            self.rejection = "cold start not found"
            self.forget()
            return None
        self.prediction = found
        self._candidates = None
        solution = self.solve(dx0, rounds=2)
        if solution is None:
            self.forget()
        return solution

    def solve(self, dx0, rounds=6):
        """Certified optimum near the predicted active set, or None.

        A few primal-dual active-set corrections are tried: the most violated
        output row of each stage (and any violated input bound) joins the
        set, constraints with negative multipliers leave it.  In the first
        round the rows the last certified solution touched without binding
        are checked before all rows; violated ones join the set and the
        round is repeated (it does not count among `rounds`, the all-rows
        checks).
        """
        self.rejection = "no prediction"
        if self.prediction is None:
            return None
        side, rows = self.prediction
        side, rows = side.copy(), rows.copy()
        if self.riccati:
            unconstrained = self._riccati_unconstrained(dx0)
        else:
            base = self.Phi @ dx0 + self.D                    # X with v = 0
            g = self.G @ base
        tol = self.tolerance
        p = self.C.shape[0]
        # The last factor of any round (of this or an earlier step): the
        # shifted active set of the next step shares most of its rows.
        factor = self._recent
        candidates = self._candidates
        checks = 0
        while checks < rounds:
            factor = self._factor(side, rows, reuse=factor)
            if factor is None:
                self.rejection = "singular active set"
                return None
            self._recent = factor
            if self.riccati:
                v, lam, mu, states, consistent = self._riccati_equality_solution(
                    factor, side, dx0, unconstrained)
            else:
                v, lam, mu = self._equality_solution(factor, side, g, base)
                states = (base + self.Gamma @ v).reshape(self.N, self.r)
                consistent = True
            low = v < self.du_min - tol
            high = v > self.du_max + tol
            scale = max(1.0, np.abs(lam).max(initial=0.0), np.abs(mu).max(initial=0.0))
            negative_rows = lam < -tol * scale
            negative_inputs = mu < -tol * scale
            if candidates is not None:
                # The rows the last solution touched: a few hundred products
                # of length r instead of the all-rows check.  Violated ones
                # join the set and the equality QP is solved again; the
                # all-rows check follows once they hold.
                joining = self._violated_rows(candidates, states)
                candidates = None
                if joining.size:
                    self._correct(side, rows, factor, low, high,
                                  negative_rows, negative_inputs)
                    rows.reshape(-1)[joining] = True     # a view
                    continue
            checks += 1
            outputs, excess = self._excess(states)
            worst = excess.reshape(self.N, 2, p).max(axis=2).T      # (2, N)
            violated = worst > tol
            if consistent and not (low.any() or high.any() or violated.any()
                                   or negative_rows.any()
                                   or negative_inputs.any()):
                inputs = v.reshape(self.N, self.q)
                cost = self._cost(dx0, states, inputs)
                self._predict_from_multipliers(factor, side, lam, mu, scale,
                                               excess)
                self.rejection = None
                return CertifiedSolution(
                    states=states, inputs=inputs, objective=float(cost),
                    rows=int(np.count_nonzero(rows)), outputs=outputs.T,
                    max_violation=float(max(worst.max(), 0.0)), excess=excess)
            self._correct(side, rows, factor, low, high, negative_rows,
                          negative_inputs)
            # The most violated rows of each stage and side join the set.
            self._add_most_violated(rows, excess)
        self.rejection = "active set not found"
        return None
