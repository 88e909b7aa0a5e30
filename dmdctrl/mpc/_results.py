"""What the MPC returns: solve records, targets, the exported QP, errors.

The public records (:class:`MPCSolveInfo`, :class:`SteadyStateTarget`,
:class:`SparseQP`) and the small frozen results the engines hand back to the
controller (:class:`QPSolution`, :class:`CertifiedSolution`,
:class:`SoftenedSolution`, :class:`StepResult`).
"""

import dataclasses

import numpy as np
import scipy.sparse as sp


class MPCError(RuntimeError):
    """PIQP did not solve an MPC quadratic program (status in the message).

    The base class of the MPC solver errors: catching it also catches
    :class:`MPCInfeasibleError`.

    Examples
    --------
    A 1-state plant ``x+ = 0.5 x + u`` with ``u <= 0.2`` holds at most
    ``y = 0.4``, so a hard lower output bound of 0.5 cannot be met:

    >>> import control
    >>> import dmdctrl as dc
    >>> sys = control.ss([[0.5]], [[1.0]], [[1.0]], 0, 1.0)
    >>> mpc = dc.MPC(sys, horizon=3, u_max=0.2, y_min=0.5, soft=False)
    >>> try:
    ...     mpc.set_target([0.8])
    ... except dc.MPCError as error:
    ...     print(type(error).__name__)
    MPCInfeasibleError
    """


class MPCInfeasibleError(MPCError):
    """The hard-constrained MPC quadratic program is infeasible.

    Raised only with ``soft=False``; with ``soft=True`` the MPC solves the
    slack QP instead (:attr:`MPCSolveInfo.relaxed`).

    Examples
    --------
    The 1-state plant ``x+ = 0.5 x + u`` has steady-state gain 2, so with
    ``u <= 0.2`` no steady output reaches the hard bound ``y >= 0.5``:

    >>> import control
    >>> import dmdctrl as dc
    >>> sys = control.ss([[0.5]], [[1.0]], [[1.0]], 0, 1.0)
    >>> hard = dc.MPC(sys, horizon=3, u_max=0.2, y_min=0.5, soft=False)
    >>> hard.set_target([0.8])
    Traceback (most recent call last):
    ...
    dmdctrl.mpc.MPCInfeasibleError: the hard-constrained QP is infeasible ...

    The soft MPC relaxes the bound and holds the best reachable output,
    ``y = 2 * 0.2``:

    >>> soft = dc.MPC(sys, horizon=3, u_max=0.2, y_min=0.5, soft=True)
    >>> target = soft.set_target([0.8])
    >>> target.info.relaxed, round(float(target.y[0]), 6)
    (True, 0.4)
    """


