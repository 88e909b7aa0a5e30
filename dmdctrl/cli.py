"""The ``dmdctrl`` command line (also ``python -m dmdctrl``)."""

import argparse
import functools
import pathlib
import sys
import tempfile

__all__ = ["main"]


class _ArgumentParser(argparse.ArgumentParser):
    """Bad arguments: one line on stderr and exit code 2, never a traceback."""

    def error(self, message):
        self.exit(2, f"{self.prog}: error: {message}\n")


def _integer(minimum, maximum=None, why=""):
    """An argparse type: an integer in ``minimum..maximum``, else a one-line error."""
    def parse(text):
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(
                f"expected an integer, got {text!r}") from None
        if value < minimum:
            raise argparse.ArgumentTypeError(f"must be >= {minimum}, got {value}")
        if maximum is not None and value > maximum:
            raise argparse.ArgumentTypeError(
                f"must be <= {maximum}{why}, got {value}")
        return value
    return parse


_non_negative_int, _positive_int = _integer(0), _integer(1)
# Upper limits that keep a run within memory and hours, not days: the plant
# keeps every field (71 x 71 floats, 40 kB, per step), the case study solves
# six QPs (~5 ms each) per closed-loop step.
_plant_steps = _integer(1, 25_000, " (every field and its modal copy are kept: 2 GB)")
_loop_steps = _integer(1, 100_000, " (six QPs per step)")


def _output_directory(parser, path):
    """The directory `path`, created if missing; a one-line error unless writable.

    The writability probe is an anonymous temporary file (``O_EXCL``): it
    cannot write through a link planted in the directory.
    """
    if not path:
        parser.error("--out must name a directory, got ''")
    path = pathlib.Path(path)
    try:
        path.mkdir(parents=True, exist_ok=True)
        with tempfile.TemporaryFile(dir=path):
            pass
    except OSError as error:
        parser.error(f"--out {str(path)!r} is not a writable directory "
                     f"({error.strerror})")
    return path


def _replaceable_directory(parser, path):
    """Check early that the case study can swap its outputs in as `path`."""
    from ._files import check_output_directory

    if not path:
        parser.error("--out must name a directory, got ''")
    try:
        check_output_directory(path)
    except (OSError, ValueError) as error:
        parser.error(f"--out: {error}")
    return pathlib.Path(path)


def _run_plant(args, parser):
    import numpy as np

    from .plant import HeatPlant2D
    from ._files import write_file_atomically
    from .plotting import plot_fields
    from .signals import random_steps

    out = _output_directory(parser, args.out)
    plant = HeatPlant2D()
    u = random_steps(plant.n_inputs, args.steps, hold=50, seed=args.seed)
    images = plant.observe(plant.simulate(u))
    if args.save_images:
        _save_experiment(args.save_images, images, u, parser)
    frames = np.unique(np.linspace(0, args.steps, args.frames + 1).astype(int)[1:])
    figure, _ = plot_fields(images[frames], titles=[f"k = {k}" for k in frames],
                            heaters=plant.heater_positions_in_window)
    figure.suptitle(f"Camera frames of the heated plate (seed {args.seed})")
    target = write_file_atomically(out / "plant_frames.png", functools.partial(
        figure.savefig, format="png", dpi=110))
    print(f"simulated {args.steps} steps of {plant!r}")
    print(f"camera image range [{images.min():.3f}, {images.max():.3f}] scaled "
          f"units; frames saved to {target}")
    return 0


def _run_casestudy(args, parser):
    from .casestudy import (CaseStudyConfig, format_table, run_case_study,
                            write_case_study)
    from .signals import REFERENCE_FIELDS

    out = _replaceable_directory(parser, args.out)
    references = REFERENCE_FIELDS if args.reference == "all" else (args.reference,)
    options = dict(seed=args.seed, references=references, steps=args.steps,
                   reports=not args.no_reports)
    if args.reference != "all":
        options["sweep_reference"] = args.reference
    try:
        config = (CaseStudyConfig.quick(**options) if args.quick
                  else CaseStudyConfig(**options))
    except ValueError as error:
        parser.error(str(error))
    result = run_case_study(config, progress=not args.no_progress)
    written = write_case_study(result, out)
    numbers = result.to_dict()["identification"]
    print(f"DMDc model r = {result.model.r}, s = {result.model.s}: validation "
          f"max-abs error median {numbers['validation_max_abs_error_median']:.2e} "
          f"over {numbers['validation_steps']} images")
    print(format_table(result))
    total = sum(result.timings.values())
    print(f"{len(written)} files written to {out} in {total:.1f} s")
    return 0


