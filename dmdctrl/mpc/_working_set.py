"""The exact working-set scheme for the output-bound rows, on PIQP.

:class:`_OutputBoundQP` holds one stage-structured QP and solves it on a
working set of its output-bound rows; :class:`_SoftenedQP` pairs the hard
QP with its exact-penalty soft twin.  Why the scheme is exact and when the
soft QP is used: the theory page, :ref:`mpc-working-set` and
:ref:`mpc-soft-bounds`.
"""

import numpy as np
import piqp
import scipy.sparse as sp

from ._layout import _signed_row_sums
from ._results import MPCError, MPCInfeasibleError, QPSolution, SoftenedSolution, SparseQP

#: PIQP KKT backends by the name :class:`~dmdctrl.mpc.MPC` accepts.
KKT_SOLVERS = {"multistage": piqp.sparse_multistage, "ldlt": piqp.sparse_ldlt}

#: Most violated rows added per stage and working-set round.
_ROWS_PER_ROUND = 32


def _round_capacity(count):
    """Slots for `count` rows: 50 % headroom, a multiple of 8 (0 for 0)."""
    return int(8 * np.ceil(1.5 * count / 8))


def _piqp_settings(solver, kkt_solver, options):
    settings = solver.settings
    settings.verbose = False
    settings.eps_abs = 1e-9
    settings.eps_rel = 1e-10
    settings.eps_duality_gap_abs = 1e-10
    settings.eps_duality_gap_rel = 1e-10
    settings.kkt_solver = kkt_solver
    for key, value in (options or {}).items():
        if not hasattr(settings, key):
            raise ValueError(f"solver_settings: unknown PIQP setting {key!r}")
        setattr(settings, key, value)


