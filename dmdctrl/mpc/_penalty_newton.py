"""A warm start for the dual active-set method when thousands of soft rows
are violated at once (a hot start, a large image far from its target).

The dual method (:mod:`._dual_active_set`) finds the saturated rows -- those
whose multiplier is the penalty at the optimum -- one pivot each, so a step
with thousands of them takes thousands of pivots.  But any saturated set is
dual feasible (a saturated row's multiplier is the penalty, inside
``[0, rho]``), so the method may start from a guess and corrects it.  The
guess comes from a few projected Newton steps on the exact-penalty objective

    f(v) = 1/2 v' H v + g' v + rho * sum_rows max(0, a_i' v - b_i)

over the input box: at ``v`` the violated rows ``S`` are priced linearly
(the gradient of the penalty there), the inputs at a bound whose gradient
points outward are held, and the Newton step of that smooth model is
searched on a log-spaced grid along the projected path ``clip(v + t d)``
for the least ``f`` (one batched product for the whole grid, with only the
rows that are neither violated everywhere in the box nor nowhere:
:class:`RowSubset`).  A step's cost is one Cholesky factor of the free
inputs' Hessian and ``O(p r N T)`` for the grid of ``T`` points; the steps
stop after :data:`ROUNDS` or once one gains less than :data:`STALL`.  The
saturated set it ends with is what the dual method starts from.  Nothing
here decides the answer: the dual method's optimality test does.
"""

import numpy as np
import scipy.linalg

from ._layout import _masked_total

#: Most projected Newton steps of the warm start (0: no warm start).
ROUNDS = 15

#: Relative decrease of the objective below which a round ends the guess
#: (on the reference plate's hot start the later rounds gain 1e-6 each).
STALL = 1e-5

#: Step lengths searched along the projected path (fractions of the
#: Newton step: the penalty's linear term makes the full step overshoot by
#: orders of magnitude, so the grid spans seven decades).
STEPS = np.logspace(-7, 0, 22)

#: Grid points evaluated at once: the whole grid (the products are bound
#: by reading the row normals, not by the points: one pass over the rows
#: for all 22 points costs less than three passes for four each).
_CHUNK = STEPS.size

#: Row values held at once by the grid search (elements, 32 MB).
_BLOCK = 2**22


class RowSubset:
    """The rows whose penalty the guess has to evaluate, for one solve.

    Over the input box a row's value ``s C_i x_k - b_i`` lies in a range
    (:meth:`~._dual_active_set._DualActiveSetQP._excess_range`): a row
    whose largest value is not positive never contributes, and one whose
    least value is positive (violated whatever the inputs do) contributes
    its value, a linear function of the states summed into one vector.
    Only the others are evaluated row by row.  From a hot start that is a
    third of the rows or fewer.  Valid for points inside the box only (the
    guess's iterates and grid points are clipped to it).

    Parameters
    ----------
    qp : _DualActiveSetQP
        Its output matrix and bounds are read.
    certain, possible : numpy.ndarray of bool, (N, 2 p)
        The rows violated everywhere in the box, and those violated
        somewhere in it (`certain` a subset).
    weights : numpy.ndarray, (N, r), optional
        The certain rows' signed output rows summed per stage (``C_i`` for
        an upper, ``-C_i`` for a lower row), if known.
    """

    def __init__(self, qp, certain, possible, weights=None):
        c, p = qp.cond, qp.p
        bound = np.concatenate([c.y_max, -c.y_min])
        uncertain = possible & ~certain
        self.stages = []
        for k in range(qp.N):
            rows = np.flatnonzero(uncertain[k])
            if rows.size:
                # (Gathered: a stacked [C; -C] would copy every row.)
                normals = c.C[rows % p]
                normals[rows >= p] *= -1.0
                self.stages.append((k, normals, bound[rows][:, None],
                                    float(bound[rows].sum()), rows))
        if weights is None:
            weights = qp._mask_sums(certain)
        self.certain = certain
        self.linear = np.asarray(weights, dtype=float).ravel()   # (N r,)
        # (An infinite bound is never certain.)
        self.constant = -_masked_total(certain, qp._finite_bounds())
        self.N, self.r = qp.N, qp.r

    def violated_at(self, X):
        """The rows violated at the states ``X`` (N r,) of a point inside
        the box, (N, 2 p), and their signed output rows summed per stage,
        (N r,): the certain rows and those of the others found violated
        (no product with every row)."""
        violated = self.certain.copy()
        sums = self.linear.reshape(self.N, self.r).copy()
        stages = X.reshape(self.N, self.r)
        for k, rows, bound, _, index in self.stages:
            hit = rows @ stages[k] > bound[:, 0]
            if hit.any():
                violated[k, index[hit]] = True
                sums[k] += rows[hit].sum(axis=0)
        return violated, sums.ravel()

    def stage_excess(self, X):
        """``(k, index, excess)`` of each stage's rows evaluated row by
        row, at the states ``X`` (N r, or (N, r)): their columns of the
        (N, 2 p) table and exact excess."""
        stages = X.reshape(self.N, self.r)
        return [(k, index, rows @ stages[k] - bound[:, 0])
                for k, rows, bound, _, index in self.stages]

    def largest_excess(self, X):
        """The largest excess of the rows evaluated row by row at the
        states ``X`` (N r,) (-inf: none)."""
        return max((float(np.max(excess))
                    for _, _, excess in self.stage_excess(X)),
                   default=-np.inf)

    def penalty(self, X, rho):
        """``rho * sum max(0, a_i' w - b_i)`` for the states ``X`` (N r, T)
        of points inside the box."""
        total = self.linear @ X + self.constant
        stages = X.reshape(self.N, self.r, -1)
        for k, rows, bound, bound_sum, _ in self.stages:
            # max(0, y - b) = max(y, b) - b, in place on the product.
            values = rows @ stages[k]
            total += np.maximum(values, bound, out=values).sum(axis=0) - bound_sum
        return rho * total


