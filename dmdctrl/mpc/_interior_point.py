"""A primal-dual interior-point method for the multistage tracking QP.

The tracking QP in deviation variables (the ``dmdctrl.mpc`` package
docstring) is solved in its stage form, not condensed:

    min  dx_0' Q dx_0 + sum_{k=1}^{N} x_k' Q_k x_k + sum_{k<N} u_k' R u_k
         + rho * sum_rows max(0, a_i' x_k(i) - b_i)
    s.t. x_{k+1} = A x_k + B u_k + e,   du_min <= u_k <= du_max

with one output row per pixel, stage and side (``a_i = +-C_pixel``);
``rho = inf`` is the hard QP.  Why and how: the theory page,
:ref:`mpc-interior-point`.  In short:

* Mehrotra's predictor-corrector over *every* output row of the horizon:
  each row's slack and multipliers are vectors of ``2 N p`` entries, its
  value for all rows one ``(N x r)(r x p)`` product, so every iterate is
  checked against every pixel (the per-pixel guarantee) and there is no
  working-set loop.
* The Newton system is the LQ problem of the stage weights ``2 Q_k + C'
  D_k C`` and ``2 R + diag(input-box weights)`` (``D_k`` the barrier
  weights of stage ``k``'s pixels, upper and lower rows added; a soft
  row's slack eliminated analytically, weight ``d_1 d_2 / (d_1 + d_2)``),
  factored by the Riccati recursion of :mod:`dmdctrl.mpc._riccati`: linear
  in the horizon and in the pixels (``C' D_k C`` is one ``(r x p)(p x r)``
  product a stage, the Riccati factor ``O(r^3 + r^2 q + q^3)`` a stage).
* Soft rows that are violated whatever the inputs do (a hot start: every
  pixel above its bound) are no barrier rows: their L1 price is the
  linear term ``rho a_i`` (their multiplier is ``rho`` at the optimum).

Memory per step: ``O(N p)`` for the row vectors (slacks, multipliers),
``O(p r)`` for ``C`` and one scaled copy, ``O(N (r^2 + q^2))`` for the
factors; never rows x rows.
"""

import dataclasses

import numpy as np

from ._layout import (RowThreads, _all_rows_product, _signed_row_sums,
                      _stage_cost, _stage_excess)
from ._results import MPCError, MPCInfeasibleError
from ._riccati import RiccatiFactor
from ._working_set import first_stage_reach


#: The complementarity products of a start (times rho for the soft QP).
_START_MU = 0.1

#: Gondzio centrality correctors per iteration, at most (default plate hot
#: start: 47 -> 40 iterations in its first step, 38 -> 30 in its second).
_CORRECTORS = 2

#: Fraction of the distance to the boundary a step may go.
_STEP_FRACTION = 0.995

#: Relative accuracy of a converged solve (residuals, duality measure).
_ACCURACY = 1e-11

#: Iterations of the hard attempt of a soft QP before the soft QP is solved
#: (a hard QP without a solution is found by its diverging multipliers;
#: feasible ones converged in 10-50 iterations on the reference plate).
_HARD_ATTEMPT = 60

#: Relative accuracy accepted when the Newton step breaks down before
#: _ACCURACY is reached (the Riccati factor of barrier weights beyond 1e20
#: is not definite).  Reference plate from its zero field, every row: the
#: breakdown came at iteration 17; 1e-10 was reached at iteration 21 and
#: its objective is 5e-12 from the exact (active-set) optimum's.
_BREAKDOWN_ACCURACY = 1e-8

#: The penalty of the feasibility probe after a hard solve failed.
_PROBE_PENALTY = 1e8

#: Most violated rows of each stage and side that join a working set per
#: round (:meth:`_InteriorPointQP.solve_working_set`).
_WORKING_ROWS_PER_STAGE = 80

#: Working-set rounds before every row is solved at once.
_WORKING_ROUNDS = 30

#: A stage and side whose rows are still violated after a round grows its
#: rows by this factor (10,000 px from the plate at its lower bound: 16
#: rounds and 590 iterations doubling, 12 and 483 at four times).
_WORKING_SET_GROWTH = 4

#: Relative accuracy of a working-set round.  The solves on a few thousand
#: nearly parallel rows at their kinks stall at the last digits of
#: _ACCURACY (the Riccati factor of weights beyond 1e20 loses definiteness);
#: 1e-9 leaves the objective within 1e-11 of the every-row solve's.
_WORKING_SET_ACCURACY = 1e-9


@dataclasses.dataclass(frozen=True)
class InteriorPointSolution:
    """The optimum found by :class:`_InteriorPointQP` (deviation variables)."""

    inputs: np.ndarray        # (N, q)
    states: np.ndarray        # (N, r)
    outputs: np.ndarray       # (p, N)
    objective: float          # with the initial stage's cost and the L1 price
    max_violation: float
    slack: float              # largest row violation paid for (soft)
    relaxed: bool
    rows: int                 # rows at their bound (active)
    priced: int               # rows priced linearly
    iterations: int           # Newton iterations
    candidates: np.ndarray    # (N, 2 p) bool: the active rows (for a polish)
    excess: np.ndarray        # (N, 2 p): every row's excess at the optimum
    priced_rows: np.ndarray   # (N, 2 p) bool: the rows priced linearly
    input_side: np.ndarray = None  # (N, q) int8: -1 / +1 at a lower / upper bound
    binding: np.ndarray = None     # (N, 2 p) bool: every row at its bound
                                   # with a multiplier (candidates uncapped)
    saturated: np.ndarray = None   # (N, 2 p) bool: the rows paid for
    rounds: int = 1           # working-set rounds (solve_working_set)


