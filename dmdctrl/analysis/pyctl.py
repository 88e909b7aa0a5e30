"""Drop-in replacements for python-control's ``hsvd``, ``balred`` and ``gram``.

Same names, signatures and return types as ``control.hsvd``,
``control.balred`` and ``control.gram``, but correct for **discrete-time**
systems (python-control's ``hsvd`` raises ``NotImplementedError`` on them and
its ``balred`` reduces them as if continuous, returning a ``dt = 0`` model),
and accepting everything :func:`~dmdctrl.systems.as_linear_system` accepts
(a ``TransferFunction``, a DMD model, a plate).  Continuous-time systems are
handed to python-control unchanged.

They are thin layers over :func:`~dmdctrl.analysis.hankel_singular_values`,
:func:`~dmdctrl.analysis.balanced_truncation` and the Gramians of
:mod:`~dmdctrl.analysis.gramians`; only the discrete residualisation of
``'matchdc'`` and the stable/unstable split of ``balred`` live here.
"""

import numbers

import numpy as np
import scipy.linalg

from .._linalg import psd_factor
from ..systems import as_linear_system, same_signal_names
from .gramians import controllability_gramian, observability_gramian
from .reduction import balanced_truncation, hankel_singular_values, numerical_order

__all__ = ["hsvd", "balred", "gram", "upper_cholesky_factor"]

_GRAM_TYPES = ("c", "o", "cf", "of")
_BALRED_METHODS = ("truncate", "matchdc")


def _continuous_statespace(sys):
    """``control.ss(sys)`` for a continuous-time LTI system, else None."""
    import control

    if isinstance(sys, control.LTI) and sys.isctime(strict=True):
        return control.ss(sys)
    return None


def hsvd(sys):
    """Hankel singular values, as ``control.hsvd``, also in discrete time.

    Parameters
    ----------
    sys : control.StateSpace or control.TransferFunction or DMD model
        A stable system.  Continuous-time systems go to ``control.hsvd``.

    Returns
    -------
    numpy.ndarray, shape (n,)
        Descending, as ``control.hsvd``.

    Raises
    ------
    ValueError
        For an unstable system.

    See Also
    --------
    hankel_singular_values : the discrete-time computation used here.

    Examples
    --------
    ``control.hsvd`` refuses this discrete system; its Hankel singular value
    is ``1 / (1 - 0.5**2)``:

    >>> import control
    >>> import dmdctrl as dc
    >>> sys = control.ss([[0.5]], [[1.0]], [[1.0]], 0, 1.0)
    >>> [round(float(s), 12) for s in dc.hsvd(sys)]
    [1.333333333333]
    """
    continuous = _continuous_statespace(sys)
    if continuous is not None:
        import control

        return control.hsvd(continuous)
    return hankel_singular_values(sys)


def upper_cholesky_factor(gramian=None, factor=None):
    """python-control's Gramian factor: upper-triangular ``R`` with ``W = R' R``.

    This library's low-rank factors are ``Z`` with ``W = Z Z'``
    (:func:`~dmdctrl.controllability_gramian_factor`,
    :func:`~dmdctrl.observability_gramian_factor`); ``R`` is the triangular
    factor of the QR decomposition ``Z' = Q R``, since then ``R' R = Z Q' Q
    Z' = Z Z'``.  The diagonal is made non-negative, so for a positive
    definite ``W`` this is ``cholesky(W).T``, SLICOT's ``SB03OD`` factor
    that ``control.gram(sys, 'cf')`` returns.

    Parameters
    ----------
    gramian : array_like, shape (n, n), optional
        A symmetric positive semidefinite ``W`` (factored PSD-safely first,
        so a singular ``W`` works).
    factor : array_like, shape (n, k), optional
        A factor ``Z`` with ``W = Z Z'`` instead (exactly one of the two).

    Returns
    -------
    numpy.ndarray, shape (n, n)
        Upper triangular (zero rows below the rank of a low-rank ``Z``).

    Examples
    --------
    >>> import numpy as np
    >>> import dmdctrl as dc
    >>> W = np.array([[4.0, 2.0], [2.0, 5.0]])
    >>> R = dc.upper_cholesky_factor(W)
    >>> R.tolist(), bool(np.allclose(R.T @ R, W))
    ([[2.0, 1.0], [0.0, 2.0]], True)
    >>> Z = np.array([[1.0], [2.0], [0.0]])   # W = Z Z', rank one
    >>> R = dc.upper_cholesky_factor(factor=Z)
    >>> R.shape, bool(np.allclose(R.T @ R, Z @ Z.T))
    ((3, 3), True)
    """
    if (gramian is None) == (factor is None):
        raise ValueError("pass exactly one of gramian= and factor=")
    if gramian is not None:
        matrix = np.asarray(gramian, dtype=float)
        if matrix.ndim != 2 or matrix.shape[0] != matrix.shape[1]:
            raise ValueError(f"gramian must be square (n, n), got shape {matrix.shape}")
        factor = psd_factor(0.5 * (matrix + matrix.T))
    factor = np.asarray(factor, dtype=float)
    if factor.ndim != 2:
        raise ValueError(f"factor must be 2-D (n, k), got shape {factor.shape}")
    n = factor.shape[0]
    triangle = scipy.linalg.qr(factor.T, mode="r")[0][:n]
    signs = np.where(np.diag(triangle) < 0, -1.0, 1.0)
    upper = np.zeros((n, n))
    upper[:triangle.shape[0]] = signs[:, None] * triangle
    return upper


