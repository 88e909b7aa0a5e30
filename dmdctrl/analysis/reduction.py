"""Model reduction of discrete systems: Hankel singular values, balanced truncation."""

from dataclasses import dataclass

import numpy as np

from .._linalg import psd_factor
from .._validation import integer_argument
from ..systems import as_linear_system, same_signal_names
from .gramians import (_require_stable, controllability_gramian,
                       observability_gramian)

__all__ = ["hankel_singular_values", "BalancedTruncation", "balanced_truncation"]


def _square_root_balancing(state_space, method):
    wc = controllability_gramian(state_space, method=method)
    wo = observability_gramian(state_space, method=method)
    lc, lo = psd_factor(wc), psd_factor(wo)
    left, singular, right_t = np.linalg.svd(lo.T @ lc)
    return lc, lo, left, singular, right_t.T


def hankel_singular_values(system, method="auto"):
    """Hankel singular values of a stable discrete-time system.

    ``sigma_i = sqrt(lambda_i(W_c W_o))`` from the discrete Gramians,
    computed as the singular values of ``L_o' L_c`` (square-root method).
    python-control's ``hankel_singular_values`` refuses discrete systems.

    Parameters
    ----------
    system : control.StateSpace or DMD model
        A stable discrete-time system.
    method : {'auto', 'slycot', 'scipy', 'modal'}, optional
        How the Gramians are computed (see :func:`controllability_gramian`).

    Returns
    -------
    numpy.ndarray, shape (n,)
        Descending.

    Examples
    --------
    >>> import control
    >>> import dmdctrl as dc
    >>> sys = control.ss([[0.5]], [[1.0]], [[1.0]], 0, 1.0)
    >>> float(dc.hankel_singular_values(sys)[0])  # 1 / (1 - 0.25)
    1.333333333333...
    """
    state_space = as_linear_system(system).to_statespace()
    return _square_root_balancing(state_space, method)[3]


@dataclass(eq=False)
class BalancedTruncation:
    """A balanced-truncation reduced model of a discrete system.

    Attributes
    ----------
    system : control.StateSpace
        Reduced discrete-time system (same ``dt``).
    hankel_singular_values : numpy.ndarray
        All Hankel singular values of the original system (descending).
    error_bound : float
        ``2 * sum`` of the discarded Hankel singular values, an upper bound
        on ``||G - G_r||_inf`` (on the unit circle).
    right_projection, left_projection : numpy.ndarray
        ``T_r`` (n, r) and ``T_l`` (r, n) with ``A_r = T_l A T_r``,
        ``T_l T_r = I`` (square-root method; None with slycot).

    Examples
    --------
    Keep the dominant mode of a 2-state system; the bound is twice the
    discarded Hankel singular value:

    >>> import numpy as np, control
    >>> import dmdctrl as dc
    >>> sys = control.ss([[0.5, 0.0], [0.0, 0.1]], [[1.0], [0.1]],
    ...                  [[1.0, 1.0]], 0, 1.0)
    >>> reduced = dc.balanced_truncation(sys, 1)
    >>> sigma = reduced.hankel_singular_values
    >>> sigma.shape, bool(np.isclose(reduced.error_bound, 2 * sigma[1]))
    ((2,), True)
    >>> T_l, T_r = reduced.left_projection, reduced.right_projection
    >>> bool(np.allclose(T_l @ T_r, np.eye(1)))
    True

    The H-infinity error (here at DC, ``z = 1``) is within the bound:

    >>> dc_error = abs(control.dcgain(sys) - control.dcgain(reduced.system))
    >>> bool(dc_error <= reduced.error_bound)
    True
    """

    system: object
    hankel_singular_values: np.ndarray
    error_bound: float
    right_projection: np.ndarray = None
    left_projection: np.ndarray = None


