"""The plant and a controller in the loop, with the camera as the sensor.

:func:`closed_loop` steps a :class:`~dmdctrl.plant.HeatPlant2D` under any
controller that maps a measurement to an input (``controller.control(y)``,
e.g. :class:`~dmdctrl.mpc.MPC`) and returns a :class:`ClosedLoopResult`
with the trajectory and per-step metrics.  The error is always measured on
the full camera window, whatever the controller itself observes.

Scenarios of a real set-up are arguments of :func:`closed_loop`, not
wrappers: a disturbance added to the plant, a heater gain error, camera
noise and dead pixels; and a declared fallback (``on_failure``) when the
controller fails, so that a run is never lost.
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
    applied_inputs : numpy.ndarray, shape (q, steps)
        The inputs that reached the plate: `inputs` times the `input_gain`
        of :func:`closed_loop` (equal to `inputs` without one).
    failures : list of (int, Exception)
        The steps at which the controller failed and its exception; the
        status of such a step is ``'failed'``.
    completed : bool
        False when ``on_failure='raise'`` stopped the run early (then the
        arrays hold the steps before the failure).
    input_disturbance : numpy.ndarray, shape (q, steps), or None
        The controller's estimated input disturbance ``d`` after each step
        (in input units) when it has an input-disturbance estimator
        (``MPC(..., disturbance='input')``; for ``'input_gain'`` the
        equivalent ``theta * u`` of the input applied, for ``'combined'``
        ``theta * u + c``), else None; a heater whose ``d``
        is far from zero acts unlike the model's
        (:func:`~dmdctrl.robustness.flag_actuators`).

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
    applied_inputs: np.ndarray = None
    failures: list = dataclasses.field(default_factory=list)
    completed: bool = True
    input_disturbance: np.ndarray = None

    @property
    def final_error(self):
        """``error[-1]``, the window error after the last step."""
        return float(self.error[-1])

    def actuator_report(self, threshold=0.2, window=5):
        """Heaters acting unlike the model, from :attr:`input_disturbance`.

        :func:`~dmdctrl.robustness.flag_actuators` of the estimated input
        disturbance and the commanded `inputs`.

        Parameters
        ----------
        threshold, window : optional
            As in :func:`~dmdctrl.robustness.flag_actuators` (0.2, 5).

        Returns
        -------
        ActuatorReport

        Raises
        ------
        ValueError
            If the run has no input-disturbance estimate (the controller
            had no ``disturbance='input'`` estimator).

        Examples
        --------
        Heater 1 delivers half of what the controller sends:

        >>> import numpy as np
        >>> import dmdctrl as dc
        >>> plant = dc.HeatPlant2D(grid_shape=9, length=4.0, alpha=0.5,
        ...                        heater_positions=[[3, 3], [5, 5]],
        ...                        window=((1, 8), (1, 8)))
        >>> mpc = dc.MPC(plant.to_statespace(), horizon=3, disturbance="input")
        >>> _ = mpc.set_target(np.full(49, 0.3))
        >>> result = dc.closed_loop(plant, mpc, steps=40, input_gain=[1.0, 0.5])
        >>> report = result.actuator_report()
        >>> report.flagged, np.round(report.relative_effect, 1).tolist()
        ((1,), [1.0, 0.5])
        """
        from .robustness import flag_actuators

        if self.input_disturbance is None:
            raise ValueError("input_disturbance is None: run the loop with "
                             "an input-disturbance estimator (MPC(..., "
                             "disturbance='input'))")
        return flag_actuators(self.input_disturbance, self.inputs,
                              threshold=threshold, window=window)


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


_ON_FAILURE = ("raise", "hold")


class _Scenario:
    """What the loop adds to the ideal plant and camera (closed_loop's
    `disturbance`, `input_gain`, `measurement_noise`, `dead_pixels`)."""

    def __init__(self, plant, disturbance, input_gain, measurement_noise,
                 seed, dead_pixels):
        self.plant = plant
        if disturbance is not None and not callable(disturbance):
            disturbance = self._field(disturbance)
        self.disturbance = disturbance
        self.gain = None
        if input_gain is not None:
            gain = np.asarray(input_gain, dtype=float)
            if gain.ndim > 1 or gain.size not in (1, plant.n_inputs) or not (
                    np.all(np.isfinite(gain))):
                raise ValueError(f"input_gain must be a finite scalar or one "
                                 f"value per input ({plant.n_inputs}), got "
                                 f"{input_gain!r}")
            self.gain = np.broadcast_to(gain.ravel(), (plant.n_inputs,))
        self.noise = None
        if measurement_noise is not None:
            noise = np.asarray(measurement_noise, dtype=float)
            if not np.all(np.isfinite(noise)) or np.any(noise < 0):
                raise ValueError("measurement_noise must be a finite, "
                                 "non-negative standard deviation (scalar or "
                                 f"per measurement value), got "
                                 f"{measurement_noise!r}")
            self.noise = noise
        self.rng = np.random.default_rng(seed)
        self.dead = dead_pixels

    def _field(self, value, name="disturbance"):
        """A full-grid field or an interior state -> an interior state."""
        value = np.asarray(value, dtype=float)
        if value.shape == self.plant.grid_shape:
            value = self.plant.grid_to_state(value)
        if value.shape != (self.plant.n_states,) or not np.all(
                np.isfinite(value)):
            raise ValueError(f"{name} must be a finite full-grid field "
                             f"{self.plant.grid_shape} or interior state "
                             f"({self.plant.n_states},), got shape "
                             f"{value.shape}")
        return value

    def applied(self, u):
        return u if self.gain is None else self.gain * u

    def disturb(self, field, k):
        """`field` (the plant's next one) plus the disturbance of step `k`."""
        if self.disturbance is None:
            return field
        w = (self._field(self.disturbance(k), "disturbance(k)")
             if callable(self.disturbance) else self.disturbance)
        field = field.copy()
        field[1:-1, 1:-1] += w.reshape(self.plant.interior_shape)
        return field

    def measured(self, measurement, k):
        """The controller's view of step `k`: noise, then dead pixels."""
        if self.noise is None and self.dead is None:
            return measurement
        measurement = np.array(measurement, dtype=float)
        if self.noise is not None:
            measurement += self.noise * self.rng.standard_normal(
                measurement.shape)
        dead = self.dead(k) if callable(self.dead) else self.dead
        if dead is not None:
            measurement.reshape(-1)[_dead_index(dead, measurement.size)] = np.nan
        return measurement


def _dead_index(dead, size):
    """A boolean mask or flat indices of `size` values -> flat indices."""
    dead = np.asarray(dead)
    if dead.dtype == bool:
        if dead.size != size:
            raise ValueError(f"dead_pixels as a mask must have one entry per "
                             f"measurement value ({size}), got {dead.size}")
        return np.flatnonzero(dead)
    if not np.issubdtype(dead.dtype, np.integer) or (
            dead.size and not (0 <= dead.min() and dead.max() < size)):
        raise ValueError(f"dead_pixels must be a boolean mask or flat indices "
                         f"in [0, {size}), got {dead!r}")
    return dead.ravel()


def _checked_input(u, n_inputs):
    u = np.asarray(u, dtype=float)
    if u.shape != (n_inputs,):
        raise ValueError(f"controller returned an input of shape {u.shape},"
                         f" expected ({n_inputs},)")
    return u


def _finite_input(u, n_inputs):
    u = _checked_input(u, n_inputs)
    if not np.all(np.isfinite(u)):
        raise ValueError("controller returned a non-finite input")
    return u


def _input_disturbance(controller, u):
    """The input-disturbance estimate of the controller's estimator behind
    input `u` (``theta * u`` for a gain model), or None."""
    estimator = getattr(controller, "estimator", None)
    offset = getattr(estimator, "input_disturbance", None)
    if offset is None or getattr(estimator, "disturbance_model", None) is None:
        return None
    return offset(u)


def _loop_result(plant, fields, inputs, applied, reference, bounds, times,
                 statuses, infos, failures, completed, disturbances=()):
    """The :class:`ClosedLoopResult` of the first ``len(fields)`` fields."""
    low, high = bounds
    images = plant.observe(fields)
    flat = images.reshape(len(fields), -1)
    error = np.linalg.norm(flat - reference.ravel(), axis=1)
    if low is None and high is None:
        violation = np.full(len(fields), np.nan)
    else:
        excess = np.zeros_like(flat)
        if high is not None:
            excess = np.maximum(excess, flat - high)
        if low is not None:
            excess = np.maximum(excess, low - flat)
        violation = excess.max(axis=1)
    return ClosedLoopResult(fields=fields, images=images, inputs=inputs,
                            reference=reference, error=error,
                            solve_times=times, max_violation=violation,
                            statuses=statuses, infos=infos,
                            applied_inputs=applied, failures=failures,
                            completed=completed, input_disturbance=(
                                np.array(disturbances).T if len(disturbances)
                                and disturbances[0] is not None else None))


def closed_loop(plant, controller, steps=30, x0=None, *, reference=None,
                measure=None, y_min=None, y_max=None, progress=False,
                blas_threads=1, on_failure="raise", disturbance=None,
                input_gain=None, measurement_noise=None, seed=None,
                dead_pixels=None):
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
    on_failure : {'raise', 'hold'}, optional
        What a controller failure (``control`` raising, or returning a
        non-finite input) does.  ``'raise'`` (default): stop and re-raise
        the exception with the partial result attached as its
        ``closed_loop_result`` attribute (``completed=False``; nothing is
        discarded).  ``'hold'``: apply the last input again (zeros before
        the first one), record the failure in ``failures`` and the status
        ``'failed'``, and continue.  A controller that cannot handle NaN
        (dead pixels) fails this way; the state estimators of
        :mod:`dmdctrl.estimation` use only the valid pixels instead.
    disturbance : array_like or callable, optional
        Added to the plant's interior state after every step: a full-grid
        field or an interior state vector, or ``disturbance(k)`` returning
        one for step ``k`` (an unmeasured heat input).
    input_gain : float or array_like, optional
        Actual heater gains: the plate receives ``input_gain * u`` (scalar
        or one per heater) while the controller believes it applied ``u``.
    measurement_noise : float or array_like, optional
        Standard deviation of white noise added to each measurement (after
        `measure`), drawn from ``numpy.random.default_rng(seed)``.
    seed : int or numpy.random.Generator, optional
        Seed of the measurement noise.
    dead_pixels : array_like or callable, optional
        Measurement values set to NaN every step: a boolean mask of the
        measurement's size, or flat (row-major) indices into it; or
        ``dead_pixels(k)`` returning one (or None) for step ``k``.

    Returns
    -------
    ClosedLoopResult

    Raises
    ------
    Exception
        With ``on_failure='raise'``, the controller's exception, carrying
        the partial :class:`ClosedLoopResult` as ``closed_loop_result``.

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
    bounds = _bounds(controller, y_min, y_max, reference.size)
    if on_failure not in _ON_FAILURE:
        raise ValueError(f"on_failure must be one of {_ON_FAILURE}, got "
                         f"{on_failure!r}")
    scenario = _Scenario(plant, disturbance, input_gain, measurement_noise,
                         seed, dead_pixels)
    # Without on_failure='hold' the input is checked as before (its shape);
    # 'hold' also treats a non-finite input as a failure.
    check = _finite_input if on_failure == "hold" else _checked_input

    fields = np.empty((steps + 1,) + plant.grid_shape)
    fields[0] = plant.simulate(np.zeros((plant.n_inputs, 0)), x0=x0)[0]
    inputs = np.empty((plant.n_inputs, steps))
    applied = np.empty((plant.n_inputs, steps))
    solve_times = np.empty(steps)
    statuses, infos, failures, disturbances = [], [], [], []
    last_input = np.zeros(plant.n_inputs)
    iterator = range(steps)
    if progress:
        from tqdm.auto import tqdm
        iterator = tqdm(iterator, desc="closed loop", leave=False)
    for k in iterator:
        measurement = scenario.measured(measure(fields[k]), k)
        start = time.perf_counter()
        try:
            u = check(controller.control(measurement), plant.n_inputs)
            status = None
        except Exception as error:          # the declared fallback decides
            solve_times[k] = time.perf_counter() - start
            failures.append((k, error))
            if on_failure == "raise":
                error.closed_loop_result = _loop_result(
                    plant, fields[:k + 1], inputs[:, :k], applied[:, :k],
                    reference, bounds, solve_times[:k], statuses, infos,
                    failures, False, disturbances)
                raise
            u, status = last_input, "failed"
        else:
            solve_times[k] = time.perf_counter() - start
        inputs[:, k] = last_input = u
        disturbances.append(_input_disturbance(controller, u))
        applied[:, k] = scenario.applied(u)
        info = None if status else getattr(controller, "last", None)
        infos.append(info)
        statuses.append(status or getattr(info, "status", "n/a"))
        with limited_blas(blas_threads):
            fields[k + 1] = scenario.disturb(
                plant.step(fields[k], applied[:, k]), k)
    return _loop_result(plant, fields, inputs, applied, reference, bounds,
                        solve_times, statuses, infos, failures, True,
                        disturbances)
