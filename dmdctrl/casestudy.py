"""The paper's case study (Section 4) end to end, from the public API only.

:func:`run_case_study` computes every number (identification, proxy model,
closed loops, controllability limits and reports, sweeps) into a
:class:`CaseStudyResult`; :func:`write_case_study` turns a result into PNG
figures, ``results.json`` and ``report.md``.  Computing and writing are
separate so that a notebook can run the study and plot only what it needs.
"""

import contextlib
import dataclasses
import functools
import json
import math
import time

import numpy as np
from threadpoolctl import threadpool_limits

from ._files import check_output_directory, write_directory_atomically
from ._validation import integer_argument, real_scalar
from .analysis import controllability_report, steady_state_limit
from .closedloop import closed_loop
from .dmd import fit_dmdc
from .mpc import MPC
from .plant import HeatPlant2D
from .proxy import proxy_model, proxy_mpc
from .signals import REFERENCE_FIELDS, random_steps, reference_field

__all__ = ["CaseStudyConfig", "CaseStudyResult", "ControllerRun",
           "run_case_study", "write_case_study", "format_table"]

CONTROLLERS = ("dmd-mpc", "proxy-mpc")


@dataclasses.dataclass(frozen=True)
class CaseStudyConfig:
    """Settings of the case study; the defaults are the paper's reference setup.

    Parameters
    ----------
    seed : int
        Seed of the identification experiment (default 0).
    proxy_seed : int
        Seed of the proxy model's own experiment (default 1).
    experiment_steps : int
        Length of each identification experiment (default 4000).
    hold : int
        Steps each random input level is held (default 50).
    training_pairs : int
        Snapshot pairs used for the fit, ``m`` (default 3000); the remaining
        images are the validation set.
    r, s : int
        DMDc truncation orders (defaults 40 and 50).
    horizon : int
        MPC horizon ``N`` (default 10).
    steps : int
        Closed-loop steps (default 30).
    references : tuple of str
        Reference fields to track (default all three).
    u_min, u_max, y_min, y_max : float
        Input and field bounds (defaults 0, 10, 0, 1).
    orders : tuple of int
        Model orders of the order sweep (default 10, 20, 30, 40; empty skips).
    data_lengths : tuple of int
        Training lengths ``m`` of the data sweep (default 1000, 2000, 3000;
        empty skips).
    sweep_reference : str
        Reference used by both sweeps (default ``'gaussian'``).
    reports : bool
        Compute the controllability reports of plant and model (default True).
    full_spectrum : bool
        Compute every singular value of ``Omega`` and ``Y`` so that the energy
        curves are also reported in the plain convention (default True; two
        values-only SVDs, about 15 s here, skipped by :meth:`quick`).

    Examples
    --------
    >>> import dmdctrl as dc
    >>> dc.CaseStudyConfig().r, dc.CaseStudyConfig().training_pairs
    (40, 3000)
    """

    seed: int = 0
    proxy_seed: int = 1
    experiment_steps: int = 4000
    hold: int = 50
    training_pairs: int = 3000
    r: int = 40
    s: int = 50
    horizon: int = 10
    steps: int = 30
    references: tuple = REFERENCE_FIELDS
    u_min: float = 0.0
    u_max: float = 10.0
    y_min: float = 0.0
    y_max: float = 1.0
    orders: tuple = (10, 20, 30, 40)
    data_lengths: tuple = (1000, 2000, 3000)
    sweep_reference: str = "gaussian"
    reports: bool = True
    full_spectrum: bool = True

    def __post_init__(self):
        for name in ("seed", "proxy_seed"):
            integer_argument(getattr(self, name), name, minimum=0)
        for name in ("experiment_steps", "hold", "training_pairs", "r", "s",
                     "horizon", "steps"):
            integer_argument(getattr(self, name), name)
        if self.training_pairs >= self.experiment_steps:
            raise ValueError(
                f"training_pairs ({self.training_pairs}) must be smaller than "
                f"experiment_steps ({self.experiment_steps}) to leave validation data")
        for name in ("references", "orders", "data_lengths"):
            object.__setattr__(self, name, _as_tuple(getattr(self, name), name))
        for name in self.references + (self.sweep_reference,):
            if not isinstance(name, str) or name not in REFERENCE_FIELDS:
                raise ValueError(f"references must be among {REFERENCE_FIELDS}, "
                                 f"got {name!r}")
        if not self.references:
            raise ValueError("references must name at least one reference field")
        for length in self.data_lengths:
            integer_argument(length, "data_lengths")
            if not 1 <= length <= self.experiment_steps - 1:
                raise ValueError(f"data_lengths must lie in 1..{self.experiment_steps - 1},"
                                 f" got {length!r}")
        self._check_orders_and_bounds()

    def _check_orders_and_bounds(self):
        """What would otherwise fail only when the run reaches it (the sweeps
        come last in a full study)."""
        if self.r > self.s:
            raise ValueError(f"r ({self.r}) must not exceed s ({self.s}): the "
                             "model's order is at most the rank of Omega")
        for order in self.orders:
            integer_argument(order, "orders", why=" (model orders)")
            if order > self.training_pairs:
                raise ValueError(f"orders must not exceed training_pairs "
                                 f"({self.training_pairs}), got {order}")
        for low, high in (("u_min", "u_max"), ("y_min", "y_max")):
            lower = real_scalar(getattr(self, low), low, allow_inf=True)
            upper = real_scalar(getattr(self, high), high, allow_inf=True)
            if lower > upper:
                raise ValueError(f"{low} ({lower:g}) must not exceed {high} "
                                 f"({upper:g})")

    @classmethod
    def quick(cls, **changes):
        """The study without the sweeps and the full spectra (plain energies).

        Seconds instead of tens of seconds; everything else is computed as in
        the full study.

        Parameters
        ----------
        **changes
            Any other field to override.

        Returns
        -------
        CaseStudyConfig

        Examples
        --------
        >>> import dmdctrl as dc
        >>> config = dc.CaseStudyConfig.quick(steps=10)
        >>> config.orders, config.full_spectrum, config.steps
        ((), False, 10)
        """
        return cls(**{"orders": (), "data_lengths": (), "full_spectrum": False,
                      **changes})


