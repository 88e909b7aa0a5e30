"""Benchmark: fit_dmdc at scale -- in memory, out of core on Dask, and PyDMD.

The data: the reference plate (50 x 50 window, 36 heaters, the reference
excitation, held 50 steps) upsampled to ``side x side`` pixels by separable
linear interpolation and stored as float32 in a zarr store chunked in bands
of rows over every frame (so each out-of-core block is one chunk).  The
store is written band by band, never whole.  The upsampling keeps the
plate's dynamics and its singular-value decay; it is not a finer-grid
simulation.

Each case runs in its own subprocess, which reports its wall time and peak
RSS (``resource.getrusage``; the in-memory cases include the data):

* ``memory``: ``fit_dmdc(images, u, r=40, s=50)`` on the float32 stack
  loaded from the store; ``'auto'`` fits tall float32 data by the Krylov
  SVD on the float32 data (single-precision passes; the target: <= 10 s
  at 65,536 px x 4,000 frames, peak RSS <= 2x the data);
* ``gram``: the peer in memory, ``svd_method='gram'`` (the Gram engine,
  float32 kept; what ``'auto'`` did before);
* ``float64``: the route before, a float64 copy of the stack and
  ``'auto'`` on it (the Krylov SVD, the exact one as fallback);
* ``dask``: ``fit_dmdc(read_images(store), u, r=40, s=50)``, out of core on
  the threaded scheduler (the target: Markov parameters equal to the
  in-memory fit's to 1e-8, relative);
* ``pydmd``: the obvious peer, PyDMD's ``DMDc(svd_rank=40,
  svd_rank_omega=50)`` on the same data in memory (its SVD is LAPACK's).

Models are compared by their Markov parameters ``U_r A^k B`` (k < 10) on
2,000 fixed pixels (all of them would be 10 x n x 36 values), against the
``gram`` case when it ran, and by the relative open-loop prediction error
on those pixels over a second, 1,000-step experiment (another input seed,
upsampled the same way; written next to the store).  ``--blas-threads N``
limits BLAS in every case (threadpoolctl).

Run: ``python benchmarks/bench_scale.py [--quick] [--side N] [--frames M]
[--cases memory,gram,float64,dask,pydmd] [--store DIR] [--blas-threads N]
[--chunking] [--mpc [SIDE ...]]``.  The defaults are the issue's
65,536-pixel row (about 1 GB of data; the peer needs several GB and
minutes); ``--side 1024 --frames 2000 --cases dask`` is the megapixel row
(an 8 GB store).  ``--quick``: 64 x 64 pixels x 300 frames, under a minute.

Measured (2 cores shared with other jobs, load average 3-5): 65,536 px x
4,000 frames (0.98 GB): float64 Krylov 32-43 s / 3.4-4.1 GB peak, Gram
in memory ('auto') 12.6-54 s / 1.79 GB, zarr on Dask 14.5-20 s / 1.3 GB
(the spread is the other jobs' load), Markov parameters 1.9e-12 /
7.7e-13 from the Krylov fit's; PyDMD was stopped after 17 minutes at
9.9 GB.  With the Gram pass as in-place dsyrk updates: 'gram' 13.5 s /
1.73 GB against main's 14.2 s / 1.79 GB at load average 1.0-1.3 (37.7
and 42.6 s against 39.3 and 46.7 s at 2.3-3.7); the dsyrk of the
65,536 x 4,000 block columns (1e12 flops) is most of it.  1,048,576 px x 2,000 frames (7.8 GB store,
written in 55 s): Dask 137 s, peak 2.61 GB.

Float32 Krylov route ('auto' now; load average 2.4-5.1, other jobs on
both cores): 6.6-10.7 s wall, 6.1-8.3 s CPU over five runs (one BLAS
thread or the default two), peak 1.84-1.91 GB (1.89-1.95x the data),
against 'gram' 23-55 s and 1.73 GB in the same runs (2.7-5.3x); Markov
parameters 2.7e-7 from the Gram fit's, validation error 0.01416 for both;
Dask 42.6-50 s at that load, 1.44-1.47 GB, 5.5e-13.

``--chunking`` instead writes one stack with ``write_images(...,
chunks='rows')`` (the default) and ``chunks='frames'`` (whole frames, the
layout before) and fits each store out of core.  Measured (65,536 px x
2,000 frames, load average 3.3): rows (488, 16, 256) 22.3 s / 0.73 GB,
frames (30, 256, 256) 40.4 s / 0.88 GB (1.8x), identical models.

``--mpc [SIDE ...]`` (default 256 1024) instead reports the MPC step at
those sizes: ``dc.MPC(model, horizon=10)`` (default method) and
``method='dual_active_set'`` on :func:`upsampled_model` (the reference DMDc
model, basis interpolated to side x side and re-orthonormalised: a model
whose C has side^2 rows, not a fit at that size), target the steady state
of u = 0.4, 10 steps from 80% of it with the model as the plant; each in a
subprocess, peak RSS (VmHWM reset after the model is built) of the MPC
phase with the model held.  Measured (load average 1.5): 65,536 px:
setup 0.6 s, median step 30 ms (working_set) / 34 ms (dual_active_set),
peak 0.45 GB; 1,048,576 px: setup 13 s, median 0.53 s / 1.4 s, worst
3.1 s / 2.2 s, peak 4.6 GB (the basis alone is 0.34 GB).
"""