def _save_experiment(path, images, u, parser):
    """Write the plant's camera frames to `path` and its inputs next to it."""
    import numpy as np

    from ._files import write_file_atomically
    from .io import write_images

    path = pathlib.Path(path)
    inputs = path.with_name(path.name.rsplit(".", 1)[0] + ".inputs.npy")
    try:
        write_images(path, images)
    except (OSError, ValueError, ImportError) as error:
        parser.error(f"--save-images: {error}")
    write_file_atomically(inputs, functools.partial(np.save, arr=u,
                                                    allow_pickle=False))
    print(f"images {images.shape} written to {path}, inputs {u.shape} to {inputs}")


def _rank(text):
    """--r / --s: an int (rank), a float in (0, 1] (energy) or 'auto'."""
    if text == "auto":
        return text
    try:
        return int(text)
    except ValueError:
        pass
    try:
        return float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"expected an integer rank, an energy in (0, 1] or 'auto', got "
            f"{text!r}") from None


def _frame_range(text):
    """--frames a:b or a:b:c (Python slice syntax, parts may be empty)."""
    parts = text.split(":")
    try:
        if len(parts) not in (2, 3):
            raise ValueError
        return slice(*(int(part) if part else None for part in parts))
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"expected start:stop or start:stop:step, got {text!r}") from None


def _aligned_inputs(u, total, frames, parser):
    """The inputs between the selected frames: (q, m - 1) of a (q, total - 1) record."""
    selected = range(total)[frames]
    if u.shape[1] == len(selected) - 1:
        return u
    if u.shape[1] == total - 1 and selected.step == 1:
        return u[:, selected.start:selected.stop - 1]
    parser.error(f"--inputs has {u.shape[1]} time steps; the {len(selected)} "
                 f"frames selected of {total} need {len(selected) - 1} "
                 f"(or {total - 1} for the whole record with a step-1 --frames)")


def _run_identify(args, parser):
    import numpy as np

    from .dmd import fit_dmdc
    from .io import read_images, read_inputs

    try:
        stack = read_images(args.file, dataset=args.dataset, dtype=np.float64)
        u = read_inputs(args.inputs)
    except (OSError, ValueError, ImportError) as error:
        parser.error(str(error))
    frames = args.frames or slice(None)
    u = _aligned_inputs(u, len(stack), frames, parser)
    images = stack[frames]
    try:
        model = fit_dmdc(images, u, args.r, args.s)
    except (ValueError, TypeError) as error:
        parser.error(str(error))
    # save appends .npz when missing, as NumPy does
    target = args.out if args.out.endswith(".npz") else args.out + ".npz"
    try:
        model.save(args.out)
    except OSError as error:
        parser.error(f"--out {args.out!r}: {error}")
    print(f"DMDc model r = {model.r}, s = {model.s} from {images.shape[0]} "
          f"frames of {images.shape[1]} x {images.shape[2]} and {u.shape[0]} "
          f"inputs; saved to {target}")
    return 0


def _run_robustness(args, parser):
    from ._files import write_file_atomically
    from .robustness import (RobustnessConfig, plot_robustness,
                             run_robustness_study)

    out = _output_directory(parser, args.out)
    options = {} if args.steps is None else dict(steps=args.steps)
    if args.all:
        from .robustness import ALL_SCENARIOS
        options["scenarios"] = ALL_SCENARIOS
    if args.disturbance is not None:
        options["disturbance"] = args.disturbance
    if args.uncertainty_backoff is not None:
        text = args.uncertainty_backoff.strip().lower()
        try:
            options["uncertainty_backoff"] = None if text == "none" else float(text)
        except ValueError:
            parser.error("--uncertainty-backoff must be a non-negative number "
                         f"or 'none', got {args.uncertainty_backoff!r}")
    try:
        config = (RobustnessConfig.quick(**options) if args.quick
                  else RobustnessConfig(**options))
    except ValueError as error:
        parser.error(str(error))
    result = run_robustness_study(config, progress=not args.no_progress)
    print(result.format_table())
    misses = result.missed_targets()
    print("robustness targets (offset-free MPC): "
          + ("all met" if not misses else "missed: " + "; ".join(misses)))
    figure, _ = plot_robustness(result)
    figure_path = write_file_atomically(out / "robustness.png", functools.partial(
        figure.savefig, format="png", dpi=110))
    json_path = write_file_atomically(
        out / "robustness.json",
        lambda handle: handle.write(result.to_json().encode()))
    print(f"figure {figure_path}, numbers {json_path}")
    return 0