def _as_tuple(value, name):
    """A tuple of the items of a sequence (a string is one name, not letters)."""
    if isinstance(value, str) or not isinstance(value, (tuple, list, range,
                                                        np.ndarray)):
        raise TypeError(f"{name} must be a tuple or list, got {value!r}")
    return tuple(value)


@dataclasses.dataclass
class ControllerRun:
    """One controller on one reference: the closed loop and its summary.

    Attributes
    ----------
    controller : str
        ``'dmd-mpc'`` or ``'proxy-mpc'``.
    reference : str
        Reference field name.
    result : ClosedLoopResult
        The closed loop.
    limit : float
        Controllability limit of this reference.

    Examples
    --------
    >>> import dmdctrl as dc
    >>> config = dc.CaseStudyConfig.quick(
    ...     experiment_steps=400, training_pairs=300, hold=5, r=10, s=20,
    ...     references=("sliced",), steps=3, reports=False)
    >>> result = dc.run_case_study(config, progress=False)
    >>> run = result.runs["sliced", "dmd-mpc"]
    >>> run.ratio_to_limit == run.final_error / run.limit
    True
    >>> sorted(run.summary())[:3]
    ['error', 'final_error', 'limit']
    """

    controller: str
    reference: str
    result: object
    limit: float

    @property
    def final_error(self):
        """``||y_N - y_ref||_2`` at the last step."""
        return float(self.result.error[-1])

    @property
    def ratio_to_limit(self):
        """Final error divided by the controllability limit."""
        return self.final_error / self.limit

    @property
    def max_violation(self):
        """Largest bound violation over the whole closed loop."""
        return float(np.nanmax(self.result.max_violation))

    def summary(self):
        """Every number of this run as plain Python types (JSON-ready).

        Returns
        -------
        dict
        """
        times = np.asarray(self.result.solve_times)
        statuses = {}
        for status in self.result.statuses:
            statuses[str(status)] = statuses.get(str(status), 0) + 1
        return {
            "final_error": self.final_error,
            "limit": self.limit,
            "ratio_to_limit": self.ratio_to_limit,
            "max_violation": self.max_violation,
            "error": [float(e) for e in self.result.error],
            "max_violation_per_step": [float(v) for v in self.result.max_violation],
            "solve_time_median": float(np.median(times)),
            "solve_time_max": float(times.max()),
            "statuses": statuses,
        }