import argparse
import json
import os
import resource
import shutil
import subprocess
import sys
import tempfile
import time
import warnings

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
#: Float64 bytes per block of the out-of-core passes (ImageStack.to_dask's).
BLOCK_BYTES = 64 * 2 ** 20
MARKOV_STEPS, MARKOV_PIXELS = 10, 2000


def peak_rss_gb():
    """Peak RSS of this process, GB: VmHWM on Linux (getrusage's maxrss
    there also counts the parent's memory at fork), else getrusage."""
    try:
        with open("/proc/self/status") as status:
            for line in status:
                if line.startswith("VmHWM:"):
                    return int(line.split()[1]) / 2 ** 20
    except OSError:
        pass
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 2 ** 20


def interpolation_matrix(size, coarse):
    """``(size, coarse)`` linear interpolation from `coarse` to `size` points."""
    positions = np.linspace(0.0, coarse - 1.0, size)
    left = np.clip(np.floor(positions).astype(int), 0, coarse - 2)
    weight = positions - left
    R = np.zeros((size, coarse))
    R[np.arange(size), left] = 1.0 - weight
    R[np.arange(size), left + 1] = weight
    return R


def band_rows(side, frames):
    return max(1, BLOCK_BYTES // (frames * side * 8))


def inputs_path(store):
    return os.path.splitext(os.path.abspath(store).rstrip(os.sep))[0] + ".inputs.npy"


def write_store(path, side, frames):
    """The upsampled plate recording, band by band; returns its inputs."""
    import zarr

    import dmdctrl as dc

    plant = dc.HeatPlant2D()
    u = dc.random_steps(36, frames - 1, hold=50, seed=0)
    coarse = plant.observe(plant.simulate(u))            # (frames, 50, 50)
    R = interpolation_matrix(side, coarse.shape[1])
    columns = (coarse @ R.T).astype(np.float32)            # (frames, 50, side)
    rows = band_rows(side, frames)
    group = zarr.open_group(path, mode="w")
    images = group.create_array("images", shape=(frames, side, side),
                                dtype="float32", chunks=(frames, rows, side),
                                compressors=None)
    for start in range(0, side, rows):
        images[:, start:start + rows, :] = R[start:start + rows].astype(
            np.float32) @ columns
    np.save(inputs_path(path), u)
    return u


def validation_path(store):
    return os.path.splitext(os.path.abspath(store).rstrip(os.sep))[0] + ".validation.npz"


def write_validation(store, side, pixels, steps=1000):
    """A second experiment (another input seed) upsampled as the store:
    its first frame whole and every frame on `pixels`, with its inputs."""
    import dmdctrl as dc

    plant = dc.HeatPlant2D()
    u = dc.random_steps(36, steps, hold=50, seed=1)
    coarse = plant.observe(plant.simulate(u))                # (steps + 1, 50, 50)
    R = interpolation_matrix(side, coarse.shape[1])
    first = (R @ coarse[0] @ R.T).ravel()
    rows, cols = np.divmod(pixels, side)
    on_pixels = np.einsum("ka,tab,kb->tk", R[rows], coarse, R[cols])
    np.savez(validation_path(store), u=u, first=first, frames=on_pixels)


def validation_error(model, store, pixels):
    """Relative open-loop prediction error of `model` on the validation run."""
    run = np.load(validation_path(store))
    z = model.basis.T @ run["first"]
    C = model.basis[pixels]
    predicted = np.empty_like(run["frames"])
    for k in range(predicted.shape[0]):
        predicted[k] = C @ z
        if k < run["u"].shape[1]:
            z = model.A @ z + model.B @ run["u"][:, k]
    return float(np.linalg.norm(predicted - run["frames"])
                 / np.linalg.norm(run["frames"]))


def markov_pixels(side):
    return np.random.default_rng(0).choice(side * side,
                                           min(MARKOV_PIXELS, side * side),
                                           replace=False)


def markov_on_pixels(basis, A, B, pixels):
    out, block = [], B
    for _ in range(MARKOV_STEPS):
        out.append(basis[pixels] @ block)
        block = A @ block
    return np.array(out)


def child(case, store, out, threads=None):
    """One case in this process: time, peak RSS, Markov parameters to `out`."""
    import dmdctrl as dc

    u = np.load(inputs_path(store))
    stack = dc.read_images(store)
    m, side, _ = stack.shape
    baseline = peak_rss_gb()
    pixels = markov_pixels(side)
    chunks = (-1, band_rows(side, m), -1)
    if threads:
        from threadpoolctl import threadpool_limits
        threadpool_limits(threads, user_api="blas")
    if case == "dask":
        start, cpu = time.perf_counter(), time.process_time()
        model = dc.fit_dmdc(stack.to_dask(chunks=chunks), u, r=40, s=50)
        elapsed = time.perf_counter() - start
        markov = markov_on_pixels(model.basis, model.A, model.B, pixels)
        methods = model.svd_methods
    else:
        images = stack[:]                                   # float32
        start, cpu = time.perf_counter(), time.process_time()
        if case in ("memory", "gram", "float64"):
            # 'auto' fits this tall float32 stack by the Krylov SVD on the
            # float32 data ('randomized'); 'gram' asks for the Gram engine
            # (float32 kept; 'auto' until this change); 'float64' is the
            # route before both: a float64 copy and 'auto' on it
            if case == "float64":
                images = images.astype(np.float64)
            model = dc.fit_dmdc(images, u, r=40, s=50,
                                svd_method="gram" if case == "gram" else "auto")
            markov = markov_on_pixels(model.basis, model.A, model.B, pixels)
            methods = model.svd_methods
        else:
            from pydmd import DMDc

            # float64, as dmdctrl computes (PyDMD would SVD float32 in float32)
            snapshots = images.reshape(m, -1).T.astype(np.float64)
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                peer = DMDc(svd_rank=40, svd_rank_omega=50).fit(snapshots, u)
            basis, methods = peer.basis, ("LAPACK", "LAPACK")
            markov = markov_on_pixels(basis, peer.operator.as_numpy_array,
                                      basis.T @ peer.B, pixels)
        elapsed = time.perf_counter() - start
    cpu = time.process_time() - cpu
    peak = peak_rss_gb()
    np.save(out, markov)
    error = (validation_error(model, store, pixels)
             if case != "pydmd" and os.path.exists(validation_path(store))
             else float("nan"))
    print(json.dumps({"time": elapsed, "peak": peak, "cpu": cpu,
                      "baseline": baseline, "methods": list(methods),
                      "validation": error}))


def run_case(case, store, threads=None):
    with tempfile.NamedTemporaryFile(suffix=".npy", delete=False) as handle:
        out = handle.name
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(
        [os.path.dirname(HERE), os.environ.get("PYTHONPATH", "")]))
    done = subprocess.run([sys.executable, __file__, "--child", case,
                           "--store", store, "--out", out]
                          + (["--blas-threads", str(threads)] if threads else []),
                          env=env, capture_output=True, text=True)
    if done.returncode:
        raise RuntimeError(f"case {case} failed:\n{done.stderr}")
    result = json.loads(done.stdout.strip().splitlines()[-1])
    result["markov"] = np.load(out)
    os.remove(out)
    return result


