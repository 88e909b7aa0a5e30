"""Benchmark: the MPC step where it used to stall (issue 11).

Scenarios on the reference model (r = 40, q = 36, 50 x 50 pixels), each a
closed loop on the reference plate under the README's controller
(``MPC(model, horizon=N)``):

* ``nominal``: the README loop (Gaussian target, zero initial field),
* ``target on bound``: ``set_target(zeros)`` (hold the plate at ambient,
  every pixel's target on its lower bound) from the zero field,
* ``hot start``: the Gaussian target from a plate at 1.2 everywhere (above
  ``y_max = 1``: the soft QP is needed for the first steps),
* ``noise 0.01`` / ``noise 0.03``: the README loop with Gaussian camera
  noise of that standard deviation (seeded),
* ``unstable``: the model's ``A`` scaled to spectral radius 1.02 (as a
  ``control.StateSpace``; the plant stays the reference plate),
* ``horizon 20`` / ``horizon 40``: the README loop with longer horizons,
* larger images: the reference physics on a bigger plate (same node
  spacing, the reference's 6 x 6 heaters spread over the window), from the
  zero field and from a hot start: 100 x 100 pixels by default, also
  160 x 160 and 256 x 256 with ``--full`` (or ``--sides 100,160,256``).
  The model's orders scale with the window's side (:func:`larger_model`:
  r = 80 / 128 / 205); the reference's r = 40 rings below ambient there.

The controller under test is ``MPC(model, horizon=N, method=METHOD)``,
``--method working_set`` (default, as ``MPC``: the certified prediction,
PIQP on a working set, the dual method for hot and large-image steps),
``dual_active_set`` (the dual active-set method for every step) or
``interior_point`` (the certified prediction, else a primal-dual
interior-point method on the multistage QP; the default was
``dual_active_set`` before 2026-12-24, so the theory page's earlier runs
without ``--method`` are of the dual method), with
``--hot-start-method`` ``dual_active_set`` (default, as ``MPC``) or ``piqp``
for the working set's hot-start steps (``MPC(hot_start_method=...)``).

Per scenario: median and worst step time (``mpc.control``, its own timer),
peak traced memory of a step (tracemalloc, in a replay of the recorded
measurements on a fresh controller, so that tracing does not distort the
timings), the largest number of rows and of PIQP solves per step, the
statuses, the largest number of iterations (PIQP's, or the dual method's
pivots), and the agreement with the peer -- PIQP with every output row
(``constraints='all'``, no prediction), the reference formulation -- on a
few steps (``--quick``: 2, default: 3, ``--full``: every step): the largest
relative objective difference (target 1e-8; objectives below 1 compared
absolutely), and the peer's median step time as a ratio to ours.  At the
larger images the peer is checked on the first and last step only
(``--peer-cap``: skipped when one peer step would take longer, estimated
from its measured steps: at most about 160 us per row from the zero field
-- measured 3.5 s at 10,000 pixels with r = 80, 58 s at 65,536 with r = 40
-- and from a hot start growing with the pixels and the cube of r as well,
its soft QP a slack per violated row: 31 s at 10,000 pixels with r = 40,
261 s with r = 80, more than 15 minutes at 65,536; ``--peer-cap 600``
checks the 10,000-pixel hot start).

Where that PIQP step would be too slow, the peer is the multistage
interior-point method with every row (``method='interior_point',
active_set_prediction=False``; estimated at 1.5 ns times ``N p r^2``, it
checks the 25,600- and 65,536-pixel runs), marked in the statuses.

An address-space cap (``--memory-cap``, GB, default 8) turns a runaway step
into a reported ``MemoryError`` instead of swapping the machine.  It holds
while the scenarios run, not while the larger plates are simulated and
identified (at 256 x 256 pixels the 4,000 images alone are 2.3 GB) nor
while the peer runs (the reference, not the controller measured: the
all-rows interior point of the 65,536-pixel hot start needs 4.3 GB of
address space, and under the cap it failed after the scenario); below
1 GB it is refused (measured at 0.3 GB: OpenBLAS's buffers do not fit and a
LAPACK call hangs instead of failing).  A peer that fails anyway is marked
in the statuses.

``--only NAME[,NAME]`` runs only the scenarios whose name contains one of
the given texts (e.g. ``--only hot`` or ``--only "nominal,10,000 px"``).

``--repeats K`` runs each scenario K times (the loop once, its recorded
measurements replayed on K - 1 fresh controllers: the same steps): the
median column is the median of the K runs' medians, the worst the worst
step of all, and the statuses give the medians' range.  On a machine
whose speed drifts within minutes one run's median can be 50 % off
another's.

The machine's own speed is printed before the scenarios and after them
(:func:`machine_speed`: the kernels the large steps are made of, timed on
seeded data).  On a shared machine it drifts by 30-50 % within an hour;
two runs' step times compare only as far as their kernels' times agree.

Run: ``PYTHONPATH=. python benchmarks/bench_mpc_stress.py [--quick|--full]``
"""

