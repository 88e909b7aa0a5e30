"""Constraint tightening from data: output margins from prediction errors.

:func:`constraint_margins` measures how far the model's ``k``-step
predictions (``k = 1..N``, each started from the least-squares state of a
recorded image and driven by the recorded inputs) miss the recorded images,
per stage and per pixel, signed: the upper margin is how much hotter the
plate was than predicted, the lower how much colder.  ``MPC(...,
output_margin=margins)`` then bounds the predictions by ``y_min + lower <=
C x_k <= y_max - upper``: the data-driven counterpart of the paper's error
bound.

Which statistic: the prediction errors of step-excitation data are
dominated by the first steps after an input switch (about 0.09 on the
reference plate against a median of 4e-3), which a closed loop near its
target never sees; their maximum tightens far too much.  The default
``'steady'`` uses only the windows in which the input has been constant for
`settle` steps before and during the prediction: the error the model makes
near a steady state, which is what a tracking loop sits at.  The measured
effect on the reference plate: the documentation of :func:`constraint_margins`.
"""

import dataclasses
import numbers

import numpy as np

from .._validation import integer_argument
from ..systems import dense_model

#: Statistics accepted by :func:`constraint_margins` besides a quantile.
MARGIN_STATISTICS = ("steady", "max")


@dataclasses.dataclass(frozen=True)
class ConstraintMargins:
    """Per-stage, per-pixel output margins (:func:`constraint_margins`).

    Attributes
    ----------
    upper : numpy.ndarray, shape (N, p)
        Margin below ``y_max`` for the prediction of stage ``k = 1..N``
        (row ``k - 1``), non-negative.
    lower : numpy.ndarray, shape (N, p)
        Margin above ``y_min``, non-negative.
    statistic : str or float
        How the errors were summarised.
    samples : numpy.ndarray, shape (N,)
        Prediction windows used per stage.

    Examples
    --------
    >>> import numpy as np
    >>> import dmdctrl as dc
    >>> m = dc.ConstraintMargins(upper=np.array([[0.1, 0.0], [0.2, 0.1]]),
    ...                          lower=np.zeros((2, 2)), statistic="max",
    ...                          samples=np.array([10, 9]))
    >>> m.horizon, m.pixel_upper.tolist()
    (2, [0.2, 0.1])
    """

    upper: np.ndarray
    lower: np.ndarray
    statistic: object
    samples: np.ndarray

    @property
    def horizon(self):
        """Number of stages ``N``."""
        return self.upper.shape[0]

    @property
    def pixel_upper(self):
        """Per-pixel upper margin, the largest over the stages, (p,)."""
        return self.upper.max(axis=0)

    @property
    def pixel_lower(self):
        """Per-pixel lower margin, the largest over the stages, (p,)."""
        return self.lower.max(axis=0)


def _data(images, inputs, p, q):
    Y = np.asarray(images, dtype=float)
    if Y.ndim == 3:
        Y = Y.reshape(Y.shape[0], -1).T
    U = np.asarray(inputs, dtype=float)
    if Y.ndim != 2 or Y.shape[0] != p:
        raise ValueError(f"images must be images of {p} pixels (m + 1, H, W) "
                         f"or columns (p, m + 1), got shape {np.shape(images)}")
    if U.shape != (q, Y.shape[1] - 1):
        raise ValueError(f"inputs must have shape ({q}, {Y.shape[1] - 1}), got "
                         f"{U.shape}")
    if not (np.all(np.isfinite(Y)) and np.all(np.isfinite(U))):
        raise ValueError("images and inputs must be finite")
    return Y, U


def _statistic(statistic):
    if isinstance(statistic, str):
        if statistic not in MARGIN_STATISTICS:
            raise ValueError(f"statistic must be one of {MARGIN_STATISTICS} or a "
                             f"quantile in (0, 1], got {statistic!r}")
        return statistic
    if (isinstance(statistic, bool) or not isinstance(statistic, numbers.Real)
            or not 0 < statistic <= 1):
        raise ValueError(f"statistic must be one of {MARGIN_STATISTICS} or a "
                         f"quantile in (0, 1], got {statistic!r}")
    return float(statistic)


def _steady_windows(U, settle, k, count):
    """Starts ``t`` whose input is constant on ``t - settle .. t + k - 1``."""
    changed = np.concatenate([[True], np.any(U[:, 1:] != U[:, :-1], axis=0)])
    # last_change[t]: the latest index <= t where the input changed.
    last_change = np.maximum.accumulate(np.where(changed, np.arange(changed.size), 0))
    t = np.arange(count)
    return (t - last_change[t + k - 1] >= settle) & (t >= settle)


