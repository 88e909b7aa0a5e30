"""Benchmark: one DMD-MPC step of the reference case study.

The reference DMD-MPC (r = 40, q = 36, N = 10, all 2 x 2500 x 10 output
bound rows honoured) runs 30 closed-loop steps on the reference plate.  At
the measurements of that run, the same tracking QP is also solved

* by PIQP with every output row (``constraints='all'``, the reference
  formulation),
* by cvxpy with its default solver (problem compiled once with a parameter
  for the initial state, so each step is one re-solve; only a few steps by
  default, it is slow),
* by our controller without the active-set prediction (PIQP on the
  working set at every step),
* by PIQP without any output row: not the same QP, but the cost of the bare
  PIQP solve of this formulation.

Printed: per-step medians (of `--repeats` closed-loop runs for our
controller), worst step, rows and solves per step, ratios, and the largest
objective / input differences against the peers.

BLAS is limited to one thread for that comparison: the products here are
small, and on a loaded two-core machine threaded BLAS only adds contention
(same setting for every solver compared).

First, the threading table (issue 15): the README's loop
``closed_loop(plant, mpc, steps=30)``, median step (``mpc.control``) and
loop time per step, in three settings side by side -- the process's default
BLAS threads on an idle machine, the same with one busy background process
(a CPU-burning child started and stopped here), and pinned (the whole
process at one BLAS thread, as ``OPENBLAS_NUM_THREADS=1`` does) -- each for
the MPC's default ``blas_threads=1`` and for ``blas_threads=None`` (the
caller's threads, the behaviour before).  Target: busy median within 1.3x
of pinned.  Also printed: the cost of entering the threading limit once.

Run: ``PYTHONPATH=. python benchmarks/bench_mpc.py [--reference gaussian]``
"""

import argparse
import contextlib
import multiprocessing
import os
import time

import numpy as np
from threadpoolctl import threadpool_info, threadpool_limits

import dmdctrl as dc
from dmdctrl._threads import limited_blas


def reference_model():
    plant = dc.HeatPlant2D()
    inputs = dc.random_steps(36, 4000, hold=50, seed=0)
    images = plant.observe(plant.simulate(inputs))
    return plant, dc.fit_dmdc(images[:3001], inputs[:, :3000], r=40, s=50)


def cvxpy_tracking_problem(mpc):
    """The tracking QP (hard bounds, all rows) with x_0 as a parameter."""
    import cvxpy as cp

    A, B, C, N = mpc.A, mpc.B, mpc.C, mpc.horizon
    x_s, u_s = mpc.target.x, mpc.target.u
    x0 = cp.Parameter(mpc.n_states)
    x = cp.Variable((mpc.n_states, N + 1))
    u = cp.Variable((mpc.n_inputs, N))
    outputs = C @ x[:, 1:]
    constraints = [x[:, 0] == x0, x[:, 1:] == A @ x[:, :-1] + B @ u,
                   u >= mpc.u_min[:, None], u <= mpc.u_max[:, None],
                   outputs >= mpc.y_min[:, None], outputs <= mpc.y_max[:, None]]
    cost = sum(cp.quad_form(x[:, k] - x_s, mpc.Q) + cp.quad_form(u[:, k] - u_s, mpc.R)
               for k in range(N)) + cp.quad_form(x[:, N] - x_s, mpc.QN)
    return cp.Problem(cp.Minimize(cost), constraints), x0, u


def replay(make_controller, images, steps, repeats=1):
    """Fresh controller(s) fed the recorded measurements at `steps`.

    Returns per-step wall and CPU seconds (medians over `repeats`), the
    objectives, first inputs and solve records of the first repeat.  CPU time is reported
    too because on a loaded machine wall time is mostly waiting for a core.
    """
    walls, cpus = [], []
    for repeat in range(repeats):
        controller = make_controller()
        wall, cpu, objectives, first_inputs, infos = [], [], [], [], []
        for k in steps:
            start, start_cpu = time.perf_counter(), time.process_time()
            first_inputs.append(controller.control(images[k]))
            wall.append(time.perf_counter() - start)
            cpu.append(time.process_time() - start_cpu)
            objectives.append(controller.last.objective)
            infos.append(controller.last)
        walls.append(wall)
        cpus.append(cpu)
        if repeat == 0:
            result = (np.array(objectives), np.array(first_inputs), infos)
    return np.median(walls, axis=0), np.median(cpus, axis=0), *result