import argparse
import contextlib
import re
import resource
import time
import tracemalloc

import control
import numpy as np

import dmdctrl as dc


def reference_model(plant, r=40, s=50):
    """The reference identification (r = 40, s = 50 on 50 x 50 pixels)."""
    inputs = dc.random_steps(plant.n_inputs, 4000, hold=50, seed=0)
    images = plant.observe(plant.simulate(inputs))
    return dc.fit_dmdc(images[:3001], inputs[:, :3000], r=r, s=s)


def larger_model(plant, side):
    """The reference identification with its orders scaled with the
    window's side, ``r = 40 side / 50``, ``s = 50 side / 50``.

    With the reference's r = 40 on a larger window the heaters' responses
    ring below ambient (at the horizon, 10 steps, the lowest pixel of the
    worst heater's unit-step response is -3.6 % of its peak at 100 x 100
    pixels, -12 % at 160 x 160, -25 % at 256 x 256; the reference model's
    -0.4 %): at 160 x 160 five heaters then cool the plate in their first
    step, the loop from the zero field never heats (no input at all is the
    optimum: any input dips pixels below the ambient lower bound), and
    the first steps churn through thousands of nearly parallel rows held at
    that bound.  Scaled (r = 80, 128, 205), it is -0.16 %, -0.14 % and
    -0.02 %, and the loops from the zero field heat: every step certified
    at 10,000 and 25,600 pixels (measured: 5.4 / 7.7 ms median).
    """
    scale = side / 50
    return reference_model(plant, r=round(40 * scale), s=round(50 * scale))


def heater_undershoot(model, steps=10):
    """The lowest pixel of the worst heater's unit-step response after
    `steps` steps, relative to that response's peak (0 for none below
    ambient)."""
    A, B, C = (np.asarray(matrix) for matrix in (model.A, model.B, model.basis))
    x = np.zeros_like(B)
    for _ in range(steps):
        x = A @ x + B
    response = C @ x
    return float(min(0.0, (response.min(axis=0) / response.max(axis=0)).min()))


def larger_plant(pixels_per_side):
    """The reference physics on a bigger plate: same spacing (40 / 70), the
    window 10 nodes from the edge, the reference's 6 x 6 heaters spread over
    the window as in the reference (5 nodes in from its edges)."""
    nodes = pixels_per_side + 21
    lattice = np.linspace(15, nodes - 17, 6).round().astype(int)
    return dc.HeatPlant2D(grid_shape=nodes, length=40.0 / 70 * (nodes - 1),
                          heater_rows=lattice, heater_cols=lattice,
                          window=((10, 10 + pixels_per_side),) * 2)


def closed_loop_measurements(plant, mpc, steps, x0, noise):
    """Run the loop; return the measurements, step times and records."""
    rng = np.random.default_rng(0)
    x = np.zeros(plant.grid_shape) if x0 is None else np.array(x0, dtype=float)
    measurements, times, infos = [], [], []
    for _ in range(steps):
        image = plant.observe(x)
        if noise:
            image = image + noise * rng.standard_normal(image.shape)
        y = image.ravel() if mpc.image_shape is None else image
        u = mpc.control(y)
        measurements.append(y)
        times.append(mpc.last.solve_time)
        infos.append(mpc.last)
        x = plant.step(x, u)
    return measurements, np.array(times), infos


