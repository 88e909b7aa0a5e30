"""The plant and a controller in the loop, with the camera as the sensor.

:func:`closed_loop` steps a :class:`~dmdctrl.plant.HeatPlant2D` under any
controller that maps a measurement to an input (``controller.control(y)``,
e.g. :class:`~dmdctrl.mpc.MPC`) and returns a :class:`ClosedLoopResult`
with the trajectory and per-step metrics.  The error is always measured on
the full camera window, whatever the controller itself observes.
"""

import dataclasses
import time

import numpy as np

from ._threads import blas_threads_argument, limited_blas
from ._validation import integer_argument, real_array

__all__ = ["closed_loop", "ClosedLoopResult"]


@dataclasses.dataclass
class ClosedLoopResult:
    """Trajectory and metrics of a closed-loop run.

    Attributes
    ----------
    fields : numpy.ndarray, shape (steps + 1, rows, cols)
        Full-grid fields, ``fields[0]`` the initial one.
    images : numpy.ndarray, shape (steps + 1, H, W)
        Camera images of the fields.
    inputs : numpy.ndarray, shape (q, steps)
        Applied inputs; column ``k`` acts between fields ``k`` and ``k + 1``.
    reference : numpy.ndarray, shape (H, W)
        Reference image the error is measured against.
    error : numpy.ndarray, shape (steps + 1,)
        ``||y_k - y_ref||_2`` over the window pixels, ``k = 0..steps``.
    solve_times : numpy.ndarray, shape (steps,)
        Wall-clock seconds of each ``controller.control`` call.
    max_violation : numpy.ndarray, shape (steps + 1,)
        Largest excess of the image over ``[y_min, y_max]`` per step (0 when
        inside; NaN when no bounds were given).
    statuses : list of str
        Solver status per step (``controller.last.status`` when available).
    infos : list
        ``controller.last`` after each step (None if the controller has none).

    Examples
    --------
    With the heater off the field stays at zero, so against a reference of
    ones on the 5 x 5 window the error is ``sqrt(25) = 5`` at every step:

    >>> import numpy as np
    >>> import dmdctrl as dc
    >>> plant = dc.HeatPlant2D(grid_shape=9, length=4.0, alpha=0.5,
    ...                        heater_positions=[[4, 4]], window=((2, 7), (2, 7)))
    >>> class Off:
    ...     def control(self, image):
    ...         return np.zeros(1)
    >>> result = dc.closed_loop(plant, Off(), steps=2,
    ...                         reference=np.ones((5, 5)), y_max=1.0)
    >>> result.fields.shape, result.inputs.shape
    ((3, 9, 9), (1, 2))
    >>> result.error.tolist(), result.final_error
    ([5.0, 5.0, 5.0], 5.0)
    >>> result.max_violation.tolist(), result.statuses
    ([0.0, 0.0, 0.0], ['n/a', 'n/a'])
    """

    fields: np.ndarray
    images: np.ndarray
    inputs: np.ndarray
    reference: np.ndarray
    error: np.ndarray
    solve_times: np.ndarray
    max_violation: np.ndarray
    statuses: list
    infos: list

    @property
    def final_error(self):
        """``error[-1]``, the window error after the last step."""
        return float(self.error[-1])


def _reference_image(plant, controller, reference):
    if reference is None:
        reference = getattr(controller, "y_ref", None)
        if reference is None or np.size(reference) != np.prod(plant.image_shape):
            raise ValueError("reference is required: the controller has no "
                             "window-sized y_ref (e.g. a proxy MPC that tracks "
                             "sensor values)")
    reference = real_array(reference, "reference", finite=True)
    # Only the image itself or its flattened pixels: a (4, 25) array must
    # not be silently read as a (10, 10) image.
    if reference.shape not in (tuple(plant.image_shape),
                               (int(np.prod(plant.image_shape)),)):
        raise ValueError(f"reference must be an image {plant.image_shape} (or "
                         f"its {int(np.prod(plant.image_shape))} pixels), got "
                         f"shape {reference.shape}")
    return reference.reshape(plant.image_shape)


def _bounds(controller, y_min, y_max, size):
    """Window bounds for the violation metric: arguments, else the MPC's."""
    bounds = []
    for value, name in ((y_min, "y_min"), (y_max, "y_max")):
        if value is None:
            value = getattr(controller, name, None)
            if value is not None and np.size(value) != size:
                # The controller bounds other outputs (e.g. sensors): a
                # uniform bound still applies to every pixel, others do not.
                value = np.asarray(value, dtype=float).ravel()
                value = value[0] if value.size and np.all(value == value[0]) else None
        if value is not None and np.all(np.isinf(value)):
            value = None
        bounds.append(None if value is None else
                      np.broadcast_to(np.asarray(value, dtype=float), (size,)))
    return bounds