@dataclasses.dataclass
class CaseStudyResult:
    """Everything the case study computed.

    Attributes
    ----------
    config : CaseStudyConfig
    plant : HeatPlant2D
    inputs : numpy.ndarray, shape (q, experiment_steps)
        Identification inputs.
    images : numpy.ndarray, shape (experiment_steps + 1, H, W)
        Identification camera images.
    model : DMDcModel
        The DMD-MPC model.
    validation_images, validation_prediction : numpy.ndarray, shape (T, H, W)
        True and predicted validation images.
    proxy : DMDcModel
        The proxy model (DMDc of the sensor readings at the heater nodes).
    references : dict
        ``{name: (H, W) reference image}``.
    limits : dict
        ``{name: SteadyStateLimit}``.
    runs : dict
        ``{(reference, controller): ControllerRun}``.
    reports : dict
        ``{'plant': ControllabilityReport, 'model': ControllabilityReport}``
        (empty when disabled).
    order_sweep, data_sweep : dict
        ``{value: error curve}`` of the sweeps.
    timings : dict
        Wall-clock seconds per stage.

    Examples
    --------
    >>> import dmdctrl as dc
    >>> config = dc.CaseStudyConfig.quick(
    ...     experiment_steps=400, training_pairs=300, hold=5, r=10, s=20,
    ...     references=("sliced",), steps=3, reports=False)
    >>> result = dc.run_case_study(config, progress=False)
    >>> result.validation_images.shape  # the images after the training pairs
    (100, 50, 50)
    >>> result.to_dict()["identification"]["r"]
    10
    """

    config: CaseStudyConfig
    plant: object
    inputs: np.ndarray
    images: np.ndarray
    model: object
    validation_images: np.ndarray
    validation_prediction: np.ndarray
    proxy: object
    references: dict
    limits: dict
    runs: dict
    reports: dict
    order_sweep: dict
    data_sweep: dict
    timings: dict

    @property
    def validation_max_error(self):
        """Per-step max abs pixel error of the open-loop validation prediction."""
        difference = self.validation_prediction - self.validation_images
        return np.abs(difference).reshape(len(difference), -1).max(axis=1)

    def to_dict(self):
        """Every number of the study as plain Python types (JSON-ready).

        Returns
        -------
        dict
        """
        config = dataclasses.asdict(self.config)
        model = self.model
        validation = self.validation_max_error
        checkpoints = [k for k in range(200, len(validation), 200)]
        out = {
            "config": {key: list(value) if isinstance(value, tuple) else value
                       for key, value in config.items()},
            "identification": {
                "n_pixels": int(model.n_states_full),
                "r": int(model.r), "s": int(model.s),
                "spectral_radius": float(model.spectral_radius),
                "energy_omega_squared": _energy_at(model, "omega", "squared", model.s),
                "energy_omega_plain": _energy_at(model, "omega", "plain", model.s),
                "energy_y_squared": _energy_at(model, "y", "squared", model.r),
                "energy_y_plain": _energy_at(model, "y", "plain", model.r),
                "validation_steps": int(len(validation)),
                "validation_max_abs_error_median": float(np.median(validation)),
                "validation_max_abs_error_max": float(validation.max()),
                "validation_max_abs_error_at": {str(k): float(validation[k])
                                                for k in checkpoints},
            },
            "proxy": {
                "spectral_radius": float(self.proxy.spectral_radius),
                "rank_omega": int(self.proxy.s),
                "states": int(self.proxy.r),
            },
            "references": {},
            "sweeps": {
                "reference": self.config.sweep_reference,
                "order": {str(k): [float(e) for e in v]
                          for k, v in self.order_sweep.items()},
                "data_length": {str(k): [float(e) for e in v]
                                for k, v in self.data_sweep.items()},
            },
            "controllability": {name: _report_numbers(report)
                                for name, report in self.reports.items()},
            "timings": dict(self.timings),
        }
        for name in self.references:
            out["references"][name] = {
                "limit": float(self.limits[name].error),
                "limit_input": [float(v) for v in self.limits[name].input],
                "controllers": {controller: self.runs[name, controller].summary()
                                for controller in CONTROLLERS},
            }
        return out