class _OutputBoundQP:
    """A stage-structured QP plus the rows ``y_min <= C x_j <= y_max``.

    The base QP ``min 1/2 z'Pz + c'z, A z = b, x_l <= z <= x_u`` has, for
    each constrained stage ``j``, the state block ``layout.x[j]``.  Row ``i``
    of stage ``j`` on the upper side is ``C_i x_j <= y_max_i``, on the lower
    side ``-C_i x_j <= -y_min_i``.  Soft (`penalty` given): every row handed
    to PIQP gets its own slack ``s >= 0`` (``C_i x_j - s <= y_max_i``)
    priced ``penalty * s``.  Both the tracking and the target QP use this
    one engine.

    The working rows sit in slots of fixed sparsity: each stage has
    ``capacity[0]`` upper-side and ``capacity[1]`` lower-side slots, each
    slot with its slack column (after the base variables); an unused slot is
    the row ``0 <= 1``.  Changing rows is then a PIQP ``update``; only a
    capacity change needs a new ``setup``.
    """

    def __init__(self, P, c, A, x_l, x_u, C, y_min, y_max, layout, penalty,
                 lazy, kkt_solver, options):
        self.P = sp.csc_array(sp.triu(P))
        self.c = np.asarray(c, dtype=float)
        self.A, self.x_l, self.x_u = sp.csc_array(A), x_l, x_u
        self.n_base = self.P.shape[0]
        self.C = np.ascontiguousarray(C)
        self.y_min, self.y_max = y_min, y_max
        self.layout = layout
        self.state_columns = np.asarray(layout.x[:, 0], dtype=np.int64)
        self.penalty = penalty
        self.lazy, self.kkt_solver = lazy, kkt_solver
        self.tolerance, self.max_rounds = options.tolerance, options.max_rounds
        self.solver_settings = options.solver_settings
        self.n_stages = len(self.state_columns)
        self.n_outputs = self.C.shape[0]
        # Columns 0..p-1 of a stage's row mask are upper-side rows, p..2p-1
        # lower-side rows.  Rows with an infinite bound never bind.
        self.finite = np.concatenate([np.isfinite(y_max), np.isfinite(y_min)])
        self.bound = np.concatenate([y_max, -y_min])
        # (No stacked [C; -C]: a row's signed output row is gathered with its
        # sign, and [C; -C] was 214 MB per engine at 65,536 pixels, two
        # engines a target, 50 ms of copies in each set_target.)
        self.members = np.zeros((self.n_stages, 2 * self.n_outputs), dtype=bool)
        if not lazy:
            self.members[:] = self.finite
        # Soft, lazy: the rows predicted violated, priced by their linear
        # penalty in the cost (:meth:`_split_penalty`).
        self.linear = np.zeros_like(self.members)
        self.solver = None
        self.capacity = (0, 0)
        self._loaded = None
        self._rows_stale = self._box_stale = False

    def move_bounds(self, du_min, du_max, y_min, y_max):
        """Re-centre on a new target: input and output bounds of the
        deviation variables change, the matrices and the set-up stay."""
        inputs = self.layout.u
        self.x_l[inputs], self.x_u[inputs] = du_min, du_max
        self.y_min, self.y_max = y_min, y_max
        self.bound = np.concatenate([y_max, -y_min])
        # The slot rows' right-hand sides (and the split penalty's constant)
        # follow the bounds, and PIQP gets the new box, on the next load:
        # most re-centred steps are certified without PIQP.
        self._rows_stale = self._box_stale = True

    # -- the working set
    def set_rows(self, members):
        """Replace the working set by (a copy of) the mask `members`."""
        self.members = members.copy()

    def carry(self, z, shift, margin):
        """Working set for the next solve: every row within `margin` of
        binding at `z` (in the working set or not), `shift` stages on.

        Stage ``j`` inherits the rows of stage ``j + shift``; the last stages
        repeat the last one (the new end of the horizon looks like the old).
        Rows that were far from binding leave the set, so it cannot grow
        without bound.
        """
        self.carry_excess(self.excess(z), shift, margin)

    def carry_excess(self, excess, shift, margin):
        """:meth:`carry` from row excesses ``(n_stages, 2 p)``."""
        if not self.lazy:
            return
        # Soft: the violated rows are priced in the cost (`linear`); the
        # rows that need a row of their own are those near their kink.
        closeness = excess if self.penalty is None else -np.abs(excess)
        active = self.finite & (closeness > -margin)
        # A stage's rows live in r coordinates: beyond a few r they are
        # dependent, and a field held on its bound would otherwise carry
        # every pixel (PIQP's work grows with the rows); the closest to
        # binding stay, the working set adds any others that get violated.
        cap = max(_ROWS_PER_ROUND, 2 * self.C.shape[1])
        # (A per-stage count costs ~0.2 ms; the total, a few microseconds.)
        over = (np.flatnonzero(active.sum(axis=1) > cap)
                if np.count_nonzero(active) > cap else ())
        if len(over):
            keep = np.argpartition(np.where(active[over], -closeness[over], np.inf),
                                   cap, axis=1)[:, :cap]
            active[over] = False
            active[over[:, None], keep] = True
        if shift:
            active = np.concatenate([active[shift:],
                                     np.repeat(active[-1:], shift, axis=0)])
        self.members = active
        if self.penalty is not None:
            violated = self.finite & (excess > self.tolerance)
            if shift:
                violated = np.concatenate([violated[shift:],
                                           np.repeat(violated[-1:], shift, axis=0)])
            self.linear = violated

    def reset(self):
        """Forget the working set (lazy mode)."""
        if self.lazy:
            self.members[:] = False
            self.linear[:] = False

    # -- slots
    @staticmethod
    def _counts(members, p):
        return (int(members[:, :p].sum(axis=1).max(initial=0)),
                int(members[:, p:].sum(axis=1).max(initial=0)))

    def _slot_matrix(self, members, capacity, linear=None):
        """The slot rows ``G`` (CSC, explicit zeros kept) and ``h_u``; rows
        in `linear` are the correction rows ``-(a_i) <= t_i``."""
        r, p = self.C.shape[1], self.n_outputs
        per_stage = sum(capacity)
        total = self.n_stages * per_stage
        soft = self.penalty is not None
        width = r + soft
        data = np.zeros((total, width))
        cols = np.empty((total, width), dtype=np.int64)
        cols[:, :r] = (np.repeat(self.state_columns, per_stage)[:, None]
                       + np.arange(r))
        if soft:
            cols[:, r] = self.n_base + np.arange(total)
        h_u = np.ones(total)
        for j in range(self.n_stages):
            rows = np.flatnonzero(members[j])
            for ids, offset, side in ((rows[rows < p], 0, 1.0),
                                      (rows[rows >= p], capacity[0], -1.0)):
                slots = j * per_stage + offset + np.arange(ids.size)
                flip = (np.ones(ids.size) if linear is None
                        else np.where(linear[j, ids], -1.0, 1.0))
                data[slots, :r] = (side * flip)[:, None] * self.C[ids % p]
                h_u[slots] = flip * self.bound[ids]
                if soft:
                    data[slots, r] = -1.0
        G = sp.csc_array((data.ravel(), (np.repeat(np.arange(total), width),
                                         cols.ravel())),
                         shape=(total, self.n_base + soft * total))
        return G, h_u

    def _split_penalty(self, linear):
        """Cost vector and constant of the rows in `linear` (soft QP).

        The exact penalty of a row ``a_i = s_i C_i x_j - b_i`` is
        ``penalty * max(0, a_i) = penalty * a_i + penalty * max(0, -a_i)``.
        For a row predicted violated the first term is linear, part of the
        cost; the second needs a slack row only if the row turns out to hold
        (the correction row ``-a_i <= t_i``).  Thousands of violated pixels
        then cost a cost vector, not thousands of slacks.
        """
        c = self.c.copy()
        weights = _signed_row_sums(linear, self.C)               # (stages, r)
        c[self.state_columns[:, None] + np.arange(self.C.shape[1])] += (
            self.penalty * weights)
        return c, -self.penalty * float(self.bound @ linear.sum(axis=0))

    def _problem(self, slots, c=None):
        """``(P, c, A, x_l, x_u)`` with `slots` slot slacks appended (soft)."""
        if self.penalty is None:
            return self.P, self.c, self.A, self.x_l, self.x_u
        c = self.c if c is None else c
        return (sp.csc_array(sp.block_diag([self.P, sp.csc_array((slots, slots))])),
                np.concatenate([c, np.full(slots, self.penalty)]),
                sp.csc_array(sp.hstack([self.A, sp.csc_array((self.A.shape[0], slots))])),
                np.concatenate([self.x_l, np.zeros(slots)]),
                np.concatenate([self.x_u, np.full(slots, np.inf)]))

    def _load(self, b):
        """Hand the current rows and vectors to PIQP; True if it set up."""
        upper, lower = self._counts(self.members, self.n_outputs)
        soft = self.penalty is not None
        linear = self.linear if soft else None
        state = (self.members, self.linear) if soft else (self.members,)
        if (self.solver is not None and upper <= self.capacity[0]
                and lower <= self.capacity[1]):
            vectors = {"b": b}
            if self._box_stale:
                slots = self.n_stages * sum(self.capacity) if soft else 0
                vectors["x_l"] = np.concatenate([self.x_l, np.zeros(slots)])
                vectors["x_u"] = np.concatenate([self.x_u, np.full(slots, np.inf)])
                self._box_stale = False
            if soft and (self._rows_stale
                         or not np.array_equal(self._loaded[1], self.linear)):
                c, self._constant = self._split_penalty(self.linear)
                vectors["c"] = np.concatenate(
                    [c, np.full(self.n_stages * sum(self.capacity), self.penalty)])
            if not self._rows_stale and all(
                    np.array_equal(old, new) for old, new in zip(self._loaded, state)):
                self.solver.update(**vectors)
            else:
                G, h_u = self._slot_matrix(self.members, self.capacity, linear)
                self.solver.update(G=G, h_u=h_u, **vectors)
                self._loaded = tuple(mask.copy() for mask in state)
                self._rows_stale = False
            return False
        # Headroom (lazy mode) so that a few new rows do not force a set-up.
        self.capacity = ((_round_capacity(upper), _round_capacity(lower))
                         if self.lazy else (upper, lower))
        G, h_u = self._slot_matrix(self.members, self.capacity, linear)
        c_split = None
        if soft:
            c_split, self._constant = self._split_penalty(self.linear)
        P, c, A, x_l, x_u = self._problem(G.shape[0], c_split)
        self.solver = piqp.SparseSolver()
        _piqp_settings(self.solver, self.kkt_solver, self.solver_settings)
        if G.shape[0]:
            self.solver.setup(P, c, A, b, G, None, h_u, x_l, x_u)
        else:
            self.solver.setup(P, c, A, b, x_l=x_l, x_u=x_u)
        self._loaded = tuple(mask.copy() for mask in state)
        self._rows_stale = self._box_stale = False
        return True

    def export(self, b, constant):
        """The QP with every finite output row, as a :class:`SparseQP`."""
        members = np.broadcast_to(self.finite, self.members.shape)
        capacity = self._counts(members, self.n_outputs)
        G, h_u = self._slot_matrix(members, capacity)
        P, c, A, x_l, x_u = self._problem(G.shape[0])
        return SparseQP(P=sp.csc_array(P + sp.triu(P, k=1).T), c=c.copy(), A=A,
                        b=b, G=G, h_l=np.full(G.shape[0], -np.inf), h_u=h_u,
                        x_l=x_l.copy(), x_u=x_u.copy(), constant=constant)

    # -- solving
    def outputs(self, z):
        """Outputs ``C x_j`` of every constrained stage, shape (p, n_stages)."""
        r = self.C.shape[1]
        return self.C @ z[self.state_columns[:, None] + np.arange(r)].T

    def violations(self, outputs):
        """Bound violations (positive = violated), shape (n_stages, 2 p)."""
        return np.concatenate([outputs - self.y_max[:, None],
                               self.y_min[:, None] - outputs]).T

    def excess(self, z):
        """Bound violations of the outputs at `z`, (n_stages, 2 p)."""
        return self.violations(self.outputs(z))

    def _piqp_solve(self):
        """One PIQP solve; raises unless PIQP reports solved."""
        status = self.solver.solve()
        if status != piqp.PIQP_SOLVED:
            if status == piqp.PIQP_PRIMAL_INFEASIBLE and self.penalty is None:
                raise MPCInfeasibleError(
                    "the hard-constrained QP is infeasible (PIQP status "
                    f"{status.name}); use soft=True to relax the output "
                    "bounds")
            raise MPCError(f"PIQP did not solve the QP: status {status.name}"
                           f" after {self.solver.result.info.iter} iterations")
        return status

    def _grow(self, excess, new):
        """Let the most violated rows of each stage join the working set.

        At most as many join as the stage already has (and at least
        _ROWS_PER_ROUND): the QPs stay small when a field is far outside its
        bounds and thousands of rows are violated at once, and a stage that
        does need thousands gets them in a few doubling rounds.
        """
        limit = np.maximum(self.members.sum(axis=1), _ROWS_PER_ROUND)
        for j in np.flatnonzero(new.sum(axis=1) > limit):
            keep = np.argpartition(-excess[j], limit[j])[:limit[j]]
            new[j] = False
            new[j, keep] = True
        self.members |= new

    def _split_round(self, excess, flipped):
        """Fix the rows outside the working set whose penalty is wrong.

        A row priced linearly (in :attr:`linear`) must not hold, one priced
        zero must not be violated (beyond `tolerance`).  A wrong row changes
        its pricing once per solve (`flipped` records it); a second time it
        joins the working set, with its own slack or correction row, where
        its penalty is exact.  Each round thus changes something, a row at
        most twice: the solve ends.  Returns False when no row is wrong.
        """
        tol = self.tolerance
        wrong = (self.finite & ~self.members
                 & np.where(self.linear, excess < -tol, excess > tol))
        if not wrong.any():
            return False
        toggle = wrong & ~flipped
        self.linear ^= toggle
        flipped |= toggle
        self.members |= wrong & ~toggle
        return True

    def solve(self, b):
        """Solve on the working set until every row holds.

        Returns
        -------
        QPSolution
        """
        setups = solves = iterations = 0
        soft = self.penalty is not None
        flipped = np.zeros_like(self.members)
        for _ in range(self.max_rounds):
            setups += self._load(b)
            status = self._piqp_solve()
            solves += 1
            iterations += self.solver.result.info.iter
            solution = np.array(self.solver.result.x)
            z, slack = solution[:self.n_base], solution[self.n_base:]
            full = self.excess(z)
            if soft:
                if not self._split_round(full, flipped):
                    break
                continue
            # Rows outside the working set have no slack: any violation counts.
            excess = np.where(self.finite & ~self.members, full, -np.inf)
            new = excess > self.tolerance
            if not new.any():
                break
            self._grow(excess, new)
        else:
            raise MPCError(f"the working set did not converge in "
                           f"{self.max_rounds} rounds; raise max_rounds")
        violation = np.maximum(full[:, self.finite], 0)
        objective = self.solver.result.info.primal_obj
        if soft:
            # The rows priced linearly carry their excess as implicit slack.
            slack = np.append(slack, violation[self.linear[:, self.finite]])
            objective += self._constant
        return QPSolution(
            z=z, status=status.name, iterations=iterations, solves=solves,
            setups=setups, rows=int(self.members.sum()),
            max_violation=float(violation.max(initial=0)),
            slack=float(slack.max(initial=0.0)), objective=float(objective))


