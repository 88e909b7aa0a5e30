"""Benchmark: the output controllability Gramian of the reference plate.

dmdctrl's closed form in the DST-I eigenbasis against a dense discrete
Lyapunov solve (``scipy.linalg.solve_discrete_lyapunov``, Schur based, O(n^3)).

1. The default plate (4761 states, 36 heaters, 2500 window pixels): dmdctrl's
   ``output_controllability_gramian``; checked against an independent
   brute-force sum ``sum_k (C A^k B)(C A^k B)'`` of simulated impulse
   responses (converged: rho(A)^(2K) < 1e-30) and by the Lyapunov residual of
   the state Gramian, applied with the plant's fast solver.
2. The same plate physics on a 41 x 41 grid (1521 states): both methods, same
   run, ratio and agreement; the dense time is extrapolated to 4761 states
   with the O(n^3) law and stated as such (``--full-dense`` runs the real
   4761-state dense solve instead, which takes many minutes).

The generic low-rank Smith iteration (``controllability_gramian_factor``,
what ``method='auto'`` uses for large non-symmetric systems) is timed on the
default plate too, for scale.

3. ``--window-side 50 100``: the window Gramian of bigger plates (the
   reference physics and node spacing, a side x side window, as in
   bench_mpc_stress.larger_plant), each route in its own subprocess for its
   peak RSS (VmHWM): the separable blocked route (default since issue 12)
   against the previous congruence route (two fast transforms of the dense
   (n, n) modal Gramian), with their agreement on a sample of rows.
   Measured (2 cores, load average 1.2-1.3): 2,500 px: 0.66 s / 0.27 GB
   peak against 1.26 s / 0.51 GB; 10,000 px (14,161 states, 0.75 GB
   result): 7.0 s / 1.19 GB against 15.6 s / 4.19 GB (main before the
   change: 11.1-16.0 s / 4.19 GB), relative difference 1.5e-15.

Run: ``PYTHONPATH=. python benchmarks/bench_gramian.py [--repeats 3] [--full-dense]
[--window-side 50 100 [--window-only]]``
"""

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time

import numpy as np
import scipy.linalg

import dmdctrl as dc
from _timing import timed


def relative(x, y):
    return float(np.linalg.norm(x - y) / np.linalg.norm(y))


def coarse_plate(nodes):
    """The reference plate physics on a coarser grid (same domain, alpha, dt).

    Heaters and window are mapped to the nearest nodes of the coarse grid.
    """
    scale = (nodes - 1) / 70
    lines = sorted({int(round(v * scale)) for v in (15, 23, 31, 37, 45, 54)})
    start, stop = int(round(10 * scale)), int(round(60 * scale))
    return dc.HeatPlant2D(grid_shape=nodes, heater_rows=lines, heater_cols=lines,
                          window=((start, stop), (start, stop)))


def dense_output_gramian(plant):
    sys = plant.to_statespace()
    gramian = scipy.linalg.solve_discrete_lyapunov(sys.A, sys.B @ sys.B.T)
    return sys.C @ gramian @ sys.C.T


def brute_force_output_gramian(plant, steps):
    """``sum_{k<steps} (C A^k B)(C A^k B)'`` from simulated unit impulses."""
    blocks = []
    for heater in range(plant.n_inputs):
        u = np.zeros((plant.n_inputs, steps))
        u[heater, 0] = 1.0
        # fields[k + 1] = A^k B e_j: the response to a unit impulse at step 0.
        images = plant.observe(plant.simulate(u))[1:]
        blocks.append(images.reshape(steps, -1))
    stacked = np.concatenate(blocks, axis=0)
    return stacked.T @ stacked


def lyapunov_residual(plant):
    """``||A W A' + B B' - W|| / ||W||`` of the full state Gramian, via DSTs."""
    gramian = dc.controllability_gramian(plant)
    applied = plant.solve(plant.solve(gramian).T)  # A W A' with A = M^-1 symmetric
    inputs = plant.solve(plant.implicit_euler_input_matrix().toarray().T)  # B' (q, n)
    applied += inputs.T @ inputs
    return relative(applied, gramian)


def peak_rss_gb():
    """VmHWM of this process, GB (Linux)."""
    with open("/proc/self/status") as status:
        for line in status:
            if line.startswith("VmHWM:"):
                return int(line.split()[1]) / 2 ** 20
    return float("nan")


def window_child(route, side, out):
    """One route on the larger plate; its time, peak RSS and sampled rows to `out`."""
    from bench_mpc_stress import larger_plant
    from dmdctrl.analysis import gramians

    plant = larger_plant(side)
    modal = plant.modal_form()
    base = peak_rss_gb()
    start = time.perf_counter()
    if route == "separable":
        gramian = dc.output_controllability_gramian(plant)
    else:
        gramian = gramians._modal_gramian_of(modal, "c", None, True, separable=False)
    elapsed = time.perf_counter() - start
    np.save(out + ".npy", gramian[::97])
    with open(out, "w") as handle:
        json.dump({"time": elapsed, "peak": peak_rss_gb(), "base": base,
                   "states": plant.n_states, "result": gramian.nbytes / 2 ** 30},
                  handle)


