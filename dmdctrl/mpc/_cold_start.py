"""Cold start of the certified active-set prediction (a first step).

Without a previous solution there is no active set to predict from, and the
prediction's primal-dual correction rounds do not converge from the empty
set on the reference plate: from the zero field the heaters saturate at
once, while the image corners, which the model cools when the heaters are
on, sit on their lower bound at the first stage, where only the first
inputs act; fixing every violated constraint and releasing every negative
multiplier at once then cycles.  :func:`cold_start_active_set` finds the
active set by the dual active-set method of Goldfarb and Idnani instead, on
the prediction's own linear algebra (theory page, :ref:`mpc-cold-start`).
The set it ends with is certified by the prediction's check, so round-off in
the search's updates can change whether the set is found, never the answer.
"""

import numpy as np
import scipy.linalg

from ._layout import _mask_rows, _most_violated_rows


#: Primal-dual rounds for the input box alone, the search's warm start.
_BOX_ROUNDS = 8

#: Most violated rows per stage that become candidates at an all-rows
#: check; the steps between two checks choose among them.
_CANDIDATES_PER_STAGE = 8

#: Most all-rows checks that find violated rows before the search gives
#: up: the reference plate's first step needs 2 at N = 10 to 40; at 10,000
#: pixels each check brings about ten new rows of thousands that bind, and
#: the search would only delay PIQP (0.8 s for 80 steps, 15 checks).
_CHECKS = 6


class _Pool:
    """The constraints met by the search: their data, their block of the
    store's Schur complement ``S`` and their values at the current
    minimiser (positive: violated).

    A constraint is an output row ``a' x_k <= b`` (``a = sign C_pixel'``;
    `stage` k, `index` its column in the (N, 2 p) row mask) or an input at
    a bound, ``s u_j <= s bound_j`` (stage -1, `index` the flat input j),
    keyed as in the prediction's store.
    """

    def __init__(self, predictor):
        self.predictor = predictor
        self.keys, self.stage, self.index = [], [], []
        self.sign, self.normal = [], []
        self.S = np.empty((0, 0))
        self.values = np.empty(0)

    def refresh(self, wanted, states, inputs):
        """Keep the constraints `wanted` (a list of pool positions) and add
        the new ones given as ``(stage, index, sign)``; their ``S`` from
        the store (the new ones' LQ columns in one stacked solve) and their
        values at the minimiser with `states`, `inputs` (flat)."""
        predictor = self.predictor
        C, p = predictor.C, predictor.C.shape[0]
        width = 2 * p
        keys, stage, index, sign, normal = [], [], [], [], []
        for item in wanted:
            if isinstance(item, tuple):
                k, i, s = item
                keys.append(k * width + i if k >= 0 else -1 - 2 * i - (s > 0))
                stage.append(k), index.append(i), sign.append(s)
                normal.append(s * C[i % p] if k >= 0
                              else np.zeros(predictor.r))
            else:
                keys.append(self.keys[item]), stage.append(self.stage[item])
                index.append(self.index[item]), sign.append(self.sign[item])
                normal.append(self.normal[item])
        self.keys, self.stage, self.index = keys, stage, index
        self.sign, self.normal = sign, normal
        stage = np.array(stage, dtype=np.int64)
        index = np.array(index, dtype=np.int64)
        sign = np.array(sign, dtype=float)
        normal = np.array(normal).reshape(len(keys), predictor.r)
        is_row = stage >= 0
        _, self.S = predictor._constraint_store().schur(
            keys, stage, normal, np.where(is_row, -1, index), sign)
        values = np.empty(len(keys))
        pixel = index[is_row] % p
        values[is_row] = (np.einsum("ar,ar->a", normal[is_row],
                                    states[stage[is_row]])
                          - np.where(sign[is_row] > 0, predictor.y_max[pixel],
                                     -predictor.y_min[pixel]))
        held = index[~is_row]
        values[~is_row] = sign[~is_row] * inputs[held] - np.where(
            sign[~is_row] > 0, predictor.du_max[held], -predictor.du_min[held])
        self.values = values