def relative(a, b):
    return float(np.abs(a - b).max() / np.abs(b).max())


def upsampled_model(side):
    """The reference plate's DMDc model with its basis upsampled to side x side.

    ``fit_dmdc`` on the 50 x 50 reference recording (4,000 steps, r = 40,
    s = 50), each basis image interpolated as in :func:`write_store`, and
    re-orthonormalised (``R B = Q T``): the model in the new coordinates is
    ``(T A T^-1, T B, Q)``, so its outputs are the interpolated outputs of
    the reference model.  Not a fit at that size (that takes minutes; see
    the ``dask`` case): a model whose ``C`` has side^2 orthonormal columns.
    """
    import dmdctrl as dc

    plant = dc.HeatPlant2D()
    u = dc.random_steps(36, 4000, hold=50, seed=0)
    images = plant.observe(plant.simulate(u))
    reference = dc.fit_dmdc(images[:3001], u[:, :3000], r=40, s=50)
    coarse = reference.basis.reshape(*plant.image_shape, -1)
    R = interpolation_matrix(side, coarse.shape[0])
    fine = np.einsum("ia,abk->ibk", R, coarse)
    fine = np.einsum("jb,ibk->ijk", R, fine).reshape(side * side, -1)
    basis, triangle = np.linalg.qr(fine)
    del fine
    A = triangle @ reference.A @ np.linalg.inv(triangle)
    return dc.DMDcModel(A, triangle @ reference.B, basis, reference.dt,
                        s=reference.s, image_shape=(side, side))