@dataclasses.dataclass(frozen=True)
class _Trajectory:
    states: np.ndarray
    inputs: np.ndarray


@dataclasses.dataclass
class _Iterate:
    """Primal-dual point: the trajectory, and per output row the slack
    ``t`` of ``a'x + t = b (+ s)``, multiplier ``lam``, soft slack ``s``
    and its multiplier ``nu``; per input bound ``t`` and ``lam``."""

    states: np.ndarray
    inputs: np.ndarray
    t: np.ndarray
    lam: np.ndarray
    s: np.ndarray
    nu: np.ndarray
    t_low: np.ndarray
    lam_low: np.ndarray
    t_high: np.ndarray
    lam_high: np.ndarray


#: A row (or pixel) weight below this fraction of its stage's largest is
#: left out of the Newton terms: it changes no bit of the sum (late in a
#: solve, the rows far from their bound or saturated: half or more).
_NEGLIGIBLE_WEIGHT = 1e-16


def _gram(rows, weights):
    """``rows' diag(weights) rows`` for nonnegative `weights`: as ``S' S``
    with ``S = sqrt(weights) rows``, which NumPy's product of an array's
    transpose with itself computes as a symmetric rank-k update (half
    the flops of the general product)."""
    scaled = rows * np.sqrt(weights)[:, None]
    return scaled.T @ scaled


class _RowSet:
    """The output rows of one solve, as flat indices into the stage-major
    ``(N, 2 p)`` layout ``[upper rows | lower rows]``: values, gradients and
    the Newton system's pixel terms for all of them by products with ``C``.

    Every row of the horizon: products with all of ``C``.  A subset (a
    working set, :meth:`_InteriorPointQP.solve_working_set`): the signed
    rows ``a_i = +-C_pixel`` gathered stage by stage, so that an iteration
    costs ``O(rows r)``, not ``O(N p r)``.
    """

    def __init__(self, qp, mask, y_low, y_high):
        N, p = qp.N, qp.p
        self.qp, self.N, self.p = qp, N, p
        self.flat = np.flatnonzero(mask)
        self.stage = self.flat // (2 * p)
        bound = np.concatenate([y_high, -y_low])
        self.bound = np.broadcast_to(bound, (N, 2 * p)).ravel()[self.flat]
        self.size = self.flat.size
        self._all = self.size == 2 * N * p
        if not self._all:
            index = self.flat % (2 * p)
            sign = np.where(index < p, 1.0, -1.0)
            self._pixel = index % p
            self._normals = qp.C[self._pixel] * sign[:, None]      # (rows, r)
            # flat is sorted, hence stage-major: one slice per stage.
            edges = np.searchsorted(self.stage, np.arange(N + 1))
            self._slices = [slice(edges[k], edges[k + 1]) for k in range(N)]

    def values(self, states):
        """``a_i' x_k`` of every row."""
        if not self._all:
            # A product per stage: no (rows, r) gather of the states.
            values = np.empty(self.size)
            for k, part in enumerate(self._slices):
                if part.stop > part.start:
                    np.matmul(self._normals[part], states[k], out=values[part])
            return values
        outputs = _all_rows_product(states, self.qp._C_rows,
                                    self.qp.row_threads.threads)
        return np.concatenate([outputs, -outputs], axis=1).ravel()

    def gradient(self, z):
        """``sum_i z_i a_i`` per stage, (N, r)."""
        if not self._all:
            total = np.zeros((self.N, self.qp.r))
            for k, part in enumerate(self._slices):
                if part.stop > part.start:
                    total[k] = z[part] @ self._normals[part]
            return total
        full = z.reshape(self.N, 2 * self.p)
        p = self.p
        return (full[:, :p] - full[:, p:]) @ self.qp.C

    def add_newton_terms(self, Q_stages, w):
        """``Q_k += C' D_k C`` (``D_k`` the rows' weights `w` of stage
        ``k``, a pixel's upper and lower rows added), in place."""
        if not self._all:
            for k, part in enumerate(self._slices):
                if part.stop > part.start:
                    weights = w[part]
                    kept = weights >= _NEGLIGIBLE_WEIGHT * weights.max()
                    Q_stages[k] += _gram(self._normals[part][kept],
                                         weights[kept])
            return
        full = w.reshape(self.N, 2 * self.p)
        pixels = full[:, :self.p] + full[:, self.p:]               # (N, p)
        C = self.qp.C
        negligible = pixels < _NEGLIGIBLE_WEIGHT * pixels.max(axis=1,
                                                              keepdims=True)
        for k in range(self.N):
            kept = np.flatnonzero(~negligible[k])
            if 2 * kept.size < self.p:
                Q_stages[k] += _gram(C[kept], pixels[k, kept])
            else:
                Q_stages[k] += _gram(C, pixels[k])