def window_scaling(sides):
    print("\nwindow Gramian of bigger plates (one subprocess per route; peak = VmHWM,"
          " 'before' = the plant and modal form alone)")
    for side in sides:
        results = {}
        with tempfile.TemporaryDirectory() as folder:
            for route in ("separable", "congruence"):
                out = os.path.join(folder, route)
                subprocess.run([sys.executable, __file__, "--child", route, str(side),
                                out], check=True)
                with open(out) as handle:
                    results[route] = json.load(handle)
                results[route]["rows"] = np.load(out + ".npy")
        new, old = results["separable"], results["congruence"]
        print(f"  {side * side:7d} pixels, {new['states']} states, result "
              f"{new['result']:.2f} GB:")
        for name, row in (("separable blocked (now)", new), ("congruence (before)", old)):
            print(f"    {name:24s} {row['time']:7.2f} s, peak RSS {row['peak']:5.2f} GB"
                  f" (before the call {row['base']:4.2f} GB)")
        print(f"    ratio before / now: time {old['time'] / new['time']:5.1f}x, peak "
              f"{old['peak'] / new['peak']:4.1f}x; relative difference "
              f"{relative(new['rows'], old['rows']):.1e}")


def main():
    if len(sys.argv) > 1 and sys.argv[1] == "--child":
        window_child(sys.argv[2], int(sys.argv[3]), sys.argv[4])
        return
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--coarse-nodes", type=int, default=41)
    parser.add_argument("--skip-smith", action="store_true",
                        help="skip the generic low-rank Smith iteration")
    parser.add_argument("--full-dense", action="store_true",
                        help="also run the dense solve on the 4761-state plate")
    parser.add_argument("--window-side", type=int, nargs="*", default=[],
                        help="window sides of the bigger-plate section (e.g. 50 100)")
    parser.add_argument("--window-only", action="store_true",
                        help="run only the bigger-plate section")
    args = parser.parse_args()
    if args.window_only:
        window_scaling(args.window_side)
        return

    plant = dc.HeatPlant2D()
    print(f"default plate: {plant.n_states} states, {plant.n_inputs} inputs, "
          f"{np.prod(plant.image_shape)} outputs; median of {args.repeats} runs")
    gramian, ours, _ = timed(lambda: dc.output_controllability_gramian(plant), args.repeats)
    print(f"  dmdctrl modal closed form (C W C', 2500 x 2500): {ours:8.3f} s")

    radius = 1.0 / plant.operator_eigenvalues().min()
    steps = int(np.ceil(np.log(1e-30) / (2 * np.log(radius))))
    start = time.perf_counter()
    brute = brute_force_output_gramian(plant, steps)
    brute_time = time.perf_counter() - start
    print(f"  brute-force impulse-response sum ({steps} steps):    {brute_time:8.3f} s,"
          f" relative difference {relative(gramian, brute):.2e}")
    print(f"  Lyapunov residual of the 4761 x 4761 state Gramian: "
          f"{lyapunov_residual(plant):.2e}")
    if not args.skip_smith:
        factor, smith, _ = timed(lambda: dc.controllability_gramian_factor(plant), 1)
        rows = plant.output_matrix() @ factor
        print(f"  dmdctrl low-rank Smith factor (rank {factor.shape[1]}, generic "
              f"path, 1 run): {smith:8.3f} s, relative difference "
              f"{relative(rows @ rows.T, gramian):.2e}")

    coarse = coarse_plate(args.coarse_nodes)
    print(f"\ncoarse plate {coarse.grid_shape}: {coarse.n_states} states, "
          f"{coarse.n_inputs} inputs, {np.prod(coarse.image_shape)} outputs")
    modal, ours_coarse, _ = timed(
        lambda: dc.output_controllability_gramian(coarse), args.repeats)
    dense, dense_coarse, _ = timed(lambda: dense_output_gramian(coarse), args.repeats)
    print(f"  dmdctrl modal closed form:                    {ours_coarse:8.3f} s")
    print(f"  scipy solve_discrete_lyapunov (dense):        {dense_coarse:8.3f} s")
    print(f"  ratio dense / dmdctrl: {dense_coarse / ours_coarse:8.1f}x, relative "
          f"difference {relative(modal, dense):.2e}")

    extrapolated = dense_coarse * (plant.n_states / coarse.n_states) ** 3
    print(f"\ndense solve on {plant.n_states} states, EXTRAPOLATED from "
          f"{coarse.n_states} states by the O(n^3) law: {extrapolated:8.1f} s")
    print(f"  extrapolated ratio dense / dmdctrl on the default plate: "
          f"{extrapolated / ours:8.1f}x")
    if args.full_dense:
        start = time.perf_counter()
        dense_full = dense_output_gramian(plant)
        elapsed = time.perf_counter() - start
        print(f"  measured dense solve on {plant.n_states} states: {elapsed:8.1f} s, "
              f"ratio {elapsed / ours:8.1f}x, relative difference "
              f"{relative(gramian, dense_full):.2e}")
    if args.window_side:
        window_scaling(args.window_side)


if __name__ == "__main__":
    main()