@dataclasses.dataclass
class MPCSolveInfo:
    """What one MPC solve (tracking or target QP) did.

    Attributes
    ----------
    status : str
        ``'PIQP_SOLVED'`` when PIQP produced the result (any other PIQP
        status raises), ``'ACTIVE_SET_VERIFIED'`` when the predicted active
        set passed the KKT check (:ref:`mpc-active-set`),
        ``'DUAL_ACTIVE_SET'`` when the dual active-set method solved it
        (``method='dual_active_set'``, :ref:`mpc-dual-active-set`),
        ``'INTERIOR_POINT'`` when the multistage interior-point method did
        (``method='interior_point'``, :ref:`mpc-interior-point`).
    iterations : int
        PIQP interior-point iterations, summed over the working-set rounds
        (``'DUAL_ACTIVE_SET'``: constraint additions, removals and
        saturations of the dual method; ``'INTERIOR_POINT'``: the Newton
        iterations of the solve that gave the result).
    objective : float
        Optimal cost, constants included (the tracking cost of
        ``dmdctrl.mpc``, or ``||W (x_s - x_ref)||^2``), plus the slack penalty.
    solve_time : float
        Wall-clock seconds of the whole call (set-up, rounds, checks).
    solves : int
        PIQP solves (working-set rounds).
    setups : int
        PIQP set-ups among them (only when the slot capacity changed).
    rows : int
        Output-bound rows handed to PIQP in the final round (for
        ``'ACTIVE_SET_VERIFIED'``: the rows of the predicted active set,
        dependent ones included; for the relaxed QP on the working set the
        rows with a slack row, not the violated rows priced in the cost).
    max_violation : float
        Largest violation of ``y_min <= C x_k <= y_max`` by the predicted
        trajectory, over all rows and stages ``k >= 1`` (0 if none).
    slack : float
        Largest slack used (0 for ``soft=False``).
    initial_violation : float
        Violation of the output bounds by the measured state ``C x_0``
        (NaN for the target QP).
    relaxed : bool
        True when the hard QP was infeasible and the soft (slack) QP gave
        the result.
    polished : bool
        True when PIQP's solution was replaced by the exact solution on its
        active set, certified by the KKT check (:ref:`mpc-active-set`).
    states : numpy.ndarray, shape (r, N + 1)
        Predicted reduced states ``x_0 .. x_N`` (target QP: ``x_s``, one
        column).
    inputs : numpy.ndarray, shape (q, N)
        Optimal inputs ``u_0 .. u_{N-1}`` (target QP: ``u_s``).
    disturbance : numpy.ndarray or None
        With an estimator (offset-free tracking), its disturbance estimate
        ``d`` behind this step (one per heater for ``'input'``: what
        :func:`~dmdctrl.flag_actuators` reads); None without one.
    output_residual : numpy.ndarray or None
        With an estimator with ``residual_std``, the per-pixel residual the
        output bounds were moved by (:ref:`constraint-adaptation`).

    Examples
    --------
    Track ``y = 0.6`` on the 1-state plant ``x+ = 0.5 x + u`` from rest:

    >>> import numpy as np, control
    >>> import dmdctrl as dc
    >>> sys = control.ss([[0.5]], [[1.0]], [[1.0]], 0, 1.0)
    >>> mpc = dc.MPC(sys, horizon=3, u_max=1.0, y_max=1.0)
    >>> _ = mpc.set_target([0.6])
    >>> u0 = mpc.control([0.0])
    >>> info = mpc.last
    >>> info.states.shape, info.inputs.shape, info.relaxed, info.max_violation
    ((1, 4), (1, 3), False, 0.0)

    The first predicted state follows the model from ``x_0 = 0``:

    >>> bool(np.isclose(info.states[0, 1], 0.5 * 0.0 + u0[0]))
    True
    """

    status: str
    iterations: int
    objective: float
    solve_time: float
    solves: int
    setups: int
    rows: int
    max_violation: float
    slack: float
    initial_violation: float
    relaxed: bool
    states: np.ndarray
    inputs: np.ndarray
    polished: bool = False
    disturbance: np.ndarray = None
    output_residual: np.ndarray = None


@dataclasses.dataclass
class SteadyStateTarget:
    """Result of :meth:`MPC.set_target`.

    Attributes
    ----------
    x : numpy.ndarray, shape (r,)
        Steady reduced state ``x_s``.
    u : numpy.ndarray, shape (q,)
        Steady input ``u_s``.
    y : numpy.ndarray, shape (p,)
        Steady output ``C x_s``, as predicted by the model.
    y_ref : numpy.ndarray, shape (p,)
        The requested reference (flattened).
    error : float
        ``||C x_s - y_ref||_2``: how far from the reference the model says
        it can hold the outputs.
    info : MPCSolveInfo
        Solver record of the target QP.

    Examples
    --------
    The 1-state plant ``x+ = 0.5 x + u`` holds ``y = 0.6`` with the steady
    input ``u_s = (1 - 0.5) * 0.6 = 0.3``:

    >>> import control
    >>> import dmdctrl as dc
    >>> sys = control.ss([[0.5]], [[1.0]], [[1.0]], 0, 1.0)
    >>> target = dc.MPC(sys, horizon=3).set_target([0.6])
    >>> round(float(target.u[0]), 6), round(float(target.y[0]), 6)
    (0.3, 0.6)
    >>> target.error < 1e-8
    True

    Above the output bound ``y_max = 1`` the target stops at the bound:

    >>> target = dc.MPC(sys, horizon=3).set_target([1.5])
    >>> round(float(target.y[0]), 6), round(target.error, 6)
    (1.0, 0.5)
    """

    x: np.ndarray
    u: np.ndarray
    y: np.ndarray
    y_ref: np.ndarray
    error: float
    info: MPCSolveInfo