def _burn(deadline):
    """The busy background process: spin until `deadline` (time.time())."""
    count = 0
    while time.time() < deadline:
        count += 1


@contextlib.contextmanager
def busy_background(seconds):
    """One CPU-burning child process, for at most `seconds`, stopped on exit."""
    process = multiprocessing.get_context("spawn").Process(
        target=_burn, args=(time.time() + seconds,), daemon=True)
    process.start()
    time.sleep(0.5)                 # let it start burning
    try:
        yield
    finally:
        process.terminate()
        process.join()


def loop_step_times(plant, model, reference, repeats, blas_threads):
    """Median ``control`` time and loop time per step of the README loop."""
    steps, loops = [], []
    for _ in range(repeats):
        mpc = dc.MPC(model, horizon=10, blas_threads=blas_threads)
        mpc.set_target(reference)
        start = time.perf_counter()
        run = dc.closed_loop(plant, mpc, steps=30,
                             blas_threads=blas_threads)
        loops.append((time.perf_counter() - start) / 30)
        steps.extend(run.solve_times)
    return np.median(steps), np.median(loops)


def enter_cost(context, repeats):
    """Median seconds to enter and leave `context()` once."""
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        with context():
            pass
        times.append(time.perf_counter() - start)
    return np.median(times)


def threading_table(plant, model, reference, repeats):
    """Step medians with the process's BLAS threads, busy or not, and pinned."""
    blas = sorted({info["num_threads"] for info in threadpool_info()
                   if info["user_api"] == "blas"})
    print(f"threading: the process's BLAS threads {blas}, {os.cpu_count()} "
          f"cores, load average {os.getloadavg()[0]:.2f}")
    settings = {}
    variants = (("blas_threads=1 (default)", 1), ("blas_threads=None", None))
    for name, threads in variants:
        settings["default threads, idle", name] = loop_step_times(
            plant, model, reference, repeats, threads)
    with busy_background(seconds=600):
        for name, threads in variants:
            settings["default threads, busy", name] = loop_step_times(
                plant, model, reference, repeats, threads)
        with threadpool_limits(1):
            for name, threads in variants:
                settings["pinned, busy", name] = loop_step_times(
                    plant, model, reference, repeats, threads)
    header = f"{'setting':28s}" + "".join(f"{name:>38s}" for name, _ in variants)
    print(header)
    print(f"{'':28s}" + f"{'step ms   loop ms/step':>38s}" * len(variants))
    for setting in ("default threads, idle", "default threads, busy", "pinned, busy"):
        print(f"{setting:28s}" + "".join(
            f"{1e3 * settings[setting, name][0]:>26.2f}{1e3 * settings[setting, name][1]:>12.2f}"
            for name, _ in variants))
    for name, _ in variants:
        ratio = settings["default threads, busy", name][0] / settings["pinned, busy", name][0]
        print(f"{name}: busy / pinned step median {ratio:.2f}x "
              f"({'within' if ratio <= 1.3 else 'NOT within'} 1.3x)")
    ours = enter_cost(lambda: limited_blas(1), 2000)
    fresh = enter_cost(lambda: threadpool_limits(1), 200)
    print(f"entering the limit once: {1e6 * ours:.1f} us (one ThreadpoolController, "
          f".limit), vs {1e6 * fresh:.0f} us for a fresh threadpool_limits(1); "
          f"per step (control + plant step) {2e6 * ours:.1f} us")
    print()


