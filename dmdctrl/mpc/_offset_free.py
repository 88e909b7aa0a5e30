"""Offset-free tracking: the MPC's estimator hook (Pannocchia and Rawlings).

With an estimator (:class:`~dmdctrl.estimation.KalmanFilter` with a
disturbance model ``x+ = A x + B u + B_d d``, measured reduced state
``x + C_d d``), every :meth:`MPC.control <dmdctrl.MPC.control>` call

1. updates the estimator with the input applied last and the new image;
2. re-solves the steady-state target with the estimated disturbance: in the
   measured coordinates ``xt = x + C_d d`` the model is ``xt+ = A xt + B u
   + e`` with the drift ``e = B_d d + (I - A) C_d d``, so the target QP
   ``min ||xt_s - x_ref||^2`` s.t. ``(I - A) xt_s - B u_s = e`` and the
   bounds on ``C xt_s`` keeps its matrices: only its right-hand side moves,
   and its active set repeats from step to step.  It is solved first on
   the previous step's active set (:class:`_TargetActiveSet`: condensed to
   the inputs, equality-constrained, kept only if the KKT conditions
   certify it, as the tracking QP's prediction), else by PIQP with an
   ``update(b)`` of the target QP set up by ``set_target`` (no new set-up);
3. re-centres the tracking QP on the new target without rebuilding it: the
   deviation variables' input bounds ``u_min - u_s``, output bounds
   ``y_min - C xt_s`` and the model residual are vectors of the PIQP
   problem (``update``) and of the active-set predictor, whose cached
   factorisations depend only on the model and the active set;
4. solves the tracking QP from the estimate ``xt_0 = x + C_d d``.

With an ``'input_gain'`` estimator (heater ``i`` delivers ``(1 + theta_i)
u_i``) the QPs plan the delivered input ``v = (1 + theta) u`` with the
nominal model, which is exact for ``x+ = A x + B v``: the input box becomes
``(1 + theta) u_min <= v <= (1 + theta) u_max`` -- the QPs' input bounds
move, vectors only again -- and :meth:`MPC.control <dmdctrl.MPC.control>`
returns ``u = v / (1 + theta)`` (``mpc.last`` and the target hold ``v``).

The ``'combined'`` model adds output offsets ``C_d d`` (in the reduced
directions no steady input reaches) to the heater gains: they drift the
model by ``(I - A) C_d d`` as an ``'output'`` model's do, while the gains
scale the input box.

With an estimator that tracks the per-pixel output residual ``rho``
(``KalmanFilter(residual_std=...)``), steps 2-3 also move the output
bounds of the target and tracking QPs to ``y_min - rho <= C xt <= y_max -
rho`` (constraint adaptation): again vectors only.

With ``KalmanFilter(uncertainty_backoff=k)`` the upper output bounds of
both QPs are also lowered by ``k`` times the filter's
:meth:`~dmdctrl.KalmanFilter.steady_output_std` at the previous target's
input (the steady pixels' std that the disturbance estimate's excess
covariance leaves): large while the filter is still learning the
disturbance, about 0 once it has converged.  Vectors only, as the
adaptation; the back-off of the last step is ``mpc._offset_free.backoff``.
It is exact only on the pixels near their upper bound, and a proven upper
bound of it on the others, which the step then leaves inactive (checked
after the step; :mod:`._uncertainty_backoff`).  A target that PIQP solves
is polished on its active set like the tracking QP's steps.

Without an estimator none of this runs and the MPC is unchanged.
"""

import dataclasses
import time
import weakref

import numpy as np
import scipy.linalg
from scipy.linalg import lapack

from ..estimation import KalmanFilter
from ._results import StepResult
from ._uncertainty_backoff import UncertaintyBackoff


def offset_free_estimator(mpc, estimator, disturbance):
    """The checked estimator of `mpc` (one built with defaults for
    `disturbance`), or None."""
    if estimator is None:
        if disturbance is None:
            return None
        return KalmanFilter(_model_view(mpc), disturbance=disturbance,
                            blas_threads=None)
    if not isinstance(estimator, KalmanFilter):
        raise TypeError("estimator must be a dmdctrl.KalmanFilter, got "
                        f"{type(estimator).__name__}")
    if disturbance is not None and disturbance != estimator.disturbance_model:
        raise ValueError(f"disturbance={disturbance!r} but the estimator's "
                         f"disturbance model is {estimator.disturbance_model!r}")
    for name in ("A", "B", "C"):
        mine, theirs = getattr(mpc, name), getattr(estimator, name)
        if mine.shape != theirs.shape or not np.allclose(mine, theirs, rtol=1e-12,
                                                         atol=0):
            raise ValueError(f"estimator was built on another model (its {name} "
                             "differs from the MPC's)")
    return estimator


