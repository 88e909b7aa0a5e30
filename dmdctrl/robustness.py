"""Robustness of the image MPC: actuator diagnostics and a scenario study.

:func:`flag_actuators` reads the input disturbance ``d`` that an
input-disturbance estimator (``MPC(model, disturbance='input')``) keeps per
heater: the plate behaves as if heater ``i`` delivered ``u_i + d_i`` where
the controller sent ``u_i``, so ``(u_i + d_i) / u_i`` is the heater's effect
relative to the model's (1 for a healthy heater, 0.5 for one at half gain,
about 0 for a failed one).

:func:`run_robustness_study` runs the real-camera scenarios
(nominal, camera noise, a heater gain error, a heat load, dead pixels), each
with the paper's MPC and with the offset-free, tightened MPC
(``MPC(model, estimator=KalmanFilter(model, disturbance='combined',
residual_std=..., uncertainty_backoff=UNCERTAINTY_BACKOFF),
output_margin=constraint_margins(..., adapted=True))``: constraint
adaptation and a back-off from the filter's own uncertainty,
:ref:`constraint-adaptation`), and measures every run against the *true* plant's steady-state limit.
``ALL_SCENARIOS`` adds the other mismatches of the issue's targets (heater
gains x1.2, plate conductivity 5.0 and 7.0, the boundary 0.1 warmer or
colder), each a plate of its own (``HeatPlant2D(alpha=..., boundary=...)``).
"""

import dataclasses
import json
import time

import numpy as np

from ._validation import nonnegative_or_none

__all__ = ["ActuatorReport", "flag_actuators", "RobustnessConfig",
           "RobustnessResult", "run_robustness_study", "plot_robustness"]


@dataclasses.dataclass(frozen=True)
class ActuatorReport:
    """Which heaters act unlike the model (result of :func:`flag_actuators`).

    Attributes
    ----------
    relative_effect : numpy.ndarray, shape (q,)
        ``(u + d) / u`` averaged over the last steps: the heater's effect
        relative to the model's; NaN where the heater was (nearly) off, so
        its effect cannot be judged.
    input_disturbance : numpy.ndarray, shape (q,)
        The averaged disturbance estimate ``d``.
    inputs : numpy.ndarray, shape (q,)
        The averaged commanded inputs ``u``.
    flagged : tuple of int
        Heaters with ``|relative_effect - 1| > threshold``.
    threshold : float
        The threshold used.

    Examples
    --------
    >>> import numpy as np
    >>> import dmdctrl as dc
    >>> report = dc.flag_actuators([0.0, -1.0], [2.0, 2.0], threshold=0.2)
    >>> report.relative_effect.tolist(), report.flagged
    ([1.0, 0.5], (1,))
    """

    relative_effect: np.ndarray
    input_disturbance: np.ndarray
    inputs: np.ndarray
    flagged: tuple
    threshold: float


def _signal(values, name):
    values = np.asarray(values, dtype=float)
    if values.ndim == 1:
        values = values[:, None]
    if values.ndim != 2 or values.shape[1] == 0 or not np.all(np.isfinite(values)):
        raise ValueError(f"{name} must be a finite (q,) or (q, T) array with "
                         f"T >= 1, got shape {values.shape}")
    return values