def _priced_minimiser(predictor, dx0, pool, active, multipliers):
    """States (N, r) and stacked inputs of the LQ minimiser with the
    `active` pool constraints priced at `multipliers`."""
    N, r, q = predictor.N, predictor.r, predictor.q
    state_terms, input_terms = np.zeros((N, r)), np.zeros(N * q)
    for slot, price in zip(active, multipliers):
        if pool.stage[slot] >= 0:
            state_terms[pool.stage[slot]] += price * pool.normal[slot]
        else:
            input_terms[pool.index[slot]] += price * pool.sign[slot]
    drift = np.broadcast_to(predictor._residual, (N, r))
    states, inputs = predictor._constraint_store().riccati.solve(
        dx0, state_terms=state_terms, input_terms=input_terms.reshape(N, q),
        drift=drift)
    return states, inputs.ravel()


def _pool_minimiser(predictor, dx0, pool, side):
    """The minimiser with every `pool` constraint active: its states, its
    stacked inputs (the held ones exactly on the bound `side` gives them)
    and the multipliers, or None (a singular ``S``)."""
    # S mu = C v_0 - b (the values at the unconstrained minimiser).
    try:
        mu = scipy.linalg.cho_solve(
            scipy.linalg.cho_factor(pool.S, check_finite=False),
            pool.values, check_finite=False)
    except np.linalg.LinAlgError:
        return None
    states, v = _priced_minimiser(predictor, dx0, pool, range(mu.size), mu)
    held = np.array([j for k, j in zip(pool.stage, pool.index) if k < 0],
                    dtype=np.int64)
    v[held] = np.where(side[held] > 0, predictor.du_max[held],
                       predictor.du_min[held])
    return states, v, mu


def _box_optimum(predictor, dx0, unconstrained, pool):
    """The optimum of the QP without its output rows, by primal-dual
    rounds (violated inputs join at their bound, negative multipliers
    leave; for a box alone this settles in a few rounds) on the store's
    Schur entries, or None (not settled, or singular).

    Returns ``(side, v, states, mu)``: the inputs' sides (flat), the
    minimiser's stacked inputs and its states, and the fixed inputs'
    multipliers (in flat order); `pool` then holds exactly those inputs.
    """
    tol = predictor.tolerance
    states0, inputs0 = unconstrained[0], unconstrained[1].ravel()
    side = np.zeros(predictor.N * predictor.q, dtype=np.int8)
    for _ in range(_BOX_ROUNDS):
        fixed = np.flatnonzero(side)
        pool.refresh([(-1, int(j), float(side[j])) for j in fixed],
                     states0, inputs0)
        if fixed.size:
            solved = _pool_minimiser(predictor, dx0, pool, side)
            if solved is None:
                return None
            states, v, mu = solved
        else:
            states, v, mu = states0, inputs0.copy(), np.zeros(0)
        low = v < predictor.du_min - tol
        high = v > predictor.du_max + tol
        negative = mu < -tol * max(1.0, np.abs(mu).max(initial=0.0))
        if not (low.any() or high.any() or negative.any()):
            return side, v, states, mu
        side[low], side[high] = -1, 1
        side[fixed[negative]] = 0
    return None


def _warm_optimum(predictor, dx0, unconstrained, pool, start):
    """A dual feasible start from the guess `start` ``(side, rows)``: the
    minimiser on its constraints with their multipliers, the constraints
    whose multipliers are negative dropped until none is; or None (nothing
    left, a singular set, or no dual feasible subset in a few rounds).

    Returns ``(states, v, mu)``; `pool` then holds exactly the kept
    constraints, in the order of `mu`.
    """
    tol, p = predictor.tolerance, predictor.C.shape[0]
    side, rows = start
    side = np.asarray(side).ravel()
    stage, index = _mask_rows(rows)
    items = ([(-1, int(j), float(side[j])) for j in np.flatnonzero(side)]
             + [(int(k), int(i), 1.0 if i < p else -1.0)
                for k, i in zip(stage, index)])
    states0, inputs0 = unconstrained[0], unconstrained[1].ravel()
    for _ in range(_BOX_ROUNDS):
        if not items:
            return None
        pool.refresh(items, states0, inputs0)
        solved = _pool_minimiser(predictor, dx0, pool, side)
        if solved is None:
            return None
        states, v, mu = solved
        negative = mu < -tol * max(1.0, np.abs(mu).max(initial=0.0))
        if not negative.any():
            return states, v, np.maximum(mu, 0.0)
        items = [item for item, drop in zip(items, negative) if not drop]
    return None