def _model_view(mpc):
    import control

    return control.ss(mpc.A, mpc.B, mpc.C, 0, mpc.dt)


class OffsetFreeTracking:
    """The per-step work of an MPC with an estimator (module docstring)."""

    def __init__(self, mpc, estimator):
        self.estimator = estimator
        A = mpc.A
        self._gain_model = estimator.gain_error is not None
        # The heater gains enter no drift (the QPs plan v = (1 + theta) u);
        # an output offset (C_d d) drifts by (I - A) C_d d.
        B_d = estimator.disturbance_input.copy()
        if self._gain_model:
            B_d[:, :estimator.n_inputs] = 0.0
        self._drift_matrix = B_d + (np.eye(A.shape[0]) - A) @ estimator.disturbance_output
        self.last_input = None
        self._references = None
        self._active_set = _TargetActiveSet(mpc)
        # The bounds before adaptation (tightened by any output margin).
        self._fixed_bounds = mpc._y_bounds
        # KalmanFilter(uncertainty_backoff=...): the output back-off.
        self._backoff = (None if estimator.uncertainty_backoff is None else
                         UncertaintyBackoff(estimator, self._fixed_bounds,
                                            10 * _BACKOFF * mpc.tolerance))

    def drift(self):
        """``e = B_d d + (I - A) C_d d`` of the current disturbance estimate."""
        return self._drift_matrix @ self.estimator.disturbance

    def observe(self, mpc, y):
        """Steps 1-3 of the module docstring; returns ``xt_0``."""
        if mpc._tracking is None:
            raise RuntimeError("call set_target(y_ref) before control()")
        self.estimator._update(y, self.last_input)
        mpc._drift = mpc._model_offset + self.drift()
        if self._backoff is not None:
            self._backoff.compute(self.command(mpc.target.u))
        return self.retarget(mpc)

    def retarget(self, mpc):
        """Steps 2-3 with the current estimate and back-off; returns ``xt_0``."""
        start = time.perf_counter()
        x_ref, y_ref = self._reference(mpc)
        if self._gain_model:
            gain = self.delivered_gain()
            mpc._u_bounds = (gain * mpc.u_min, gain * mpc.u_max)
        rho = self.estimator.output_residual
        backoff = self.backoff
        if rho is not None or backoff is not None:
            low, high = self._fixed_bounds
            if rho is not None:
                low, high = low - rho, high - rho
            if backoff is not None:
                high = high - backoff
            mpc._y_bounds = (low, high)
        found = self._active_set.solve(x_ref, mpc._drift)
        if found is None:
            if self._gain_model or rho is not None or backoff is not None:
                self._adapt_bounds(mpc, y_ref)
            target = mpc._solve_target(mpc._target_qp, x_ref, mpc.y_ref, start)
            self._active_set.predict_from(target, x_ref)
            # PIQP's answer, polished: solved again on its active set, kept
            # if certified (PIQP alone is accurate to its tolerance only, and
            # the tracking QP is centred on this target).
            found = self._active_set.solve(x_ref, mpc._drift)
            if found is not None:
                piqp = target.info
                found = (dataclasses.replace(
                    found[0], status=piqp.status, iterations=piqp.iterations,
                    solves=piqp.solves, setups=piqp.setups, polished=True),
                    found[1])
        if found is not None:
            step, y_s = found
            info = mpc._record(step, None, x_ref, 0.0, np.nan, start)
            x_s, u_s = info.states[:, 0], info.inputs[:, 0]
            target = dataclasses.replace(
                mpc.target, x=x_s, u=u_s, y=y_s,
                error=float(np.linalg.norm(y_s - mpc.y_ref)), info=info)
        mpc.target = target
        recenter(mpc)
        return self.estimator.measured_state

    @property
    def backoff(self):
        """The last upper-bound back-off ``(p,)`` (None without one): the
        filter's :meth:`~dmdctrl.KalmanFilter.output_backoff` at the
        previous target's input on the pixels near their bound, a proven
        upper bound of it on the others (:mod:`._uncertainty_backoff`).

        Only ``y_max`` moves: the loop starts from a cold plate far below
        ``y_max`` but at ``y_min``, where a raised lower bound would make
        the first stages infeasible on thousands of pixels (measured on
        the reference plate with the back-off on both sides: a first step
        of 24 s of soft-bound iterations instead of 0.06 s at ``k = 2``,
        an overshoot of 0.0053 instead of 1e-5 at ``k = 1``).
        """
        return None if self._backoff is None else self._backoff.values

    def backoff_unresolved(self, mpc, rounds):
        """After a step with the back-off: True if a pixel whose back-off
        was the bound came near its bound (its back-off is now exact and
        the step must be solved again)."""
        if self._backoff is None:
            return False
        high = mpc._y_bounds[1]
        excess = mpc._certified_excess
        if excess is not None:
            plan = excess[:, :high.size].max(axis=0)
        else:
            plan = (mpc.C @ mpc.last.states[:, 1:]).max(axis=1) - high
        return self._backoff.unresolved(mpc.target.y - high, plan, rounds)

    def _reference(self, mpc):
        """``x_ref = C^+ y_ref`` and ``C x_ref`` of the current reference
        (two pixel-sized products, once per :meth:`MPC.set_target`)."""
        if self._references is None or self._references[0] is not mpc.y_ref:
            x_ref = mpc._output_pinv @ mpc.y_ref
            self._references = (mpc.y_ref, x_ref, mpc.C @ x_ref)
        return self._references[1:]

    def delivered_gain(self):
        """``1 + theta`` of an input-gain model (kept >= ``_MIN_GAIN``: a
        heater estimated dead still gets a finite command)."""
        return np.maximum(1.0 + self.estimator.gain_error, _MIN_GAIN)

    def command(self, v):
        """The input to send for the planned (delivered) input `v`."""
        return v / self.delivered_gain() if self._gain_model else v

    def _adapt_bounds(self, mpc, y_ref):
        """Move the target QP's bounds to the MPC's current ones (the output
        bounds moved by the estimated residual, the input box by the gains)
        before PIQP solves it: the active-set solve reads the MPC's bounds,
        so most steps never touch the PIQP problem."""
        # The target QP's variables are deviations from x_ref (y_ref = C x_ref).
        for engine in mpc._target_qp.engines():
            engine.move_bounds(*mpc._u_bounds, mpc._y_bounds[0] - y_ref,
                               mpc._y_bounds[1] - y_ref)

    def applied(self, u):
        """Remember the input sent to the plant (the next prediction's)."""
        self.last_input = np.array(u, dtype=float)


