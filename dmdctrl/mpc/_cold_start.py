"""Cold start of the certified active-set prediction (a first step).

Without a previous solution there is no active set to predict from.  The
primal-dual correction rounds of the prediction do not converge from the
empty set on the reference plate: from the zero field the heaters saturate
at once, and the image corners, which the model cools when the heaters are
on, sit on their lower bound at the first stage, where only the first
inputs act; fixing violated constraints and releasing negative multipliers
all at once then cycles.  :func:`cold_start_active_set` finds the active
set by the dual active-set method of Goldfarb and Idnani instead, one
constraint at a time, on the linear algebra of the prediction's Riccati
path: the LQ solve with a constraint's unit term is its column ``-H^-1 c``
(inputs) and ``-Gamma H^-1 c`` (states), the Schur complement ``S = C H^-1
C'`` of the active constraints is kept as its inverse (bordered when a
constraint joins, downdated when one leaves), and a step costs one LQ solve
and products with the active columns -- linear in the horizon.  The set it
ends with is then certified by the prediction's own check (theory page,
:ref:`mpc-active-set`), so round-off in these updates cannot change the
answer, only whether it is found.
"""

import numpy as np
import scipy.linalg

from ._active_set import _INPUT_CONSTRAINTS_UP_TO

#: Primal-dual rounds for the input box alone, the search's warm start.
_BOX_ROUNDS = 8

#: Most violated rows per stage kept as candidates after an all-rows check;
#: the steps between two checks choose among them and the inputs.
_CANDIDATES_PER_STAGE = 8


class _Constraints:
    """The active constraints of the search and their columns.

    A constraint is an output row ``a' x_k <= b`` (``a = sign C_pixel'``,
    stored with its `stage` and mask `index`) or an input at a bound, ``s
    u_j <= s bound_j`` (stage -1, `index` the flat input ``j``).
    """

    def __init__(self, N, r, q, capacity=64):
        self.N, self.r, self.q = N, r, q
        self.size = 0
        self.stage = np.empty(capacity, dtype=np.int64)
        self.index = np.empty(capacity, dtype=np.int64)
        self.sign = np.empty(capacity)
        self.normal = np.empty((capacity, r))
        self.states = np.empty((capacity, N, r))
        self.inputs = np.empty((capacity, N * q))
        self.multiplier = np.empty(capacity)
        self.inverse = np.empty((0, 0))         # S^-1 of the active set
        self.keys = {}

    def _grow(self):
        for name in ("stage", "index", "sign", "normal", "states", "inputs",
                     "multiplier"):
            old = getattr(self, name)
            grown = np.empty((2 * old.shape[0],) + old.shape[1:], dtype=old.dtype)
            grown[:self.size] = old[:self.size]
            setattr(self, name, grown)

    def applied(self, states, inputs):
        """The active constraints' normals applied to one column (``c_k' w``
        for the inputs `inputs` and states `states` of ``w``)."""
        m = self.size
        rows = self.stage[:m] >= 0
        values = np.empty(m)
        values[rows] = np.einsum("ar,ar->a", self.normal[:m][rows],
                                 states[self.stage[:m][rows]])
        values[~rows] = self.sign[:m][~rows] * inputs[self.index[:m][~rows]]
        return values

    def load_inputs(self, inputs, signs, states, columns, multipliers, keys):
        """Start with the inputs `inputs` (flat) at the bounds of `signs`,
        their LQ columns (`states` (N, r, m), `columns` (N q, m)) and
        multipliers; False if their ``S`` is not positive definite."""
        m = inputs.size
        while self.stage.size < m:
            self._grow()
        S = -signs[:, None] * columns[inputs]
        S = 0.5 * (S + S.T)
        try:
            factor = scipy.linalg.cho_factor(S, check_finite=False)
        except np.linalg.LinAlgError:
            return False
        self.inverse = scipy.linalg.cho_solve(factor, np.eye(m),
                                              check_finite=False)
        self.stage[:m], self.index[:m], self.sign[:m] = -1, inputs, signs
        self.normal[:m] = 0.0
        self.states[:m] = np.moveaxis(states, -1, 0)
        self.inputs[:m] = columns.T
        self.multiplier[:m] = multipliers
        self.keys = {key: slot for slot, key in enumerate(keys)}
        self.size = m
        return True

    def add(self, key, stage, index, sign, normal, states, inputs, schur_column,
            schur_diagonal, solved, multiplier):
        """Join the set: bordered ``S^-1`` from the new column of ``S``
        (`schur_column`, `schur_diagonal`) and ``S^-1 schur_column``
        (`solved`)."""
        if self.size == self.stage.size:
            self._grow()
        m = self.size
        gamma = schur_diagonal - schur_column @ solved
        inverse = np.empty((m + 1, m + 1))
        inverse[:m, :m] = self.inverse + np.outer(solved, solved) / gamma
        inverse[:m, m] = inverse[m, :m] = -solved / gamma
        inverse[m, m] = 1.0 / gamma
        self.inverse = inverse
        self.stage[m], self.index[m], self.sign[m] = stage, index, sign
        self.normal[m] = normal
        self.states[m], self.inputs[m] = states, inputs
        self.multiplier[m] = multiplier
        self.keys[key] = m
        self.size = m + 1

    def drop(self, k, key_of):
        """Leave the set: ``S^-1`` downdated, the last constraint moved into
        slot `k` (`key_of(slot)` names a slot's key)."""
        m = self.size - 1
        inverse = self.inverse
        kept = np.concatenate([np.arange(k), np.arange(k + 1, m + 1)])
        inverse = (inverse[np.ix_(kept, kept)]
                   - np.outer(inverse[kept, k], inverse[k, kept]) / inverse[k, k])
        del self.keys[key_of(k)]
        if k != m:
            # The last slot moves to k: in `kept` order it is the last one.
            order = np.concatenate([np.arange(k), [m - 1], np.arange(k, m - 1)])
            inverse = inverse[np.ix_(order, order)]
            for name in ("stage", "index", "sign", "normal", "states", "inputs",
                         "multiplier"):
                array = getattr(self, name)
                array[k] = array[m]
            self.keys[key_of(k)] = k
        self.inverse = inverse
        self.size = m


