"""DMD with control: identify a reduced ``control.StateSpace`` from snapshots.

Projected DMDc (Proctor, Brunton and Kutz 2016; the paper's Section 2): the
reduced model ``z+ = A~ z + B~ u``, ``x ~ U_r z``, from the truncated SVDs
of ``Omega = [X; U]`` and ``Y``, as products of thin factors (no ``n x n``
matrix is formed).  The equations, and how the SVDs are found, are on the
theory page of the documentation ("DMD with control").

Modules: ``_snapshots`` (every accepted data layout), ``_svd`` (exact and
randomized SVDs, their acceptance test and the rank selection), ``_model``
(:class:`DMDcModel`, save/load), ``_fit`` (:func:`fit_dmdc`,
:func:`dmdc_factors`), ``_streaming`` (:class:`StreamingDMDc`,
:meth:`DMDcModel.update`: incremental updates).
"""

from ._fit import DMDcFactors, _projected_operators, dmdc_factors, fit_dmdc
from ._model import DMDcModel, UnstableModelWarning
from ._snapshots import _trajectory_data
from ._svd import DEFAULT_ENERGY
from ._streaming import StreamingDMDc, StreamingState

__all__ = ["fit_dmdc", "DMDcModel", "UnstableModelWarning", "DEFAULT_ENERGY",
           "dmdc_factors", "DMDcFactors", "StreamingDMDc", "StreamingState"]