def mpc_child(side, method, steps, out):
    """Build an MPC on the upsampled model; run `steps` steps with the model as plant."""
    import dmdctrl as dc

    start = time.perf_counter()
    model = upsampled_model(side)
    built = time.perf_counter() - start
    after_model = peak_rss_gb()
    try:
        # Reset VmHWM to the current RSS (Linux >= 4.0), so the reported peak
        # is that of the MPC (model held), not of the reference simulation.
        with open("/proc/self/clear_refs", "w") as handle:
            handle.write("5")
    except OSError:
        pass
    # Target: the steady state of a constant input inside the bounds; start
    # from 80% of it plus a bump (the model is the plant: z+ = A z + B u).
    q = model.n_inputs
    steady = np.linalg.solve(np.eye(model.r) - model.A, model.B @ np.full(q, 0.4))
    options = {} if method == "default" else {"method": method}
    start = time.perf_counter()
    mpc = dc.MPC(model, horizon=10, **options)
    mpc.set_target(model.reconstruct(steady))
    setup = time.perf_counter() - start
    z = 0.8 * steady + 0.05 * np.random.default_rng(0).standard_normal(model.r)
    times, solver = [], []
    for _ in range(steps):
        image = model.reconstruct(z)
        start = time.perf_counter()
        u = mpc.control(image)
        times.append(time.perf_counter() - start)
        solver.append(mpc.last.solve_time)
        z = model.A @ z + model.B @ u
    error = float(np.linalg.norm(z - steady) / np.linalg.norm(steady))
    with open(out, "w") as handle:
        json.dump({"times": times, "solver": solver, "build": built, "setup": setup,
                   "model_peak": after_model, "peak": peak_rss_gb(),
                   "error": error, "method": mpc.solver_options.method}, handle)


