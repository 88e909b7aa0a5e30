"""Benchmark: one streaming update (:meth:`dmdctrl.DMDcModel.update`) against refits.

The reference plate physics on a bigger grid (same node spacing, 36 heaters,
a 256 x 256 camera window: n = 65,536 pixels; ``--quick``: 64 x 64).  A
:class:`dmdctrl.StreamingDMDc` (r = 40, s = 50, ``buffer_rank`` 10) is fed
the first ``M0`` frames, then one 50-frame segment; the update is timed and
compared with what a user without streaming does after 50 new frames:

- refit :func:`dmdctrl.fit_dmdc` on all frames (default 'auto' and 'exact');
- refit PyDMD's ``DMDc(svd_rank=40, svd_rank_omega=50)`` on all frames (the
  obvious peer: PyDMD has no streaming DMDc);
- online DMD as published (Zhang, Rowley, Deem and Cattafesta 2019,
  Algorithm 1, with the inputs appended to the state, ``z = [x; u]``): a
  rank-one (Sherman-Morrison) update of the full ``n x (n + q)`` operator and
  the ``(n + q)^2`` inverse Gram matrix per frame, ``O(n^2)`` time and
  memory.  At 65,536 pixels its matrices alone would take 34 GB, so it runs
  at ``--online-side`` (default 48 x 48 pixels) and its 65,536-pixel cost
  is extrapolated by ``n^2`` (labelled as such).

Printed: wall and CPU (``process_time``) seconds, ratios (peer / update)
and the peak traced memory
(tracemalloc: NumPy's allocations) of each, the agreement of the updated
model with the exact batch fit of the same frames (Markov parameters), and
the machine load.  Target of issue 12: one 50-frame update at 65,536 pixels
<= 0.5 s.

Everything runs with ``--blas-threads`` BLAS threads (default 1: on a
shared, loaded 2-core machine two OpenBLAS threads spin against other
processes and make a thin QR 20x slower; 0 keeps the library default).

Run: ``python benchmarks/bench_streaming.py [--quick] [--repeats N]
[--blas-threads N]`` (``--quick``: a smoke run in well under a minute).
"""

import argparse
import os
import time
import tracemalloc
import warnings

import numpy as np

import dmdctrl as dc
from dmdctrl._threads import limited_blas
from _timing import timed

R, S, BUFFER, SEGMENT = 40, 50, 10, 50


def larger_plant(pixels_per_side):
    """The reference physics on a bigger plate (as bench_mpc_stress.py): same
    node spacing, the window 10 nodes from the edge, 6 x 6 heaters."""
    nodes = pixels_per_side + 21
    lattice = np.linspace(15, nodes - 17, 6).round().astype(int)
    return dc.HeatPlant2D(grid_shape=nodes, length=40.0 / 70 * (nodes - 1),
                          heater_rows=lattice, heater_cols=lattice,
                          window=((10, 10 + pixels_per_side),) * 2)


def recording(side, frames, seed=0):
    plant = larger_plant(side)
    inputs = dc.random_steps(plant.n_inputs, frames - 1, hold=50, seed=seed)
    return plant.observe(plant.simulate(inputs)), inputs


def traced(function):
    """``(result, peak MB, seconds)`` of one call: NumPy's allocations
    traced (tracemalloc's overhead is per allocation: negligible for these
    few large arrays)."""
    tracemalloc.start()
    try:
        tracemalloc.reset_peak()
        start, cpu = time.perf_counter(), time.process_time()
        result = function()
        seconds = time.perf_counter() - start
        cpu = time.process_time() - cpu
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    return result, peak / 2**20, seconds, cpu


def relative_difference(a, b):
    return float(np.abs(a - b).max() / np.abs(b).max())


def pydmd_refit(images, inputs):
    from pydmd import DMDc

    snapshots = images.reshape(images.shape[0], -1).T
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return DMDc(svd_rank=R, svd_rank_omega=S).fit(snapshots, inputs)


class OnlineDMDc:
    """Online DMD (Zhang et al. 2019, Algorithm 1) on ``z = [x; u]``.

    ``A_k = Y_k Z_k^+`` (``n x (n + q)``, holding ``[A B]``) and ``P_k =
    (Z_k Z_k')^-1`` by the Sherman-Morrison update per snapshot pair; the
    initial ``P`` is the regularised inverse of the first pairs' Gram matrix
    (their recursive least squares start, as fewer pairs than ``n + q``).
    """

    def __init__(self, Z, Y, delta=1e-6):
        gram = Z @ Z.T
        gram[np.diag_indices_from(gram)] += delta * np.trace(gram) / len(gram)
        self.P = np.linalg.inv(gram)
        self.A = (Y @ Z.T) @ self.P

    def update(self, z, y):
        Pz = self.P @ z
        gamma = 1.0 / (1.0 + z @ Pz)
        self.A += gamma * np.outer(y - self.A @ z, Pz)
        self.P -= gamma * np.outer(Pz, Pz)


def online_peer(side, repeats):
    """Per-50-frame time and peak memory of online DMD at ``side**2`` pixels."""
    images, inputs = recording(side, 300 + SEGMENT + 1, seed=1)
    D = images.reshape(images.shape[0], -1).T
    Z = np.vstack([D[:, :-1], inputs])
    online, init_peak, _, _ = traced(lambda: OnlineDMDc(Z[:, :300], D[:, 1:301]))

    def segment():
        for k in range(300, 300 + SEGMENT):
            online.update(Z[:, k], D[:, k + 1])

    _, median, _ = timed(segment, repeats)
    _, peak, _, _ = traced(segment)
    state = (online.A.nbytes + online.P.nbytes) / 2**20
    return D.shape[0], median, max(peak, init_peak), state