def cold_start_active_set(predictor, dx0, max_steps, start=None):
    """The active set of the tracking QP at `dx0`, searched from the empty
    set.

    Goldfarb and Idnani's dual method: from a dual feasible start (the
    optimum with the input box alone, else the unconstrained minimiser) a
    violated constraint -- the most violated row among the candidates of
    the last all-rows check -- is priced up until it holds, the active
    constraints' multipliers moving so that the minimiser stays on them;
    an active constraint whose multiplier reaches 0 first leaves instead.
    Every multiplier stays nonnegative and the dual objective grows with
    every step, so no set repeats.  A step works on the store's Schur
    complement entries alone (``S^-1`` of the active set bordered when a
    constraint joins, downdated when one leaves; the candidates' values
    moved by their entries); an all-rows check costs one LQ solve for the
    minimiser and one ``(N x r)(r x p)`` product.

    Parameters
    ----------
    predictor : _ActiveSetPredictor
        Either backend: the search reads the Riccati path's store.
    dx0 : (r,) array
        Initial state deviation.
    max_steps : int
        Most steps (a constraint joining or leaving) before giving up (and
        at most ``_CHECKS`` all-rows checks that find violated rows).

    Returns
    -------
    tuple or None
        ``(side, rows)``: the inputs' sides (N, q) and the row mask (N, 2 p)
        of the set found; None when the steps ran out, the QP looks
        infeasible (a violated constraint dependent on the active set with
        no multiplier to give way) or the linear algebra failed.
    """
    N, q, tol = predictor.N, predictor.q, predictor.tolerance
    p = predictor.C.shape[0]
    if predictor._constraint_store() is None:
        return None
    unconstrained = predictor._riccati_unconstrained(dx0)
    pool = _Pool(predictor)
    warm = (None if start is None else
            _warm_optimum(predictor, dx0, unconstrained, pool, start))
    box = (None if warm is not None else
           _box_optimum(predictor, dx0, unconstrained, pool))
    if warm is not None:
        states, inputs, multipliers = warm
        active = list(range(multipliers.size))
    elif box is not None:
        # The box optimum is dual feasible for the whole QP (nonnegative
        # multipliers, no row priced): its fixed inputs join at once
        # instead of one step each.
        _, inputs, states, multipliers = box
        active = list(range(multipliers.size))
    else:
        pool.refresh([], unconstrained[0], unconstrained[1].ravel())
        states, inputs = unconstrained[0], unconstrained[1].ravel()
        active, multipliers = [], np.zeros(0)
    try:
        inverse = (scipy.linalg.cho_solve(
            scipy.linalg.cho_factor(pool.S, check_finite=False),
            np.eye(len(active)), check_finite=False)
            if active else np.empty((0, 0)))
    except np.linalg.LinAlgError:
        return None
    steps = checks = 0
    while True:
        # An all-rows check at the minimiser: the violated rows (the most
        # violated per stage) and inputs become the candidates.
        _, excess = predictor._excess(states)
        excess = excess.copy()
        for slot in active:
            if pool.stage[slot] >= 0:
                excess[pool.stage[slot], pool.index[slot]] = -np.inf
        # The violated rows, the most violated _CANDIDATES_PER_STAGE of
        # each stage.
        stage, index = _most_violated_rows(excess, p, _CANDIDATES_PER_STAGE,
                                           tol, per_side=False)
        new = [(int(k), int(i), 1.0 if i < p else -1.0)
               for k, i in zip(stage, index)]
        over = inputs - predictor.du_max
        under = predictor.du_min - inputs
        held = {pool.index[slot] for slot in active if pool.stage[slot] < 0}
        new += [(-1, int(j), 1.0 if over[j] > 0 else -1.0)
                for j in np.flatnonzero(np.maximum(over, under) > tol)
                if int(j) not in held]
        if not new:
            break                       # primal feasible: the optimum
        checks += 1
        if checks > _CHECKS:
            return None
        pool.refresh(active + new, states, inputs)
        m = len(active)
        active = list(range(m))
        # S^-1 of the active set and the pool's columns of S at the active
        # constraints, in buffers with room for every candidate to join
        # (a join writes a row and a column, no copy).
        capacity = len(pool.keys)
        buffer = np.empty((capacity, capacity))
        buffer[:m, :m] = inverse
        inverse = buffer
        active_columns = np.empty((capacity, capacity))
        active_columns[:, :m] = pool.S[:, :m]
        while True:
            values = pool.values.copy()
            values[active] = -np.inf
            choice = int(np.argmax(values))
            if values[choice] <= tol:
                break
            # Price the chosen constraint up until it holds, dropping the
            # active constraints whose multipliers reach 0 on the way.
            price = 0.0
            while True:
                steps += 1
                if steps > max_steps:
                    return None
                m = len(active)
                column = active_columns[choice, :m]
                solved = inverse[:m, :m] @ column
                gamma = pool.S[choice, choice] - column @ solved
                full = (pool.values[choice] / gamma
                        if gamma > 1e-10 * pool.S[choice, choice] else np.inf)
                positive = np.flatnonzero(
                    solved > 1e-12 * max(1.0, np.abs(solved).max(initial=0.0)))
                partial, leaving = np.inf, -1
                if positive.size:
                    ratios = (np.maximum(multipliers[positive], 0.0)
                              / solved[positive])
                    at = int(np.argmin(ratios))
                    partial, leaving = ratios[at], int(positive[at])
                if not np.isfinite(min(full, partial)):
                    return None          # infeasible as far as it can tell
                t = max(min(full, partial), 0.0)
                # The values move with the minimiser: by -t c_i' z with
                # H z = c_choice - C_K' solved.
                pool.values -= t * (pool.S[:, choice]
                                    - active_columns[:, :m] @ solved)
                multipliers = multipliers - t * solved
                price += t
                if full <= partial:
                    # Join: S^-1 bordered by the new row and column.
                    inverse[:m, :m] += np.outer(solved, solved / gamma)
                    inverse[:m, m] = inverse[m, :m] = -solved / gamma
                    inverse[m, m] = 1.0 / gamma
                    active_columns[:, m] = pool.S[:, choice]
                    active.append(choice)
                    multipliers = np.append(multipliers, price)
                    break
                # Leave (rare): S^-1 downdated, the Schur complement of its
                # entry; the later constraints move up one place.
                kept = np.delete(np.arange(m), leaving)
                inverse[:m - 1, :m - 1] = (
                    inverse[np.ix_(kept, kept)]
                    - np.outer(inverse[kept, leaving], inverse[leaving, kept])
                    / inverse[leaving, leaving])
                active_columns[:, :m - 1] = active_columns[:, kept]
                del active[leaving]
                multipliers = np.delete(multipliers, leaving)
        # The candidates hold: the minimiser on the active set, for the
        # all-rows check.
        inverse = inverse[:len(active), :len(active)].copy()
        states, inputs = _priced_minimiser(predictor, dx0, pool, active,
                                           multipliers)
    side = np.zeros(N * q, dtype=np.int8)
    rows = np.zeros((N, 2 * p), dtype=bool)
    for slot in active:
        if pool.stage[slot] >= 0:
            rows[pool.stage[slot], pool.index[slot]] = True
        else:
            side[pool.index[slot]] = int(pool.sign[slot])
    return side.reshape(N, q), rows