def main(args, plant, model):
    reference = dc.reference_field(args.reference)

    def make(**options):
        def build():
            mpc = dc.MPC(model, horizon=10, **options)
            mpc.set_target(reference)
            return mpc
        return build

    run = dc.closed_loop(plant, make()(), steps=args.steps)
    images, infos = run.images, run.infos
    every = range(args.steps)
    ours, ours_cpu, ours_objective, ours_inputs, _ = replay(make(), images, every,
                                                            args.repeats)
    assert np.allclose(ours_inputs, run.inputs.T, atol=1e-12), "not deterministic"

    peer_steps = np.unique(np.linspace(0, args.steps - 1, args.peer_steps).astype(int))
    piqp_only = dict(active_set_prediction=False)
    working_set, working_set_cpu, _, _, ws_infos = replay(
        make(**piqp_only), images, every, args.repeats)
    floor, floor_cpu, _, _, _ = replay(make(y_min=None, y_max=None, **piqp_only),
                                       images, every, args.repeats)
    all_rows, all_rows_cpu, all_objective, all_inputs, _ = replay(
        make(constraints="all", **piqp_only), images, peer_steps)

    print(f"reference {args.reference!r}: r = {model.r}, q = {model.n_inputs}, "
          f"N = 10, output rows per QP = 2 x {model.n_states_full} x 10")
    print(f"final window error {run.final_error:.4f}, largest bound "
          f"excess on the plant {run.max_violation.max():.4f}")
    print(f"output rows per step (PIQP working set, or the active rows of a "
          f"certified step): median {np.median([i.rows for i in infos]):.0f}"
          f" (max {max(i.rows for i in infos)}), PIQP solves per step "
          f"median {np.median([i.solves for i in infos]):.0f} (max "
          f"{max(i.solves for i in infos)}), set-ups {sum(i.setups for i in infos)}"
          f" in {args.steps} steps, iterations per step median "
          f"{np.median([i.iterations for i in infos]):.0f}")
    print(f"PIQP working set alone: rows per step median "
          f"{np.median([i.rows for i in ws_infos]):.0f} (max "
          f"{max(i.rows for i in ws_infos)}), PIQP solves per step median "
          f"{np.median([i.solves for i in ws_infos]):.0f} (max "
          f"{max(i.solves for i in ws_infos)}), set-ups "
          f"{sum(i.setups for i in ws_infos)}, iterations per step median "
          f"{np.median([i.iterations for i in ws_infos]):.0f}")
    statuses = [info.status for info in infos]
    print(f"steps certified on the predicted active set: "
          f"{statuses.count('ACTIVE_SET_VERIFIED')} of {args.steps}, by PIQP: "
          f"{statuses.count('PIQP_SOLVED')}")
    print(f"largest predicted-bound violation over all rows "
          f"{max(i.max_violation for i in infos):.2e}, relaxed steps "
          f"{sum(i.relaxed for i in infos)}")
    print()
    header = (f"{'solver':38s} {'median ms':>10s} {'worst ms':>9s} {'ratio':>8s}"
              f" {'CPU median':>11s} {'CPU ratio':>10s}")
    print(header)
    print("-" * len(header))
    base, base_cpu = np.median(ours), np.median(ours_cpu)

    def row(name, wall, cpu):
        print(f"{name:38s} {1e3 * np.median(wall):10.2f} {1e3 * wall.max():9.2f} "
              f"{np.median(wall) / base:7.1f}x {1e3 * np.median(cpu):11.2f} "
              f"{np.median(cpu) / base_cpu:9.1f}x")

    row(f"dmdctrl MPC (median of {args.repeats} runs)", ours, ours_cpu)
    row("  same, PIQP working set only", working_set, working_set_cpu)
    row("PIQP, no output rows (not the QP)", floor, floor_cpu)
    row(f"PIQP, all rows ({len(peer_steps)} steps)", all_rows, all_rows_cpu)

    agreement = [("PIQP all rows", peer_steps, all_objective, all_inputs)]
    if args.tight_steps > 0:
        # PIQP's default tolerances leave ~1e-6 in u_0; with tight ones the
        # all-rows solution shows what the exact answer is.
        tight_steps = np.unique(np.linspace(0, args.steps - 1,
                                            args.tight_steps).astype(int))
        tight = dict(eps_abs=1e-12, eps_rel=1e-14, eps_duality_gap_abs=1e-13,
                     eps_duality_gap_rel=1e-14, max_iter=500)
        _, _, tight_objective, tight_inputs, _ = replay(
            make(constraints="all", solver_settings=tight, **piqp_only), images,
            tight_steps)
        agreement.append(("PIQP all rows, tight", tight_steps, tight_objective,
                          tight_inputs))
    if args.cvxpy_steps > 0:
        cvx_steps = np.unique(np.linspace(0, args.steps - 1,
                                          args.cvxpy_steps).astype(int))
        problem, x0, u = cvxpy_tracking_problem(make()())
        mpc = make()()
        cvx_times, cvx_cpu, cvx_objective, cvx_inputs = [], [], [], []
        for k in cvx_steps:
            start, start_cpu = time.perf_counter(), time.process_time()
            x0.value = mpc.project(images[k])
            problem.solve(solver=args.cvxpy_solver)
            cvx_times.append(time.perf_counter() - start)
            cvx_cpu.append(time.process_time() - start_cpu)
            if problem.status != "optimal":
                raise RuntimeError(f"cvxpy status {problem.status} at step {k}")
            cvx_objective.append(problem.value)
            cvx_inputs.append(u.value[:, 0])
        name = problem.solver_stats.solver_name
        row(f"cvxpy {name} ({len(cvx_steps)} steps)", np.array(cvx_times),
            np.array(cvx_cpu))
        agreement.append((f"cvxpy {name}", cvx_steps, np.array(cvx_objective),
                          np.array(cvx_inputs)))
    print()
    for name, steps, objective, inputs in agreement:
        relative = np.abs(objective - ours_objective[steps]) / np.abs(objective)
        print(f"vs {name:20s}: objective max rel diff {relative.max():.1e}, "
              f"u_0 max abs diff {np.abs(inputs - ours_inputs[steps]).max():.1e}")
    print(f"\ntarget: median < 5 ms per step -> wall {1e3 * base:.2f} ms, CPU "
          f"{1e3 * base_cpu:.2f} ms ({'met' if base < 5e-3 else 'NOT met'} in "
          f"wall time)")
    print(f"issue 11 target: nominal median <= 2 ms -> wall {1e3 * base:.2f} ms "
          f"({'met' if base <= 2e-3 else 'NOT met'}), CPU {1e3 * base_cpu:.2f} ms "
          f"({'met' if base_cpu <= 2e-3 else 'NOT met'}); load average "
          f"{os.getloadavg()[0]:.2f} on {os.cpu_count()} cores")


def parse_args():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--reference", default="gaussian",
                        choices=list(dc.REFERENCE_FIELDS))
    parser.add_argument("--steps", type=int, default=30)
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--peer-steps", type=int, default=10,
                        help="steps (evenly spaced) at which the slow peers solve")
    parser.add_argument("--cvxpy-steps", type=int, default=3,
                        help="steps (evenly spaced) solved by cvxpy (slow)")
    parser.add_argument("--tight-steps", type=int, default=2,
                        help="steps re-solved with all rows at tight tolerances")
    parser.add_argument("--cvxpy-solver", default=None,
                        help="cvxpy solver name (default: cvxpy's choice)")
    parser.add_argument("--threading-repeats", type=int, default=3,
                        help="closed loops per threading setting (0: no table)")
    return parser.parse_args()


if __name__ == "__main__":
    arguments = parse_args()
    with threadpool_limits(1):      # the same model, to the bit, as before
        reference_plant, reference_dmdc = reference_model()
    if arguments.threading_repeats > 0:
        threading_table(reference_plant, reference_dmdc,
                        dc.reference_field(arguments.reference),
                        arguments.threading_repeats)
    with threadpool_limits(1):
        main(arguments, reference_plant, reference_dmdc)