def flag_actuators(input_disturbance, inputs, threshold=0.2, window=5,
                   min_input=1e-2):
    """Flag heaters whose estimated effect differs from the model's.

    Parameters
    ----------
    input_disturbance : array_like, shape (q,) or (q, T)
        Estimated input disturbance ``d`` (e.g.
        ``ClosedLoopResult.input_disturbance``).
    inputs : array_like, shape (q,) or (q, T)
        The inputs the *controller* sent (``ClosedLoopResult.inputs``, not
        ``applied_inputs``: ``d`` is what the plate did on top of them).
    threshold : float, optional
        Flag heater ``i`` when ``|(u_i + d_i) / u_i - 1| > threshold``
        (default 0.2).
    window : int, optional
        Average ``u`` and ``d`` over the last `window` steps (default 5): the
        estimate is meaningful once it has settled.
    min_input : float, optional
        Heaters with ``|u_i| <= min_input`` are not judged (NaN effect): an
        idle heater shows no gain error (default 1e-2).

    Returns
    -------
    ActuatorReport

    Examples
    --------
    A heater at half gain carries ``d = -u / 2``; one stuck at 3 units while
    commanded 5 carries ``d = -2``:

    >>> import dmdctrl as dc
    >>> report = dc.flag_actuators([0.01, -2.0, -2.0, 0.0], [4.0, 4.0, 5.0, 0.0])
    >>> report.flagged
    (1, 2)
    >>> [round(float(v), 3) for v in report.relative_effect[:3]]
    [1.002, 0.5, 0.6]
    """
    from ._validation import integer_argument

    d = _signal(input_disturbance, "input_disturbance")
    u = _signal(inputs, "inputs")
    if d.shape != u.shape:
        raise ValueError(f"input_disturbance {d.shape} and inputs {u.shape} "
                         "must have the same shape")
    window = integer_argument(window, "window")
    if window < 1:
        raise ValueError(f"window must be >= 1, got {window}")
    for value, name in ((threshold, "threshold"), (min_input, "min_input")):
        if not (np.isscalar(value) and np.isfinite(value) and value >= 0):
            raise ValueError(f"{name} must be a non-negative number, got {value!r}")
    d, u = d[:, -window:].mean(axis=1), u[:, -window:].mean(axis=1)
    active = np.abs(u) > min_input
    effect = np.full(u.shape, np.nan)
    effect[active] = (u[active] + d[active]) / u[active]
    flagged = tuple(int(i) for i in np.flatnonzero(
        active & (np.abs(np.where(active, effect, 1.0) - 1.0) > threshold)))
    return ActuatorReport(relative_effect=effect, input_disturbance=d,
                          inputs=u, flagged=flagged, threshold=float(threshold))


# ------------------------------------------------------------------ study
SCENARIOS = ("nominal", "noise 0.01", "noise 0.03", "gain 0.8", "heat load",
             "dead pixels")
#: Every mismatch scenario with a target: ``SCENARIOS`` plus the other
#: mismatches (heater gains x1.2, plate conductivity 5.0 and 7.0 against
#: the fitted 5.95, the plate boundary 0.1 warmer or colder).
ALL_SCENARIOS = SCENARIOS[:4] + ("gain 1.2", "alpha 5.0", "alpha 7.0",
                                 "heat load", "ambient +0.1", "ambient -0.1",
                                 "dead pixels")
CONTROLLERS = ("paper MPC", "offset-free + tightened")
#: Default ``uncertainty_backoff`` of the study's Kalman filter: its output
#: bounds are tightened by twice the predicted std of the steady pixels
#: that the filter's disturbance uncertainty leaves
#: (:ref:`constraint-adaptation`).
UNCERTAINTY_BACKOFF = 2.0


