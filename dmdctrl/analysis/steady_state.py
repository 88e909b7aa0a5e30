"""The steady-state limit: the best steady state any controller can hold."""

import warnings
from dataclasses import dataclass

import numpy as np

from .._validation import bound_vector, real_array
from ..dmd import UnstableModelWarning
from ..systems import as_linear_system

__all__ = ["SteadyStateLimit", "steady_state_limit", "steady_state_gain"]


def steady_state_gain(system, output="window"):
    """The DC gain ``C (I - A)^-1 B + D`` of a discrete system.

    Parameters
    ----------
    system : control.StateSpace or DMD model or plate
        A discrete-time system (a system with a modal form, such as a plate,
        gets the gain entry by entry in its eigenbasis).
    output : {'window', 'full'}, optional
        Output selection of a system offering ``modal_form(output)`` (a plate).

    Returns
    -------
    numpy.ndarray, shape (p, q)
        Always 2-D (``control.dcgain`` squeezes a SISO gain to a scalar).  A
        pole at ``z = 1`` gives what ``control.dcgain`` gives: ``inf``
        entries (``nan`` if ``z = 1`` is also a zero of the system), never
        a ``LinAlgError``.

    Warns
    -----
    UnstableModelWarning
        The spectral radius is at least one: no steady state is approached,
        so the gain describes an equilibrium the system never reaches; or
        ``I - A`` is singular (a pole at ``z = 1``) and the gain is infinite.

    Examples
    --------
    >>> import control
    >>> import dmdctrl as dc
    >>> sys = control.ss([[0.5]], [[1.0]], [[1.0]], 0, 1.0)
    >>> float(dc.steady_state_gain(sys)[0, 0])
    2.0

    A discrete integrator has an infinite DC gain, as ``control.dcgain`` says:

    >>> import warnings
    >>> integrator = control.ss([[1.0]], [[1.0]], [[1.0]], 0, 1.0)
    >>> with warnings.catch_warnings():
    ...     warnings.simplefilter("ignore", dc.UnstableModelWarning)
    ...     gain = dc.steady_state_gain(integrator)
    >>> gain.tolist(), float(control.dcgain(integrator))
    ([[inf]], inf)
    """
    view = as_linear_system(system, output)
    radius = view.spectral_radius
    gain = view.steady_state_gain()
    if not np.all(np.isfinite(gain)):
        warnings.warn("steady_state_gain: pole at z = 1 (I - A is singular): "
                      "the DC gain is infinite (inf entries, nan where z = 1 "
                      "is also a zero, as control.dcgain)", UnstableModelWarning,
                      stacklevel=2)
    elif not radius < 1.0:
        warnings.warn(f"steady_state_gain: the system is not stable (spectral "
                      f"radius {radius:.6g} >= 1); its steady states are never "
                      "reached", UnstableModelWarning, stacklevel=2)
    return gain


@dataclass(eq=False)
class SteadyStateLimit:
    """The best steady state any controller can hold under the bounds.

    Attributes
    ----------
    error : float
        ``||G u - y_ref||_2``, the least achievable steady-state error.
    input : numpy.ndarray, shape (q,)
        The optimal constant input.
    field : numpy.ndarray
        The steady output ``G u`` (image-shaped when `y_ref` was an image).
    relative_error : float
        ``error / ||y_ref||``.
    status : str
        PIQP status of the solve (``'PIQP_SOLVED'``).
    iterations : int
        Solver iterations.
    active_input_bounds : int
        Inputs at a bound (within 1e-6).
    active_output_bounds : int
        Outputs at a bound (within 1e-6).

    Examples
    --------
    ``x+ = 0.5 x + u``, ``y = x`` has steady-state gain ``G = 1 / (1 - 0.5)
    = 2``.  With ``u <= 1`` the steady output is at most 2, so a reference
    of 3 is missed by 1, with the input at its bound:

    >>> import control
    >>> import dmdctrl as dc
    >>> sys = control.ss([[0.5]], [[1.0]], [[1.0]], 0, 1.0)
    >>> limit = dc.steady_state_limit(sys, [3.0], u_min=0.0, u_max=1.0)
    >>> round(limit.error, 6), round(float(limit.input[0]), 6)
    (1.0, 1.0)
    >>> round(float(limit.relative_error), 6), limit.active_input_bounds
    (0.333333, 1)

    An output bound ``y <= 2.5`` binds instead when ``u <= 2``:

    >>> limit = dc.steady_state_limit(sys, [3.0], u_min=0.0, u_max=2.0, y_max=2.5)
    >>> round(float(limit.field[0]), 6), round(float(limit.input[0]), 6)
    (2.5, 1.25)
    >>> limit.active_input_bounds, limit.active_output_bounds
    (0, 1)
    """

    error: float
    input: np.ndarray
    field: np.ndarray
    relative_error: float
    status: str
    iterations: int
    active_input_bounds: int
    active_output_bounds: int