class _SoftenedQP:
    """Hard QP first; the exact-penalty soft QP only when the hard one fails.

    `build(soft)` makes an :class:`_OutputBoundQP`; the soft one is built on
    first need.  Both engines share one working set.
    """

    def __init__(self, build, soft):
        self._build, self.soft = build, soft
        self.hard = build(False)
        self.relaxed = None
        # After a step that needed slack, the next one most likely does too:
        # go to the soft QP directly until a soft solution uses no slack.
        self.prefer_soft = False

    def engines(self):
        """The engines built so far (hard first)."""
        return [self.hard] + ([self.relaxed] if self.relaxed is not None else [])

    def solve(self, b):
        """Solve, falling back on the soft QP (if `soft`).

        Returns
        -------
        SoftenedSolution
        """
        # The carried rows, not those a failed hard solve piled up (the
        # soft QP prices violated rows without rows of their own).
        self._carried = self.hard.members.copy()
        if not self.prefer_soft:
            try:
                return SoftenedSolution(self.hard.solve(b), self.hard, False)
            except MPCError:
                if not self.soft:
                    raise
        if self.relaxed is None:
            self.relaxed = self._build(True)
            self.relaxed.set_rows(self._carried)
        solution = self.relaxed.solve(b)
        self.prefer_soft = solution.slack > self.relaxed.tolerance
        return SoftenedSolution(solution, self.relaxed, True)

    def carry(self, engine, z, shift, margin):
        """:meth:`_OutputBoundQP.carry` on `engine`, shared with the other."""
        engine.carry(z, shift, margin)
        self._share(engine)

    def carry_outputs(self, outputs, shift, margin, excess=None):
        """Carry the rows near binding at the stage outputs (p, N) (a
        solution found without PIQP), for every engine; `excess`: their
        :meth:`_OutputBoundQP.violations`, when already computed."""
        if excess is None:
            excess = self.hard.violations(outputs)
        self.hard.carry_excess(excess, shift, margin)
        self._share(self.hard)

    def reset(self):
        """Forget the working set of every engine."""
        for engine in self.engines():
            engine.reset()

    def _share(self, engine):
        for other in self.engines():
            if other is not engine:
                other.set_rows(engine.members)