def balanced_truncation(system, r, method="sqrt"):
    """Balanced truncation of a stable **discrete-time** system to order `r`.

    python-control's ``balred`` calls SLICOT with ``DICO='C'`` and returns a
    continuous-time model; this keeps the system discrete.

    Parameters
    ----------
    system : control.StateSpace or DMD model
        A stable discrete-time system.
    r : int
        Reduced order, ``1 <= r <= n``.
    method : {'sqrt', 'slycot'}, optional
        ``'sqrt'``: square-root balancing from the discrete Gramians;
        ``'slycot'``: SLICOT ``AB09AD`` with ``DICO='D'``.

    Returns
    -------
    BalancedTruncation

    Examples
    --------
    >>> import control
    >>> import dmdctrl as dc
    >>> sys = control.ss([[0.5, 0.0], [0.0, 0.1]], [[1.0], [0.1]],
    ...                  [[1.0, 1.0]], 0, 1.0)
    >>> reduced = dc.balanced_truncation(sys, 1)
    >>> reduced.system.nstates, reduced.system.dt
    (1, 1.0)
    """
    view = as_linear_system(system)
    n = view.n_states
    if integer_argument(r, "r") > n:
        raise ValueError(f"r must be an integer in 1..{n}, got {r!r}")
    _require_stable(view.spectral_radius, "system", None)
    if method == "slycot":
        return _slycot_truncation(view, int(r))
    if method != "sqrt":
        raise ValueError(f"method must be 'sqrt' or 'slycot', got {method!r}")
    return _square_root_truncation(view, int(r))


def _slycot_truncation(view, r):
    """SLICOT ``AB09AD`` with ``DICO='D'`` (balance & truncate, discrete)."""
    import control
    from slycot import ab09ad

    state_space = view.to_statespace()
    a, b = np.asarray(state_space.A, dtype=float), np.asarray(state_space.B, dtype=float)
    c = np.asarray(state_space.C, dtype=float)
    nr, ar, br, cr, hsv = ab09ad("D", "B", "N", view.n_states, b.shape[1], c.shape[0],
                                 a, b, c, nr=r, tol=0.0)
    if nr != r:
        raise ValueError(f"r = {r} exceeds the order {nr} of a minimal "
                         "realisation (slycot AB09AD)")
    reduced = control.StateSpace(ar, br, cr, np.asarray(state_space.D, dtype=float),
                                 state_space.dt, **same_signal_names(state_space))
    return BalancedTruncation(reduced, np.asarray(hsv), float(2 * np.sum(hsv[r:])))


def numerical_order(singular, n):
    """How many Hankel singular values lie above ``n * eps * sigma_1``."""
    if singular.size == 0 or singular[0] <= 0:
        return 0
    return int(np.count_nonzero(singular > singular[0] * n * np.finfo(float).eps))


def _square_root_truncation(view, r):
    """Square-root balancing from the discrete Gramians, truncated to `r`."""
    import control

    state_space = view.to_statespace()
    n = view.n_states
    lc, lo, left, singular, right = _square_root_balancing(state_space, "auto")
    if r > numerical_order(singular, n):
        raise ValueError(f"r = {r} exceeds the numerical order of the system "
                         f"(Hankel singular value {r} is {singular[r - 1]:.3e})")
    scale = 1.0 / np.sqrt(singular[:r])
    right_projection = lc @ right[:, :r] * scale
    left_projection = (scale[:, None] * left[:, :r].T) @ lo.T
    a, b = np.asarray(state_space.A, dtype=float), np.asarray(state_space.B, dtype=float)
    c, d = np.asarray(state_space.C, dtype=float), np.asarray(state_space.D, dtype=float)
    reduced = control.StateSpace(left_projection @ a @ right_projection,
                                 left_projection @ b, c @ right_projection, d,
                                 state_space.dt, **same_signal_names(state_space))
    return BalancedTruncation(reduced, singular, float(2 * np.sum(singular[r:])),
                              right_projection, left_projection)