def steady_state_limit(sys_or_gain, y_ref, u_min, u_max, y_min=None, y_max=None,
                       output="window", eps=1e-10, max_iter=500):
    """The controllability limit: the best steady-state tracking error.

    With ``G`` the steady-state gain, solves the convex QP::

        min_u ||G u - y_ref||^2  s.t.  u_min <= u <= u_max,
                                       y_min <= G u <= y_max

    with PIQP.  No controller can hold a steady state closer to `y_ref`
    than this (a steady state of a stable plant under constant input ``u`` is
    ``G u``).

    Parameters
    ----------
    sys_or_gain : array_like or control.StateSpace or DMD model or plate
        The gain ``G`` (p, q) itself, or a system to take it from.
    y_ref : array_like
        Target output, ``(p,)`` or an image.
    u_min, u_max : float or array_like
        Input bounds (scalars broadcast to all inputs).
    y_min, y_max : float or array_like, optional
        Output bounds (None = unbounded).
    output : {'window', 'full'}, optional
        Output selection of a system offering ``modal_form(output)``.
    eps : float, optional
        PIQP absolute and relative tolerances.
    max_iter : int, optional
        PIQP iteration limit.

    Returns
    -------
    SteadyStateLimit

    Raises
    ------
    ValueError
        If the system has a pole at ``z = 1`` (infinite gain).
    RuntimeError
        If PIQP does not report ``PIQP_SOLVED`` (e.g. infeasible bounds).

    Examples
    --------
    >>> import numpy as np
    >>> import dmdctrl as dc
    >>> gain = np.array([[1.0, 0.0], [1.0, 1.0]])
    >>> limit = dc.steady_state_limit(gain, [2.0, 1.0], u_min=0, u_max=10)
    >>> round(limit.error, 6), np.round(limit.input, 6).tolist()
    (0.707107, [1.5, 0.0])
    """
    if isinstance(sys_or_gain, (np.ndarray, list, tuple)):
        gain = real_array(sys_or_gain, "sys_or_gain", finite=True)
        if gain.ndim != 2:
            raise ValueError(f"sys_or_gain as an array must be 2-D (p, q), got "
                             f"shape {gain.shape}")
    else:
        gain = steady_state_gain(sys_or_gain, output=output)
        if not np.all(np.isfinite(gain)):
            raise ValueError("sys_or_gain has a pole at z = 1: its steady-state "
                             "gain is infinite, there is no steady-state limit")
    n_outputs, n_inputs = gain.shape
    # Checked here, or a NaN reference surfaces as PIQP blaming the bounds.
    reference = real_array(y_ref, "y_ref", finite=True)
    shape = reference.shape
    reference = reference.ravel()
    if reference.size != n_outputs:
        raise ValueError(f"y_ref must have {n_outputs} entries (the outputs of "
                         f"the gain), got shape {shape}")
    bounds = (_bound_pair(u_min, u_max, n_inputs, "u")
              + _bound_pair(y_min, y_max, n_outputs, "y"))
    offset = (None if isinstance(sys_or_gain, (np.ndarray, list, tuple))
              else _steady_output_offset(sys_or_gain, output))
    return _solve_limit(gain, reference, shape, bounds, eps, max_iter, offset)


def _steady_output_offset(system, output):
    """Steady outputs at zero input of an affine system, or None if zero.

    A plate with a warm boundary or a heat load offers its zero-input steady
    field (``steady_state_offset``); an affine model (``x+ = A x + B u + c``)
    has ``C (I - A)^-1 c``.  The steady outputs are then ``G u + offset``.
    """
    field = getattr(system, "steady_state_offset", None)
    if field is not None:
        offset = system.output_matrix(output) @ system.grid_to_state(field)
    else:
        view = as_linear_system(system, output)
        if view.offset is None:
            return None
        offset = view.C @ np.linalg.solve(np.eye(view.n_states) - view.A, view.offset)
    offset = np.asarray(offset, dtype=float).ravel()
    return offset if np.any(offset != 0) else None


def _bound_pair(low, high, size, name):
    lower = bound_vector(low, size, f"{name}_min", -np.inf, flatten=True)
    upper = bound_vector(high, size, f"{name}_max", np.inf, flatten=True)
    if np.any(lower > upper):
        raise ValueError(f"{name}_min must not exceed {name}_max")
    return lower, upper


def _solve_limit(gain, reference, shape, bounds, eps, max_iter, offset=None):
    """PIQP on ``min ||G u + offset - y_ref||^2`` under input and output bounds."""
    import piqp

    lower, upper, out_lower, out_upper = bounds
    offset = np.zeros(gain.shape[0]) if offset is None else offset
    solver = piqp.DenseSolver()
    solver.settings.eps_abs = eps
    solver.settings.eps_rel = eps
    solver.settings.max_iter = int(max_iter)
    hessian = np.asfortranarray(gain.T @ gain)
    linear = -(gain.T @ (reference - offset))
    bounded = np.isfinite(out_lower) | np.isfinite(out_upper)
    if bounded.any():
        rows = np.asfortranarray(gain[bounded])
        solver.setup(hessian, linear, None, None, rows,
                     (out_lower - offset)[bounded], (out_upper - offset)[bounded],
                     lower, upper)
    else:
        solver.setup(hessian, linear, None, None, None, None, None, lower, upper)
    status = solver.solve()
    if status != piqp.PIQP_SOLVED:
        raise RuntimeError(f"steady_state_limit: PIQP returned {status.name} "
                           "(check that the input and output bounds are "
                           "compatible)")
    u = np.array(solver.result.x)
    steady = gain @ u + offset
    error = float(np.linalg.norm(steady - reference))
    norm = np.linalg.norm(reference)
    active_out = (np.abs(steady - out_lower) <= 1e-6) | (np.abs(steady - out_upper) <= 1e-6)
    active_in = (np.abs(u - lower) <= 1e-6) | (np.abs(u - upper) <= 1e-6)
    return SteadyStateLimit(
        error=error, input=u, field=steady.reshape(shape),
        relative_error=error / norm if norm > 0 else np.inf,
        status=status.name, iterations=int(solver.result.info.iter),
        active_input_bounds=int(active_in.sum()),
        active_output_bounds=int(active_out.sum()))
