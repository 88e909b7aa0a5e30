"""The MPC controller: checks, QP assembly, the step and the record."""

import contextlib
import dataclasses
import hashlib
import time
import weakref

import numpy as np
import piqp

from .._threads import limited_blas
from .._validation import magnitude_within, real_array
from ..systems import dense_model
from ._active_set import _CONDENSED_LIMIT, _ActiveSetPredictor
from ._dual_active_set import _DualActiveSetQP
from ._interior_point import _InteriorPointQP
from ._layout import (RowThreads, SingleRows, _all_rows_product,
                      _any_above, _block_matrix, _check_horizon,
                      _checked_stage_excess, _largest_masked_excess,
                      _row_excess, _stage_layout)
from ._margins import tightened_bounds
from ._iosystem import mpc_iosystem
from ._offset_free import OffsetFreeTracking, _model_view, offset_free_estimator
from ._options import MPCProblem, MPCSolverOptions, script_target_weight
from ._results import (MPCError, MPCInfeasibleError, MPCSolveInfo,
                       StepResult, SteadyStateTarget)
from ._working_set import (KKT_SOLVERS, _OutputBoundQP, _SoftenedQP,
                           FirstStageReach)


def _is_default(value, default):
    try:
        return type(value) is type(default) and bool(value == default)
    except (TypeError, ValueError):      # arrays: never "the default"
        return False


def _grouped(cls, given, name, keywords):
    """`given` (a `cls`), or a `cls` of the flat `keywords`; not both."""
    if given is None:
        return cls(**keywords)
    if not isinstance(given, cls):
        raise TypeError(f"{name} must be a {cls.__name__}, got "
                        f"{type(given).__name__}")
    defaults = {field.name: field.default for field in dataclasses.fields(cls)}
    changed = sorted(key for key, value in keywords.items()
                     if not _is_default(value, defaults[key]))
    if changed:
        raise ValueError(f"pass either {name}= or the keywords {changed}, "
                         "not both")
    return given


def _step_result(solution, relaxed, states, inputs, objective=None,
                 max_violation=None, polished=False, constant=0.0):
    """The record of a PIQP solve (`objective`, `max_violation`: polished)."""
    return StepResult(
        status=solution.status, iterations=solution.iterations,
        objective=(float(solution.objective + constant) if objective is None
                   else objective),
        solves=solution.solves, setups=solution.setups, rows=solution.rows,
        max_violation=(solution.max_violation if max_violation is None
                       else max_violation),
        slack=solution.slack, relaxed=relaxed, polished=polished,
        states=states, inputs=inputs)


def _certified_result(certified):
    return StepResult(
        status="ACTIVE_SET_VERIFIED", iterations=0,
        objective=certified.objective, solves=0, setups=0, rows=certified.rows,
        max_violation=certified.max_violation, slack=0.0, relaxed=False,
        polished=False, states=certified.states, inputs=certified.inputs)


#: Pixels above which the working set's uncertified steps go to the dual
#: active-set method before PIQP (:meth:`MPC._large_image_step`): 2,500
#: pixels of the reference plate run on PIQP's working set, 6,400 of the
#: same physics already took tens of seconds a step there.
_LARGE_IMAGE_PIXELS = 4096

#: Pixels up to which a large image's step without a last step's sets (the
#: first) is still the dual method's (:meth:`MPC._large_image_step`); above,
#: the interior point's on a working set.  Measured on the reference physics
#: from the zero field: 10,000 pixels, dual 2.5 s (5,065 pivots) against the
#: interior point's 2.2-3.4 s on a loaded machine, 0.8-1.1 s each idle;
#: 25,600 pixels, the dual method's cap of 22,600 pivots after 110 s against
#: 14 s loaded, 4.5 s idle.
_COLD_DUAL_PIXELS = 16384


def _weak_builder(method, *arguments):
    """``build(soft) = method(soft, *arguments)`` through a weak reference
    to the method's controller.  The engines a controller keeps build
    through it: a bound method kept would close a reference cycle, and a
    dropped controller's arrays would wait for the cyclic garbage
    collector, which then freed them inside a later controller's step (a
    47 ms pause in a 0.5 ms step of ``bench_mpc_stress.py``)."""
    method = weakref.WeakMethod(method)

    def build(soft):
        return method()(soft, *arguments)

    return build