def only_texts(only):
    """The texts of ``--only``: split at commas, but not at a thousands
    separator ("nominal,10,000 px hot" is "nominal" and "10,000 px hot")."""
    return [text for text in re.split(r",(?!\d{3}(?:\D|$))", only) if text]


def replayed_times(make, measurements):
    """Step times of the recorded measurements replayed on a fresh MPC (the
    same steps: the loop is deterministic)."""
    mpc = make()
    times = []
    for y in measurements:
        mpc.control(y)
        times.append(mpc.last.solve_time)
    return np.array(times)


def peak_memory(make, measurements):
    """Largest traced allocation peak of one step, replayed on a fresh MPC."""
    mpc = make()
    peaks = []
    tracemalloc.start()
    try:
        for y in measurements:
            tracemalloc.reset_peak()
            mpc.control(y)
            peaks.append(tracemalloc.get_traced_memory()[1])
    finally:
        tracemalloc.stop()
    return max(peaks) / 2**20


def agreement(make_peer, measurements, infos, which):
    """Largest relative objective difference to all-rows PIQP, and its time."""
    peer = make_peer()
    worst, times = 0.0, []
    for k in which:
        peer.control(measurements[k])
        times.append(peer.last.solve_time)
        ours, theirs = infos[k].objective, peer.last.objective
        # Relative, with objectives below 1 compared absolutely (held at
        # ambient the cost is ~1e-11, below PIQP's own accuracy).
        worst = max(worst, abs(ours - theirs) / max(abs(theirs), 1.0))
    return worst, float(np.median(times))


def scenario(name, plant, model, args, *, reference, horizon=10, x0=None,
             noise=0.0, large=False):
    if args.only and not any(text in name for text in only_texts(args.only)):
        return
    def make(**options):
        mpc = dc.MPC(model, horizon=horizon, **options)
        mpc.set_target(reference)
        return mpc

    ours = dict(method=args.method, hot_start_method=args.hot_start_method)
    start = time.perf_counter()
    try:
        measurements, times, infos = closed_loop_measurements(
            plant, make(**ours), args.steps, x0, noise)
        runs = [times] + [replayed_times(lambda: make(**ours), measurements)
                          for _ in range(args.repeats - 1)]
        peak = peak_memory(lambda: make(**ours), measurements)
    except MemoryError:
        print(f"{name:18s} MemoryError under the {args.memory_cap:g} GB cap "
              f"after {time.perf_counter() - start:.1f} s")
        return
    count = len(times)
    which = (range(count) if args.full and not large else
             sorted({0, 1, count - 1} if not (args.quick or large)
                    else {0, count - 1}))
    pixels = int(np.prod(plant.image_shape))
    rows = 2 * pixels * horizon
    difference = peer_time = np.nan
    order = np.asarray(model.A).shape[0]
    estimate = 1.6e-4 * rows * (max(1.0, pixels / 1e4) * (order / 40) ** 3
                                if x0 is not None else 1.0)
    peer = None
    if not large or estimate <= args.peer_cap:
        peer = "piqp", dict(constraints="all", active_set_prediction=False)
    elif 1.5e-9 * horizon * pixels * order ** 2 <= args.peer_cap:
        # PIQP too slow: the multistage interior point with every row
        # (none of the working set's or the dual method's code; measured
        # 1.4 s a hot step at 10,000 pixels, 28 s at 65,536).
        peer = "interior point", dict(method="interior_point",
                                      active_set_prediction=False)
    peer_failed = False
    if peer is not None:
        # (The cap guards the controller measured, not the reference: the
        # interior point with every row of the 65,536-pixel hot start needs
        # 4.3 GB of address space on its own.)
        with memory_cap(None):
            try:
                difference, peer_time = agreement(
                    lambda: make(**peer[1]), measurements, infos, which)
            except MemoryError:
                peer_failed = True
    statuses = sorted({info.status + ("/relaxed" if info.relaxed else "")
                       for info in infos})
    medians = [float(np.median(run)) for run in runs]
    median, worst = float(np.median(medians)), max(run.max() for run in runs)
    if len(runs) > 1:
        statuses.append(f"(medians {1e3 * min(medians):.2f}-"
                        f"{1e3 * max(medians):.2f} ms in {len(runs)} runs)")
    if peer is not None and (peer[0] != "piqp" or peer_failed):
        statuses.append(f"(peer: {peer[0]}"
                        + (": MemoryError)" if peer_failed else ")"))
    print(f"{name:18s} {1e3 * median:9.2f} {1e3 * worst:9.1f} "
          f"{peak:8.1f} {max(i.rows for i in infos):7d} "
          f"{max(i.solves for i in infos):6d} "
          f"{max(i.iterations for i in infos):6d} {difference:9.1e} "
          f"{1e3 * peer_time:9.0f} {peer_time / median:8.0f}x  "
          f"{', '.join(statuses)}")