def main(quick=False, repeats=5, online_side=48):
    side, first = (64, 600) if quick else (256, 1000)
    online_side = min(online_side, 32) if quick else online_side
    load = ", ".join(f"{v:.1f}" for v in os.getloadavg())
    print(f"streaming DMDc: {side} x {side} = {side * side:,} pixels, 36 inputs, "
          f"r = {R}, s = {S}, buffer_rank = {BUFFER}; first segment {first} "
          f"frames, then one update of {SEGMENT} frames")
    print(f"load average (1, 5, 15 min) before: {load}; "
          f"OPENBLAS_NUM_THREADS={os.environ.get('OPENBLAS_NUM_THREADS', 'unset')}")
    start = time.perf_counter()
    images, inputs = recording(side, first + SEGMENT)
    print(f"simulated {images.shape[0]} frames in {time.perf_counter() - start:.1f} s")
    total = images.shape[0] - 1
    head = (images[:first], inputs[:, :first - 1])
    segment = (images[first - 1:], inputs[:, first - 1:])

    base, _, first_time, _ = traced(lambda: dc.StreamingDMDc(
        r=R, s=S, buffer_rank=BUFFER, warn_unstable=False).update(*head))
    update = lambda: base.update(*segment, warn_unstable=False)
    updated, update_time, update_times = timed(update, repeats)
    # CPU time (one BLAS thread): what the update takes on a core of its
    # own; the wall time on a shared, loaded machine is longer.
    update_cpu = float(np.median([traced(update)[3] for _ in range(repeats)]))
    update_peak = traced(update)[1]

    rows = [("StreamingDMDc: one 50-frame update", update_time, update_cpu,
             update_peak)]
    fits = {}
    # one run each (timed and traced together): they take tens of seconds
    for label, method in (("auto", "auto"), ("exact", "exact")):
        fits[label], peak, seconds, cpu = traced(lambda: dc.fit_dmdc(
            images, inputs, r=R, s=S, svd_method=method, warn_unstable=False))
        rows.append((f"refit fit_dmdc ({label}), all {total} pairs", seconds,
                     cpu, peak))
    _, peak, seconds, cpu = traced(lambda: pydmd_refit(images, inputs))
    rows.append((f"refit PyDMD DMDc(40, 50), all {total} pairs", seconds, cpu,
                 peak))

    print(f"first segment ({first} frames, a batch fit): {first_time:.2f} s")
    print(f"{'':44s} {'wall s':>8s} {'/ update':>9s} {'CPU s':>8s} "
          f"{'/ update':>9s} {'peak MB':>9s}")
    for label, wall, cpu, peak in rows:
        print(f"{label:44s} {wall:8.3f} {wall / update_time:8.1f}x {cpu:8.3f} "
              f"{cpu / update_cpu:8.1f}x {peak:9.1f}")
    n_small, online_time, online_peak, online_state = online_peer(
        online_side, max(1, repeats // 2))
    scale = (side * side / n_small) ** 2
    print(f"online DMD (Zhang et al. 2019) at {n_small:,} px, 50 frames "
          f"{online_time:9.3f} s   peak {online_peak:.1f} MB (A, P: "
          f"{online_state:.1f} MB)")
    print(f"  extrapolated (n^2) to {side * side:,} px: {online_time * scale:.1f} s "
          f"= {online_time * scale / update_time:.0f}x the update; A and P "
          f"{online_state * scale / 1024:.1f} GB")
    verdict = ("not measured (quick run: smaller images)" if quick else
               f"wall {'met' if update_time <= 0.5 else 'NOT met'}, CPU "
               f"{'met' if update_cpu <= 0.5 else 'NOT met'}")
    print(f"update: wall min {min(update_times):.3f} s, median "
          f"{update_time:.3f} s over {repeats} runs, CPU median "
          f"{update_cpu:.3f} s; target <= 0.5 s at 65,536 px: {verdict}")
    markov = fits["exact"].markov_parameters(10)
    print("Markov parameters U_r A^k B, k < 10, vs the exact batch fit of all "
          "frames (max rel. difference):")
    print(f"  streamed (first segment + update) : "
          f"{relative_difference(updated.markov_parameters(10), markov):.2e}")
    print(f"  fit_dmdc auto                     : "
          f"{relative_difference(fits['auto'].markov_parameters(10), markov):.2e}")
    # The scale of "the truncation error": how much the batch model itself
    # moves when s changes by the buffer, and the singular values at the cut.
    wider = dc.fit_dmdc(images, inputs, r=R, s=S + BUFFER, warn_unstable=False)
    values = fits["exact"].singular_values_omega
    print(f"  batch s = {S + BUFFER} vs s = {S} (truncation sensitivity): "
          f"{relative_difference(wider.markov_parameters(10), markov):.2e}")
    print(f"  sigma_(s+1) / sigma_1 = {values[S] / values[0]:.2e}, "
          f"sigma_(s+buffer+1) / sigma_1 = {values[S + BUFFER] / values[0]:.2e}")
    print(f"load average (1, 5, 15 min) after: "
          f"{', '.join(f'{v:.1f}' for v in os.getloadavg())}")


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true",
                        help="64 x 64 pixels: a smoke run under a minute")
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--online-side", type=int, default=48)
    parser.add_argument("--blas-threads", type=int, default=1)
    options = parser.parse_args()
    print(f"BLAS threads: {options.blas_threads or 'library default'}")
    with limited_blas(options.blas_threads or None):
        main(options.quick, options.repeats, options.online_side)