def first_stage_reach(gain, du_min, du_max):
    """Least and largest ``C B du`` per output over the input box
    (`gain` = ``C B``, formed once per model).

    ``x_1 = A x_0 + B u_0`` is the only stage the first input alone decides:
    if an output cannot reach its bound there whatever ``u_0`` does, the
    hard QP is infeasible and the soft QP can be solved at once (a hot
    start: the whole plate above ``y_max``), skipping a hard attempt that
    fails only after its working set has grown.
    """
    with np.errstate(invalid="ignore"):          # 0 * inf: that input no effect
        at_min, at_max = gain * du_min, gain * du_max
    at_min, at_max = (np.where(gain == 0, 0.0, part) for part in (at_min, at_max))
    return (np.minimum(at_min, at_max).sum(axis=1),
            np.maximum(at_min, at_max).sum(axis=1))


class FirstStageReach:
    """:func:`first_stage_reach` for one `gain`, called once per step.

    The offset-free MPC re-centres on a new target every step; with finite
    input bounds the extremes are two products with the positive and the
    negative part of ``C B`` (split once), instead of six ``p x q``
    temporaries.
    """

    def __init__(self, gain):
        self.gain = gain
        self._positive, self._negative = np.maximum(gain, 0.0), np.minimum(gain, 0.0)

    def __call__(self, du_min, du_max):
        if not (np.all(np.isfinite(du_min)) and np.all(np.isfinite(du_max))):
            return first_stage_reach(self.gain, du_min, du_max)
        return (self._positive @ du_min + self._negative @ du_max,
                self._positive @ du_max + self._negative @ du_min)