@dataclasses.dataclass(frozen=True)
class RobustnessConfig:
    """Settings of :func:`run_robustness_study`.

    Attributes
    ----------
    plant : HeatPlant2D or None
        The true plate (default None: the reference 71 x 71 plate).
    steps : int
        Closed-loop steps per run (default 100).
    scenarios : tuple of str
        A subset of ``ALL_SCENARIOS`` (default ``SCENARIOS``, the six of the
        case study; ``ALL_SCENARIOS`` all eleven, each with a target).
    identification_steps, training_steps, hold : int
        Excitation length (default 4000), training pairs (default 3000; the
        rest is the validation data of the margins) and hold (default 50).
    r, s : int
        DMDc orders (default 40, 50, the README's fit).
    horizon : int
        MPC horizon (default 10).
    reference_decay, reference_peak : float
        The Gaussian reference (:func:`~dmdctrl.gaussian_field`; defaults
        1e-3 and 1, the case study's on the 50 x 50 window).
    heat_load : float
        Peak of the Gaussian heat load of the ``'heat load'`` scenario (a
        plant ``source``; default 0.05 per step, centred on the plate).
    seed : int
        Seed of the excitation and of the camera noise (default 0).
    disturbance : {'combined', 'input', 'input_gain', 'output'}
        Disturbance model of the offset-free MPC's Kalman filter (default
        'combined': heater gains, heater offsets and output offsets where no
        steady input reaches, the one model that meets the targets in every
        scenario, :ref:`constraint-adaptation`; 'input': heater offsets;
        'input_gain': relative heater gains; 'output' also follows loads the
        heaters cannot reproduce, see :ref:`actuator-diagnostics`).  Any
        name of ``estimation.DISTURBANCE_MODELS`` but None.
    residual_accuracy : float or None
        Posterior std of the filter's per-pixel residual estimate (default
        2.5e-3; its ``residual_std`` is
        :func:`~dmdctrl.estimation.residual_walk_std` of it and the camera
        noise): the offset-free MPC adapts its output bounds to the
        estimated residual and uses ``constraint_margins(..., adapted=True)``;
        None: no adaptation, the plain steady margins
        (:ref:`constraint-adaptation`).
    uncertainty_backoff : float or None
        ``KalmanFilter(uncertainty_backoff=...)`` of the offset-free MPC
        (default ``UNCERTAINTY_BACKOFF``, 2): its upper output bounds are
        lowered by this many predicted stds of the steady pixels that the
        filter's disturbance uncertainty leaves, which removes the
        overshoot of the first approach under the conductivity 7.0
        (:ref:`constraint-adaptation`).  Only for the time-varying filters
        of 'combined' and 'input_gain' (the steady-state filters of
        'input' and 'output' have a fixed covariance); None: no back-off.

    Examples
    --------
    >>> import dmdctrl as dc
    >>> dc.RobustnessConfig.quick().steps
    30
    """

    plant: object = None
    steps: int = 100
    scenarios: tuple = SCENARIOS
    identification_steps: int = 4000
    training_steps: int = 3000
    hold: int = 50
    r: int = 40
    s: int = 50
    horizon: int = 10
    reference_decay: float = 1e-3
    reference_peak: float = 1.0
    heat_load: float = 0.05
    seed: int = 0
    disturbance: str = "combined"
    residual_accuracy: float = 2.5e-3
    uncertainty_backoff: float = UNCERTAINTY_BACKOFF

    def __post_init__(self):
        from .estimation import DISTURBANCE_MODELS

        models = tuple(m for m in DISTURBANCE_MODELS if m is not None)
        if not isinstance(self.disturbance, str) or self.disturbance not in models:
            raise ValueError(f"disturbance must be one of {models}, got "
                             f"{self.disturbance!r}")
        unknown = sorted(set(self.scenarios) - set(ALL_SCENARIOS))
        if unknown or not self.scenarios:
            raise ValueError(f"scenarios must be a non-empty subset of "
                             f"{ALL_SCENARIOS}, got {self.scenarios!r}")
        if not 0 < self.training_steps < self.identification_steps:
            raise ValueError("training_steps must be in (0, identification_steps)"
                             f", got {self.training_steps}")
        if self.steps < 1:
            raise ValueError(f"steps must be >= 1, got {self.steps}")
        if self.residual_accuracy is not None and not (
                isinstance(self.residual_accuracy, (int, float))
                and not isinstance(self.residual_accuracy, bool)
                and 0 < self.residual_accuracy < 0.01):
            raise ValueError("residual_accuracy must be None or a number in "
                             "(0, 0.01) (below the filter's camera noise), got "
                             f"{self.residual_accuracy!r}")
        nonnegative_or_none(self.uncertainty_backoff, "uncertainty_backoff")

    @classmethod
    def quick(cls, **changes):
        """The quick study: 30 steps (every scenario; about 6 s on the reference plate).

        Parameters
        ----------
        **changes
            Other fields to set.

        Returns
        -------
        RobustnessConfig

        Examples
        --------
        >>> import dmdctrl as dc
        >>> dc.RobustnessConfig.quick(steps=10).steps
        10
        """
        options = dict(steps=30)
        options.update(changes)
        return cls(**options)