def mpc_cases(sides, steps):
    print(f"MPC step on the upsampled reference model (r = 40, 36 heaters, horizon 10;"
          f" the model is the plant; {steps} steps; load average "
          f"{os.getloadavg()[0]:.1f} on {os.cpu_count()} cores)")
    print(f"{'pixels':>10} {'method':>16} {'setup s':>8} {'median ms':>10} "
          f"{'worst ms':>9} {'MPC peak GB':>12} {'build peak':>11} {'final error':>12}")
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(
        [os.path.dirname(HERE), os.environ.get("PYTHONPATH", "")]))
    for side in sides:
        for method in ("default", "dual_active_set"):
            with tempfile.TemporaryDirectory() as folder:
                out = os.path.join(folder, "mpc.json")
                done = subprocess.run(
                    [sys.executable, __file__, "--mpc-child", str(side), method,
                     str(steps), out], env=env, capture_output=True, text=True)
                if done.returncode:
                    print(f"{side * side:>10,} {method:>16} FAILED: "
                          f"{done.stderr.strip().splitlines()[-1][:160]}")
                    continue
                with open(out) as handle:
                    row = json.load(handle)
            times = 1e3 * np.array(row["times"])
            label = (f"({row['method']})" if method == "default" else method)
            print(f"{side * side:>10,} {label:>16} {row['setup']:>8.2f} "
                  f"{np.median(times):>10.1f} {times.max():>9.1f} {row['peak']:>12.2f} "
                  f"{row['model_peak']:>11.2f} {row['error']:>12.1e}")


def chunking_cases(side, frames, threads=None):
    """The out-of-core fit of one stack written by ``write_images`` both ways."""
    import dmdctrl as dc

    print(f"write_images chunking: {side} x {side} pixels x {frames:,} frames "
          f"(float32, {side * side * frames * 4 / 2 ** 30:.2f} GB), fit from "
          f"the store on Dask (r = 40, s = 50); load average "
          f"{os.getloadavg()[0]:.1f} on {os.cpu_count()} cores")
    folder = tempfile.mkdtemp(prefix="bench_chunks-")
    try:
        source = os.path.join(folder, "plate.zarr")
        u = write_store(source, side, frames)
        images = dc.read_images(source)[:]
        results = {}
        for chunks in ("rows", "frames"):
            store = os.path.join(folder, f"{chunks}.zarr")
            start = time.perf_counter()
            dc.write_images(store, images, chunks=chunks)
            written = time.perf_counter() - start
            np.save(inputs_path(store), u)
            import zarr

            layout = zarr.open_group(store, mode="r")["images"].chunks
            results[chunks] = run_case("dask", store, threads)
            row = results[chunks]
            print(f"chunks={chunks!r:<9} {str(tuple(layout)):<18} written "
                  f"{written:6.2f} s; fit {row['time']:7.2f} s (CPU "
                  f"{row['cpu']:.2f}), peak {row['peak']:.2f} GB")
        print(f"fit time frames / rows: "
              f"{results['frames']['time'] / results['rows']['time']:.2f}x; "
              f"Markov parameters equal to "
              f"{relative(results['frames']['markov'], results['rows']['markov']):.1e}")
    finally:
        shutil.rmtree(folder, ignore_errors=True)