def _energy_at(model, matrix, convention, order):
    """Cumulative energy at `order`, None when the spectrum is incomplete."""
    totals = model.total_energy_omega if matrix == "omega" else model.total_energy_y
    if convention == "plain" and not np.isfinite(totals[1]):
        return None
    curve = np.asarray(model.cumulative_energy(matrix, convention))
    return float(curve[order - 1])


def _report_numbers(report):
    numbers = {}
    for field in dataclasses.fields(report):
        value = getattr(report, field.name)
        if isinstance(value, (bool, np.bool_)):
            numbers[field.name] = bool(value)
        elif isinstance(value, (int, np.integer)):
            numbers[field.name] = int(value)
        elif isinstance(value, (float, np.floating)):
            numbers[field.name] = float(value) if math.isfinite(value) else str(value)
        elif isinstance(value, dict) and all(
                isinstance(v, (int, float, np.integer, np.floating)) for v in value.values()):
            numbers[field.name] = {str(k): float(v) for k, v in value.items()}
    return numbers


def _progress(iterable, enabled, desc, total=None):
    if not enabled:
        return iterable
    from tqdm.auto import tqdm

    return tqdm(iterable, desc=desc, total=total, leave=False)


def _mpc_options(config):
    return dict(horizon=config.horizon, u_min=config.u_min, u_max=config.u_max,
                y_min=config.y_min, y_max=config.y_max)


def _dmd_mpc_loop(plant, model, reference, config, progress):
    controller = MPC(model, **_mpc_options(config))
    controller.set_target(reference)
    return _loop(plant, controller, reference, config, progress)


def _loop(plant, controller, reference, config, progress):
    # The violation metric is always taken on the camera window, also for
    # the proxy MPC whose own bounds live on the sensor nodes.  One BLAS
    # thread: the loop's products are small (2500 x 40 at most) and threaded
    # BLAS makes a ~5 ms QP step about three times slower.
    with threadpool_limits(1):
        return closed_loop(plant, controller, steps=config.steps,
                           reference=reference, y_min=config.y_min,
                           y_max=config.y_max, progress=progress)


def _closed_loops(plant, model, proxy, references, limits, config, progress, runs):
    for name in _progress(references, progress, "closed loops"):
        ref = references[name]
        limit = float(limits[name].error)
        runs[name, "dmd-mpc"] = ControllerRun(
            "dmd-mpc", name, _dmd_mpc_loop(plant, model, ref, config, progress),
            limit)
        controller = proxy_mpc(plant, ref, proxy, **_mpc_options(config))
        runs[name, "proxy-mpc"] = ControllerRun(
            "proxy-mpc", name, _loop(plant, controller, ref, config, progress),
            limit)