def gram(sys, type):  # noqa: A002 - python-control's own argument name
    """Gramians, as ``control.gram``, for any discrete system this library takes.

    Parameters
    ----------
    sys : control.StateSpace or control.TransferFunction or DMD model or plate
        A stable system.  Continuous-time ones go to ``control.gram``.
    type : {'c', 'o', 'cf', 'of'}
        ``'c'``/``'o'``: controllability / observability Gramian ``W``;
        ``'cf'``/``'of'``: its upper-triangular Cholesky factor ``R`` with
        ``W = R' R`` (python-control's and SLICOT's convention; this
        library's factors are ``Z`` with ``W = Z Z'``, converted by
        :func:`upper_cholesky_factor`).

    Returns
    -------
    numpy.ndarray, shape (n, n)

    Raises
    ------
    ValueError
        For an unknown `type` or an unstable system (as ``control.gram``).

    Examples
    --------
    >>> import numpy as np, control
    >>> import dmdctrl as dc
    >>> sys = control.tf([1.0], [1.0, -0.5], 1.0)   # control.gram wants a StateSpace
    >>> float(dc.gram(sys, 'c')[0, 0])               # 1 / (1 - 0.25)
    1.3333333333333333
    >>> R = dc.gram(sys, 'cf')
    >>> bool(np.allclose(R.T @ R, dc.gram(sys, 'c')))
    True
    """
    if not isinstance(type, str) or type not in _GRAM_TYPES:
        raise ValueError(f"type must be one of {_GRAM_TYPES}, got {type!r}")
    continuous = _continuous_statespace(sys)
    if continuous is not None:
        import control

        return control.gram(continuous, type)
    solve = controllability_gramian if type[0] == "c" else observability_gramian
    gramian = solve(sys)
    return gramian if len(type) == 1 else upper_cholesky_factor(gramian)


def balred(sys, orders, method="truncate", alpha=None):
    """Balanced reduced-order models, as ``control.balred``, kept discrete.

    A discrete system is balanced with its discrete Gramians (square-root
    method, :func:`balanced_truncation`) and stays discrete (same ``dt``).
    Modes with ``|z| >= alpha`` are split off first (ordered real Schur form
    and a Sylvester equation, as Hsu and Hou, the reference of
    ``control.balred``) and kept unreduced; the rest is reduced.

    Parameters
    ----------
    sys : control.StateSpace or control.TransferFunction or DMD model
        The system.  Continuous-time ones go to ``control.balred``.
    orders : int or sequence of int
        Order of the reduced model, unstable modes included.  A sequence
        gives a list of models (a one-element sequence gives the model
        itself, as ``control.balred``).
    method : {'truncate', 'matchdc'}, optional
        ``'truncate'``: balanced truncation; ``'matchdc'``: singular
        perturbation of the balanced realisation, which keeps the DC gain:
        in discrete time the discarded states are held at their fixed point
        ``x2 = (I - A22)^-1 (A21 x1 + B2 u)``.
    alpha : float, optional
        Stability boundary ``0 < alpha <= 1`` on ``|z|`` (default 1).

    Returns
    -------
    control.StateSpace or list of control.StateSpace

    Raises
    ------
    ValueError
        For an unknown `method`, an `alpha` outside ``(0, 1]``, an order
        below the number of modes with ``|z| >= alpha`` or above the
        numerical order of the system.

    Examples
    --------
    >>> import numpy as np, control
    >>> import dmdctrl as dc
    >>> sys = control.ss([[0.5, 0.0], [0.0, 0.1]], [[1.0], [0.1]],
    ...                  [[1.0, 1.0]], 0, 1.0)
    >>> reduced = dc.balred(sys, 1, method='matchdc')
    >>> reduced.nstates, reduced.dt
    (1, 1.0)
    >>> bool(np.isclose(control.dcgain(reduced), control.dcgain(sys)))
    True
    >>> [model.nstates for model in dc.balred(sys, [1, 2])]
    [1, 2]
    """
    if method not in _BALRED_METHODS:
        raise ValueError(f"method must be one of {_BALRED_METHODS}, got {method!r}")
    continuous = _continuous_statespace(sys)
    if continuous is not None:
        import control

        return control.balred(continuous, orders, method=method, alpha=alpha)
    if alpha is None:
        alpha = 1.0
    if (isinstance(alpha, bool) or not isinstance(alpha, numbers.Real)
            or not 0.0 < alpha <= 1.0):
        raise ValueError(f"alpha must be a number in (0, 1] for a discrete "
                         f"system, got {alpha!r}")
    state_space = as_linear_system(sys).to_statespace()
    try:
        order_list = list(orders)
    except TypeError:  # a scalar order, as control.balred
        order_list = [orders]
    split = _stable_split(state_space, float(alpha))
    models = [_balred_discrete(state_space, split, order, method)
              for order in order_list]
    return models[0] if len(models) == 1 else models