def machine_speed(repeats=25, warm=5):
    """Median times (ms) of the kernels a large step is made of, on seeded
    data: a matrix-vector product with the 65,536 x 205 ``C'`` in double
    precision (the projection ``C^+ y``), one with 10 states in single
    precision (a check's outputs), and a gather of 20,000 of its rows --
    one thread each, as the step's; each run `warm` times first (its
    output's pages faulted in)."""
    from dmdctrl._threads import limited_blas
    rng = np.random.default_rng(0)
    rows = rng.standard_normal((205, 65536))
    single = rows.astype(np.float32)
    y = rng.standard_normal(65536)
    states = rng.standard_normal((10, 205)).astype(np.float32)
    index = np.sort(rng.choice(65536, 20000, replace=False))
    table = np.ascontiguousarray(single.T)
    kernels = {"C'y (double)": lambda: rows @ y,
               "X C' (single, 10 states)": lambda: states @ single,
               "gather 20,000 rows": lambda: table[index]}
    times = {}
    with limited_blas(1):
        for name, kernel in kernels.items():
            for _ in range(warm):
                kernel()
            runs = []
            for _ in range(repeats):
                start = time.perf_counter()
                kernel()
                runs.append(time.perf_counter() - start)
            times[name] = 1e3 * float(np.median(runs))
    return times


def print_machine_speed(when):
    print(f"machine speed ({when}): " + ", ".join(
        f"{name} {ms:.2f} ms" for name, ms in machine_speed().items()))


@contextlib.contextmanager
def memory_cap(gigabytes):
    """The address-space cap (soft limit; 0: none added; None: lifted to
    the hard limit) while the block runs."""
    soft, hard = resource.getrlimit(resource.RLIMIT_AS)
    if gigabytes is None:
        resource.setrlimit(resource.RLIMIT_AS, (hard, hard))
    elif gigabytes:
        cap = int(gigabytes * 2**30)
        resource.setrlimit(resource.RLIMIT_AS, (
            cap if hard == resource.RLIM_INFINITY else min(cap, hard), hard))
    try:
        yield
    finally:
        resource.setrlimit(resource.RLIMIT_AS, (soft, hard))