def build_parser():
    """The argument parser of the ``dmdctrl`` command.

    Returns
    -------
    argparse.ArgumentParser
    """
    parser = _ArgumentParser(prog="dmdctrl", description=(
        "Image-based model predictive control via dynamic mode decomposition."))
    commands = parser.add_subparsers(dest="command", required=True,
                                     parser_class=_ArgumentParser)
    plant = commands.add_parser(
        "plant", help="simulate the reference plate and save camera frames")
    plant.add_argument("--out", default="dmdctrl-output",
                       help="output directory (default: %(default)s)")
    plant.add_argument("--steps", type=_plant_steps, default=4000,
                       help="simulated steps (default: %(default)s)")
    plant.add_argument("--seed", type=_non_negative_int, default=0,
                       help="seed of the random step excitation (default: %(default)s)")
    plant.add_argument("--frames", type=_positive_int, default=5,
                       help="number of frames in the figure (default: %(default)s)")
    plant.add_argument("--save-images", metavar="PATH",
                       help="also write the camera frames (.zarr, .h5, .tif or "
                            ".npy) and the inputs to PATH's stem + .inputs.npy")
    plant.set_defaults(run=_run_plant)

    identify = commands.add_parser(
        "identify", help="fit a DMDc model to an image file and its inputs")
    identify.add_argument("file", help="images: TIFF, PNG folder/glob, HDF5, "
                                       "zarr, .npy or video")
    identify.add_argument("--inputs", required=True,
                          help="heater commands (q, T) .npy, or a .csv of T rows")
    identify.add_argument("--r", type=_rank, default=None,
                          help="model order: rank, energy or 'auto' "
                               "(default: the energy threshold)")
    identify.add_argument("--s", type=_rank, default=None,
                          help="rank of [X; U] (same conventions as --r)")
    identify.add_argument("--out", default="model.npz",
                          help="model file (default: %(default)s)")
    identify.add_argument("--dataset", default=None,
                          help="array name in an HDF5 file or zarr group")
    identify.add_argument("--frames", type=_frame_range, default=None,
                          help="frame range start:stop[:step]")
    identify.set_defaults(run=_run_identify)

    from .signals import REFERENCE_FIELDS

    study = commands.add_parser(
        "casestudy", help="reproduce the paper's case study (figures, table, JSON)")
    study.add_argument("--out", default="dmdctrl-output",
                       help="output directory (default: %(default)s)")
    study.add_argument("--seed", type=_non_negative_int, default=0,
                       help="seed of the identification experiment (default: %(default)s)")
    study.add_argument("--reference", choices=REFERENCE_FIELDS + ("all",),
                       default="all", help="reference field(s) (default: %(default)s)")
    study.add_argument("--steps", type=_loop_steps, default=30,
                       help="closed-loop steps (default: %(default)s)")
    study.add_argument("--quick", action="store_true",
                       help="skip the model-order and data-length sweeps")
    study.add_argument("--no-reports", action="store_true",
                       help="skip the controllability reports")
    study.add_argument("--no-progress", action="store_true",
                       help="no progress bars")
    study.set_defaults(run=_run_casestudy)

    robust = commands.add_parser(
        "robustness", help="real-camera scenarios: paper MPC vs offset-free MPC")
    robust.add_argument("--out", default="dmdctrl-output",
                        help="output directory (default: %(default)s)")
    robust.add_argument("--quick", action="store_true",
                        help="30 closed-loop steps per run (about 6 s)")
    robust.add_argument("--steps", type=_loop_steps, default=None,
                        help="closed-loop steps (default: 100, 30 with --quick)")
    robust.add_argument("--no-progress", action="store_true",
                        help="no line per run")
    robust.add_argument("--all", action="store_true",
                        help="every mismatch scenario (also "
                             "gains x1.2, conductivity 5 and 7, ambient +-0.1)")
    robust.add_argument("--disturbance", default=None,
                        help="disturbance model of the offset-free MPC's "
                             "filter: combined (the default), input, "
                             "input_gain or output (checked by RobustnessConfig "
                             "against estimation.DISTURBANCE_MODELS)")
    robust.add_argument("--uncertainty-backoff", default=None, metavar="K",
                        help="the filter's uncertainty back-off factor "
                             "(KalmanFilter(uncertainty_backoff=K); default "
                             "RobustnessConfig's, 'none' for no back-off)")
    robust.set_defaults(run=_run_robustness)
    return parser


def main(argv=None):
    """Run the ``dmdctrl`` command.

    Parameters
    ----------
    argv : list of str, optional
        Arguments (default ``sys.argv[1:]``).

    Returns
    -------
    int
        Exit code: 0 on success, 2 on bad arguments, 130 when interrupted
        (Ctrl-C; one line on stderr, no traceback), 1 when out of memory.
    """
    parser = build_parser()
    args = parser.parse_args(sys.argv[1:] if argv is None else argv)
    try:
        return args.run(args, parser)
    except KeyboardInterrupt:
        # A case study interrupted here has not touched --out (its outputs
        # are swapped in only when complete).
        print(f"{parser.prog}: interrupted", file=sys.stderr)
        return 130
    except MemoryError:
        print(f"{parser.prog}: error: out of memory; try fewer --steps",
              file=sys.stderr)
        return 1