@dataclasses.dataclass(frozen=True)
class RobustnessResult:
    """Result of :func:`run_robustness_study`.

    Attributes
    ----------
    config : RobustnessConfig
    rows : tuple of dict
        One per (scenario, controller): ``scenario``, ``controller``,
        ``final_error``, ``limit`` (the true plant's steady-state limit),
        ``ratio`` (final error / limit), ``max_violation`` (largest excess
        of the true plate's image over ``y_max`` in the run),
        ``final_violation`` (the same at the last step), ``median_ms``,
        ``worst_ms`` (controller step times), ``failed_steps``.
    errors : dict
        ``(scenario, controller) -> (steps + 1,)`` error curve.
    timings : dict
        Seconds of the set-up and of the runs.

    Examples
    --------
    >>> import dmdctrl as dc
    >>> result = dc.RobustnessResult(dc.RobustnessConfig.quick(), (), {}, {})
    >>> result.to_dict()["rows"]
    []
    """

    config: RobustnessConfig
    rows: tuple
    errors: dict
    timings: dict

    def format_table(self):
        """The table as Markdown.

        Returns
        -------
        str

        Examples
        --------
        >>> import dmdctrl as dc
        >>> row = dict(scenario="nominal", controller="paper MPC",
        ...            final_error=1.0, limit=1.0, ratio=1.0,
        ...            max_violation=0.0, final_violation=0.0,
        ...            median_ms=5.0, worst_ms=9.0,
        ...            failed_steps=0)
        >>> print(dc.RobustnessResult(None, (row,), {}, {}).format_table())
        ... # doctest: +NORMALIZE_WHITESPACE
        | scenario | controller | final error | limit | ratio | max violation | final violation | median ms | worst ms | failed |
        |---|---|---|---|---|---|---|---|---|---|
        | nominal | paper MPC | 1.0000 | 1.0000 | 1.0000 | 0.0000 | 0.0000 | 5.0 | 9.0 | 0 |
        """
        lines = ["| scenario | controller | final error | limit | ratio | "
                 "max violation | final violation | median ms | worst ms | "
                 "failed |",
                 "|---|---|---|---|---|---|---|---|---|---|"]
        for row in self.rows:
            lines.append(
                f"| {row['scenario']} | {row['controller']} | "
                f"{row['final_error']:.4f} | {row['limit']:.4f} | "
                f"{row['ratio']:.4f} | {row['max_violation']:.4f} | "
                f"{row['final_violation']:.4f} | "
                f"{row['median_ms']:.1f} | {row['worst_ms']:.1f} | "
                f"{row['failed_steps']} |")
        return "\n".join(lines)

    def missed_targets(self, controller=CONTROLLERS[1], ratio=1.01,
                       violation=0.002, median_ms=10.0, worst_ms=100.0):
        """The rows of `controller` that miss the robustness targets, and how.

        The targets: final error at most `ratio` times the true plant's
        limit, a largest violation of ``y_max`` at most `violation` under
        camera noise and none (below ``1e-9``) without it, median and worst
        step at most `median_ms` and `worst_ms`.  Dead pixels are held to
        the same targets (no noise).

        Parameters
        ----------
        controller : str, optional
            Default the offset-free MPC (``CONTROLLERS[1]``).
        ratio, violation, median_ms, worst_ms : float, optional
            The thresholds (defaults: the issue's).

        Returns
        -------
        list of str
            One ``"scenario: what"`` line per miss (empty: all met).

        Examples
        --------
        >>> import dmdctrl as dc
        >>> row = dict(scenario="gain 0.8", controller="offset-free + tightened",
        ...            ratio=1.004, max_violation=0.0116, median_ms=2.0,
        ...            worst_ms=40.0)
        >>> dc.RobustnessResult(None, (row,), {}, {}).missed_targets()
        ['gain 0.8: violation 0.0116 > 0 (noise-free)']
        """
        misses = []
        for row in self.rows:
            if row["controller"] != controller:
                continue
            name = row["scenario"]
            allowed = violation if name.startswith("noise") else 1e-9
            checks = ((row["ratio"] > ratio, f"ratio {row['ratio']:.4f} > {ratio}"),
                      (row["max_violation"] > allowed,
                       f"violation {row['max_violation']:.4f} > "
                       + (f"{violation}" if allowed == violation else "0 (noise-free)")),
                      (row["median_ms"] > median_ms,
                       f"median step {row['median_ms']:.1f} ms > {median_ms} ms"),
                      (row["worst_ms"] > worst_ms,
                       f"worst step {row['worst_ms']:.1f} ms > {worst_ms} ms"))
            misses.extend(f"{name}: {what}" for missed, what in checks if missed)
        return misses

    def to_dict(self):
        """JSON-ready numbers (rows, error curves, timings).

        Returns
        -------
        dict

        Examples
        --------
        >>> import dmdctrl as dc
        >>> sorted(dc.RobustnessResult(None, (), {}, {}).to_dict())
        ['errors', 'rows', 'timings']
        """
        return {"rows": [dict(row) for row in self.rows],
                "errors": {f"{s} / {c}": np.asarray(e).tolist()
                           for (s, c), e in self.errors.items()},
                "timings": dict(self.timings)}

    def to_json(self):
        """:meth:`to_dict` as a JSON string.

        Returns
        -------
        str

        Examples
        --------
        >>> import dmdctrl as dc
        >>> import json
        >>> json.loads(dc.RobustnessResult(None, (), {}, {}).to_json())["rows"]
        []
        """
        return json.dumps(self.to_dict(), indent=1)


