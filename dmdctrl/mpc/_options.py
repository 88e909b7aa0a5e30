"""The MPC's two groups of settings: the problem and the solver knobs.

:class:`~dmdctrl.mpc.MPC` takes them as flat keywords (the documented
shortcut) or as the objects ``problem=`` and ``solver=``.
"""

import dataclasses

import numpy as np

from .._threads import blas_threads_argument
from .._validation import (bound_pair, bound_vector, integer_argument, real_array,
                           real_scalar)
from ._layout import _weight
from ._working_set import KKT_SOLVERS


@dataclasses.dataclass(frozen=True, eq=False)
class MPCProblem:
    """The optimal-control problem of an MPC: horizon, weights, bounds.

    The two QPs: the ``dmdctrl.mpc`` package docstring (in these names) and
    the theory page (:ref:`mpc-theory`).  Scalars for the weights mean
    multiples of the identity; vectors are diagonals; matrices are used as
    given.  Bounds are scalars or per-element arrays (``inf`` = no bound).
    :attr:`MPC.problem <dmdctrl.MPC>` holds the checked problem, with every
    weight a matrix and every bound a vector of the model's sizes.

    Parameters
    ----------
    horizon : int, optional
        Prediction horizon ``N`` (default 10).
    Q, QN, R : float or array_like, optional
        Stage, terminal and input weights (defaults 1, 2, 0.1).
    u_min, u_max : float or array_like, optional
        Input bounds (defaults 0 and 10).
    y_min, y_max : float, array_like or None, optional
        Output bounds on ``C x_k``, ``k = 1..N``, and on ``C x_s`` (defaults
        0 and 1); None means unbounded.  A lower bound of ``+inf`` or an
        upper bound of ``-inf`` (same for `u_min`, `u_max`) is refused.
    soft : bool, optional
        Soft output bounds with an exact L1 penalty (default) or hard ones.
    penalty : float, optional
        Price per unit of slack of the soft QP (default 1e5; it must exceed
        the hard QP's bound multipliers, so that a feasible problem returns
        the hard solution).
    target_weight : array_like or None, optional
        Non-negative weights ``w`` of the reduced coordinates in the target
        cost ``sum_i w_i (x_s - C^+ y_ref)_i^2`` (default None: all 1).

    Examples
    --------
    >>> import control
    >>> import dmdctrl as dc
    >>> sys = control.ss([[0.5]], [[1.0]], [[1.0]], 0, 1.0)
    >>> problem = dc.MPCProblem(horizon=3, u_max=1.0)
    >>> mpc = dc.MPC(sys, problem=problem)
    >>> mpc.horizon, mpc.problem.u_max.tolist(), mpc.problem.R.tolist()
    (3, [1.0], [[0.1]])
    """

    horizon: int = 10
    Q: object = 1.0
    QN: object = 2.0
    R: object = 0.1
    u_min: object = 0.0
    u_max: object = 10.0
    y_min: object = 0.0
    y_max: object = 1.0
    soft: bool = True
    penalty: float = 1e5
    target_weight: object = None

    def __post_init__(self):
        object.__setattr__(self, "horizon", integer_argument(self.horizon, "horizon"))
        if not isinstance(self.soft, (bool, np.bool_)):
            raise TypeError(f"soft must be True or False, got {self.soft!r}")
        object.__setattr__(self, "soft", bool(self.soft))
        penalty = real_scalar(self.penalty, "penalty")
        if penalty <= 0:
            raise ValueError(f"penalty must be positive, got {penalty!r}")
        object.__setattr__(self, "penalty", penalty)

    def sized(self, n_states, n_inputs, n_outputs):
        """This problem checked against a model's sizes, as arrays.

        Parameters
        ----------
        n_states, n_inputs, n_outputs : int
            ``r``, ``q`` and ``p`` of the model.

        Returns
        -------
        MPCProblem
            Weights as symmetric ``(r, r)`` / ``(q, q)`` matrices, bounds as
            vectors, `target_weight` as an ``(r,)`` vector.
        """
        r, q, p = n_states, n_inputs, n_outputs
        bounds = dict(u_min=bound_vector(self.u_min, q, "u_min", -np.inf),
                      u_max=bound_vector(self.u_max, q, "u_max", np.inf),
                      y_min=bound_vector(self.y_min, p, "y_min", -np.inf),
                      y_max=bound_vector(self.y_max, p, "y_max", np.inf))
        for name in ("u", "y"):
            bound_pair(bounds[f"{name}_min"], bounds[f"{name}_max"],
                       (f"{name}_min", f"{name}_max"))
        weight = np.ones(r) if self.target_weight is None else np.asarray(
            self.target_weight, dtype=float)
        if (weight.shape != (r,) or not np.all(np.isfinite(weight))
                or np.any(weight < 0)):
            raise ValueError(f"target_weight must be None or {r} non-negative "
                             f"numbers, got {self.target_weight!r}")
        return dataclasses.replace(
            self, Q=_real_weight(self.Q, r, "Q", positive=False),
            QN=_real_weight(self.QN, r, "QN", positive=False),
            R=_real_weight(self.R, q, "R", positive=True), target_weight=weight,
            **bounds)


