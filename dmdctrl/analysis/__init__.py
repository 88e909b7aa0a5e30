"""Controllability, Gramians and reachability of full and reduced models.

Discrete time throughout.  Every function accepts what
:func:`~dmdctrl.systems.as_linear_system` accepts: a discrete-time
``control.StateSpace`` or ``TransferFunction``, a DMD model (its state space
``(A~, B~, U_r)``, whose outputs are the full field reconstructed through the
DMD basis), a plate (anything offering ``modal_form(output)``, outputs chosen by
``output``) or a :class:`~dmdctrl.modal.SymmetricModalSystem`.

A system offering a modal form ``A = V diag(l) V'`` (the plate: ``V`` is the
2D type-I discrete sine transform ``S``) has its discrete Lyapunov equation
``W = A W A' + B B'`` solved entry by entry, exactly::

    W = V K V',   K_ij = (V' B B' V)_ij / (1 - l_i l_j)

so the 4761-state Gramian costs one outer product and two batched fast
transforms instead of a dense O(n^3) Schur solve.

- :mod:`~dmdctrl.analysis.gramians`: controllability, observability and
  output Gramians, low-rank factors;
- :mod:`~dmdctrl.analysis.reports`: controllability reports and comparisons;
- :mod:`~dmdctrl.analysis.reachability`: minimum-energy inputs;
- :mod:`~dmdctrl.analysis.steady_state`: steady-state gain and limit;
- :mod:`~dmdctrl.analysis.reduction`: Hankel singular values, balanced truncation;
- :mod:`~dmdctrl.analysis.pyctl`: drop-in discrete ``hsvd``, ``balred``, ``gram``.
"""

from ..modal import SymmetricModalSystem
from ..systems import symmetric_modal_form
from .gramians import (DENSE_LYAPUNOV_LIMIT, controllability_gramian,
                       controllability_gramian_factor, observability_gramian,
                       observability_gramian_factor,
                       output_controllability_gramian)
from .pyctl import balred, gram, hsvd, upper_cholesky_factor
from .reachability import MinimumEnergyResult, minimum_energy
from .reduction import BalancedTruncation, balanced_truncation, hankel_singular_values
from .reports import (ControllabilityComparison, ControllabilityReport,
                      compare_controllability, controllability_report)
from .steady_state import SteadyStateLimit, steady_state_gain, steady_state_limit

__all__ = [
    "SymmetricModalSystem", "symmetric_modal_form",
    "controllability_gramian", "observability_gramian",
    "controllability_gramian_factor", "observability_gramian_factor",
    "output_controllability_gramian",
    "ControllabilityReport", "controllability_report",
    "ControllabilityComparison", "compare_controllability",
    "MinimumEnergyResult", "minimum_energy",
    "SteadyStateLimit", "steady_state_limit", "steady_state_gain",
    "hankel_singular_values", "BalancedTruncation", "balanced_truncation",
    "hsvd", "balred", "gram", "upper_cholesky_factor",
]