def _penalty(qp, base, W, rho, rows=None):
    """``rho * sum max(0, a_i' w - b_i)`` for each column ``w`` of `W`
    (every row, one product per block of columns; `rows`: a
    :class:`RowSubset`, for points inside the box)."""
    c, N, r = qp.cond, qp.N, qp.r
    if rows is not None:
        return rows.penalty(base[:, None] + c.Gamma @ W, rho)
    p = c.C.shape[0]
    width = max(1, _BLOCK // max(1, p * N))
    total = np.empty(W.shape[1])
    for start in range(0, W.shape[1], width):
        block = W[:, start:start + width]
        X = base[:, None] + c.Gamma @ block                 # (N r, T)
        X = X.reshape(N, r, -1).transpose(1, 0, 2).reshape(r, -1)
        outputs = (c.C @ X).reshape(p, N, -1)
        over = np.maximum(outputs - c.y_max[:, None, None], 0.0).sum(axis=(0, 1))
        under = np.maximum(c.y_min[:, None, None] - outputs, 0.0).sum(axis=(0, 1))
        total[start:start + width] = rho * (over + under)
    return total


def _objective(qp, base, g, W, rho, rows=None):
    H = qp.cond.H
    return (0.5 * np.einsum("it,it->t", W, H @ W) + g @ W
            + _penalty(qp, base, W, rho, rows))


def penalty_newton_guess(qp, base, g, rho, v, rounds=None, rows=None,
                         box=None, excess_at=None):
    """Saturated rows and inputs at a bound after `rounds` projected Newton
    steps from `v` on the exact-penalty objective.

    Parameters
    ----------
    qp : _DualActiveSetQP
        Its condensed matrices and deviation bounds are read.
    base, g : numpy.ndarray
        The free response ``Phi dx_0 + D`` and the linear term ``G base``.
    rho : float
        The penalty (finite).
    v : numpy.ndarray
        The start (clipped to the input box).
    rounds : int, optional
        Newton steps (default :data:`ROUNDS`).
    rows : RowSubset, optional
        The rows to evaluate in the line search (default: every row).
    box : tuple of numpy.ndarray, optional
        ``(lower, upper)`` input bounds to search in (default the QP's):
        the box with the inputs known to sit at a bound fixed there.
    excess_at : callable, optional
        ``excess_at(v)``: every row's excess at ``v``, (N, 2 p) (default
        one product with every row; a caller that remembers its last
        checks passes its own).  Not called with `rows`: the rows violated
        at an iterate are then its certain rows and those of the others
        found violated (:meth:`RowSubset.violated_at`; at 65,536 pixels a
        check of every row and the price of the violated ones, 16 ms, for
        well under a millisecond).

    Returns
    -------
    saturated : numpy.ndarray of bool, (N, 2 p)
        The rows violated at the last iterate.
    side : numpy.ndarray of int8, (N q,)
        +1 / -1 for the inputs held at their upper / lower bound, else 0.
    v : numpy.ndarray
        The last iterate.
    """
    c = qp.cond
    rounds = ROUNDS if rounds is None else rounds
    lower, upper = (c.du_min, c.du_max) if box is None else box
    if excess_at is None:
        excess_at = lambda point: qp._excess(base + c.Gamma @ point)[0]
    v = np.clip(v, lower, upper)
    H = c.H
    current = _objective(qp, base, g, v[:, None], rho, rows)[0]
    factored = linearised = None

    def linearise(point):
        if rows is None:
            saturated = excess_at(point) > 0   # never at an infinite bound
            return _linearised(qp, point, lower, upper, saturated,
                               qp._linear_term(g, saturated, rho))
        saturated, sums = rows.violated_at(base + c.Gamma @ point)
        return _linearised(qp, point, lower, upper, saturated,
                           g + rho * (c.Gamma.T @ sums))

    for _ in range(rounds):
        linearised = linearise(v)
        saturated, side, gradient = linearised
        free = (side == 0) & (lower < upper)
        if not free.any():
            break
        d = np.zeros_like(v)
        if factored is None or not np.array_equal(factored[0], free):
            # (Consecutive rounds mostly hold the same inputs.)
            factored = (free, scipy.linalg.cho_factor(H[np.ix_(free, free)],
                                                      check_finite=False))
        chol = factored[1]
        d[free] = -scipy.linalg.cho_solve(chol, gradient[free],
                                          check_finite=False)
        best, value = _search(qp, base, g, rho, v, d, current, rows, lower,
                              upper)
        if best is None:
            break                         # no descent along the path
        # A round that lowers the objective by less than STALL (relative)
        # ends the guess: the rows it still moves are a handful, which the
        # pivots correct for less than the remaining rounds cost.
        stalled = current - value <= STALL * abs(value)
        v, current = best, value
        linearised = None                           # (v moved)
        if stalled:
            break
    if linearised is None:
        linearised = linearise(v)
    saturated, side, _ = linearised
    return saturated, side, v


def _search(qp, base, g, rho, v, d, current, rows, lower, upper):
    """The least objective on the grid ``clip(v + t d)``, ``t`` in
    :data:`STEPS` ascending, in chunks of `_CHUNK` points (the whole grid
    at once by default); with smaller chunks the search stops once a whole
    chunk lies above the best.  None when nothing is below `current`."""
    best, value = None, current
    for start in range(0, STEPS.size, _CHUNK):
        W = np.clip(v[:, None] + STEPS[None, start:start + _CHUNK] * d[:, None],
                    lower[:, None], upper[:, None])
        values = _objective(qp, base, g, W, rho, rows)
        j = int(np.argmin(values))
        if not values[j] < value:
            if best is not None:
                break
            continue
        best, value = W[:, j], values[j]
    return best, value


def _linearised(qp, v, lower, upper, saturated, linear):
    """The violated rows at `v` (`saturated`), the inputs held at a bound
    (gradient pointing out of the box) and the gradient of the smooth
    model (`linear`: ``g`` plus the saturated rows' price)."""
    c = qp.cond
    gradient = c.H @ v + linear
    side = np.zeros(v.size, dtype=np.int8)
    side[(v <= lower) & (gradient > 0)] = -1
    side[(v >= upper) & (gradient < 0)] = 1
    # An input the box fixes (known to sit at that bound) is held there.
    fixed = (lower == upper) & (side == 0)
    side[fixed] = np.where(upper[fixed] == qp.cond.du_max[fixed], 1, -1)
    return saturated, side, gradient