def _stable_split(state_space, alpha):
    """``(A_s, B_s, C_s)``, ``(A_u, B_u, C_u)``: modes ``|z| < alpha`` and the rest.

    Ordered real Schur form ``A = Q T Q'`` (stable block first), then the
    Sylvester equation ``T11 X - X T22 = -T12`` block-diagonalises ``T``.
    """
    a = np.asarray(state_space.A, dtype=float)
    b, c = np.asarray(state_space.B, dtype=float), np.asarray(state_space.C, dtype=float)
    n = a.shape[0]
    if np.max(np.abs(np.linalg.eigvals(a)), initial=0.0) < alpha:
        return (a, b, c), (np.zeros((0, 0)), np.zeros((0, b.shape[1])),
                           np.zeros((c.shape[0], 0)))
    # real Schur calls the selector with (real, imaginary) parts
    schur, basis, k = scipy.linalg.schur(
        a, output="real", sort=lambda re, im=0.0: abs(complex(re, im)) < alpha)
    coupling = scipy.linalg.solve_sylvester(schur[:k, :k], -schur[k:, k:],
                                            -schur[:k, k:])
    right = basis @ np.block([[np.eye(k), coupling], [np.zeros((n - k, k)),
                                                      np.eye(n - k)]])
    left = np.block([[np.eye(k), -coupling], [np.zeros((n - k, k)),
                                              np.eye(n - k)]]) @ basis.T
    b_modal, c_modal = left @ b, c @ right
    return ((schur[:k, :k], b_modal[:k], c_modal[:, :k]),
            (schur[k:, k:], b_modal[k:], c_modal[:, k:]))


def _balred_discrete(state_space, split, order, method):
    import control

    (a_s, b_s, c_s), (a_u, b_u, c_u) = split
    n_unstable = a_u.shape[0]
    if (isinstance(order, bool) or not isinstance(order, numbers.Integral)
            or order < max(n_unstable, 1)):
        raise ValueError(f"orders must be integers >= {max(n_unstable, 1)} (and "
                         f"at least the {n_unstable} modes with |z| >= alpha), "
                         f"got {order!r}")
    order = int(order)
    d, dt = np.asarray(state_space.D, dtype=float), state_space.dt
    stable = control.StateSpace(a_s, b_s, c_s, d, dt)
    available = numerical_order(hankel_singular_values(stable), a_s.shape[0])
    if order - n_unstable > available:
        raise ValueError(f"order {order} exceeds the numerical order "
                         f"{available + n_unstable} of the system")
    if available == 0:
        a, b, c = (np.zeros((0, 0)), np.zeros((0, d.shape[1])),
                   np.zeros((d.shape[0], 0)))
    else:
        balanced = balanced_truncation(stable, available).system
        a, b, c = (np.asarray(balanced.A), np.asarray(balanced.B),
                   np.asarray(balanced.C))
    a, b, c, d = (_residualise(a, b, c, d, order - n_unstable) if method == "matchdc"
                  else _truncate(a, b, c, d, order - n_unstable))
    return control.StateSpace(scipy.linalg.block_diag(a, a_u), np.vstack([b, b_u]),
                              np.hstack([c, c_u]), d, dt, **same_signal_names(state_space))


def _truncate(a, b, c, d, r):
    # The leading r states of a balanced realisation are its balanced truncation.
    return a[:r, :r], b[:r], c[:, :r], d


def _residualise(a, b, c, d, r):
    """Discrete singular perturbation: ``x2 = (I - A22)^-1 (A21 x1 + B2 u)``."""
    a22 = a[r:, r:]
    held = np.linalg.solve(np.eye(a22.shape[0]) - a22, np.hstack([a[r:, :r], b[r:]]))
    return (a[:r, :r] + a[:r, r:] @ held[:, :r], b[:r] + a[:r, r:] @ held[:, r:],
            c[:, :r] + c[:, r:] @ held[:, :r], d + c[:, r:] @ held[:, r:])