def _real_weight(value, size, name, positive):
    """:func:`_weight` of a real array: complex or ragged weights named here."""
    if not isinstance(value, bool):
        value = real_array(value, name)
    return _weight(value, size, name, positive)


@dataclasses.dataclass(frozen=True, eq=False)
class MPCSolverOptions:
    """How an MPC solves its QPs: constraint scheme, tolerances, PIQP knobs.

    The schemes are explained on the theory page (:ref:`mpc-working-set`,
    :ref:`mpc-active-set`); none of these options changes the solution beyond
    the tolerances.

    Parameters
    ----------
    constraints : {'lazy', 'all'}, optional
        Working-set output bounds (default) or every row handed to PIQP.
    tolerance : float, optional
        A row counts as violated when it exceeds its bound (plus slack) by
        more than this (default 1e-9, in output units).
    carry_margin : float, optional
        Rows within this distance of their bound are carried to the next
        step (default 0.01), at most ``2 r`` per stage (the closest).
    kkt_solver : {'multistage', 'ldlt'}, optional
        PIQP KKT backend of the tracking QP (default 'multistage', which
        exploits the stage structure).
    solver_settings : dict, optional
        Extra PIQP settings (attribute names of ``piqp.Settings``); the
        defaults here are ``eps_abs = 1e-9``, ``eps_rel = 1e-10`` and
        ``eps_duality_gap_abs = eps_duality_gap_rel = 1e-10``.
    max_rounds : int, optional
        Working-set rounds before giving up (default 50).
    active_set_prediction : bool, optional
        Try the previous step's active set, certified by the KKT check,
        before calling PIQP (default True).  Its linear algebra is the
        dense condensed Hessian of size ``N q`` below ``N q = 200`` and the
        Riccati recursion from there (linear in the horizon, any ``N``).
    blas_threads : int or None, optional
        BLAS threads inside :meth:`MPC.control` and :meth:`MPC.set_target`
        (default 1; None keeps the caller's setting); products with every
        pixel row run on the caller's threads once ``C`` holds ``2^19``
        entries.  Why: the ``dmdctrl.mpc`` package docstring, "BLAS
        threads".
    method : {'working_set', 'dual_active_set', 'interior_point'}, optional
        How the tracking QP is solved: PIQP on a working set of the pixel
        rows with the certified active-set prediction (default; above 4,096
        pixels the steps the prediction does not certify go to the dual
        active-set method first, where PIQP's working set stalls), or the
        dual active-set (Goldfarb-Idnani) method on the condensed QP, whose
        active set stays linearly independent however many pixels touch
        their bounds (:ref:`mpc-dual-active-set`; for large images and hot
        starts; needs ``horizon * q <= 2000``; PIQP on the working set
        remains its fallback).  ``'interior_point'``: the certified
        prediction first, the steps it cannot certify by a primal-dual
        interior-point method on the multistage QP (Riccati recursion,
        linear in the horizon; every pixel row in every iterate, soft rows
        violated whatever the inputs do priced linearly;
        :ref:`mpc-interior-point`; for the largest images, no PIQP
        fallback).  All give the same optimum.
    hot_start_method : {'piqp', 'dual_active_set'}, optional
        With ``method='working_set'``: how a step whose first stage misses
        an output bound whatever ``u_0`` does (a hot start; only the soft
        QP has a solution) is solved: by the dual active-set method, which
        prices the saturated rows linearly (default; tenths of a second at
        2,500 pixels), or by the soft QP on PIQP's working set ('piqp'; a
        slack per violated working row, seconds per step; also the choice
        above ``horizon * q = 2000``, where the dual method's dense
        condensed Hessian is not formed).  Same optimum; the dual steps
        leave PIQP's working set as it was.

    Examples
    --------
    >>> import control
    >>> import dmdctrl as dc
    >>> sys = control.ss([[0.5]], [[1.0]], [[1.0]], 0, 1.0)
    >>> options = dc.MPCSolverOptions(constraints="all", kkt_solver="ldlt")
    >>> mpc = dc.MPC(sys, horizon=3, solver=options)
    >>> mpc.solver_options.constraints, mpc.constraints
    ('all', 'all')
    """

    constraints: str = "lazy"
    tolerance: float = 1e-9
    carry_margin: float = 1e-2
    kkt_solver: str = "multistage"
    solver_settings: dict = None
    max_rounds: int = 50
    active_set_prediction: bool = True
    blas_threads: int = 1
    method: str = "working_set"
    hot_start_method: str = "dual_active_set"

    def __post_init__(self):
        tolerance = real_scalar(self.tolerance, "tolerance")
        if tolerance <= 0:
            raise ValueError(f"tolerance must be positive, got {tolerance!r}")
        if self.constraints not in ("lazy", "all"):
            raise ValueError("constraints must be 'lazy' or 'all', got "
                             f"{self.constraints!r}")
        if self.method not in ("working_set", "dual_active_set",
                               "interior_point"):
            raise ValueError("method must be 'working_set', "
                             "'dual_active_set' or 'interior_point', got "
                             f"{self.method!r}")
        if self.hot_start_method not in ("piqp", "dual_active_set"):
            raise ValueError("hot_start_method must be 'piqp' or "
                             f"'dual_active_set', got {self.hot_start_method!r}")
        if self.kkt_solver not in KKT_SOLVERS:
            raise ValueError("kkt_solver must be one of "
                             f"{sorted(KKT_SOLVERS)}, got {self.kkt_solver!r}")
        for name, value in (
                ("tolerance", tolerance),
                ("carry_margin", real_scalar(self.carry_margin, "carry_margin")),
                ("max_rounds", integer_argument(self.max_rounds, "max_rounds")),
                ("solver_settings", dict(self.solver_settings or {})),
                ("active_set_prediction", bool(self.active_set_prediction)),
                ("blas_threads", blas_threads_argument(self.blas_threads))):
            object.__setattr__(self, name, value)


def script_target_weight(n_states):
    """The reference script's target-cost weights: the last coordinate left out.

    Defined here, beside :class:`MPCProblem`, so that the MPC's
    ``drop_last_target_coordinate`` shortcut needs no upward import; the
    proxy (:mod:`dmdctrl.proxy`) re-exports it.  The script's steady-state target QP sums ``(x_s - C^+ y_ref)_i^2`` over
    all reduced coordinates but the last; ``MPC(...,
    drop_last_target_coordinate=True)`` replays it with these weights (the
    ``target_weight`` of :class:`~dmdctrl.mpc.MPCProblem`).

    Parameters
    ----------
    n_states : int
        Number of reduced coordinates ``r``.

    Returns
    -------
    numpy.ndarray, shape (r,)
        Ones, with a zero last entry.

    Examples
    --------
    >>> from dmdctrl.proxy import script_target_weight   # also dmdctrl.mpc
    >>> script_target_weight(4).tolist()
    [1.0, 1.0, 1.0, 0.0]
    """
    weight = np.ones(integer_argument(n_states, "n_states"))
    weight[-1] = 0.0
    return weight