def run_case_study(config=None, progress=True):
    """Run the paper's case study (Section 4) with the reference setup.

    1. Identification experiment, DMDc fit, validation prediction.
    2. The proxy (36 sensor nodes) experiment and model.
    3. DMD-MPC and proxy MPC closed loops on each reference field.
    4. The controllability limit of each reference and controllability
       reports of the plant and of the model.
    5. Tracking error versus model order and versus data length.

    Parameters
    ----------
    config : CaseStudyConfig, optional
        Settings (default: ``CaseStudyConfig()``, the reference setup).
    progress : bool, optional
        Show progress bars (default True).

    Returns
    -------
    CaseStudyResult

    Examples
    --------
    >>> import dmdctrl as dc
    >>> config = dc.CaseStudyConfig.quick(
    ...     experiment_steps=400, training_pairs=300, hold=5, r=10, s=20,
    ...     references=("sliced",), steps=3, reports=False)
    >>> result = dc.run_case_study(config, progress=False)
    >>> run = result.runs["sliced", "dmd-mpc"]
    >>> bool(run.result.error[-1] < run.result.error[0])
    True
    """
    config = CaseStudyConfig() if config is None else config
    if not isinstance(config, CaseStudyConfig):
        raise TypeError(f"config must be a CaseStudyConfig, got {type(config).__name__}")
    timings = {}
    with _stage(timings, "experiment"):
        plant = HeatPlant2D()
        inputs = random_steps(plant.n_inputs, config.experiment_steps,
                              hold=config.hold, seed=config.seed)
        images = plant.observe(plant.simulate(inputs))
    with _stage(timings, "identification"):
        model, validation_prediction = _identify(plant, images, inputs, config)
    with _stage(timings, "proxy"):
        proxy = proxy_model(plant, steps=config.experiment_steps, hold=config.hold,
                            seed=config.proxy_seed, training_pairs=config.training_pairs)
    with _stage(timings, "limits"):
        gain = plant.steady_state_gain()
        references = {name: reference_field(name, plant.image_shape)
                      for name in config.references}
        limits = {name: steady_state_limit(gain, ref, config.u_min, config.u_max,
                                           config.y_min, config.y_max)
                  for name, ref in references.items()}
    with _stage(timings, "closed_loops"):
        runs = {}
        _closed_loops(plant, model, proxy, references, limits, config, progress,
                      runs)
    with _stage(timings, "reports"):
        reports = {}
        if config.reports:
            reports = {"plant": controllability_report(plant),
                       "model": controllability_report(model)}
    with _stage(timings, "sweeps"):
        order_sweep, data_sweep = _sweeps(plant, images, inputs, config, progress)
    return CaseStudyResult(
        config=config, plant=plant, inputs=inputs, images=images, model=model,
        validation_images=images[config.training_pairs + 1:],
        validation_prediction=validation_prediction, proxy=proxy,
        references=references, limits=limits, runs=runs, reports=reports,
        order_sweep=order_sweep, data_sweep=data_sweep, timings=timings)


@contextlib.contextmanager
def _stage(timings, name):
    """Record the wall-clock time of the block in ``timings[name]``."""
    clock = time.perf_counter()
    yield
    timings[name] = time.perf_counter() - clock


def _identify(plant, images, inputs, config):
    """The DMDc model of the training pairs and its validation prediction."""
    m = config.training_pairs
    # The full spectra give the energy curves in both conventions (the plain
    # one needs every singular value); the sweeps do without.
    model = fit_dmdc(images[:m + 1], inputs[:, :m], r=config.r, s=config.s,
                     dt=plant.dt, full_spectrum=config.full_spectrum)
    # As in the reference scripts, the prediction starts from the projection
    # of the first validation image (the one after the training pairs' last
    # target).
    start = m + 1
    prediction = model.predict(images[start], inputs[:, start:])
    return model, prediction.T.reshape((-1,) + plant.image_shape)


def _sweeps(plant, images, inputs, config, progress):
    """DMD-MPC tracking-error curves versus the order r and the data length m."""
    m = config.training_pairs
    sweep_ref = reference_field(config.sweep_reference, plant.image_shape)
    order_sweep, data_sweep = {}, {}
    for order in _progress(config.orders, progress, "order sweep"):
        swept = fit_dmdc(images[:m + 1], inputs[:, :m], r=order,
                         s=max(config.s, order), dt=plant.dt)
        order_sweep[order] = _dmd_mpc_loop(plant, swept, sweep_ref, config,
                                           False).error
    for length in _progress(config.data_lengths, progress, "data sweep"):
        swept = fit_dmdc(images[:length + 1], inputs[:, :length], r=config.r,
                         s=config.s, dt=plant.dt)
        data_sweep[length] = _dmd_mpc_loop(plant, swept, sweep_ref, config,
                                           False).error
    return order_sweep, data_sweep