def _with_source(plant, source):
    """A copy of `plant` with the constant heat load `source` (interior)."""
    return _changed(plant, source=source)


def _changed(plant, **changes):
    """A copy of `plant` with constructor arguments `changes` (alpha,
    boundary, source)."""
    cls, args = plant.__reduce__()
    names = ("grid_shape", "length", "alpha", "dt", "heater_rows",
             "heater_cols", "heater_positions", "window", "boundary", "source")
    options = dict(zip(names, args))
    options.update(changes)
    return cls(**options)


def _heat_load(plant, peak):
    rows, cols = plant.interior_shape
    r, c = np.mgrid[0:rows, 0:cols]
    width = min(rows, cols) / 6.0
    return peak * np.exp(-((r - (rows - 1) / 2) ** 2 + (c - (cols - 1) / 2) ** 2)
                         / (2 * width ** 2))


def _scenario(name, plant, config):
    """``(true plant, closed_loop keywords, heater gain)`` of scenario `name`."""
    if name == "nominal":
        return plant, {}, 1.0
    if name.startswith("noise"):
        return plant, dict(measurement_noise=float(name.split()[1]),
                           seed=config.seed), 1.0
    if name.startswith("gain"):
        gain = float(name.split()[1])
        return plant, dict(input_gain=gain), gain
    if name.startswith("alpha"):
        return _changed(plant, alpha=float(name.split()[1])), {}, 1.0
    if name.startswith("ambient"):
        return _changed(plant, boundary=float(name.split()[1])), {}, 1.0
    if name == "heat load":
        return _with_source(plant, _heat_load(plant, config.heat_load)), {}, 1.0
    # Two dead pixels, on the first heater of the window and next to it.
    row, col = plant.heater_positions_in_window[0]
    width = plant.image_shape[1]
    return plant, dict(dead_pixels=np.array([row * width + col,
                                             row * width + col + 1])), 1.0