def constraint_margins(model, images, inputs, horizon=10, statistic="steady",
                       settle=None, adapted=False):
    """Output margins from the model's ``k``-step prediction errors on data.

    Parameters
    ----------
    model : DMDcModel or control.StateSpace
        The model the MPC uses.
    images : array_like, shape (m + 1, H, W) or (p, m + 1)
        Validation (or calibration) images, not the training data.
    inputs : array_like, shape (q, m)
        The inputs between them.
    horizon : int, optional
        Stages ``N`` (default 10, the MPC's).
    statistic : {'steady', 'max'} or float, optional
        ``'steady'`` (default): the largest error over the windows in which
        the input was constant for `settle` steps before and during the
        prediction (the error near a steady state); ``'max'``: the largest
        error over all windows (covers the recorded errors, very
        conservative after input switches); a number ``q`` in (0, 1]: the
        ``q``-quantile over all windows.
    settle : int, optional
        Steps of constant input before a window counts as steady (default
        ``N``).
    adapted : bool, optional
        Margins for an MPC with constraint adaptation (an estimator with
        ``residual_std``, :ref:`constraint-adaptation`): each window's errors
        less the residual of its start image, ``y_t - C C^+ y_t``, which
        such an MPC already adds to its predictions (default False).

    Returns
    -------
    ConstraintMargins
        Per-stage margins ``upper`` (below ``y_max``) and ``lower`` (above
        ``y_min``), non-negative.

    Notes
    -----
    Measured on the reference plate (model r = 40, s = 50 on the first 3000
    steps, margins from the 1000 validation steps, Gaussian reference, 100
    closed-loop steps, error over the steady-state limit; the plain MPC
    ends at 0.9985 and exceeds ``y_max = 1`` by 0.0032 on the heater pixels
    the model misses): ``'steady'`` (the default, ``settle = N``; at most
    0.008, above 1e-3 on about half the pixels) gives zero violation at
    1.0057 (+0.7 %); the 0.99-quantile zero at 1.0148 (+1.6 %); ``'max'``
    (0.07) zero at 1.089 (+9 %).  With the offset-free MPC
    (``disturbance='input'``) the steady margins give zero steady violation
    at 1.0046 under heater gains x0.8, x1 and x1.2 (benchmarks/
    bench_estimation.py).  The data's inputs should span the closed loop's:
    errors grow with the input, and margins from smaller excitation than
    the loop uses are too small.

    Examples
    --------
    A model that is exact up to a constant bias of 0.01 on its second
    output: the steady margin is that bias, on that side only.

    >>> import numpy as np, control
    >>> import dmdctrl as dc
    >>> sys = control.ss([[0.5]], [[1.0]], [[1.0], [0.0]], 0, 1.0)
    >>> u = np.repeat([[1.0, 0.0, 2.0]], 40, axis=1)
    >>> x = np.zeros(121)
    >>> for t in range(120):
    ...     x[t + 1] = 0.5 * x[t] + u[0, t]
    >>> Y = np.vstack([x, np.full(121, 0.01)])
    >>> m = dc.constraint_margins(sys, Y, u, horizon=3, settle=5)
    >>> np.round(m.upper, 6).tolist()
    [[0.0, 0.01], [0.0, 0.01], [0.0, 0.01]]
    >>> float(m.lower.max())
    0.0
    """
    parts = dense_model(model)
    A, B, C = parts.A, parts.B, parts.C
    p, q = C.shape[0], B.shape[1]
    horizon = integer_argument(horizon, "horizon")
    statistic = _statistic(statistic)
    settle = horizon if settle is None else integer_argument(settle, "settle",
                                                                 minimum=0)
    Y, U = _data(images, inputs, p, q)
    m = U.shape[1]
    if m < horizon:
        raise ValueError(f"{m} steps of data are fewer than horizon = {horizon}")
    predicted = np.linalg.pinv(C) @ Y[:, :m]                # starts t = 0..m-1
    if not isinstance(adapted, (bool, np.bool_)):
        raise TypeError(f"adapted must be True or False, got {adapted!r}")
    # The residual of each start image, which an adapted MPC already adds.
    start_residual = Y[:, :m] - C @ predicted if adapted else None
    upper, lower = np.zeros((horizon, p)), np.zeros((horizon, p))
    samples = np.zeros(horizon, dtype=int)
    for k in range(1, horizon + 1):
        count = m - k + 1                                   # starts 0..m-k
        predicted = (A @ predicted[:, :count] + B @ U[:, k - 1:k - 1 + count]
                     + parts.offset[:, None])            # an affine model's c
        error = Y[:, k:k + count] - C @ predicted           # (p, count)
        if adapted:
            error -= start_residual[:, :count]
        if statistic == "steady":
            error = error[:, _steady_windows(U, settle, k, count)]
        samples[k - 1] = error.shape[1]
        if error.shape[1] == 0:
            raise ValueError(f"no prediction window of {k} steps has held its "
                             f"input for settle = {settle} steps; lower settle")
        if statistic in ("steady", "max"):
            high, low = error.max(axis=1), (-error).max(axis=1)
        else:
            high = np.quantile(error, statistic, axis=1)
            low = np.quantile(-error, statistic, axis=1)
        upper[k - 1], lower[k - 1] = np.maximum(high, 0), np.maximum(low, 0)
    return ConstraintMargins(upper=upper, lower=lower, statistic=statistic,
                             samples=samples)


def tightened_bounds(y_min, y_max, margin, n_outputs):
    """``(y_min + lower, y_max - upper)`` for an MPC's `output_margin`.

    `margin`: None, a non-negative scalar or ``(p,)`` array (both sides), or
    a :class:`ConstraintMargins` (its per-pixel margins).
    """
    if margin is None:
        return y_min, y_max
    if isinstance(margin, ConstraintMargins):
        if margin.upper.shape[1] != n_outputs:
            raise ValueError(f"output_margin has {margin.upper.shape[1]} outputs, "
                             f"the model {n_outputs}")
        upper, lower = margin.pixel_upper, margin.pixel_lower
    else:
        value = np.asarray(margin, dtype=float) if not isinstance(margin, bool) else None
        if value is not None and value.size == n_outputs:
            value = value.ravel()
        if (value is None or value.shape not in ((), (n_outputs,))
                or not np.all(np.isfinite(value)) or np.any(value < 0)):
            raise ValueError("output_margin must be None, a ConstraintMargins or a "
                             f"non-negative scalar or ({n_outputs},) array, got "
                             f"{margin!r}")
        upper = lower = np.broadcast_to(value, (n_outputs,))
    low, high = y_min + lower, y_max - upper
    if np.any(low > high):
        raise ValueError("output_margin leaves no room: y_min + margin exceeds "
                         "y_max - margin on "
                         f"{int(np.sum(low > high))} outputs")
    return low, high