def _box_optimum(predictor, dx0):
    """The inputs at a bound at the optimum of the QP without output rows,
    by primal-dual rounds on the prediction's factors (violated inputs
    join at their bound, negative multipliers leave; for a box alone this
    settles in a few rounds), or None.

    Returns ``(side, v, states, mu)``: the inputs' sides (N, q), the
    minimiser's stacked inputs and states and the fixed inputs'
    multipliers (in flat order).
    """
    N, q, tol = predictor.N, predictor.q, predictor.tolerance
    no_rows = np.zeros((N, 2 * predictor.C.shape[0]), dtype=bool)
    side = np.zeros((N, q), dtype=np.int8)
    flat = side.reshape(-1)                 # a view
    unconstrained = predictor._riccati_unconstrained(dx0)
    for _ in range(_BOX_ROUNDS):
        fixed = np.flatnonzero(flat)
        if fixed.size > _INPUT_CONSTRAINTS_UP_TO:
            return None             # eliminated: no Schur entries of inputs
        factor = predictor._factor(side, no_rows)
        if factor is None or factor.inputs.size != fixed.size:
            return None                                  # degenerate
        v, _, mu, states = predictor._riccati_equality_solution(
            factor, side, dx0, unconstrained)
        low = v < predictor.du_min - tol
        high = v > predictor.du_max + tol
        negative = mu < -tol * max(1.0, np.abs(mu).max(initial=0.0))
        if not (low.any() or high.any() or negative.any()):
            return side, v, states, mu
        flat[low], flat[high] = -1, 1
        flat[fixed[negative]] = 0
    return None


