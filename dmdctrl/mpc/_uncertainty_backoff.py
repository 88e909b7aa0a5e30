"""The offset-free MPC's uncertainty back-off, exact only where it can bind.

``KalmanFilter(uncertainty_backoff=k)`` lowers the upper output bounds by
``b_i = k sqrt(C_i S C_i')`` (:meth:`~dmdctrl.KalmanFilter.output_backoff`,
``S`` the ``r x r`` excess covariance of the steady state): ``p r^2`` flops
a step for every pixel, while only a few dozen pixels come near their
upper bound (on the reference plate 4 of 2500 after step 35, 263 at step
10).  Every pixel's variance is at most ``||S||_F ||C_i||^2`` (``C_i S C_i'
<= lambda_max(S) ||C_i||^2 <= ||S||_F ||C_i||^2``), so ``k ||C_i||
||S||_F^(1/2)`` is a proven upper bound of ``b_i`` for the price of one
norm.  The MPC takes the exact back-off on the pixels that came near their
upper bound in the last step and that bound on the others.

A tighter bound on a row that is inactive at the optimum changes nothing:
the optimum is feasible for the exact (looser) bound and the row's
multiplier is 0, so the KKT conditions of the QPs with the exact back-off
hold too.  After each step :meth:`UncertaintyBackoff.unresolved` checks
exactly that -- every pixel on the bound stays more than a band below its
bound in the steady-state target and in every stage of the plan -- and
the pixels that do not join the exact ones; the step is then solved again
(the exact set only grows, and after ``_ROUNDS`` rounds every pixel is
exact).  The band is ten times the target's own back-off from its bounds
(``2e4`` tolerances), so that a binding row of either QP is never mistaken
for an inactive one.
"""

import numpy as np

#: Rounds of the exact set growing within one step before every pixel's
#: back-off is computed exactly.
_ROUNDS = 3

#: The exact rows of the next step: those within twice their bound plus
#: this fraction of the output range of their (adapted) upper bound.
_NEAR = 0.02


class UncertaintyBackoff:
    """Per-step back-off of an offset-free MPC (module docstring).

    Parameters
    ----------
    estimator : KalmanFilter
        With ``uncertainty_backoff`` set.
    fixed_bounds : tuple of numpy.ndarray
        The output bounds before adaptation ``(low, high)``, each ``(p,)``.
    band : float
        A pixel within `band` of its upper bound in the target or the plan
        counts as binding: more than the target's own back-off from its
        bounds plus the feasibility tolerance.
    """

    def __init__(self, estimator, fixed_bounds, band):
        self.estimator = estimator
        self._row_norms = np.linalg.norm(estimator.C, axis=1)
        low, high = fixed_bounds
        # At most the gap between the bounds, so that they keep their order.
        self._gap = np.maximum(high - low, 0.0)
        span = high - low
        span = span[np.isfinite(span)]
        self._near = _NEAR * (float(np.median(span)) if span.size else 1.0)
        self._band = band
        #: The last back-off, ``(p,)``: exact on :attr:`exact`, the bound
        #: elsewhere.
        self.values = None
        #: Pixels whose back-off is exact (bool ``(p,)``; None: all of them).
        self.exact = None
        self._next = None
        self._S = self._bound = None

    def compute(self, u):
        """The back-off at the target input `u`: exact on the pixels that
        came near their bound last step (every pixel on the first)."""
        S = self._S = self.estimator._steady_excess(u)
        # ||S||_F >= lambda_max(S) >= C_i S C_i' / ||C_i||^2.
        self._bound = (self.estimator.uncertainty_backoff
                       * np.sqrt(np.linalg.norm(S)) * self._row_norms)
        self._set_exact(self._next)
        return self.values

    def _set_exact(self, exact):
        """Back-off values with `exact` (bool mask, None: all) exact."""
        estimator = self.estimator
        pixels = None if exact is None else np.flatnonzero(exact)
        if pixels is None or pixels.size > exact.size // 8:
            # Many rows: the single-precision product for all is cheaper.
            self.exact = None
            self.values = np.minimum(estimator._backoff_of(self._S), self._gap)
            return
        self.exact = exact
        self.values = np.minimum(self._bound, self._gap)
        self.values[pixels] = np.minimum(estimator._backoff_of(self._S, pixels),
                                         self._gap[pixels])

    def unresolved(self, target_excess, plan_excess, rounds):
        """After a step: grow the exact set if a pixel on the bound came
        within the band of it; True if the step must be solved
        again with the new back-off (:attr:`values`).

        Parameters
        ----------
        target_excess, plan_excess : numpy.ndarray, shape (p,)
            ``y - y_high`` of the steady-state target and the largest over
            the plan's stages, with the upper bounds the step used.
        rounds : int
            Solves of this step so far.
        """
        reach = np.maximum(target_excess, plan_excess)
        # The next step's exact pixels: the back-off moves by less than the
        # bound between steps, the plan by a fraction of the output range.
        self._next = reach >= -(2 * self._bound + self._near)
        if self.exact is None:
            return False
        touching = reach >= -self._band
        touching &= ~self.exact
        if not touching.any():
            return False
        self._set_exact(None if rounds >= _ROUNDS else self.exact | touching)
        return True