def _controllers(model, margins, noise, disturbance, residual_accuracy,
                 uncertainty_backoff=None):
    from .estimation import GAIN_MODELS, KalmanFilter, residual_walk_std
    from .mpc import MPC

    def paper(horizon):
        return MPC(model, horizon=horizon)

    def offset_free(horizon):
        sigma = max(noise, 0.01)
        estimator = KalmanFilter(
            model, measurement_std=sigma, disturbance=disturbance,
            residual_std=(None if residual_accuracy is None
                          else residual_walk_std(residual_accuracy, sigma)),
            # The steady-state filters ('input', 'output') have a fixed
            # covariance: nothing to back off from.
            uncertainty_backoff=(uncertainty_backoff if disturbance in GAIN_MODELS
                                 else None))
        return MPC(model, horizon=horizon, estimator=estimator,
                   output_margin=margins)
    return dict(zip(CONTROLLERS, (paper, offset_free)))


def _run_row(true_plant, build, keywords, reference, limit, config):
    from .closedloop import closed_loop

    mpc = build(config.horizon)
    mpc.set_target(reference)
    result = closed_loop(true_plant, mpc, steps=config.steps,
                         on_failure="hold", **keywords)
    times = result.solve_times * 1e3
    return result.error, dict(
        final_error=result.final_error, limit=limit,
        ratio=result.final_error / limit,
        max_violation=float(max(0.0, (result.images - 1.0).max())),
        final_violation=float(max(0.0, (result.images[-1] - 1.0).max())),
        median_ms=float(np.median(times)), worst_ms=float(times.max()),
        failed_steps=len(result.failures))


def _identify(plant, config):
    from .dmd import fit_dmdc
    from .mpc import constraint_margins
    from .signals import random_steps

    u = random_steps(plant.n_inputs, config.identification_steps,
                     hold=config.hold, seed=config.seed)
    images = plant.observe(plant.simulate(u))
    m = config.training_steps
    model = fit_dmdc(images[:m + 1], u[:, :m], r=config.r, s=config.s)
    margins = constraint_margins(model, images[m:], u[:, m:],
                                 horizon=config.horizon,
                                 adapted=config.residual_accuracy is not None)
    return model, margins


def run_robustness_study(config=None, *, quick=False, progress=False):
    """Run the real-camera scenarios with the paper's and the offset-free MPC.

    Identifies the reference DMDc model on the (nominal) plate as in the
    README, computes the output margins on the validation part, then runs
    every scenario of `config` with both controllers (``CONTROLLERS``),
    ``on_failure='hold'`` so that a controller that cannot take dead
    pixels keeps its last input (counted in ``failed_steps``).  Each run's
    final error is divided by the steady-state limit of the *true* plant
    (its heater gain, heat load and the bounds ``0 <= u <= 10``,
    ``0 <= y <= 1``).

    Parameters
    ----------
    config : RobustnessConfig, optional
        Default :class:`RobustnessConfig` (or ``RobustnessConfig.quick()``
        with `quick`).
    quick : bool, optional
        Use ``RobustnessConfig.quick()`` when `config` is None (default
        False).
    progress : bool, optional
        Print one line per run (default False).

    Returns
    -------
    RobustnessResult

    Examples
    --------
    A tiny plate with one heater:

    >>> import dmdctrl as dc
    >>> plant = dc.HeatPlant2D(grid_shape=11, length=5.0, alpha=0.5,
    ...     heater_positions=[[5, 5]], window=((2, 9), (2, 9)))
    >>> config = dc.RobustnessConfig.quick(
    ...     plant=plant, steps=5, scenarios=("nominal",), identification_steps=200,
    ...     training_steps=150, hold=20, r=4, s=5, horizon=3,
    ...     reference_decay=5e-2, reference_peak=0.5)
    >>> result = dc.run_robustness_study(config)
    >>> [row["controller"] for row in result.rows]
    ['paper MPC', 'offset-free + tightened']
    """
    from .analysis import steady_state_limit
    from .plant import HeatPlant2D
    from .signals import gaussian_field

    if config is None:
        config = RobustnessConfig.quick() if quick else RobustnessConfig()
    if not isinstance(config, RobustnessConfig):
        raise TypeError(f"config must be a RobustnessConfig, got "
                        f"{type(config).__name__}")
    plant = HeatPlant2D() if config.plant is None else config.plant
    start = time.perf_counter()
    model, margins = _identify(plant, config)
    reference = gaussian_field(shape=plant.image_shape,
                               decay=config.reference_decay,
                               peak=config.reference_peak)
    timings = {"identification": time.perf_counter() - start}
    rows, errors = [], {}
    start = time.perf_counter()
    for name in config.scenarios:
        true_plant, keywords, gain = _scenario(name, plant, config)
        limit = steady_state_limit(true_plant, reference, u_min=0.0,
                                   u_max=10.0 * gain, y_min=0.0,
                                   y_max=1.0).error
        noise = keywords.get("measurement_noise", 0.0)
        for label, build in _controllers(model, margins, noise,
                                          config.disturbance,
                                          config.residual_accuracy,
                                          config.uncertainty_backoff).items():
            error, row = _run_row(true_plant, build, keywords, reference,
                                  limit, config)
            rows.append(dict(scenario=name, controller=label, **row))
            errors[name, label] = error
            if progress:
                print(f"{name} / {label}: ratio {row['ratio']:.4f}")
    timings["runs"] = time.perf_counter() - start
    return RobustnessResult(config=config, rows=tuple(rows), errors=errors,
                            timings=timings)


