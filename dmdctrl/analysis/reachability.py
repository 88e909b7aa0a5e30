"""Reachability in finite time: the least input energy to a target output."""

from dataclasses import dataclass

import numpy as np

from .._linalg import as_dense
from .._validation import real_array
from ..systems import as_linear_system
from .gramians import _horizon

__all__ = ["MinimumEnergyResult", "minimum_energy"]


@dataclass(eq=False)
class MinimumEnergyResult:
    """Least-energy input reaching a target output in a fixed horizon.

    Attributes
    ----------
    energy : float
        ``sum_k ||u_k||^2`` of the returned input.
    inputs : numpy.ndarray, shape (q, horizon)
        The least-norm input (among the least-squares ones if the target is
        not reachable); column ``k`` acts at step ``k``.
    field : numpy.ndarray
        The output reached at step `horizon` (image-shaped when known).
    residual : float
        ``||y_N - target||_2``.
    relative_residual : float
        ``residual / ||target - free response||``.
    reachable : bool
        ``relative_residual <= tol``.
    rank : int
        Numerical rank of the N-step output reachability matrix.

    Examples
    --------
    For ``x+ = 0.5 x + u`` from rest, ``y_2 = 0.5 u_0 + u_1``; the
    least-norm input reaching ``y_2 = 1`` is ``(0.5, 1) / 1.25``:

    >>> import numpy as np, control
    >>> import dmdctrl as dc
    >>> sys = control.ss([[0.5]], [[1.0]], [[1.0]], 0, 1.0)
    >>> result = dc.minimum_energy(sys, [1.0], horizon=2)
    >>> np.round(result.inputs, 12).tolist(), round(result.energy, 12)
    ([[0.4, 0.8]], 0.8)
    >>> result.reachable, result.rank, bool(result.residual < 1e-12)
    (True, 1, True)
    """

    energy: float
    inputs: np.ndarray
    field: np.ndarray
    residual: float
    relative_residual: float
    reachable: bool
    rank: int


def _output_markov(view, horizon):
    """Blocks ``C A^k B`` for k = 0..N-1, as an array (N, p, q)."""
    modal = view.modal
    if modal is not None:
        powers = modal.eigenvalues[None, :] ** np.arange(horizon)[:, None]
        return np.array([np.asarray(modal.output_matrix @ modal.to_state(
            powers[k][:, None] * modal.input_modal, axis=0)) for k in range(horizon)])
    c, block, blocks = as_dense(view.C), view.B, []
    for _ in range(horizon):
        blocks.append(c @ block)
        block = view.apply_A(block)
    return np.array(blocks)


def _free_response(view, horizon, x0):
    """``C A^N x0``, the output at step N without input."""
    modal = view.modal
    if modal is not None:
        return np.asarray(modal.output_matrix @ modal.to_state(
            modal.eigenvalues ** horizon * modal.to_modal(x0)))
    return as_dense(view.C) @ np.linalg.matrix_power(view.A, horizon) @ x0


def minimum_energy(system, target, horizon, x0=None, output="window", tol=1e-8):
    """The least input energy that brings the output to `target` in `horizon` steps.

    Solves ``min sum_k ||u_k||^2`` subject to ``y_N = C x_N = target`` with
    ``x_{k+1} = A x_k + B u_k`` from `x0`; when the target is not reachable,
    the least-norm minimiser of ``||y_N - target||`` (SVD pseudo-inverse)
    and its residual.

    Parameters
    ----------
    system : control.StateSpace or DMD model or plate or SymmetricModalSystem
        A discrete-time system.  For a DMD model the outputs are the
        reconstructed field ``U_r x~``.
    target : array_like
        Target output (``(p,)`` or an image).
    horizon : int
        Number of steps ``N``.
    x0 : array_like, optional
        Initial state (default 0): the interior state of a plate, the reduced
        state ``x~`` of a DMD model.
    output : {'window', 'full'}, optional
        Output selection of a system offering ``modal_form(output)`` (a plate).
    tol : float, optional
        Relative singular-value cut-off of the pseudo-inverse, and the
        relative residual below which the target counts as reachable.

    Returns
    -------
    MinimumEnergyResult

    Examples
    --------
    >>> import control
    >>> import dmdctrl as dc
    >>> sys = control.ss([[0.5]], [[1.0]], [[1.0]], 0, 1.0)
    >>> result = dc.minimum_energy(sys, [1.0], horizon=2)
    >>> round(result.energy, 6), result.reachable   # 1 / (1 + 0.25)
    (0.8, True)
    """
    horizon = _horizon(horizon)
    if horizon is None:
        raise ValueError("horizon must be a positive integer, got None")
    view = as_linear_system(system, output)
    blocks = _output_markov(view, horizon)
    n_outputs, n_inputs = blocks.shape[1:]
    target = real_array(target, "target", finite=True).ravel()
    if target.size != n_outputs:
        raise ValueError(f"target must have {n_outputs} entries (the outputs),"
                         f" got {target.size}")
    if x0 is None:
        goal = target
    else:
        x0 = real_array(x0, "x0", finite=True).ravel()
        if x0.size != view.n_states:
            raise ValueError(f"x0 must have {view.n_states} entries, got {x0.size}")
        goal = target - _free_response(view, horizon, x0)
    # u_k acts through C A^(N-1-k) B.
    reach = np.concatenate(blocks[::-1], axis=1)
    left, singular, right = np.linalg.svd(reach, full_matrices=False)
    rank = int(np.sum(singular > tol * singular[0])) if singular.size and singular[0] > 0 else 0
    coefficients = (left[:, :rank].T @ goal) / singular[:rank]
    stacked = right[:rank].T @ coefficients
    reached = reach @ stacked + (target - goal)
    residual = float(np.linalg.norm(reached - target))
    scale = np.linalg.norm(goal)
    relative = residual / scale if scale > 0 else 0.0
    shape = view.image_shape
    return MinimumEnergyResult(
        energy=float(stacked @ stacked), inputs=stacked.reshape(horizon, n_inputs).T,
        field=reached.reshape(shape) if shape and int(np.prod(shape)) == n_outputs else reached,
        residual=residual, relative_residual=relative, reachable=bool(relative <= tol),
        rank=rank)