def recenter(mpc):
    """Move the tracking QP (PIQP problems and predictor) to ``mpc.target``.

    Equal to the QP :meth:`MPC._prepare_tracking` would build around the
    target, without a new PIQP set-up or predictor: only vectors change.
    """
    u_s, y_s = mpc.target.u, mpc.target.y
    mpc._target_terms()
    low, high = mpc._y_bounds
    u_low, u_high = mpc._u_bounds
    # The deviation bounds, once for the engines and the predictor.
    bounds = (u_low - u_s, u_high - u_s, low - y_s, high - y_s)
    for engine in mpc._tracking.engines():
        engine.move_bounds(*bounds)
    if mpc._predictor is not None:
        mpc._predictor.move_bounds(*bounds, mpc._residual)


#: Smallest delivered gain 1 + theta an input-gain MPC divides by.
_MIN_GAIN = 0.05

#: Back-off of the per-step target from the output bounds, in tolerances.
#: A target exactly on a bound makes that row weakly active at every stage
#: of the tracking QP (zero multiplier, inside the predictor's 1e3
#: tolerance band), and the active-set prediction then needs three rounds
#: per step to drop the degenerate rows; 2e3 tolerances (2e-6 by default)
#: keep them out of the band at no measurable cost.
_BACKOFF = 2e3