def plot_robustness(result, axes=None, figsize=(11, 4)):
    """Figure of a robustness study: error ratio and violation per scenario.

    Left: final error over the true plant's limit (log scale), right: max
    violation of ``y_max``, grouped bars per scenario for each controller.  Made as a
    :class:`matplotlib.figure.Figure` (no pyplot state).

    Parameters
    ----------
    result : RobustnessResult
    axes : sequence of two matplotlib Axes, optional
        Draw there (default a new figure).
    figsize : tuple, optional
        Size of a new figure (default (11, 4)).

    Returns
    -------
    figure : matplotlib.figure.Figure
    axes : numpy.ndarray of Axes

    Examples
    --------
    >>> import dmdctrl as dc
    >>> rows = tuple(dict(scenario="nominal", controller=c, ratio=1.0,
    ...                   max_violation=0.0) for c in dc.robustness.CONTROLLERS)
    >>> figure, axes = dc.plot_robustness(dc.RobustnessResult(None, rows, {}, {}))
    >>> len(axes)
    2
    """
    if axes is None:
        from matplotlib.figure import Figure

        figure = Figure(figsize=figsize, layout="constrained")
        axes = np.array(figure.subplots(1, 2))
    else:
        axes = np.asarray(axes)
        if axes.size != 2:
            raise ValueError(f"axes must be two Axes, got {axes.size}")
        figure = axes.flat[0].figure
    scenarios = list(dict.fromkeys(row["scenario"] for row in result.rows))
    controllers = list(dict.fromkeys(row["controller"] for row in result.rows))
    width = 0.8 / max(len(controllers), 1)
    for ax, key, label in zip(axes.flat, ("ratio", "max_violation"),
                              ("final error / true plant's limit",
                               "max violation of y_max")):
        for j, controller in enumerate(controllers):
            values = [next((row[key] for row in result.rows
                            if row["scenario"] == s
                            and row["controller"] == controller), np.nan)
                      for s in scenarios]
            ax.bar(np.arange(len(scenarios)) + (j - (len(controllers) - 1) / 2)
                   * width, values, width, label=controller)
        ax.set_xticks(np.arange(len(scenarios)), scenarios, rotation=20)
        ax.set_ylabel(label)
    # Log scale: a controller that loses the loop (dead pixels: 20x the
    # limit) must not flatten the differences of a few per cent.
    axes.flat[0].set_yscale("log")
    axes.flat[0].axhline(1.0, color="k", linewidth=0.8)
    axes.flat[0].legend()
    return figure, axes