def closed_loop(plant, controller, steps=30, x0=None, *, reference=None,
                measure=None, y_min=None, y_max=None, progress=False,
                blas_threads=1):
    """Run `plant` under `controller` for `steps` steps.

    Each step: measure the current field (camera image by default), ask the
    controller for ``u = controller.control(measurement)``, advance the plant
    one step with ``u``.

    Parameters
    ----------
    plant : HeatPlant2D
        The plant.
    controller : object
        Anything with ``control(measurement) -> u`` of shape ``(q,)``;
        ``controller.last`` (with ``status``), ``controller.y_ref``,
        ``y_min``/``y_max`` and ``measure`` are used when present.
    steps : int, optional
        Number of control steps (default 30).
    x0 : array_like, optional
        Initial full-grid field or interior state (default zeros).
    reference : array_like, optional
        Reference image for the error (default ``controller.y_ref`` when it
        is window-sized).
    measure : callable, optional
        Field ``(rows, cols)`` -> measurement passed to the controller;
        default ``controller.measure`` if set, else ``plant.observe``.
    y_min, y_max : float or array_like, optional
        Window bounds for the violation metric (default the controller's
        when they are window-sized or uniform, as for a sensor-based MPC).
    progress : bool, optional
        Show a tqdm progress bar (default False).
    blas_threads : int or None, optional
        BLAS threads of the plant step (default 1; None keeps the caller's
        setting).  The controller chooses its own (an :class:`~dmdctrl.MPC`
        by its ``blas_threads``; why one thread: the ``dmdctrl.mpc`` package
        docstring).

    Returns
    -------
    ClosedLoopResult

    Examples
    --------
    >>> import numpy as np
    >>> import dmdctrl as dc
    >>> plant = dc.HeatPlant2D(grid_shape=9, length=4.0, alpha=0.5,
    ...                        heater_positions=[[4, 4]], window=((2, 7), (2, 7)))
    >>> class Constant:
    ...     def control(self, image):
    ...         return np.array([1.0])
    >>> result = dc.closed_loop(plant, Constant(), steps=3,
    ...                         reference=np.zeros((5, 5)))
    >>> result.images.shape, result.inputs.shape, result.error.shape
    ((4, 5, 5), (1, 3), (4,))
    """
    steps = integer_argument(steps, "steps")
    blas_threads = blas_threads_argument(blas_threads)
    if not callable(getattr(controller, "control", None)):
        raise TypeError("controller must have a control(measurement) method, "
                        f"got {type(controller).__name__}")
    reference = _reference_image(plant, controller, reference)
    if measure is None:
        measure = getattr(controller, "measure", None) or plant.observe
    if not callable(measure):
        raise TypeError(f"measure must be callable, got {measure!r}")
    low, high = _bounds(controller, y_min, y_max, reference.size)

    fields = np.empty((steps + 1,) + plant.grid_shape)
    fields[0] = plant.simulate(np.zeros((plant.n_inputs, 0)), x0=x0)[0]
    inputs = np.empty((plant.n_inputs, steps))
    solve_times = np.empty(steps)
    statuses, infos = [], []
    iterator = range(steps)
    if progress:
        from tqdm.auto import tqdm
        iterator = tqdm(iterator, desc="closed loop", leave=False)
    for k in iterator:
        start = time.perf_counter()
        u = np.asarray(controller.control(measure(fields[k])), dtype=float)
        solve_times[k] = time.perf_counter() - start
        if u.shape != (plant.n_inputs,):
            raise ValueError(f"controller returned an input of shape {u.shape},"
                             f" expected ({plant.n_inputs},)")
        inputs[:, k] = u
        info = getattr(controller, "last", None)
        infos.append(info)
        statuses.append(getattr(info, "status", "n/a"))
        with limited_blas(blas_threads):
            fields[k + 1] = plant.step(fields[k], u)

    images = plant.observe(fields)
    flat = images.reshape(steps + 1, -1)
    error = np.linalg.norm(flat - reference.ravel(), axis=1)
    if low is None and high is None:
        violation = np.full(steps + 1, np.nan)
    else:
        excess = np.zeros_like(flat)
        if high is not None:
            excess = np.maximum(excess, flat - high)
        if low is not None:
            excess = np.maximum(excess, low - flat)
        violation = excess.max(axis=1)
    return ClosedLoopResult(fields=fields, images=images, inputs=inputs,
                            reference=reference, error=error,
                            solve_times=solve_times, max_violation=violation,
                            statuses=statuses, infos=infos)