def format_table(result):
    """The case study's summary table as Markdown.

    Reference x controller -> final error, ratio to the controllability
    limit, max bound violation, median and max QP solve time.

    Parameters
    ----------
    result : CaseStudyResult

    Returns
    -------
    str

    Examples
    --------
    >>> import dmdctrl as dc
    >>> config = dc.CaseStudyConfig.quick(
    ...     experiment_steps=400, training_pairs=300, hold=5, r=10, s=20,
    ...     references=("sliced",), steps=3, reports=False)
    >>> result = dc.run_case_study(config, progress=False)
    >>> print(dc.format_table(result).splitlines()[0])
    | reference | controller | final error | limit | ratio to limit | max violation | median solve [ms] | max solve [ms] |
    """
    lines = ["| reference | controller | final error | limit | ratio to limit "
             "| max violation | median solve [ms] | max solve [ms] |",
             "|---|---|---:|---:|---:|---:|---:|---:|"]
    for name in result.references:
        for controller in CONTROLLERS:
            run = result.runs[name, controller]
            times = np.asarray(run.result.solve_times) * 1e3
            lines.append(
                f"| {name} | {controller} | {run.final_error:.4f} | {run.limit:.4f} "
                f"| {run.ratio_to_limit:.4f} | {run.max_violation:.4f} "
                f"| {np.median(times):.2f} | {times.max():.2f} |")
    return "\n".join(lines)


def _percent(fraction):
    if fraction is None:
        return "not computed (needs full_spectrum)"
    return f"{100 * fraction:.3f} %"


def _report_markdown(result, numbers):
    ident = numbers["identification"]
    lines = [
        "# dmdctrl case study",
        "",
        "Reproduction of Section 4 of Lu & Zavala, *Image-Based Model Predictive "
        "Control via Dynamic Mode Decomposition*, with the reference setup "
        "(see `results.json` for every number).",
        "",
        "## Identification",
        "",
        f"- DMDc model: r = {ident['r']}, s = {ident['s']}, "
        f"{ident['n_pixels']} pixels, spectral radius {ident['spectral_radius']:.4f}",
        f"- cumulative energy, Omega (s): "
        f"{_percent(ident['energy_omega_squared'])} squared, "
        f"{_percent(ident['energy_omega_plain'])} plain",
        f"- cumulative energy, Y (r): {_percent(ident['energy_y_squared'])} "
        f"squared, {_percent(ident['energy_y_plain'])} plain",
        f"- validation ({ident['validation_steps']} images, open loop): per-step max "
        f"abs error median {ident['validation_max_abs_error_median']:.2e}, "
        f"max {ident['validation_max_abs_error_max']:.2e}",
        f"- proxy model: {numbers['proxy']['states']} states, spectral radius "
        f"{numbers['proxy']['spectral_radius']:.4f}",
        "",
        "## Closed loops",
        "",
        format_table(result),
        "",
        "The limit is the best steady-state error any input within the bounds "
        "can hold on the true plant (`steady_state_limit`).",
    ]
    if result.order_sweep or result.data_sweep:
        lines += ["", f"## Sweeps ({result.config.sweep_reference} reference, "
                      "final error)", ""]
        for label, sweep in (("r", result.order_sweep), ("m", result.data_sweep)):
            for value, curve in sweep.items():
                lines.append(f"- {label} = {value}: {curve[-1]:.4f}")
    lines += ["", "## Timings (s)", ""]
    lines += [f"- {stage}: {seconds:.2f}" for stage, seconds in result.timings.items()]
    return "\n".join(lines) + "\n"