def unstable_model(model, radius=1.02):
    A = np.asarray(model.A)
    scale = radius / max(abs(np.linalg.eigvals(A)))
    return control.ss(scale * A, model.B, model.basis, 0, 1.0)


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    mode = parser.add_mutually_exclusive_group()
    mode.add_argument("--quick", action="store_true",
                      help="8 steps per scenario, 2 peer checks, no horizon 40")
    mode.add_argument("--full", action="store_true",
                      help="30 steps, every step checked, larger images")
    parser.add_argument("--steps", type=int, default=None)
    parser.add_argument("--memory-cap", type=float, default=8.0,
                        help="address-space cap in GB (0: none)")
    parser.add_argument("--method", default="working_set",
                        choices=["dual_active_set", "working_set",
                                 "interior_point"])
    parser.add_argument("--hot-start-method", default="dual_active_set",
                        choices=["piqp", "dual_active_set"],
                        help="the working set's hot-start steps (MPC's "
                        "hot_start_method)")
    parser.add_argument("--sides", default=None,
                        help="larger images, comma-separated sides "
                        "(default 100; --full 100,160,256; --quick none)")
    parser.add_argument("--large-only", action="store_true",
                        help="only the larger images")
    parser.add_argument("--only", default=None,
                        help="comma-separated texts: run only the scenarios "
                        "whose name contains one of them (horizon 40 then "
                        "also with --quick)")
    parser.add_argument("--repeats", type=int, default=1,
                        help="runs of each scenario (the recorded "
                        "measurements replayed on fresh controllers): the "
                        "median of their medians, the worst of every step")
    parser.add_argument("--peer-cap", type=float, default=60.0,
                        help="skip the all-rows peer at a larger image when "
                        "its step would take longer (s, estimated)")
    args = parser.parse_args()
    if args.repeats < 1:
        parser.error(f"--repeats must be at least 1, got {args.repeats}")
    if 0 < args.memory_cap < 1:
        parser.error(f"--memory-cap must be 0 (none) or at least 1 GB, got "
                     f"{args.memory_cap:g}")
    if args.steps is None:
        args.steps = 8 if args.quick else 30 if args.full else 15
    sides = (args.sides if args.sides is not None else
             "" if args.quick else "100,160,256" if args.full else "100")
    sides = [int(text) for text in sides.split(",") if text]
    if any(side < 50 for side in sides):
        # (Larger windows of the reference physics: a smaller one has no
        # room for the reference's heaters.)
        parser.error(f"--sides: each side at least 50 pixels (the reference "
                     f"window), got {sides}; '' runs none")
    import os
    print(f"load average {os.getloadavg()[0]:.2f}, {args.steps} steps per "
          f"scenario, method={args.method!r}, hot_start_method="
          f"{args.hot_start_method!r}; peer: PIQP with every output row "
          "(constraints='all')")
    print_machine_speed("before")
    plant = dc.HeatPlant2D()
    model = reference_model(plant)
    gaussian = dc.gaussian_field()
    print(f"{'scenario':18s} {'median ms':>9s} {'worst ms':>9s} {'peak MB':>8s} "
          f"{'rows':>7s} {'solves':>6s} {'iters':>6s} {'obj diff':>9s} "
          f"{'peer ms':>9s} "
          f"{'peer/us':>9s}  statuses")
    hot = np.full(plant.grid_shape, 1.2)
    hot[[0, -1]] = hot[:, [0, -1]] = 0.0          # the Dirichlet edge stays 0
    runs = [("nominal", dict(reference=gaussian)),
            ("target on bound", dict(reference=np.zeros((50, 50)))),
            ("hot start", dict(reference=gaussian, x0=hot)),
            ("noise 0.01", dict(reference=gaussian, noise=0.01)),
            ("noise 0.03", dict(reference=gaussian, noise=0.03)),
            ("horizon 20", dict(reference=gaussian, horizon=20))]
    if not args.quick or args.only is not None:
        runs.append(("horizon 40", dict(reference=gaussian, horizon=40)))
    runs.append(("unstable", dict(model=unstable_model(model),
                                  reference=gaussian.ravel())))
    for name, options in runs if not args.large_only else ():
        options = dict(options)
        with memory_cap(args.memory_cap):
            scenario(name, plant, options.pop("model", model), args, **options)
    for side in sides:
        label = f"{side * side:,} px"
        if args.only and not any(text in label for text in
                                 only_texts(args.only)):
            continue                      # (the fit alone takes seconds)
        big = larger_plant(side)
        big_model = larger_model(big, side)
        print(f"{label}: model r = {big_model.r}, s = {big_model.s}, heater "
              f"undershoot at the horizon {100 * heater_undershoot(big_model):.2f} %")
        big_hot = np.zeros(big.grid_shape)
        big_hot[1:-1, 1:-1] = 1.2
        # The reference's Gaussian, its width scaled with the image.
        big_target = dc.gaussian_field((side, side),
                                       decay=1e-3 * (50 / side) ** 2)
        with memory_cap(args.memory_cap):
            scenario(label, big, big_model, args, reference=big_target,
                     large=True)
            scenario(label + " hot", big, big_model, args,
                     reference=big_target, x0=big_hot, large=True)
    print_machine_speed("after")


if __name__ == "__main__":
    main()