def cold_start_active_set(predictor, dx0, max_steps):
    """The active set of the tracking QP at `dx0`, found from the empty set.

    Goldfarb and Idnani's dual method on the predictor's Riccati path: from
    the unconstrained LQ minimiser, a violated constraint (the most violated
    input, or row among the candidates of the last all-rows check) is
    priced up until it holds, the active ones' multipliers moving so that
    the minimiser stays on them; an active constraint whose multiplier
    reaches 0 first leaves.  Every multiplier stays nonnegative, and the
    dual objective grows with every step, so no set repeats.

    Parameters
    ----------
    predictor : _ActiveSetPredictor
        On the Riccati path.
    dx0 : (r,) array
        Initial state deviation.
    max_steps : int
        Most steps (a constraint joining or leaving) before giving up.

    Returns
    -------
    tuple or None
        ``(side, rows, columns)``: the inputs' sides (N, q) and the row
        mask (N, 2 p) of the set found, and its constraints' columns
        ``(keys, stage, normals, input_index, sign, states, inputs)`` for
        the predictor's constraint store; None when the steps ran out, the
        QP looks infeasible (a violated constraint dependent on the active
        set with no multiplier to give way) or the linear algebra failed.
    """
    N, r, q = predictor.N, predictor.r, predictor.q
    C = predictor.C
    p = C.shape[0]
    width = 2 * p
    tol = predictor.tolerance
    store = predictor._constraint_store()
    if store is None:
        return None
    riccati = store.riccati
    du_min, du_max = predictor.du_min, predictor.du_max
    y_min, y_max = predictor.y_min, predictor.y_max
    active = _Constraints(N, r, q)
    # Warm start: the optimum with the input box alone is dual feasible
    # for the whole QP (its multipliers are nonnegative, no row is priced),
    # which is all the dual method needs; most inputs at a bound then join
    # at once instead of one step each.
    box = _box_optimum(predictor, dx0)
    if box is not None and np.count_nonzero(box[0]):
        side, v, states, mu = box
        held = np.flatnonzero(side.ravel())
        signs = side.ravel()[held].astype(float)
        count = held.size
        states_k, inputs_k = store._columns(
            np.arange(count), np.full(count, -1), np.zeros((count, r)), held,
            signs)
        keys = (-1 - 2 * held - (signs > 0)).tolist()
        if not active.load_inputs(held, signs, states_k, inputs_k, mu, keys):
            box = None
    if box is not None:
        X, V = states.copy(), v.copy()
    else:
        states0, inputs0, _, _ = predictor._riccati_unconstrained(dx0)
        X, V = states0.copy(), inputs0.ravel().copy()

    def key_of(slot):
        if active.stage[slot] >= 0:
            return int(active.stage[slot] * width + active.index[slot])
        return int(-1 - 2 * active.index[slot] - (active.sign[slot] > 0))

    def column(stage, index, sign, normal):
        if stage >= 0:
            terms = np.zeros((N, r))
            terms[stage] = normal
            states, inputs = riccati.solve(x0=np.zeros(r), state_terms=terms)
        else:
            terms = np.zeros(N * q)
            terms[index] = sign
            states, inputs = riccati.solve(x0=np.zeros(r),
                                           input_terms=terms.reshape(N, q))
        return states, inputs.ravel()

    candidate_stage = candidate_index = None
    steps = 0
    while True:
        # The most violated input, or candidate row (none: an all-rows check).
        over, under = V - du_max, du_min - V
        input_excess = np.maximum(over, under)
        if active.size:
            held = active.stage[:active.size] < 0
            input_excess[active.index[:active.size][held]] = -np.inf
        j = int(np.argmax(input_excess))
        best = input_excess[j]
        choice = None
        if best > tol:
            choice = (-1, j, 1.0 if over[j] > under[j] else -1.0)
        row_excess = None
        if candidate_stage is not None and candidate_stage.size:
            pixel = candidate_index % p
            upper = candidate_index < p
            values = np.einsum("ar,ar->a", C[pixel], X[candidate_stage])
            row_excess = np.where(upper, values - y_max[pixel],
                                  y_min[pixel] - values)
            keys = candidate_stage * width + candidate_index
            row_excess[[key in active.keys for key in keys.tolist()]] = -np.inf
        if row_excess is None or (row_excess.max(initial=-np.inf) <= tol
                                  and choice is None):
            _, excess = predictor._excess(X)
            excess = excess.copy()
            if active.size:
                rows = active.stage[:active.size] >= 0
                excess[active.stage[:active.size][rows],
                       active.index[:active.size][rows]] = -np.inf
            violated = excess > tol
            if not violated.any() and choice is None:
                break                       # primal feasible: the optimum
            count = min(_CANDIDATES_PER_STAGE, width)
            top = np.argpartition(-excess, count - 1, axis=1)[:, :count]
            picked = np.take_along_axis(excess, top, axis=1) > tol
            candidate_stage = np.repeat(np.arange(N), count)[picked.ravel()]
            candidate_index = top[picked]
            row_excess = excess[candidate_stage, candidate_index]
        if row_excess.size and row_excess.max() > max(best, tol):
            at = int(np.argmax(row_excess))
            index = int(candidate_index[at])
            choice = (int(candidate_stage[at]), index,
                      1.0 if index < p else -1.0)
        if choice is None:
            continue
        stage, index, sign = choice
        normal = (sign * C[index % p] if stage >= 0 else np.zeros(r))
        key = (stage * width + index if stage >= 0
               else -1 - 2 * index - (sign > 0))
        states_p, inputs_p = column(stage, index, sign, normal)

        def applied_p(states, inputs):
            if stage >= 0:
                return normal @ states[stage]
            return sign * inputs[index]

        if stage >= 0:
            bound = y_max[index % p] if sign > 0 else -y_min[index % p]
        else:
            bound = du_max[index] if sign > 0 else -du_min[index]
        schur_diagonal = -applied_p(states_p, inputs_p)
        multiplier = 0.0
        while True:
            steps += 1
            if steps > max_steps:
                return None
            m = active.size
            schur_column = -active.applied(states_p, inputs_p)
            solved = active.inverse @ schur_column
            # The minimiser moves along -z (H z = c_p - C_K' solved), which
            # keeps every active constraint's value.
            z_inputs = -inputs_p + solved @ active.inputs[:m]
            z_states = -states_p + np.tensordot(solved, active.states[:m], 1)
            gamma = schur_diagonal - schur_column @ solved
            violation = applied_p(X, V) - bound
            full = (violation / gamma if gamma > 1e-10 * schur_diagonal
                    else np.inf)
            positive = np.flatnonzero(solved > 1e-12 * max(
                1.0, np.abs(solved).max(initial=0.0)))
            partial, leaving = np.inf, -1
            if positive.size:
                ratios = np.maximum(active.multiplier[:m][positive], 0.0) / solved[positive]
                at = int(np.argmin(ratios))
                partial, leaving = ratios[at], int(positive[at])
            if not np.isfinite(min(full, partial)):
                return None                  # infeasible as far as we see
            t = max(min(full, partial), 0.0)
            V -= t * z_inputs
            X -= t * z_states
            active.multiplier[:m] -= t * solved
            multiplier += t
            if full <= partial:
                active.add(key, stage, index, sign, normal, states_p, inputs_p,
                           schur_column, schur_diagonal, solved, multiplier)
                break
            active.drop(leaving, key_of)
        # A joining row leaves the candidates only through the active mask.
    m = active.size
    side = np.zeros(N * q, dtype=np.int8)
    rows = np.zeros((N, width), dtype=bool)
    is_row = active.stage[:m] >= 0
    side[active.index[:m][~is_row]] = active.sign[:m][~is_row].astype(np.int8)
    rows[active.stage[:m][is_row], active.index[:m][is_row]] = True
    keys = [key_of(slot) for slot in range(m)]
    columns = (keys, active.stage[:m].copy(), active.normal[:m].copy(),
               np.where(is_row, -1, active.index[:m]), active.sign[:m].copy(),
               active.states[:m].copy(), active.inputs[:m].copy())
    return side.reshape(N, q), rows, columns