class MPC:
    """Tracking MPC of a linear model's outputs on PIQP's sparse QP.

    The QPs are stated in the ``dmdctrl.mpc`` package docstring; the
    exact working set, soft bounds and the certified active-set prediction
    are explained on the theory page (:ref:`mpc-working-set`,
    :ref:`mpc-soft-bounds`, :ref:`mpc-active-set`).  The
    problem and the solver knobs are two groups (:class:`MPCProblem`,
    :class:`MPCSolverOptions`); the flat keywords below are the shortcut
    for their fields, or pass the objects as `problem` and `solver`.

    Parameters
    ----------
    model : DMDcModel or control.StateSpace
        Discrete-time model; for a DMDc model ``C`` is its basis (outputs =
        pixels), for a ``StateSpace`` its ``C`` (``D`` must be 0).
    horizon, Q, QN, R, u_min, u_max, y_min, y_max, soft : optional
        Fields of :class:`MPCProblem` (defaults 10, 1, 2, 0.1, 0, 10, 0, 1,
        True).
    penalty : float, optional
        Field of :class:`MPCProblem` (default 1e5).
    constraints, tolerance, carry_margin, kkt_solver : optional
        Fields of :class:`MPCSolverOptions` (defaults 'lazy', 1e-9, 0.01,
        'multistage').
    solver_settings, max_rounds, active_set_prediction, blas_threads : optional
        Fields of :class:`MPCSolverOptions` (defaults None, 50, True, 1:
        one BLAS thread inside the step but for its products with every
        pixel row once ``C`` holds ``2^19`` entries, which use the caller's
        threads; None keeps the caller's setting).
    method : {'working_set', 'dual_active_set', 'interior_point'}, optional
        Field of :class:`MPCSolverOptions` (default 'working_set'; the dual
        active-set method is for large images and hot starts, the
        interior-point method for the largest images).
    hot_start_method : {'piqp', 'dual_active_set'}, optional
        Field of :class:`MPCSolverOptions` (default 'dual_active_set'): the
        working set's steps from a hot start by the dual active-set method
        ('piqp': by PIQP's soft QP on the working set).
    drop_last_target_coordinate : bool, optional
        Replay the reference script's target QP, which leaves the last
        reduced coordinate out of the target cost (default False; see
        :mod:`dmdctrl.proxy`).
    measure : callable, optional
        Map from a full-grid plant field to this controller's measurement,
        used by :func:`~dmdctrl.closedloop.closed_loop` (default there: the
        camera image); :func:`~dmdctrl.proxy.proxy_mpc` sets the sensor
        readout.
    problem : MPCProblem, optional
        The problem as one object (then leave its flat keywords alone).
        A horizon whose step would need more than half of the machine's
        memory (estimated from ``N``, ``r``, ``q`` and ``p``) raises
        ValueError naming `horizon`.
    solver : MPCSolverOptions, optional
        The solver options as one object (then leave their keywords alone).
    estimator : KalmanFilter, optional
        Offset-free tracking (:ref:`mpc-offset-free`): each
        :meth:`control` updates the estimator with the last input and the
        image (which may then have NaN pixels), re-solves the target with
        the estimated disturbance and tracks from the estimate (default
        None: the projection ``C^+ y``, no disturbance).  :meth:`reset`
        keeps the estimate (``mpc.estimator.reset()`` restarts it);
        :meth:`to_qp` exports the QP from the projection.
    disturbance : {None, 'input', 'input_gain', 'output', 'combined'}, optional
        Build a :class:`~dmdctrl.estimation.KalmanFilter` with this
        disturbance model and its default noise levels as `estimator`.
    output_margin : ConstraintMargins or float or array_like, optional
        Tighten the output bounds of the tracking and the target QP to
        ``y_min + lower <= C x <= y_max - upper`` (a
        :func:`constraint_margins` result: its per-pixel margins, the
        largest over the stages; a number or ``(p,)`` array: both sides).
        :attr:`problem` keeps the given bounds.

    Attributes
    ----------
    problem : MPCProblem
        The checked problem (weights as matrices, bounds as vectors); its
        fields are also attributes of the controller (``mpc.Q``, ...).
    solver_options : MPCSolverOptions
        The solver options; their fields are also attributes.
    target : SteadyStateTarget or None
        Result of the last :meth:`set_target`.
    y_ref : numpy.ndarray or None
        The reference of the last :meth:`set_target` (flattened).
    last : MPCSolveInfo or None
        Record of the last :meth:`control` call.
    estimator : KalmanFilter or None
        The estimator of offset-free tracking.
    A, B, C : numpy.ndarray
        Model matrices.

    Examples
    --------
    >>> import numpy as np, control
    >>> import dmdctrl as dc
    >>> sys = control.ss([[0.9, 0.1], [0.0, 0.8]], [[1.0], [0.5]],
    ...                  [[1.0, 0.0], [0.0, 1.0], [1.0, 1.0]], 0, 1.0)
    >>> mpc = dc.MPC(sys, horizon=5, u_max=1.0, y_max=2.0)
    >>> target = mpc.set_target([1.0, 0.5, 1.5])
    >>> u0 = mpc.control([0.0, 0.0, 0.0])
    >>> u0.shape, mpc.last.status
    ((1,), 'PIQP_SOLVED')
    """

    def __init__(self, model, horizon=10, Q=1.0, QN=2.0, R=0.1, u_min=0.0,
                 u_max=10.0, y_min=0.0, y_max=1.0, soft=True, *,
                 penalty=1e5, constraints="lazy", tolerance=1e-9,
                 carry_margin=1e-2, drop_last_target_coordinate=False,
                 measure=None, kkt_solver="multistage", solver_settings=None,
                 max_rounds=50, active_set_prediction=True, blas_threads=1,
                 method="working_set", problem=None, solver=None, estimator=None, disturbance=None,
                 output_margin=None, hot_start_method="dual_active_set"):
        parts = dense_model(model)
        A, B, C = parts.A, parts.B, parts.C
        self.A, self.B, self.C = A, B, C
        self.dt, self.image_shape = parts.dt, parts.image_shape
        self._signal_names = parts.signal_names
        self._first_stage_reach = FirstStageReach(C @ B)   # every target
        # An affine model's constant c (x+ = A x + B u + c) enters the target
        # equations and the tracking dynamics like a known disturbance.
        self._model_offset = parts.offset
        r, q = B.shape
        p = C.shape[0]
        self.n_states, self.n_inputs, self.n_outputs = r, q, p
        problem = _grouped(MPCProblem, problem, "problem", dict(
            horizon=horizon, Q=Q, QN=QN, R=R, u_min=u_min, u_max=u_max,
            y_min=y_min, y_max=y_max, soft=soft, penalty=penalty))
        if drop_last_target_coordinate:
            if problem.target_weight is not None:
                raise ValueError("drop_last_target_coordinate and "
                                 "target_weight exclude each other")
            problem = dataclasses.replace(problem,
                                          target_weight=script_target_weight(r))
        self.problem = problem.sized(r, q, p)
        self.solver_options = _grouped(MPCSolverOptions, solver, "solver", dict(
            constraints=constraints, tolerance=tolerance,
            carry_margin=carry_margin, kkt_solver=kkt_solver,
            solver_settings=solver_settings, max_rounds=max_rounds,
            active_set_prediction=active_set_prediction,
            blas_threads=blas_threads, method=method,
            hot_start_method=hot_start_method))
        dual = self.solver_options.method == "dual_active_set"
        if dual and self.problem.horizon * q > _CONDENSED_LIMIT:
            raise ValueError(
                f"method='dual_active_set' needs horizon * n_inputs <= "
                f"{_CONDENSED_LIMIT} (its condensed Hessian is dense), got "
                f"{self.problem.horizon} * {q}; use method='working_set'")
        _check_horizon(r, q, p, self.problem.horizon,
                       (self.solver_options.active_set_prediction or dual)
                       and self.problem.horizon * q <= _CONDENSED_LIMIT)
        # The fields of both groups read as attributes (mpc.Q, mpc.tolerance).
        for group in (self.problem, self.solver_options):
            for field in dataclasses.fields(group):
                setattr(self, field.name, getattr(group, field.name))
        self.measure = measure
        # Bounds of the QP rows (tightened by output_margin); problem keeps
        # the given ones.
        self._y_bounds = tightened_bounds(self.y_min, self.y_max, output_margin, p)
        # Bounds of the QP inputs: the box, or with an input-gain estimator
        # the box of the delivered input (1 + theta) u (moved every step).
        self._u_bounds = (self.u_min, self.u_max)
        self.estimator = offset_free_estimator(self, estimator, disturbance)
        self._offset_free = (None if self.estimator is None
                             else OffsetFreeTracking(self, self.estimator))
        # Model drift e: the affine offset plus the estimated disturbance
        # (x+ = A x + B u + e).
        self._drift = self._model_offset.copy()
        # Least-squares map from outputs to states (U_r' for an orthonormal
        # basis): x_0 = C^+ y.
        self._output_pinv = np.linalg.pinv(C)
        # C' and C in single precision for a large image's products (made
        # on first use, shared with the predictor and the QPs).
        self._single = self._C_rows = None
        self.target = self.y_ref = self.last = None
        self._bound_scale = self._reference_scale = None
        self._tracking = self._predictor = self._dual = self._hot = None
        self._interior = self._large_interior = self._certified_excess = None
        # The caller's BLAS threads for the products with every pixel row,
        # shared by the QPs (set on entering control / set_target).
        self._row_threads = RowThreads()

    # ------------------------------------------------------------ inputs
    def _as_output(self, y, name):
        y = real_array(y, name)
        if self.image_shape is not None and y.shape == tuple(self.image_shape):
            y = y.ravel()
        if y.shape != (self.n_outputs,):
            expected = (f"an image {tuple(self.image_shape)} or "
                        if self.image_shape is not None else "")
            raise ValueError(f"{name} must be {expected}a vector of "
                             f"{self.n_outputs} outputs, got shape {y.shape}")
        if not np.all(np.isfinite(y)):
            raise ValueError(f"{name} contains NaN or inf")
        return y

    def _check_scale(self, y, name, reference=None):
        """Refuse outputs far beyond the bounds' (and reference's) scale."""
        if self._bound_scale is None:
            bounds = np.concatenate([self.y_min, self.y_max])
            bounds = np.abs(bounds[np.isfinite(bounds)])
            self._bound_scale = (float(bounds.max()) if bounds.size else np.nan)
        scale = self._bound_scale
        if reference is not None:
            scale = np.fmax(scale, self._reference_scale)
        if not np.isnan(scale):
            magnitude_within(y, max(1.0, scale), name)
        return y

    def project(self, y):
        """Least-squares state of a measurement, ``x = C^+ y``.

        Parameters
        ----------
        y : array_like
            Output vector ``(p,)`` or image.

        Returns
        -------
        numpy.ndarray, shape (r,)
        """
        return self._output_pinv @ self._as_output(y, "y")

    # ------------------------------------------------------ QP assembly
    def _engine(self, P, layout, A_eq, offset_x, offset_u, soft, kkt):
        """Engine for deviation variables around ``(offset_x, offset_u)``."""
        x_l = np.full(layout.n, -np.inf)
        x_u = np.full(layout.n, np.inf)
        u_low, u_high = self._u_bounds
        x_l[layout.u] = u_low - offset_u
        x_u[layout.u] = u_high - offset_u
        offset_y = self.C @ offset_x
        y_low, y_high = self._y_bounds
        return _OutputBoundQP(P, np.zeros(layout.n), A_eq, x_l, x_u, self.C,
                              y_low - offset_y, y_high - offset_y,
                              layout, self.penalty if soft else None,
                              self.constraints == "lazy", kkt,
                              self.solver_options)

    def _target_engine(self, soft, x_ref):
        r, q = self.n_states, self.n_inputs
        layout = _stage_layout(r, q, 1, leading_input=False)
        x, u = layout.x[0], layout.u[0]
        P = _block_matrix([(x, x, 2 * np.diag(self.problem.target_weight))],
                          (layout.n, layout.n))
        A_eq = _block_matrix([(x, x, np.eye(r) - self.A), (x, u, -self.B)],
                             (r, layout.n))
        return self._engine(P, layout, A_eq, x_ref, np.zeros(q), soft,
                            piqp.sparse_ldlt)

    def _tracking_engine(self, soft):
        r, q, N = self.n_states, self.n_inputs, self.horizon
        layout = _stage_layout(r, q, N, leading_input=True)
        blocks = [(layout.x[k], layout.x[k],
                   2 * (self.QN if k == N - 1 else self.Q)) for k in range(N)]
        blocks += [(cols, cols, 2 * self.R) for cols in layout.u]
        P = _block_matrix(blocks, (layout.n, layout.n))
        eye, eq = np.eye(r), []
        for k in range(N):
            rows = k * r + np.arange(r)
            eq += [(rows, layout.x[k], eye), (rows, layout.u[k], -self.B)]
            if k > 0:
                eq.append((rows, layout.x[k - 1], -self.A))
        A_eq = _block_matrix(eq, (N * r, layout.n))
        # The rare soft fallback has one slack per working row, which does
        # not fit PIQP's multistage blocks: it uses the general LDL' backend.
        kkt = piqp.sparse_ldlt if soft else KKT_SOLVERS[self.kkt_solver]
        return self._engine(P, layout, A_eq, self.target.x, self.target.u,
                            soft, kkt)

    # ------------------------------------------------------------ record
    def _record(self, step, x0, offset_x, offset_u, initial, start):
        """The one place an :class:`MPCSolveInfo` is made (`x0` None: the
        target QP, whose states have no initial column)."""
        states = (step.states + offset_x).T
        if x0 is not None:
            states = np.column_stack([x0, states])
        return MPCSolveInfo(
            status=step.status, iterations=step.iterations,
            objective=step.objective, solve_time=time.perf_counter() - start,
            solves=step.solves, setups=step.setups, rows=step.rows,
            max_violation=step.max_violation, slack=step.slack,
            initial_violation=initial, relaxed=step.relaxed,
            states=states, inputs=(step.inputs + offset_u).T,
            polished=step.polished)

    # ------------------------------------------------------------ target
    def set_target(self, y_ref):
        """Solve the steady-state target QP for a reference output.

        Parameters
        ----------
        y_ref : array_like
            Reference outputs ``(p,)`` or image.

        Returns
        -------
        SteadyStateTarget
            Also stored as :attr:`target`; :attr:`y_ref` keeps the reference.

        Raises
        ------
        ValueError
            `y_ref` has the wrong shape, NaN/inf, or a magnitude beyond 1e6
            times the scale of the output bounds (checked before any solve).
        MPCInfeasibleError
            ``soft=False`` and no steady state satisfies the bounds.
        MPCError
            PIQP failed.
        """
        with self._blas_limit():
            return self._set_target(y_ref)

    @contextlib.contextmanager
    def _blas_limit(self):
        """The step's BLAS limit (``blas_threads``), and the caller's
        threads kept for the products with every pixel row
        (:class:`~dmdctrl.mpc._layout.RowThreads`)."""
        with limited_blas(self.blas_threads) as limit:
            self._row_threads.threads = getattr(limit, "caller", None)
            yield

    def _set_target(self, y_ref):
        start = time.perf_counter()
        y_ref = self._check_scale(self._as_output(y_ref, "y_ref"), "y_ref")
        x_ref = self._output_pinv @ y_ref
        problem = _SoftenedQP(_weak_builder(self._target_engine, x_ref),
                              self.soft)
        # Kept: the offset-free MPC re-solves it every step (new b only).
        self._target_qp = problem
        self.target = self._solve_target(problem, x_ref, y_ref, start)
        self.y_ref = y_ref
        self._reference_scale = float(np.abs(y_ref).max(initial=0.0))
        self._prepare_tracking()
        return self.target

    def _solve_target(self, problem, x_ref, y_ref, start):
        # Deviation d = x_s - x_ref: (I - A) d - B u_s = -(I - A) x_ref + e
        # (e = 0 without an estimator).
        result = problem.solve(-(x_ref - self.A @ x_ref) + self._drift)
        z, layout = result.solution.z, result.engine.layout
        step = _step_result(result.solution, result.relaxed, z[layout.x],
                            z[layout.u])
        info = self._record(step, None, x_ref, 0.0, np.nan, start)
        x_s, u_s = info.states[:, 0], info.inputs[:, 0]
        y_s = self.C @ x_s
        return SteadyStateTarget(
            x=x_s, u=u_s, y=y_s, y_ref=y_ref,
            error=float(np.linalg.norm(y_s - y_ref)), info=info)

    def _prepare_tracking(self):
        """Tracking engines and predictor around the new target."""
        u_s = self.target.u
        self._tracking = _SoftenedQP(_weak_builder(self._tracking_engine),
                                     self.soft)
        self._target_terms()
        previous, self._predictor, self._dual = self._predictor, None, None
        dual = self.method == "dual_active_set"
        # Above the dense limit the prediction runs on the Riccati path
        # (linear in the horizon); only the dual method needs the condensed
        # matrices (refused above the limit in __init__).
        if self.active_set_prediction or dual:
            y_s = self.target.y
            y_low, y_high = self._y_bounds
            self._predictor = _ActiveSetPredictor(
                self.A, self.B, self.C, self.Q, self.QN, self.R, self.horizon,
                self._u_bounds[0] - u_s, self._u_bounds[1] - u_s, y_low - y_s,
                y_high - y_s, self._residual, self.tolerance,
                row_threads=self._row_threads, C_rows=self._pixel_rows())
            self._predictor.prepare_cold_start(previous)
        self._hot = None
        if dual:
            self._dual = self._new_dual()
        if (self.soft and self.method != "interior_point"
                and self._predictor is not None
                and self.n_outputs > _LARGE_IMAGE_PIXELS
                and self.horizon * self.n_inputs <= _CONDENSED_LIMIT):
            # The dual method's tables of the model, formed here rather than
            # in the first hot step (65,536 pixels: about 0.5 s), once per
            # model and weights.
            (self._dual or self._working_set_dual()).prepare()
        self._interior = self._large_interior = None
        if self.method == "interior_point":
            self._interior = self._new_interior()

    def _new_interior(self):
        """An interior-point QP for the model and weights."""
        return _InteriorPointQP(self.A, self.B, self.C, self.Q, self.QN,
                                self.R, self.horizon, self.tolerance,
                                row_threads=self._row_threads,
                                C_rows=self._pixel_rows())

    def _new_dual(self):
        """A dual active-set QP on the predictor."""
        # The dual method reads the predictor's condensed matrices (and
        # its bounds, which the offset-free re-centring moves).
        # Its factorised bases depend on the condensed Hessian only, its
        # tables on it and the model's Markov parameters and pixel rows
        # (model and weights): kept across targets while they are equal.
        predictor = self._predictor
        key = (hashlib.blake2b(predictor.H.tobytes()).digest(),
               hashlib.blake2b(predictor.Gamma[:, :self.n_inputs].tobytes())
               .digest())
        store = getattr(self, "_dual_store", None)
        if store is None or store[0] != key or store[1] is not predictor.C:
            store = self._dual_store = (key, predictor.C, {},
                                        {"single": self._single_rows()})
        return _DualActiveSetQP(
            predictor, self.tolerance,
            max_iterations=60 * self.horizon * self.n_inputs + 1000,
            bases=store[2], tables=store[3])

    def _target_terms(self):
        """Residual and first-stage reach of the deviation QP around the target."""
        x_s, u_s = self.target.x, self.target.u
        # x_s = A x_s + B u_s holds to solver accuracy only; the deviation
        # dynamics carry the residual so the model is not perturbed.
        self._residual = self.A @ x_s + self.B @ u_s - x_s + self._drift
        # The reach is read only before a PIQP solve (_first_stage_infeasible):
        # computed there, for these bounds (an offset-free MPC re-centres
        # every step and most steps are certified without PIQP).
        self._reach = None

    # ----------------------------------------------------------- control
    def _initial(self, y, x0=None):
        if self._tracking is None:
            raise RuntimeError("call set_target(y_ref) before control()")
        if x0 is None:
            y = self._check_scale(self._as_output(y, "y"), "y", self.y_ref)
            x0 = _all_rows_product(self._output_pinv, y,
                                   self._row_threads.threads)
        deviation = x0 - self.target.x
        return x0, float(deviation @ self.Q @ deviation)

    def _equality_rhs(self, x0):
        """Right-hand side of the tracking QP's dynamics rows (PIQP's ``b``)."""
        b = np.tile(self._residual, self.horizon)
        b[:self.n_states] += self.A @ (x0 - self.target.x)
        return b

    def _predicted_step(self, dx0):
        """The step on the predicted active set, or None (PIQP needed)."""
        if self._predictor is None:
            return None
        if self._predictor.prediction is not None:
            certified = self._predictor.solve_predicted(dx0)
        elif self._first_stage_infeasible(dx0):
            # No previous solution, and no hard solution at all (a hot
            # start): PIQP's soft QP (or its infeasibility error) decides.
            return None
        else:
            step = self._after_hot_step(dx0)
            if step is not None:
                return step
            # No previous solution (a first step, or after reset): the
            # active set is searched from the empty set.
            certified = self._predictor.solve_cold(dx0)
        if certified is None:
            return None
        # The certificate's check computed the excess of every row (the same
        # bounds as the engine's, moved together): carried without a second pass.
        self._tracking.carry_outputs(certified.outputs, 1, self.carry_margin,
                                     certified.excess)
        self._certified_excess = certified.excess
        return _certified_result(certified)

    def _hot_step(self, dx0):
        """Working set: a step whose first stage misses an output bound
        whatever ``u_0`` does (a hot start), by the dual active-set method,
        or None.

        Only the soft QP has a solution then, and on PIQP it needs a slack
        per violated working row (thousands, seconds per step); the dual
        method prices the saturated rows linearly and never factors them.
        """
        if (self._predictor is None or not self.soft
                or self.hot_start_method != "dual_active_set"
                or self.horizon * self.n_inputs > _CONDENSED_LIMIT
                or not self._first_stage_infeasible(dx0)):
            # (Above the dense limit the dual method's condensed Hessian
            # would not fit: PIQP's soft working set takes the step.)
            return None
        return self._dual_step(dx0, self._working_set_dual(), hot=True)

    def _after_hot_step(self, dx0):
        """Working set: the first step after hot-start steps, by the dual
        active-set method warm from the last one's sets, or None.

        A hot step's optimum is relaxed, so it predicts nothing, and the
        next step would search its active set from the input box's optimum
        (on the reference plate's hot start 5.4-5.9 ms, the scenario's
        median step).  From the hot step's sets, one stage on, the dual
        method takes 13 pivots there (4.3 ms), and its optimum is the next
        step's prediction."""
        hot = self._hot
        if (hot is None or hot.is_cold or self.last is None
                or self.last.status != "DUAL_ACTIVE_SET"):
            return None
        return self._dual_step(dx0, hot, predict=True)

    def _working_set_dual(self):
        """The dual active-set QP of the working set's hot-start and
        large-image steps (made on first use)."""
        if self._hot is None:
            self._hot = self._new_dual()
        return self._hot

    def _large_image_step(self, dx0):
        """Working set on a large image: a step the prediction did not
        certify, by the dual active-set method, or by the interior-point
        method on a working set of rows (above ``_COLD_DUAL_PIXELS`` pixels
        without a last step's sets, or when the dual method fails); None
        below the threshold.

        Above ``_LARGE_IMAGE_PIXELS`` pixels PIQP's working set stalls when
        thousands of pixels come near their bounds together: its hard QP
        grows to thousands of rows and stops at the iteration cap, and the
        soft fallback needs a slack per violated row (measured on the
        reference physics at 10,000 pixels: more than 15 minutes for 15
        steps from the zero field).  Warm from the last step's sets, the
        dual method adds one independent row at a time and prices saturated
        rows linearly (tens of milliseconds).  Without them (the first step,
        the plate at its lower bound everywhere), it churns through the
        thousands of nearly parallel pixel rows at their bound (10,000
        pixels: 5,000 pivots, 2.5 s; 25,600 pixels: its cap of 22,600
        pivots after 110 s), where the interior-point method's iterations
        do not depend on how the rows are arranged (its optimum to relative
        accuracy 1e-9, polished to the exact one when no slack is paid).
        A working set whose round does not converge (measured once, at
        25,600 pixels with 200 rows joining per stage: 40,648 rows and the
        iteration cap) is followed by the interior point with every row,
        and a failure of that by PIQP's working set (None).
        Below ``_LARGE_IMAGE_PIXELS`` nothing changes.
        """
        if (self._predictor is None or self.n_outputs <= _LARGE_IMAGE_PIXELS
                or self.horizon * self.n_inputs > _CONDENSED_LIMIT):
            return None
        dual = self._working_set_dual()
        if not dual.is_cold or self.n_outputs <= _COLD_DUAL_PIXELS:
            step = self._dual_step(dx0, dual, predict=True)
            if step is not None:
                return step
        if self._large_interior is None:
            self._large_interior = self._new_interior()
        for working_set in (True, False):
            try:
                step, solution = self._interior_step(
                    dx0, self._large_interior, working_set=working_set)
                break
            except MPCInfeasibleError:
                raise
            except MPCError:
                # A working-set round that does not converge (thousands of
                # nearly parallel rows joined at once): every row at once,
                # then PIQP's working set.
                continue
        else:
            return None
        # Its sets start the dual method of the next step.
        dual.warm_from(solution.input_side, solution.binding,
                       solution.saturated)
        return step

    def _dual_step(self, dx0, qp=None, predict=False, hot=False):
        """The step by the dual active-set method (`qp`, default the
        controller's), or None (PIQP needed: the iteration cap or a
        numerical failure).  With `predict`, an unrelaxed optimum is also
        the predictor's guess for the next step (its touching rows, shifted);
        `hot`: a step whose first stage misses a bound whatever ``u_0``
        does (:meth:`_DualActiveSetQP.solve`)."""
        qp = self._dual if qp is None else qp
        solution = qp.solve(dx0, self.penalty if self.soft else np.inf,
                            hot=hot)
        if solution is None:
            # Infeasible (hard QP), the iteration cap or round-off: PIQP on
            # the working set decides (and raises MPCInfeasibleError if the
            # hard QP has no solution).
            qp.forget()
            return None
        if predict and not solution.relaxed:
            self._predictor.predict_from(solution.inputs, solution.outputs)
        return StepResult(
            status="DUAL_ACTIVE_SET", iterations=solution.iterations,
            objective=solution.objective, solves=0, setups=0,
            rows=solution.rows, max_violation=solution.max_violation,
            slack=solution.slack, relaxed=solution.relaxed, polished=False,
            states=solution.states, inputs=solution.inputs)

    def _interior_point_step(self, dx0):
        """The certified prediction, else the interior-point method.

        A step whose first stage misses a bound whatever ``u_0`` does (a
        hot start) has no hard solution: it goes to the interior-point
        method's soft QP directly.
        """
        hot = self._first_stage_infeasible(dx0)
        if not hot:
            step = self._predicted_step(dx0)
            if step is not None:
                return step
        return self._interior_step(dx0, self._interior)[0]

    def _interior_step(self, dx0, qp, working_set=False):
        """The step by the interior-point QP `qp` with every row (or on a
        working set of rows,
        :meth:`~._interior_point._InteriorPointQP.solve_working_set`), and
        the solution.

        A hard-QP (or slack-free soft) result hands its working rows to the
        predictor, which polishes it to the exact active-set solution and
        predicts the next step.
        """
        u_s, y_s = self.target.u, self.target.y
        (u_low, u_high), (y_low, y_high) = self._u_bounds, self._y_bounds
        solve = qp.solve_working_set if working_set else qp.solve
        solution = solve(dx0, u_low - u_s, u_high - u_s, y_low - y_s,
                         y_high - y_s, self._residual,
                         self.penalty if self.soft else None)
        states, inputs = solution.states, solution.inputs
        objective, max_violation = solution.objective, solution.max_violation
        polished = self._polish(dx0, inputs, solution.outputs,
                                solution.candidates, solution.relaxed)
        if polished is not None:
            states, inputs = polished.states, polished.inputs
            objective, max_violation = polished.objective, polished.max_violation
        return StepResult(
            status="INTERIOR_POINT", iterations=solution.iterations,
            objective=objective, solves=solution.rounds, setups=0,
            rows=solution.rows, max_violation=max_violation,
            slack=solution.slack, relaxed=solution.relaxed,
            polished=polished is not None, states=states,
            inputs=inputs), solution

    def _polish(self, dx0, inputs, outputs, candidates, relaxed):
        """A solver's step certified exactly on its active set by the
        predictor, or None (no predictor, a relaxed step, or not certified).

        The active set is that of `inputs` (N, q) and `outputs` (p, N)
        among the rows `candidates` (those the solver needed); certifying it
        also sets the next step's prediction, and an uncertified one is
        still the next step's guess, shifted.
        """
        if self._predictor is None:
            return None
        self._predictor.forget()
        if relaxed:
            return None
        self._predictor.predict_from(inputs, outputs, shift=False,
                                     candidates=candidates)
        polished = self._predictor.solve(dx0, rounds=2)
        if polished is None:
            self._predictor.predict_from(inputs, outputs,
                                         candidates=candidates)
        return polished

    def _pixel_rows(self):
        """``C'`` contiguous (r, p), the layout of the products with every
        pixel row, formed once per model and shared by the predictor and
        the QPs (each made its own: a 107 MB copy per target at 65,536
        pixels)."""
        if self._C_rows is None or self._C_rows[0] is not self.C:
            self._C_rows = (self.C, np.ascontiguousarray(self.C.T))
        return self._C_rows[1]

    def _single_rows(self):
        """The model's :class:`~._layout.SingleRows` (None: a small image,
        whose products stay double), formed once per model."""
        if self._single is None or self._single[0] is not self.C:
            self._single = (self.C, SingleRows.of(self.C))
        return self._single[1]

    def _initial_violation(self, x0, y0=None):
        """The largest bound violation of the outputs `y0` (default ``C
        x0``: in single precision for a large image, its largest rows
        recomputed, exact)."""
        single = self._single_rows()
        if y0 is None and single is None:
            y0 = _all_rows_product(self.C, x0, self._row_threads.threads)
        if y0 is not None:
            return float(np.maximum(np.maximum(y0 - self.y_max,
                                               self.y_min - y0),
                                    0).max(initial=0.0))
        states = x0[None, :]
        pair = single.outputs(states, self._row_threads.threads)
        if pair is None:
            # (Beyond single precision's range: the double product.)
            return self._initial_violation(
                x0, _all_rows_product(self.C, x0, self._row_threads.threads))
        # (Its largest excess from the product directly: no table of every
        # row's excess and no recomputation of the rows near a bound.)
        every = np.ones((1, 2 * self.C.shape[0]), dtype=bool)
        return max(_largest_masked_excess(*pair, every, states, self.C,
                                          self.y_min, self.y_max), 0.0)

    def _free_state(self, dx0):
        """``x_1 - x_s`` with ``u_0 = u_s``: ``A dx_0`` plus the residual."""
        return self.A @ dx0 + self._residual

    def _prefetch_hot_outputs(self, x0, dx0, y0=None):
        """After a hot step of the dual method (relaxed), the next step's
        small products with every pixel row as one
        (:meth:`~._layout.SingleRows.prefetch`, a large image): ``C x_0``
        (the initial violation; not with `y0`), the free ``C x_1`` (the
        first-stage test) and the input box's centre states (the pinning
        test's first centres).  At 65,536 pixels the two one-state products
        took 1.2-1.75 ms each; twelve states cost about what ten do.  A
        step that turns out not to be hot has made one product of ten
        states more."""
        single = self._single_rows()
        last = self.last
        if (single is None or self._hot is None or last is None
                or last.status != "DUAL_ACTIVE_SET" or not last.relaxed
                or self._interior is not None or self._dual is not None):
            return
        states = [self._free_state(dx0)[None, :],
                  self._hot.box_centre_states(self._hot.free_response(dx0))]
        if y0 is None:
            states.insert(0, x0[None, :])
        single.prefetch(np.vstack(states), self._row_threads.threads)

    def _first_stage_infeasible(self, dx0):
        """True when some output of ``x_1`` misses its bound (by 1e3
        tolerances) whatever ``u_0`` is: the hard QP has no solution.

        The free outputs ``C x_1`` of a large image are a single-precision
        product, its rows near the margin exact
        (:func:`~._layout._checked_stage_excess`) and those the reach may
        decide recomputed (:func:`~._layout._any_above`): the test is the
        exact one."""
        state = self._free_state(dx0)
        margin = 1e3 * self.tolerance
        y_s = self.target.y
        y_low, y_high = self._y_bounds[0] - y_s, self._y_bounds[1] - y_s
        u_s, (u_low, u_high) = self.target.u, self._u_bounds
        single = self._single_rows()
        if single is None:
            free = _all_rows_product(self.C, state, self._row_threads.threads)
            excess, bound = np.concatenate([free - y_high, y_low - free]), None
        else:
            _, excess, error = _checked_stage_excess(
                state[None, :], self.C, single, y_low, y_high, margin,
                self._row_threads.threads)
            excess = excess[0]
            bound = None if error is None else np.tile(error.table()[0], 2)
        if (np.all(u_low <= u_s) and np.all(u_s <= u_high)
                and not (excess > margin).any()):
            # u_0 = u_s is in the box, so the reach's least value is <= 0
            # and its largest >= 0: no output can miss its bound whatever
            # u_0 is.  The usual case; it needs no reach (this check runs
            # every step of the working set, and an offset-free MPC
            # re-centres, so the reach would be formed every step).
            return False
        if self._reach is None:
            self._reach = self._first_stage_reach(u_low - u_s, u_high - u_s)
        # Row i misses its bound whatever u_0 does when its excess plus the
        # reach's least part (upper rows) or less its largest (lower rows)
        # still exceeds the margin.
        shift = np.concatenate([self._reach[0], -self._reach[1]])

        def exact(index):
            return shift[index] + _row_excess(
                self.C, np.zeros_like(index), index, state[None, :], y_low,
                y_high)

        return _any_above(excess + shift, bound, margin, exact)

    def _piqp_step(self, dx0, b, initial_cost):
        """The step solved by PIQP on the working set, then polished."""
        if (self.soft and not self._tracking.prefer_soft
                and self._first_stage_infeasible(dx0)):
            self._tracking.prefer_soft = True
        result = self._tracking.solve(b)
        solution, engine, relaxed = result.solution, result.engine, result.relaxed
        z, layout = solution.z, engine.layout
        needed = engine.members.copy()      # before the carry shifts them
        self._tracking.carry(engine, z, 1, self.carry_margin)
        polished = self._polish(dx0, z[layout.u], engine.outputs(z), needed,
                                relaxed)
        if polished is not None:
            return _step_result(solution, relaxed, polished.states,
                                polished.inputs, polished.objective,
                                polished.max_violation, polished=True)
        return _step_result(solution, relaxed, z[layout.x], z[layout.u],
                            constant=initial_cost)

    def control(self, y):
        """One MPC step: the first optimal input for measurement `y`.

        Parameters
        ----------
        y : array_like
            Measured outputs ``(p,)`` or image (e.g. the camera image).

        Returns
        -------
        numpy.ndarray, shape (q,)
            ``u_0``.  :attr:`last` records the solve.

        Raises
        ------
        ValueError
            `y` has the wrong shape, NaN/inf, or a magnitude beyond 1e6
            times the scale of the output bounds and the reference (checked
            before any solve).
        MPCInfeasibleError
            ``soft=False`` and the QP is infeasible.
        MPCError
            PIQP failed or the working set did not converge.
        """
        start = time.perf_counter()
        with self._blas_limit():
            x0 = y0 = None
            if self._offset_free is not None:
                x0 = self._offset_free.observe(self, y)
                y0 = self.estimator._measured_output
            self.last = self._step(y, start, x0, y0)
            rounds = 1
            while (self._offset_free is not None
                   and self._offset_free.backoff_unresolved(self, rounds)):
                # A pixel on the back-off's bound came near it: solved again
                # with its exact back-off (rare; _uncertainty_backoff).
                x0 = self._offset_free.retarget(self)
                self.last = self._step(y, start, x0, y0)
                rounds += 1
        u = self.last.inputs[:, 0].copy()
        if self._offset_free is not None:
            # The estimate behind this step, for diagnostics (flag_actuators).
            self.last = dataclasses.replace(
                self.last, disturbance=self.estimator.disturbance,
                output_residual=(None if self.estimator.output_residual is None
                                 else self.estimator.output_residual.copy()))
            u = self._offset_free.command(u)
            self._offset_free.applied(u)
        return u

    def _step(self, y, start, x0=None, y0=None):
        """The record of one step (:meth:`control` without the threading;
        `x0`: the estimator's state instead of the projection of `y`, `y0`:
        its outputs ``C x0`` if known)."""
        # The certified step's excess of every row, for the back-off check.
        self._certified_excess = None
        x0, initial_cost = self._initial(y, x0)
        dx0 = x0 - self.target.x
        self._prefetch_hot_outputs(x0, dx0, y0)
        initial = self._initial_violation(x0, y0)
        if self._interior is not None:
            step = self._interior_point_step(dx0)
        else:
            step = (self._dual_step(dx0) if self._dual is not None else
                    self._hot_step(dx0) or self._predicted_step(dx0)
                    or self._large_image_step(dx0))
            if step is None:
                step = self._piqp_step(dx0, self._equality_rhs(x0), initial_cost)
        return self._record(step, x0, self.target.x, self.target.u, initial,
                            start)

    def reset(self):
        """Forget the carried working set and the active-set prediction.

        For example after a disturbance; the target stays.
        """
        if self._tracking is not None:
            self._tracking.reset()
        if self._predictor is not None:
            self._predictor.forget()
        for qp in (self._dual, self._hot, self._interior,
                   self._large_interior):
            if qp is not None:
                qp.forget()

    # ------------------------------------------------------------ export
    def to_qp(self, y, soft=None):
        """The tracking QP for measurement `y`, every output row included.

        Parameters
        ----------
        y : array_like
            Measured outputs ``(p,)`` or image.
        soft : bool, optional
            Export the soft (slack) or hard QP (default: this controller's
            `soft`).

        Returns
        -------
        SparseQP
            In deviation variables ``x_k - x_s``, ``u_k - u_s``, ordered
            ``[u_0 | x_1 u_1 | ... | x_N]`` (:meth:`variable_index` gives the
            columns); the soft QP appends one slack per row of ``G``.
        """
        x0, initial_cost = self._initial(y)
        b = self._equality_rhs(x0)
        engine = self._tracking_engine(self.soft if soft is None else soft)
        return engine.export(b, initial_cost)

    def variable_index(self):
        """Columns of the tracking QP variables (see :meth:`to_qp`).

        Returns
        -------
        dict
            ``'x'``: (N, r) columns of ``x_1..x_N``; ``'u'``: (N, q) of
            ``u_0..u_{N-1}``.
        """
        layout = _stage_layout(self.n_states, self.n_inputs, self.horizon,
                               leading_input=True)
        return {"x": layout.x, "u": layout.u}

    # --------------------------------------------------- python-control
    def to_iosystem(self, name=None, *, inputs=None, outputs=None):
        """This controller as a discrete ``control.NonlinearIOSystem``.

        For ``control.interconnect`` with the plant's
        :meth:`~dmdctrl.HeatPlant2D.to_statespace` and
        ``control.input_output_response``, after python-control's
        ``create_mpc_iosystem``: its output at sample ``k`` is
        :meth:`control` of its input ``y_k`` (a feedthrough term), its
        state the input applied last.  The controller advances once per
        sample, exactly as under :func:`~dmdctrl.closed_loop` (how, in
        spite of python-control's repeated calls: the
        ``dmdctrl.mpc._iosystem`` module docstring); an estimator
        (``estimator=``, ``disturbance=``) is inside :meth:`control`, so
        the I/O system filters as the controller does.  The controller
        keeps its state between simulations (:meth:`reset`,
        ``mpc.estimator.reset()``); call :meth:`set_target` first.

        Parameters
        ----------
        name : str, optional
            System name (default python-control's ``sys[i]``).
        inputs, outputs : str or list of str, optional
            Signal names (a prefix or one per signal); default the model's
            output names (``y[row,col]`` for an image model, else
            ``y[i]``) and input names (``u[i]``), so that the plant's
            ``to_statespace()`` connects by name.

        Returns
        -------
        control.NonlinearIOSystem
            ``dt`` of the model, ``p`` inputs, ``q`` outputs, ``q`` states.

        Examples
        --------
        >>> import numpy as np, control
        >>> import dmdctrl as dc
        >>> plant = dc.HeatPlant2D(grid_shape=8, length=4.0, alpha=0.5,
        ...                        heater_positions=[[3, 3], [4, 5]],
        ...                        window=((1, 7), (1, 7)))
        >>> u = dc.random_steps(2, 200, hold=10, seed=0)
        >>> model = dc.fit_dmdc(plant.observe(plant.simulate(u)), u, r=4)
        >>> mpc = dc.MPC(model, horizon=5, u_max=5.0)
        >>> target = mpc.set_target(np.full((6, 6), 0.2))
        >>> loop = control.interconnect(
        ...     [plant.to_statespace(), mpc.to_iosystem("mpc")],
        ...     inplist=[], outlist=["u[0]", "u[1]"])
        >>> response = control.input_output_response(loop, np.arange(4.0))
        >>> twin = dc.MPC(model, horizon=5, u_max=5.0)
        >>> target = twin.set_target(np.full((6, 6), 0.2))
        >>> run = dc.closed_loop(plant, twin, steps=3)
        >>> bool(np.allclose(response.outputs[:, :3], run.inputs, atol=1e-8))
        True
        """
        return mpc_iosystem(self, name, inputs, outputs)

    # ------------------------------------------------------- model swap
    def update_model(self, model):
        """Swap in an updated model of the same sizes between steps.

        For streaming identification (:meth:`DMDcModel.update
        <dmdctrl.DMDcModel.update>`): the model-dependent parts are rebuilt
        by the constructor's own path (same problem and solver options), the
        last reference's target is re-solved with the new model, and the
        carried working set of output rows (pixel and stage indices) is kept
        as the warm start; the output bounds (with `output_margin`),
        :attr:`measure` and :attr:`last` stay.  PIQP is set up again (the QP
        matrices change) and the active-set prediction starts afresh.
        :meth:`control` then gives what a new MPC of the new model with the
        same reference would, to solver tolerance.

        With an estimator (offset-free tracking), the filter is rebuilt on
        the new model with the settings it was built with and carries its
        estimate (:meth:`KalmanFilter.for_model
        <dmdctrl.KalmanFilter.for_model>`): the reduced state maps by ``T =
        C_new' C_old`` (both orthonormal pixel bases; the part of the old
        field the new basis cannot represent is lost), heater offsets and
        gains are kept, reduced output offsets map by ``T``, the
        per-pixel residual is kept, and the output offsets of 'combined'
        (in directions that depend on ``A`` and ``B``) are re-projected
        onto the new model's, the rest held as heater offsets.  The last
        input sent (the next prediction's) and the target's predicted
        active set stay.  The same model in a rotated basis thus leaves the
        controls unchanged.

        Parameters
        ----------
        model : DMDcModel or control.StateSpace
            The new model: same ``r``, ``q``, ``p``, image shape and ``dt``.

        Returns
        -------
        SteadyStateTarget or None
            The re-solved target (None when no target was set).

        Raises
        ------
        ValueError
            A model of other sizes, image shape or sampling time (build a
            new MPC for it), or estimator settings that do not fit it (e.g.
            per-disturbance stds of 'combined' when the new model's steady
            inputs reach another number of directions).

        Examples
        --------
        >>> import numpy as np
        >>> import dmdctrl as dc
        >>> plant = dc.HeatPlant2D(grid_shape=8, length=4.0, alpha=0.5,
        ...                        heater_positions=[[3, 3], [4, 5]],
        ...                        window=((1, 7), (1, 7)))
        >>> u = dc.random_steps(2, 300, hold=10, seed=0)
        >>> images = plant.observe(plant.simulate(u))
        >>> stream = dc.StreamingDMDc(r=4, s=6)
        >>> mpc = dc.MPC(stream.update(images[:201], u[:, :200]), horizon=5,
        ...              u_max=5.0)
        >>> target = mpc.set_target(np.full((6, 6), 0.2))
        >>> u0 = mpc.control(images[200])
        >>> target = mpc.update_model(stream.update(images[200:], u[:, 200:]))
        >>> fresh = dc.MPC(stream.model, horizon=5, u_max=5.0)
        >>> _ = fresh.set_target(np.full((6, 6), 0.2))
        >>> bool(np.allclose(mpc.control(images[300]),
        ...                  fresh.control(images[300]), atol=1e-6))
        True

        With offset-free tracking the estimate moves to the new basis; the
        heater offsets carry over unchanged:

        >>> stream = dc.StreamingDMDc(r=4, s=6)
        >>> mpc = dc.MPC(stream.update(images[:201], u[:, :200]), horizon=5,
        ...              u_max=5.0, disturbance="input")
        >>> target = mpc.set_target(np.full((6, 6), 0.2))
        >>> u0 = mpc.control(images[200])
        >>> old, C_old = mpc.estimator, mpc.C
        >>> target = mpc.update_model(stream.update(images[200:], u[:, 200:]))
        >>> bool(np.allclose(mpc.estimator.x, mpc.C.T @ C_old @ old.x))
        True
        >>> bool(np.array_equal(mpc.estimator.disturbance, old.disturbance))
        True
        """
        parts = dense_model(model)
        sizes = (("states", self.n_states, parts.A.shape[0]),
                 ("inputs", self.n_inputs, parts.B.shape[1]),
                 ("outputs", self.n_outputs, parts.C.shape[0]),
                 ("image shape", self.image_shape, parts.image_shape),
                 ("dt", self.dt, parts.dt))
        for label, mine, theirs in sizes:
            if np.ravel(mine).tolist() != np.ravel(theirs).tolist():
                raise ValueError(f"model has {label} {theirs}, this MPC's "
                                 f"model {mine}: build a new MPC for it")
        estimator = None
        if self.estimator is not None:
            # The filter of the same settings on the new model, its estimate
            # carried; on the kind of model it was built on (the MPC's own
            # filter on its view without an affine offset or image shape).
            own = self.estimator
            estimator = own.for_model(
                model if own.image_shape is not None or own.offset_aug.any()
                else _model_view(parts))
        fresh = type(self)(model, problem=self.problem, solver=self.solver_options,
                           measure=self.measure, estimator=estimator)
        carried = (None if self._tracking is None else
                   (self._tracking.hard.members, self._tracking.prefer_soft))
        kept = dict(_y_bounds=self._y_bounds, last=self.last)
        if self._offset_free is not None:
            # The input sent last (the next prediction's), the bounds before
            # the residual moves them and the target's predicted active set
            # (input sides, pixel rows: valid for any model of these sizes,
            # checked by its KKT conditions on the new one) stay.
            old, new = self._offset_free, fresh._offset_free
            new.last_input, new._fixed_bounds = old.last_input, old._fixed_bounds
            new._active_set.active = old._active_set.active
            new._active_set._mpc = self      # it reads this MPC's moving bounds
        y_ref = self.y_ref
        vars(self).update(vars(fresh))
        vars(self).update(kept)
        if y_ref is None:
            return None
        self.set_target(y_ref)
        if carried is not None:
            self._tracking.hard.set_rows(carried[0])
            self._tracking.prefer_soft = carried[1]
        return self.target