class _TargetActiveSet:
    """The target QP on a predicted active set, certified by its KKT conditions.

    Eliminating ``xt_s = (I - A)^-1 (B u_s + e)`` leaves a QP in ``u_s``
    alone: ``min ||G u + h - x_ref||_W^2`` (``G = (I - A)^-1 B``, ``h = (I -
    A)^-1 e``) with the input box and the rows ``y_low <= C G u + C h <=
    y_high``.  With the active inputs fixed and the active rows as
    equalities it is one linear solve; the answer is the QP's optimum when
    every row and input holds and every multiplier has the right sign
    (the argument of :ref:`mpc-active-set`).  The factorisations depend on
    the active set only, so a repeated set costs two triangular solves and
    one ``p x q`` product.
    """

    def __init__(self, mpc):
        r = mpc.n_states
        self.lu = scipy.linalg.lu_factor(np.eye(r) - mpc.A)
        self.G = scipy.linalg.lu_solve(self.lu, mpc.B)
        self.C, self.CG = mpc.C, mpc.C @ self.G
        self.weight = mpc.problem.target_weight
        self.H = 2 * self.G.T @ (self.weight[:, None] * self.G)
        # Its bounds move (adaptation, input gains).  A proxy: the MPC holds
        # this, and a reference cycle would leave a dropped MPC's arrays to
        # the cyclic garbage collector (_controller._weak_builder).
        self._mpc = weakref.proxy(mpc)
        self._backed_off = None
        self.tolerance = mpc.tolerance
        self.active = None
        self._factors = {}

    def _bounds(self):
        """The MPC's output bounds, backed off by ``_BACKOFF`` tolerances
        (recomputed only when the MPC's bounds are new)."""
        bounds = self._mpc._y_bounds
        if self._backed_off is None or self._backed_off[0] is not bounds:
            low, high = bounds
            backoff = np.where(high - low > 2 * _BACKOFF * self.tolerance,
                               _BACKOFF * self.tolerance, 0.0)
            self._backed_off = (bounds, (low + backoff, high - backoff))
        return self._backed_off[1]

    def predict_from(self, target, x_ref):
        """The active set of a PIQP target (None if it needed slack)."""
        if target.info.relaxed:
            self.active = None
            return
        tol = 1e3 * self.tolerance
        low, high = self._bounds()
        u_min, u_max = self._mpc._u_bounds
        side = np.zeros(u_min.size, dtype=np.int8)
        side[target.u <= u_min + tol] = -1
        side[target.u >= u_max - tol] = 1
        self.active = (side, np.flatnonzero(target.y >= high - tol),
                       np.flatnonzero(target.y <= low + tol))

    def _factor(self, side, upper, lower):
        key = (side.tobytes(), upper.tobytes(), lower.tobytes())
        if key not in self._factors:
            if len(self._factors) > 32:
                self._factors.clear()
            free = side == 0
            fixed = ~free
            E = np.vstack([self.CG[upper], -self.CG[lower]])
            try:
                chol = scipy.linalg.cho_factor(self.H[np.ix_(free, free)])
                W = scipy.linalg.cho_solve(chol, E[:, free].T)
                chol_S = (scipy.linalg.cho_factor(E[:, free] @ W)
                          if E.shape[0] else None)
                # The slices every solve on this set uses (copied once).
                blocks = (np.ascontiguousarray(E[:, free]), E[:, fixed],
                          self.H[np.ix_(free, fixed)], self.H[fixed])
                self._factors[key] = (free, E, chol, W, chol_S, blocks)
            except np.linalg.LinAlgError:
                self._factors[key] = None
        return self._factors[key]

    def solve(self, x_ref, e):
        """``(StepResult, y_s)`` of the target (deviations from `x_ref`; the
        outputs ``y_s = C x_s``), or None."""
        if self.active is None:
            return None
        side, upper, lower = self.active
        factor = self._factor(side, upper, lower)
        if factor is None:
            return None
        free, E, chol, W, chol_S, (E_free, E_fixed, H_free_fixed, H_fixed) = factor
        fixed = ~free
        # LAPACK directly (the checks of scipy's wrappers cost more than the
        # r x r and q x q solves themselves).
        h = lapack.dgetrs(*self.lu, e)[0]
        base = h - x_ref                                  # deviation at u = 0
        f = 2 * self.G.T @ (self.weight * base)
        u_min, u_max = self._mpc._u_bounds
        u = np.where(side > 0, u_max, np.where(side < 0, u_min, 0.0))
        low, high = self._bounds()
        # C h on the active rows only: the outputs come from x_s below.
        rhs = np.concatenate([high[upper] - self.C[upper] @ h,
                              self.C[lower] @ h - low[lower]])
        f_free = f[free]
        if H_fixed.shape[0]:
            rhs = rhs - E_fixed @ u[fixed]
            f_free = f_free + H_free_fixed @ u[fixed]
        # (Every input on a bound: nothing to solve, and LAPACK refuses 0 x 0.)
        u_free = (-lapack.dpotrs(chol[0], f_free, lower=chol[1])[0]
                  if f_free.size else f_free)
        lam = np.zeros(0)
        if E.shape[0]:
            lam = lapack.dpotrs(chol_S[0], E_free @ u_free - rhs, lower=chol_S[1])[0]
            u_free = u_free - W @ lam
        u[free] = u_free
        mu = -side[fixed] * (H_fixed @ u + f[fixed] + E_fixed.T @ lam)
        z = self.G @ u + base
        # The outputs of x_s = z + x_ref (the target's y, one product).
        y = self.C @ (z + x_ref)
        tol = self.tolerance
        scale = max(1.0, np.abs(lam).max(initial=0.0), np.abs(mu).max(initial=0.0))
        excess = np.maximum(y - high, low - y)
        if (excess.max(initial=0.0) > tol or np.any(u < u_min - tol)
                or np.any(u > u_max + tol) or np.any(lam < -tol * scale)
                or np.any(mu < -tol * scale)):
            return None
        return StepResult(
            status="ACTIVE_SET_VERIFIED", iterations=0,
            objective=float(z @ (self.weight * z)), solves=0, setups=0,
            rows=int(E.shape[0]), max_violation=float(max(excess.max(), 0.0)),
            slack=0.0, relaxed=False, polished=False, states=z[None, :],
            inputs=u[None, :]), y