class _InteriorPointQP:
    """The tracking QP's interior-point solver for one model and weights.

    Parameters
    ----------
    A, B, C : arrays (r, r), (r, q), (p, r)
    Q, QN, R : arrays (r, r), (r, r), (q, q)
        The cost weights (no factor 1/2, as in the package docstring).
    horizon : int
    tolerance : float
        A row counts as violated beyond this excess (output units).
    max_iterations : int, optional
        Newton iterations per solve before :class:`MPCError`.
    """

    def __init__(self, A, B, C, Q, QN, R, horizon, tolerance,
                 max_iterations=150, row_threads=None, C_rows=None):
        self.A, self.B, self.C = A, B, C
        self.r, self.q, self.N = A.shape[0], B.shape[1], horizon
        self.p = C.shape[0]
        self.Q, self.QN, self.R = Q, QN, R
        self.tolerance = tolerance
        self.max_iterations = max_iterations
        # C' contiguous: the all-rows products X C' are plain products
        # (`C_rows`, if given: the controller's, shared).
        self._C_rows = np.ascontiguousarray(C.T) if C_rows is None else C_rows
        self.row_threads = RowThreads() if row_threads is None else row_threads
        self._state_weights = np.array([2.0 * Q] * (horizon - 1) + [2.0 * QN])
        self._input_weight = 2.0 * R
        self._reach = None                             # (key, low, high)
        self._free_factor = None        # the Riccati factor without rows
        self._previous = None

    def forget(self):
        """Drop the last step's inputs (the next start's guess)."""
        self._previous = None

    def _excess(self, states, y_low, y_high):
        """:func:`~._layout._stage_excess` (outputs (N, p), excess (N, 2 p))."""
        return _stage_excess(states, self._C_rows, y_low, y_high,
                             self.row_threads.threads)

    # ------------------------------------------------------------ rows
    def _stage_reach(self, du_min, du_max):
        """Per stage, the least and largest input contribution to every
        output: ``sum_{m<k} min/max over the box of C A^m B u`` (N, p) each.

        A row whose free response plus this extreme still misses its
        bound is violated whatever the inputs do.  Cached per box: it
        costs ``N`` products ``(p x r)(r x q)``.
        """
        key = (du_min.tobytes(), du_max.tobytes())
        if self._reach is not None and self._reach[0] == key:
            return self._reach[1], self._reach[2]
        low = np.zeros((self.N, self.p))
        high = np.zeros((self.N, self.p))
        power_B = self.B
        total_low = np.zeros(self.p)
        total_high = np.zeros(self.p)
        finite = np.isfinite(du_min) & np.isfinite(du_max)
        for k in range(self.N):
            gain = self.C @ power_B                       # (p, q)
            if finite.all():
                positive, negative = np.maximum(gain, 0.0), np.minimum(gain, 0.0)
                total_low = total_low + positive @ du_min + negative @ du_max
                total_high = total_high + positive @ du_max + negative @ du_min
            else:
                least, largest = first_stage_reach(gain, du_min, du_max)
                total_low, total_high = total_low + least, total_high + largest
            low[k], high[k] = total_low, total_high
            power_B = self.A @ power_B
        self._reach = (key, low, high)
        return low, high

    def _simulated(self, dx0, inputs, residual):
        states = np.empty((self.N, self.r))
        x = dx0
        pushed = inputs @ self.B.T + residual
        for k in range(self.N):
            x = self.A @ x + pushed[k]
            states[k] = x
        return states

    def unavoidable_rows(self, dx0, du_min, du_max, y_low, y_high, residual):
        """(N, 2 p) mask of the rows violated (by more than ``1e3``
        tolerances) whatever the inputs in the box do."""
        free_response = self._simulated(dx0, np.zeros((self.N, self.q)),
                                        residual)
        _, excess = self._excess(free_response, y_low, y_high)
        margin = 1e3 * self.tolerance
        if not (excess > margin).any():
            return np.zeros_like(excess, dtype=bool)
        low, high = self._stage_reach(du_min, du_max)
        p = self.p
        with np.errstate(invalid="ignore"):
            unavoidable = np.concatenate(
                [excess[:, :p] + low > margin, excess[:, p:] - high > margin],
                axis=1)
        return unavoidable

    # --------------------------------------------------------- solving
    # --------------------------------------------------------- solving
    def solve(self, dx0, du_min, du_max, y_low, y_high, residual, penalty,
              members=None, start=None, try_hard=True, accuracy=_ACCURACY):
        """The optimum of the tracking QP with every pixel row.

        Parameters
        ----------
        dx0 : (r,) array
            The initial state's deviation from the target.
        du_min, du_max : (q,) arrays
            Input-deviation bounds (may be infinite).
        y_low, y_high : (p,) arrays
            Output-deviation bounds (may be infinite).
        residual : (r,) array
            The deviation dynamics' constant ``e``.
        penalty : float or None
            ``rho`` of the soft QP; None: the hard QP.  The soft QP is
            tried hard first (as PIQP's soft fallback): without slacks,
            and its result can be polished by the active-set predictor.
        members : (N, 2 p) bool array, optional
            Solve with these rows only (a working set; default every row).
        start : (N, q) array, optional
            The inputs to start from (default the last solve's, one stage
            on, or the unconstrained optimum).
        try_hard : bool, optional
            False: a soft QP is solved with its slacks at once.
        accuracy : float, optional
            Relative accuracy of the residuals and the duality gap
            (default ``_ACCURACY``); a Newton step that breaks down within
            ``_BREAKDOWN_ACCURACY`` ends the solve there.

        Returns
        -------
        InteriorPointSolution

        Raises
        ------
        MPCInfeasibleError
            ``penalty`` is None and no input sequence meets every row.
        MPCError
            The iteration cap was reached.
        """
        arguments = (dx0, du_min, du_max, y_low, y_high, residual)
        with np.errstate(over="ignore", divide="ignore", invalid="ignore"):
            unavoidable = self.unavoidable_rows(*arguments)
            if penalty is not None and try_hard and not unavoidable.any():
                try:
                    return self._solve(*arguments, None, unavoidable, members,
                                       start, min(_HARD_ATTEMPT,
                                                  self.max_iterations),
                                       accuracy)
                except (_NotConverged, MPCInfeasibleError):
                    pass
            try:
                return self._solve(*arguments, penalty, unavoidable, members,
                                   start, accuracy=accuracy)
            except _NotConverged as failure:
                if penalty is not None:
                    raise MPCError(str(failure)) from None
                message = str(failure)
            # A hard solve that fails is tested by the exact-penalty probe:
            # with a large rho, a slack-free optimum is the hard optimum;
            # slack that stays means no input sequence meets every row.
            try:
                probe = self._solve(*arguments, _PROBE_PENALTY, unavoidable,
                                    members, start, accuracy=accuracy)
            except _NotConverged:
                raise MPCError(message) from None
        if probe.relaxed:
            raise MPCInfeasibleError(
                "the hard-constrained QP is infeasible: the exact-penalty "
                f"solve leaves output rows violated by up to "
                f"{probe.slack:.3g}")
        return probe

    def solve_working_set(self, dx0, du_min, du_max, y_low, y_high, residual,
                          penalty, guess=None):
        """:meth:`solve` on a working set of rows grown until no other row
        is violated: the same optimum, at a cost per iteration set by the
        working set, not by the pixels.

        Each round solves the QP with the working set's rows only and
        checks every row at its optimum (one ``(N x r)(r x p)`` product);
        the (up to) ``_WORKING_ROWS_PER_STAGE`` most violated rows of each
        stage and side then join.  A round without a violated row outside
        the set is the optimum of the whole QP: the other rows hold with
        zero multipliers, so its KKT conditions are the whole QP's.  Rows
        only join, and a stage and side still violated grows its rows by
        ``_WORKING_SET_GROWTH``: the rounds grow like the log of the rows
        needed, capped by ``_WORKING_ROUNDS`` (then every row is solved at
        once).  Each round is solved to ``_WORKING_SET_ACCURACY``.

        Parameters
        ----------
        guess : (N, 2 p) bool array, optional
            Rows to start with (e.g. the last step's active rows, shifted).

        Other parameters, returns and raises as :meth:`solve`.
        """
        N, p = self.N, self.p
        members = (np.zeros((N, 2 * p), dtype=bool) if guess is None
                   else np.array(guess, dtype=bool))
        finite = np.concatenate([np.isfinite(y_high), np.isfinite(y_low)])
        arguments = (dx0, du_min, du_max, y_low, y_high, residual, penalty)
        start, try_hard = None, True
        for round_ in range(1, _WORKING_ROUNDS + 1):
            solution = self.solve(*arguments, members=members, start=start,
                                  try_hard=try_hard,
                                  accuracy=_WORKING_SET_ACCURACY)
            # Slack paid on the working set: its hard QP has no solution,
            # nor has any larger set's (no hard attempt in later rounds).
            try_hard = try_hard and not solution.relaxed
            start = solution.inputs
            with np.errstate(invalid="ignore"):
                violated = ((solution.excess > self.tolerance)
                            & finite[None, :] & ~members & ~solution.priced_rows)
            if not violated.any():
                return dataclasses.replace(solution, rounds=round_)
            score = np.where(violated, solution.excess, -np.inf)
            for side in (slice(0, p), slice(p, 2 * p)):
                block, held = score[:, side], members[:, side]
                counts = np.minimum(np.maximum(
                    _WORKING_ROWS_PER_STAGE,
                    (_WORKING_SET_GROWTH - 1) * held.sum(axis=1)), p)
                for k in np.flatnonzero(np.isfinite(block).any(axis=1)):
                    top = np.argpartition(-block[k], counts[k] - 1)[:counts[k]]
                    held[k, top[np.isfinite(block[k, top])]] = True
        solution = self.solve(*arguments, start=start, try_hard=try_hard,
                              accuracy=_WORKING_SET_ACCURACY)
        return dataclasses.replace(solution, rounds=_WORKING_ROUNDS + 1)

    def _solve(self, dx0, du_min, du_max, y_low, y_high, residual, penalty,
               unavoidable, members=None, start=None, max_iterations=None,
               accuracy=_ACCURACY):
        p = self.p
        soft = penalty is not None
        if not soft and unavoidable.any():
            stage, index = np.divmod(np.flatnonzero(unavoidable)[0], 2 * p)
            raise MPCInfeasibleError(
                "the hard-constrained QP is infeasible: output "
                f"{index % p} misses its {'upper' if index < p else 'lower'} "
                f"bound at stage {stage + 1} whatever the inputs do")
        priced = unavoidable if soft else np.zeros_like(unavoidable)
        finite = np.concatenate([np.isfinite(y_high), np.isfinite(y_low)])
        mask = finite[None, :] & ~priced
        if members is not None:
            mask &= members
        rows = _RowSet(self, mask, y_low, y_high)
        linear = self._priced_terms(priced, penalty)
        if start is not None:
            start = _Trajectory(states=None, inputs=start)
        elif self._previous is not None:
            # The last step's inputs, one stage on: a start near the
            # optimum (about a tenth fewer iterations on a hot start); the
            # states follow from them (_start simulates).
            inputs = np.concatenate([self._previous[1:], self._previous[-1:]])
            start = _Trajectory(states=None, inputs=inputs)
        else:
            start = self._unconstrained(dx0, linear, residual)
        iterate, iterations = self._interior_point(
            rows, linear, dx0, du_min, du_max, residual, penalty, start,
            max_iterations or self.max_iterations, accuracy)
        outputs, excess = self._excess(iterate.states, y_low, y_high)
        if (excess[priced] <= self.tolerance).any():
            # Cannot happen (a priced row misses its bound whatever the
            # inputs do); checked since the price would be wrong.
            raise _NotConverged("a priced output row holds its bound")
        self._previous = iterate.inputs
        return self._solution(dx0, iterate, rows, priced, outputs, excess,
                              penalty, iterations)

    def _priced_terms(self, priced, penalty):
        """Linear state terms ``rho sum_P a_i`` per stage (N, r)."""
        if penalty is None or not priced.any():
            return None
        return penalty * _signed_row_sums(priced, self.C,
                                          C_rows=self._C_rows)

    def _solution(self, dx0, iterate, rows, priced, outputs, excess, penalty,
                  iterations):
        states, inputs = iterate.states, iterate.inputs
        cost = float(dx0 @ self.Q @ dx0
                     + _stage_cost(states, inputs, self.Q, self.QN, self.R))
        positive = np.maximum(excess, 0.0)
        positive[~np.isfinite(positive)] = 0.0
        paid = np.where(positive > self.tolerance, positive, 0.0)
        slack = float(paid.max(initial=0.0))
        if penalty is not None:
            cost += penalty * float(paid.sum())
        # Active: the rows at their bound (within 1e3 tolerances) with the
        # largest multipliers, at most 2 r a stage: held on its bound, a
        # field has thousands of dependent rows at the bound, whose
        # multipliers the interior point spreads over all of them; the
        # predictor certifies an independent subset of the candidates.
        touching = np.abs(excess) <= 1e3 * self.tolerance
        multipliers = np.zeros(excess.size)
        multipliers[rows.flat] = iterate.lam
        multipliers = multipliers.reshape(excess.shape)
        count = min(2 * self.r, multipliers.shape[1])
        kth = np.partition(multipliers, -count, axis=1)[:, -count]
        # A touching row with a negligible multiplier does not bind (a field
        # held exactly on its bound by u = u_s): no candidate.
        significant = max(1e-7, 1e-3 * float(multipliers.max(initial=0.0)))
        candidates = (touching & (multipliers >= kth[:, None])
                      & (multipliers > significant))
        return InteriorPointSolution(
            inputs=inputs, states=states, outputs=outputs.T, objective=cost,
            max_violation=float(positive.max(initial=0.0)), slack=slack,
            relaxed=slack > 0.0, rows=int(np.count_nonzero(candidates)),
            priced=int(np.count_nonzero(priced)), iterations=iterations,
            candidates=candidates, excess=excess, priced_rows=priced,
            input_side=self._input_side(iterate),
            binding=touching & (multipliers > significant),
            saturated=priced | (excess > 1e3 * self.tolerance))

    @staticmethod
    def _input_side(iterate):
        """-1 / +1 for the inputs at their lower / upper bound, (N, q): a
        bound whose multiplier exceeds its slack (an interior point is at
        no bound exactly)."""
        return np.where(iterate.lam_high > iterate.t_high, 1, np.where(
            iterate.lam_low > iterate.t_low, -1, 0)).astype(np.int8)

    # ------------------------------------------------ the Newton steps
    def _start(self, rows, dx0, du_min, du_max, residual, penalty, previous,
               linear=None):
        """A strictly positive starting point from the trajectory
        `previous`, centred at products ``mu`` (see ``_START_MU``)."""
        # The inputs moved into the box (a margin inside) and the states
        # simulated from them: a start far outside the box makes the first
        # Newton steps so long that every slack blocks them.
        width = np.where(np.isfinite(du_max - du_min), du_max - du_min, 1.0)
        margin = 1e-2 * width
        inputs = np.clip(previous.inputs, du_min + margin, du_max - margin)
        inputs = np.where(du_min + margin > du_max - margin,
                          0.5 * (du_min + du_max), inputs)
        states = self._simulated(dx0, inputs, residual)
        # The start's products on the scale of the multipliers to come (a
        # soft row's reach rho): a start too close to the boundary crawls.
        mu = _START_MU * (1.0 if penalty is None else penalty)
        t, lam, s, nu = self._row_start(rows.bound - rows.values(states), mu,
                                        penalty)
        low, high = self._box(du_min, du_max)
        input_floor = np.maximum(1e-2 * width, 1e-2)
        # A violated bound's slack starts at the size of its violation: a
        # small slack would block the step that removes the violation.
        t_low = np.where(low, np.maximum(np.abs(inputs - du_min),
                                         input_floor), 1.0)
        t_high = np.where(high, np.maximum(np.abs(du_max - inputs),
                                           input_floor), 1.0)
        lam_low = np.where(low, mu / t_low, 0.0)
        lam_high = np.where(high, mu / t_high, 0.0)
        # The input bounds take up the start's dual residual (the reduced
        # gradient, e.g. the price of thousands of violated rows on the
        # heaters): a start far from dual feasible crawls (on the hot start
        # of the reference plate 69 iterations without this, 46 with it).
        trial = _Iterate(states=states, inputs=inputs, t=t, lam=lam, s=s,
                         nu=nu, t_low=t_low, lam_low=lam_low, t_high=t_high,
                         lam_high=lam_high)
        reduced = self._dual_residual(*self._gradients(trial, rows, linear))
        lam_low = np.where(low, np.maximum(lam_low, lam_low + reduced), 0.0)
        lam_high = np.where(high, np.maximum(lam_high, lam_high - reduced), 0.0)
        return _Iterate(states=states, inputs=inputs, t=t, lam=lam, s=s, nu=nu,
                        t_low=t_low, lam_low=lam_low, t_high=t_high,
                        lam_high=lam_high)

    def _gradients(self, it, rows, linear):
        """Gradient of the Lagrangian without the dynamics: per stage of
        the states (N, r) and of the inputs (N, q)."""
        g_x = np.einsum("kij,kj->ki", self._state_weights, it.states)
        if linear is not None:
            g_x += linear
        if rows.size:
            g_x += rows.gradient(it.lam)
        g_u = 2.0 * it.inputs @ self.R + it.lam_high - it.lam_low
        return g_x, g_u

    def _newton_weights(self, rows, weight):
        """The stage matrices ``2 Q_k + C' D_k C`` (``D_k`` the pixels'
        weights, upper and lower rows added): one ``(r x p)(p x r)``
        product a stage (of the working set's rows for a subset)."""
        Q_stages = self._state_weights.copy()
        if rows.size:
            rows.add_newton_terms(Q_stages, weight)
        return Q_stages

    def _interior_point(self, rows, linear, dx0, du_min, du_max, residual,
                        penalty, previous, max_iterations, accuracy=_ACCURACY):
        """Mehrotra's predictor-corrector; returns the converged iterate
        and the iterations used."""
        N, q = self.N, self.q
        soft = penalty is not None
        it = self._start(rows, dx0, du_min, du_max, residual, penalty,
                         previous, linear)
        low, high = self._box(du_min, du_max)
        count = max((2 if soft else 1) * rows.size
                    + int(low.sum() + high.sum()), 1)
        du_min_k = np.broadcast_to(du_min, (N, q))
        du_max_k = np.broadcast_to(du_max, (N, q))
        bound_scale = 1.0 + max(
            np.abs(rows.bound).max(initial=0.0),
            np.abs(du_min[np.isfinite(du_min)]).max(initial=0.0),
            np.abs(du_max[np.isfinite(du_max)]).max(initial=0.0))
        values = rows.values(it.states)
        for iteration in range(1, max_iterations + 1):
            # Primal residuals of a x (- s) + t = b and of the box rows.
            r_rows = values + it.t - rows.bound
            if soft:
                r_rows -= it.s
                r_soft = penalty - it.lam - it.nu
            r_low = np.where(low, du_min_k - it.inputs + it.t_low, 0.0)
            r_high = np.where(high, it.inputs + it.t_high - du_max_k, 0.0)
            g_x, g_u = self._gradients(it, rows, linear)
            complementarity = (it.t @ it.lam + (it.s @ it.nu if soft else 0.0)
                               + np.sum(it.t_low * it.lam_low)
                               + np.sum(it.t_high * it.lam_high))
            mu = complementarity / count
            primal = max(np.abs(r_rows).max(initial=0.0),
                         np.abs(r_low).max(initial=0.0),
                         np.abs(r_high).max(initial=0.0))
            dual = np.abs(self._dual_residual(g_x, g_u)).max(initial=0.0)
            scale = 1.0 + max(np.abs(g_x).max(initial=0.0),
                              np.abs(g_u).max(initial=0.0))
            objective = 1.0 + self._magnitude(it, linear)
            reached = max(primal / bound_scale, dual / scale,
                          np.abs(r_soft).max(initial=0.0) / penalty
                          if soft else 0.0,
                          complementarity / (10 * objective))
            if reached <= accuracy:
                return it, iteration - 1
            if not np.isfinite(complementarity) or (
                    not soft and it.lam.max(initial=0.0) > 1e14 * scale):
                break
            # Barrier weights of the rows and of the input bounds.
            # (Capped: a row at its kink or bound to round-off has t/lam
            # and s/nu below 1e-300.)
            if soft:
                weight = 1.0 / np.maximum(it.t / it.lam + it.s / it.nu,
                                          1e-250)
            else:
                weight = it.lam / np.maximum(it.t, 1e-250 * it.lam)
            if not np.all(np.isfinite(weight)):
                break
            weight_low = np.where(low, it.lam_low / it.t_low, 0.0)
            weight_high = np.where(high, it.lam_high / it.t_high, 0.0)
            R_stages = np.broadcast_to(self._input_weight, (N, q, q)).copy()
            R_stages[:, np.arange(q), np.arange(q)] += weight_low + weight_high
            try:
                factor = RiccatiFactor(self.A, self.B,
                                       self._newton_weights(rows, weight),
                                       R_stages)
            except np.linalg.LinAlgError:
                if reached <= _BREAKDOWN_ACCURACY:
                    # Rows at their bound to round-off (thousands of
                    # nearly parallel pixels at the plate's ambient bound):
                    # weights beyond 1e20 leave no definite Newton step,
                    # and the iterate is as accurate as double allows.
                    return it, iteration - 1
                # Weights beyond double range: a hard QP without a solution
                # drives its multipliers to infinity (decided by the probe).
                break

            def direction(c_rows, c_soft, c_low, c_high):
                # Row shift e: d lam = D (a' dx + e).
                shift = r_rows - c_rows / it.lam
                if soft:
                    shift = shift + (c_soft + it.s * r_soft) / it.nu
                shift_low = np.where(low, r_low - np.divide(
                    c_low, it.lam_low, out=np.zeros_like(c_low),
                    where=low), 0.0)
                shift_high = np.where(high, r_high - np.divide(
                    c_high, it.lam_high, out=np.zeros_like(c_high),
                    where=high), 0.0)
                state_terms = g_x + rows.gradient(weight * shift)
                input_terms = (g_u - weight_low * shift_low
                               + weight_high * shift_high)
                d_states, d_inputs = factor.solve(None, state_terms,
                                                  input_terms, None)
                d_values = rows.values(d_states)
                d_lam = weight * (d_values + shift)
                d_t = -(c_rows + it.t * d_lam) / it.lam
                if soft:
                    d_nu = r_soft - d_lam
                    d_s = -(c_soft + it.s * d_nu) / it.nu
                else:
                    d_nu = d_s = np.zeros(0)
                d_lam_low = weight_low * (shift_low - d_inputs)
                d_lam_high = weight_high * (shift_high + d_inputs)
                d_t_low = np.where(low, -(c_low + it.t_low * d_lam_low)
                                   / np.where(low, it.lam_low, 1.0), 0.0)
                d_t_high = np.where(high, -(c_high + it.t_high * d_lam_high)
                                    / np.where(high, it.lam_high, 1.0), 0.0)
                return _Iterate(states=d_states, inputs=d_inputs, t=d_t,
                                lam=d_lam, s=d_s, nu=d_nu, t_low=d_t_low,
                                lam_low=d_lam_low, t_high=d_t_high,
                                lam_high=d_lam_high), d_values

            products = (it.t * it.lam, it.s * it.nu if soft else None,
                        it.t_low * it.lam_low, it.t_high * it.lam_high)
            affine, _ = direction(*products)
            alpha = self._step_length(it, affine, low, high)
            predicted = self._complementarity(it, affine, alpha)
            sigma = (predicted / max(complementarity, 1e-300)) ** 3
            target = sigma * mu
            corrected = (
                products[0] + affine.t * affine.lam - target,
                (products[1] + affine.s * affine.nu - target) if soft else None,
                np.where(low, products[2] + affine.t_low * affine.lam_low
                         - target, 0.0),
                np.where(high, products[3] + affine.t_high * affine.lam_high
                         - target, 0.0))
            step, d_values = direction(*corrected)
            alpha = min(1.0, _STEP_FRACTION
                        * self._step_length(it, step, low, high, fraction=1.0))
            for _ in range(_CORRECTORS if alpha < 0.9 else 0):
                # Gondzio's centrality correctors: the products the step
                # would reach at a longer step are pulled into [0.1, 10]
                # times the target, one more solve on the same factor each
                # (cheap beside the factor's C' D C), kept while the step
                # grows.
                trial = min(1.0, 1.5 * alpha + 0.1)
                pairs = ((it.t, step.t, it.lam, step.lam, None),
                         (it.s, step.s, it.nu, step.nu, None),
                         (it.t_low, step.t_low, it.lam_low, step.lam_low, low),
                         (it.t_high, step.t_high, it.lam_high, step.lam_high,
                          high))
                shifted = []
                for (x, dx, z, dz, mask), c in zip(pairs, corrected):
                    if c is None:
                        shifted.append(None)
                        continue
                    reached = (x + trial * dx) * (z + trial * dz)
                    pull = np.clip(reached, 0.1 * target, 10.0 * target) - reached
                    pull = np.maximum(pull, -10.0 * target)
                    if mask is not None:
                        pull = np.where(mask, pull, 0.0)
                    shifted.append(c - pull)
                candidate, candidate_values = direction(*shifted)
                longer = min(1.0, _STEP_FRACTION * self._step_length(
                    it, candidate, low, high, fraction=1.0))
                if longer < alpha + 0.1 * (trial - alpha):
                    break
                step, d_values, alpha = candidate, candidate_values, longer
                corrected = tuple(shifted)
            it = self._moved(it, step, alpha)
            values = values + alpha * d_values
        else:
            raise _NotConverged(
                f"the interior-point method did not converge in "
                f"{max_iterations} iterations ({rows.size} rows)")
        raise _NotConverged(
            f"the interior-point method broke down after {iteration} "
            f"iterations ({rows.size} rows): its multipliers diverge")

    @staticmethod
    def _row_start(gap, mu, penalty):
        """Slack and multipliers of rows with the given gaps ``b - a'x``
        whose products are `mu`."""
        if penalty is None:
            # A violated row's slack starts at the size of its violation:
            # a small slack would block the step that removes it.
            t = np.maximum(np.abs(gap), 1e-1)
            return t, mu / t, np.zeros(0), np.zeros(0)
        # Each soft row on the central path of its own gap: t lam = s nu
        # = mu, lam + nu = rho, t - s = gap (the positive root of rho s^2 +
        # (rho gap - 2 mu) s - mu gap = 0), so the start is centred and
        # primal feasible whatever the rows' violations.
        b = penalty * gap - 2.0 * mu
        root = np.sqrt((penalty * gap) ** 2 + 4.0 * mu * mu)
        # s = (root - b) / (2 rho); for b >= 0 (then gap > 0) the same
        # root as 2 mu gap / (root + b), without the cancellation.
        s = np.where(b < 0, (root - b) / (2.0 * penalty),
                     2.0 * mu * gap / np.where(b < 0, 1.0, root + b))
        s = np.maximum(s, 1e-300)
        t = s + gap
        nu = mu / s
        lam = penalty - nu
        bad = (t <= 0) | (lam <= 0)
        if bad.any():
            # Round-off at extreme gaps: the nearest interior point.
            t[bad] = np.maximum(gap[bad], 0.0) + mu / penalty
            s[bad] = t[bad] - gap[bad]
            lam[bad] = nu[bad] = 0.5 * penalty
        return t, lam, s, nu

    def _unconstrained(self, dx0, linear, residual):
        """The LQ optimum without inequality rows (a trajectory only)."""
        if self._free_factor is None:
            self._free_factor = RiccatiFactor(
                self.A, self.B, self._state_weights,
                np.broadcast_to(self._input_weight, (self.N, self.q, self.q)))
        states, inputs = self._free_factor.solve(
            dx0, linear, None, np.broadcast_to(residual, (self.N, self.r)))
        return _Trajectory(states=states, inputs=inputs)

    def _box(self, du_min, du_max):
        low = np.broadcast_to(np.isfinite(du_min), (self.N, self.q))
        high = np.broadcast_to(np.isfinite(du_max), (self.N, self.q))
        return low, high

    def _dual_residual(self, g_x, g_u):
        """The reduced gradient ``g_u - B' pi_k`` with the costates of the
        dynamics from the backward sweep (zero at a stationary point)."""
        residual = np.empty_like(g_u)
        pi = np.zeros(self.r)
        for k in range(self.N - 1, -1, -1):
            pi = self.A.T @ pi - g_x[k]
            residual[k] = g_u[k] - self.B.T @ pi
        return residual

    def _magnitude(self, it, linear):
        """Size of the objective's terms: the scale of the duality gap."""
        states, inputs = it.states, it.inputs
        value = _stage_cost(states, inputs, self.Q, self.QN, self.R)
        if linear is not None:
            value += abs(np.sum(linear * states))
        return float(value)

    @staticmethod
    def _largest_step(value, change):
        """Largest alpha in (0, 1] with ``value + alpha change >= 0``."""
        falling = change < 0
        if not falling.any():
            return np.inf
        return float(np.min(-value[falling] / change[falling]))

    def _step_length(self, it, d, low, high, fraction=None):
        alpha = min(self._largest_step(it.t, d.t),
                    self._largest_step(it.lam, d.lam),
                    self._largest_step(it.t_low[low], d.t_low[low]),
                    self._largest_step(it.lam_low[low], d.lam_low[low]),
                    self._largest_step(it.t_high[high], d.t_high[high]),
                    self._largest_step(it.lam_high[high], d.lam_high[high]))
        if it.s.size:
            alpha = min(alpha, self._largest_step(it.s, d.s),
                        self._largest_step(it.nu, d.nu))
        return alpha if fraction is not None else min(1.0, alpha)

    @staticmethod
    def _complementarity(it, d, alpha):
        total = (it.t + alpha * d.t) @ (it.lam + alpha * d.lam)
        if it.s.size:
            total += (it.s + alpha * d.s) @ (it.nu + alpha * d.nu)
        total += np.sum((it.t_low + alpha * d.t_low)
                        * (it.lam_low + alpha * d.lam_low))
        total += np.sum((it.t_high + alpha * d.t_high)
                        * (it.lam_high + alpha * d.lam_high))
        return total

    @staticmethod
    def _moved(it, d, alpha):
        return _Iterate(**{field.name: getattr(it, field.name)
                           + alpha * getattr(d, field.name)
                           for field in dataclasses.fields(_Iterate)})


class _NotConverged(Exception):
    """An iteration cap or a breakdown (message for :class:`MPCError`)."""