def write_case_study(result, out):
    """Write the figures, ``results.json`` and ``report.md`` of a result.

    All files are written into a hidden temporary sibling of `out`, a
    ``manifest.json`` listing them is written last, and the directory is then
    swapped in: an interrupted run leaves a previous `out` untouched, and a
    finished one leaves exactly its own files (none of an earlier run).
    Nothing is written through symbolic links.

    Parameters
    ----------
    result : CaseStudyResult
        Output of :func:`run_case_study`.
    out : str or pathlib.Path
        Output directory: new, empty, or written by an earlier call (it is
        then replaced as a whole).

    Returns
    -------
    list of pathlib.Path
        The files written, ``manifest.json`` last.

    Raises
    ------
    ValueError
        `out` is empty, a symbolic link, not a directory, or a directory
        holding files that no finished run wrote.

    Examples
    --------
    >>> import tempfile
    >>> import dmdctrl as dc
    >>> config = dc.CaseStudyConfig.quick(
    ...     experiment_steps=400, training_pairs=300, hold=5, r=10, s=20,
    ...     references=("sliced",), steps=3, reports=False)
    >>> result = dc.run_case_study(config, progress=False)
    >>> written = dc.write_case_study(result, tempfile.mkdtemp())
    >>> sorted(path.name for path in written)[-3:]
    ['results.json', 'surface_sliced.png', 'tracking_error_sliced.png']
    >>> written[-1].name
    'manifest.json'
    """
    from . import plotting

    check_output_directory(out)     # fail before drawing anything
    numbers = result.to_dict()
    return write_directory_atomically(
        out, _output_items(result, plotting, numbers),
        description={"config": numbers["config"]})


def _output_items(result, plotting, numbers):
    """``(file name, writer)`` of every output; figures drawn one at a time."""
    for figure, name in _figures(result, plotting):
        yield name, functools.partial(figure.savefig, format="png", dpi=110)
    text = json.dumps(numbers, indent=2).encode("utf-8")
    yield "results.json", lambda handle: handle.write(text)
    report = _report_markdown(result, numbers).encode("utf-8")
    yield "report.md", lambda handle: handle.write(report)


def _figures(result, plotting):
    """``(figure, file name)`` of every figure of a result, drawn one by one."""
    yield from _identification_figures(result, plotting)
    yield from _reference_figures(result, plotting)
    yield from _sweep_figures(result, plotting)


def _identification_figures(result, plotting):
    model, config = result.model, result.config
    heaters = result.plant.heater_positions_in_window
    complete = np.isfinite(model.total_energy_omega[1]) and np.isfinite(
        model.total_energy_y[1])
    figure, _ = plotting.plot_energy(model, max_order=4 * max(model.r, model.s),
                                     convention="both" if complete else "squared")
    yield figure, "energy.png"

    times = [k for k in (1, 200, 400, 600, 800, 998)
             if k < len(result.validation_images)]
    start = config.training_pairs + 1
    figure, _ = plotting.plot_prediction(result.validation_images,
                                         result.validation_prediction,
                                         inputs=result.inputs[:, start:],
                                         times=times, heaters=heaters)
    yield figure, "prediction.png"
    figure, _ = plotting.plot_prediction_error(result.validation_images,
                                               result.validation_prediction)
    yield figure, "prediction_error.png"


def _reference_figures(result, plotting):
    config = result.config
    heaters = result.plant.heater_positions_in_window
    names = list(result.references)
    figure, _ = plotting.plot_fields([result.references[n] for n in names],
                                     titles=names, heaters=heaters)
    yield figure, "references.png"

    for name in names:
        runs = {controller: result.runs[name, controller].result
                for controller in CONTROLLERS}
        finals = {controller: run.images[-1] for controller, run in runs.items()}
        figure, _ = plotting.plot_final_fields(result.references[name], finals,
                                               heaters=heaters)
        yield figure, f"final_{name}.png"
        figure, _ = plotting.plot_tracking_error(runs, limit=result.limits[name])
        yield figure, f"tracking_error_{name}.png"
        figure, _ = plotting.plot_surface_with_bounds(
            runs["dmd-mpc"].images[-1], lower=config.y_min, upper=config.y_max,
            title=f"DMD-MPC, {name}, k = {config.steps}")
        yield figure, f"surface_{name}.png"


def _sweep_figures(result, plotting):
    config = result.config
    sweep_limit = None
    if config.sweep_reference in result.limits:
        sweep_limit = result.limits[config.sweep_reference]
    for label, sweep, parameter in (("order", result.order_sweep, "r"),
                                    ("data", result.data_sweep, "m")):
        if sweep:
            figure, _ = plotting.plot_sweep(list(sweep), list(sweep.values()),
                                            parameter=parameter, limit=sweep_limit)
            yield figure, f"sweep_{label}.png"