def main(side, frames, cases, store=None, threads=None):
    data_gb = side * side * frames * 4 / 2 ** 30
    print(f"bench_scale: {side} x {side} = {side * side:,} pixels x {frames:,} "
          f"frames, float32 data {data_gb:.2f} GB; r = 40, s = 50; load "
          f"average {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores; BLAS "
          f"threads {threads or 'default'}")
    folder = None
    if store is None or not os.path.exists(store):
        if store is None:
            folder = tempfile.mkdtemp(prefix="bench_scale-")
            store = os.path.join(folder, "plate.zarr")
        start = time.perf_counter()
        write_store(store, side, frames)
        print(f"store written band by band in {time.perf_counter() - start:.1f}"
              f" s ({band_rows(side, frames)} rows per chunk): {store}")
    if not os.path.exists(validation_path(store)):
        write_validation(store, side, markov_pixels(side))
    results = {}
    try:
        for case in cases:
            try:
                results[case] = run_case(case, store, threads)
            except RuntimeError as error:       # report the others anyway
                print(f"{case}: FAILED ({str(error).splitlines()[-1][:200]})")
    finally:
        if folder is not None:
            shutil.rmtree(folder, ignore_errors=True)
    reference = results.get("gram", results.get("memory"))
    name = "gram" if "gram" in results else "memory"
    print(f"{'case':<30}{'time s':>8}{'CPU s':>8}{'peak RSS GB':>12}{'peak/data':>10}"
          f"{'Markov vs ' + name:>16}{'validation':>11}  SVDs")
    for case, result in results.items():
        label = {"memory": "fit_dmdc in memory ('auto')",
                 "dask": "fit_dmdc zarr on Dask",
                 "gram": "in memory, 'gram' (peer)",
                 "float64": "in memory, float64 copy",
                 "pydmd": "PyDMD DMDc (peer)"}[case]
        versus = ("" if reference is None or result is reference
                  else f"{relative(result['markov'], reference['markov']):.1e}")
        print(f"{label:<30}{result['time']:>8.2f}{result['cpu']:>8.2f}"
              f"{result['peak']:>12.2f}{result['peak'] / data_gb:>10.2f}"
              f"{versus:>16}{result['validation']:>11.5f}  "
              f"{'/'.join(result['methods'])}")
    if "memory" in results and "gram" in results:
        print(f"time gram / auto: {results['gram']['time'] / results['memory']['time']:.1f}x"
              f" (CPU {results['gram']['cpu'] / results['memory']['cpu']:.1f}x), "
              f"peak gram / auto: {results['gram']['peak'] / results['memory']['peak']:.2f}x")
    if "pydmd" in results:
        for case in ("memory", "gram", "float64", "dask"):
            if case in results:
                print(f"time PyDMD / {case:<7}: "
                      f"{results['pydmd']['time'] / results[case]['time']:.1f}x, "
                      f"peak RSS PyDMD / {case}: "
                      f"{results['pydmd']['peak'] / results[case]['peak']:.1f}x")
    if not results:
        return results
    print(f"(peak RSS includes the interpreter and imports, about "
          f"{min(r['baseline'] for r in results.values()):.2f} GB)")
    return results


if __name__ == "__main__":
    if len(sys.argv) > 1 and sys.argv[1] == "--mpc-child":
        mpc_child(int(sys.argv[2]), sys.argv[3], int(sys.argv[4]), sys.argv[5])
        sys.exit()
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true",
                        help="64 x 64 pixels x 300 frames (under a minute)")
    parser.add_argument("--side", type=int, default=256)
    parser.add_argument("--frames", type=int, default=4000)
    parser.add_argument("--cases", default="memory,gram,dask")
    parser.add_argument("--store", help="zarr store to use (written if missing)")
    parser.add_argument("--mpc", type=int, nargs="*", default=None, metavar="SIDE",
                        help="instead: the MPC step at these image sides "
                        "(default 256 1024) on the upsampled reference model")
    parser.add_argument("--mpc-steps", type=int, default=10)
    parser.add_argument("--chunking", action="store_true",
                        help="instead: the out-of-core fit of a store written by "
                        "write_images with chunks='rows' and chunks='frames'")
    parser.add_argument("--blas-threads", type=int, default=None,
                        help="BLAS threads in each case (default: the library's)")
    parser.add_argument("--child", help=argparse.SUPPRESS)
    parser.add_argument("--out", help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.mpc is not None:
        mpc_cases(args.mpc or [256, 1024], args.mpc_steps)
    elif args.chunking:
        chunking_cases(*((64, 300) if args.quick else (args.side, args.frames)),
                       args.blas_threads)
    elif args.child:
        child(args.child, args.store, args.out, args.blas_threads)
    else:
        side, frames = (64, 300) if args.quick else (args.side, args.frames)
        main(side, frames, args.cases.split(","), args.store, args.blas_threads)