@dataclasses.dataclass
class SparseQP:
    """A QP ``min 1/2 z'Pz + c'z + constant`` in PIQP's form.

    Subject to ``A z = b``, ``h_l <= G z <= h_u`` and ``x_l <= z <= x_u``
    (infinite entries mean no bound).

    Attributes
    ----------
    P : scipy.sparse.csc_array
        Hessian (full symmetric).
    c, b, h_l, h_u, x_l, x_u : numpy.ndarray
        Vectors.
    A, G : scipy.sparse.csc_array
        Equality and inequality matrices.
    constant : float
        Constant added to the objective.

    Examples
    --------
    Export the hard tracking QP of a 1-state MPC (horizon 3: variables
    ``u_0 | x_1 u_1 | x_2 u_2 | x_3``) and evaluate it at the controller's
    solution, in deviation variables:

    >>> import numpy as np, control
    >>> import dmdctrl as dc
    >>> sys = control.ss([[0.5]], [[1.0]], [[1.0]], 0, 1.0)
    >>> mpc = dc.MPC(sys, horizon=3, u_max=1.0, y_max=1.0, soft=False)
    >>> target = mpc.set_target([0.6])
    >>> u0 = mpc.control([0.0])
    >>> qp = mpc.to_qp([0.0])
    >>> qp.P.shape, qp.A.shape
    ((6, 6), (3, 6))
    >>> index = mpc.variable_index()
    >>> z = np.zeros(6)
    >>> z[index["u"].ravel()] = mpc.last.inputs[0] - target.u[0]
    >>> z[index["x"].ravel()] = mpc.last.states[0, 1:] - target.x[0]
    >>> bool(np.allclose(qp.A @ z, qp.b))
    True
    >>> bool(np.isclose(qp.objective(z), mpc.last.objective))
    True
    """

    P: sp.csc_array
    c: np.ndarray
    A: sp.csc_array
    b: np.ndarray
    G: sp.csc_array
    h_l: np.ndarray
    h_u: np.ndarray
    x_l: np.ndarray
    x_u: np.ndarray
    constant: float

    def objective(self, z):
        """Objective value at `z`, constant included.

        Parameters
        ----------
        z : array_like, shape (n,)
            A point in the QP's variables.

        Returns
        -------
        float
        """
        z = np.asarray(z, dtype=float)
        return float(0.5 * z @ (self.P @ z) + self.c @ z + self.constant)


# -------------------------------------------------- engine results (private)
@dataclasses.dataclass(frozen=True)
class QPSolution:
    """A working-set solve (:meth:`_OutputBoundQP.solve`), deviation variables.

    ``z`` is the solution in the base variables (slacks dropped), ``objective``
    PIQP's objective (no constant), ``rows`` the rows of the final round.
    """

    z: np.ndarray
    status: str
    iterations: int
    solves: int
    setups: int
    rows: int
    max_violation: float
    slack: float
    objective: float


@dataclasses.dataclass(frozen=True)
class SoftenedSolution:
    """A :class:`QPSolution`, the engine that produced it, hard or relaxed."""

    solution: QPSolution
    engine: object
    relaxed: bool


@dataclasses.dataclass(frozen=True)
class CertifiedSolution:
    """A KKT-certified optimum of the tracking QP (:class:`_ActiveSetPredictor`).

    ``states`` (N, r) and ``inputs`` (N, q) are deviations from the target,
    ``outputs`` (p, N) the deviations of ``C x_1 .. C x_N``; ``objective``
    includes the constant of the initial stage; ``excess`` (N, 2 p), if
    given, the bound rows' excesses (``_OutputBoundQP.violations`` of
    ``outputs``, computed once by the certificate's check).
    """

    states: np.ndarray
    inputs: np.ndarray
    objective: float
    rows: int
    outputs: np.ndarray
    max_violation: float
    excess: np.ndarray = None


@dataclasses.dataclass(frozen=True)
class StepResult:
    """Everything :class:`MPCSolveInfo` records but the wall time and ``x_0``.

    ``states`` (N, r) and ``inputs`` (N, q) are deviations from the target
    (one row each for the target QP).
    """

    status: str
    iterations: int
    objective: float
    solves: int
    setups: int
    rows: int
    max_violation: float
    slack: float
    relaxed: bool
    polished: bool
    states: np.ndarray
    inputs: np.ndarray
