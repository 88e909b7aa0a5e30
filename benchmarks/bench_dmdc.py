"""Benchmark: the reference DMDc fit (n = 2500, m = 3000, q = 36, r = 40, s = 50).

Times :func:`dmdctrl.fit_dmdc` with its default ``svd_method='auto'`` (block
Krylov truncated SVDs with an accuracy check), with ``svd_method='exact'``
(LAPACK thin SVDs) and the obvious peer, PyDMD's
``DMDc(svd_rank=40, svd_rank_omega=50)``, on the same data, and compares the
models through basis-independent quantities: the Markov parameters
``U_r A^k B`` (k = 0..9) and the full-space operator ``U_r A U_r'`` (applied
to the data, never formed).

With ``--noise SIGMA`` (default 0.01; 0 skips it) the same fit on the
images plus seeded white camera noise: dmdctrl's default fit (which stays on
the Krylov path through its noise-floor test) against PyDMD on the same
noisy data, the noisy/clean time ratio, and the Markov parameters against
PyDMD's (an exact-SVD fit of the same noisy data) next to how far the noise
moves the exact fit from the noise-free one (the noise-level tolerance).

Run: ``python benchmarks/bench_dmdc.py [--repeats N] [--peer-repeats N]
[--noise SIGMA]``
"""

import argparse
import os
import warnings

import numpy as np

import dmdctrl as dc
from _timing import timed


def relative_difference(a, b):
    return float(np.abs(a - b).max() / np.abs(b).max())


def pydmd_markov_parameters(dmdc, count):
    """``U_r A~^k B~`` of a fitted PyDMD DMDc (its ``B`` is ``U_r B~``)."""
    basis = dmdc.basis
    A = dmdc.operator.as_numpy_array
    block = basis.T @ dmdc.B
    out = []
    for _ in range(count):
        out.append(basis @ block)
        block = A @ block
    return np.array(out)


def pydmd_fit(snapshots, U):
    from pydmd import DMDc

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return DMDc(svd_rank=40, svd_rank_omega=50).fit(snapshots, U)


def noisy_case(X, U, sigma, clean, repeats, peer_repeats, count):
    """The reference fit on ``X`` plus white noise `sigma`, and its peer."""
    noisy = X + sigma * np.random.default_rng(1).standard_normal(X.shape)
    snapshots = noisy.reshape(noisy.shape[0], -1).T.copy()
    fast, fast_time, fast_times = timed(
        lambda: dc.fit_dmdc(noisy, U, r=40, s=50), repeats)
    peer, peer_time, _ = timed(lambda: pydmd_fit(snapshots, U), peer_repeats)
    peer_markov = pydmd_markov_parameters(peer, count)
    print(f"camera noise sigma = {sigma} (seeded):")
    print(f"dmdctrl fit_dmdc (auto -> {fast.svd_methods[0]}) : median "
          f"{fast_time:.3f} s over {repeats} runs (min {min(fast_times):.3f} s)"
          f"; noisy / clean time {fast_time / clean['time']:.2f}x")
    print(f"PyDMD DMDc(40, 50)                  : median {peer_time:.3f} s "
          f"over {peer_repeats} runs")
    print(f"speed-up PyDMD / dmdctrl auto       : {peer_time / fast_time:.1f}x")
    print(f"Markov parameters U_r A^k B, k < {count} (max rel. difference):")
    print(f"  auto vs PyDMD (noisy, exact SVD)  : "
          f"{relative_difference(fast.markov_parameters(count), peer_markov):.2e}")
    print(f"  noise effect: PyDMD noisy vs exact clean : "
          f"{relative_difference(peer_markov, clean['markov']):.2e}")


def main(repeats=5, peer_repeats=3, count=10, noise=0.01):
    plant = dc.HeatPlant2D()
    inputs = dc.random_steps(36, 4000, hold=50, seed=0)
    images = plant.observe(plant.simulate(inputs))
    m = 3000
    X, U = images[:m + 1], inputs[:, :m]
    snapshots = X.reshape(m + 1, -1).T.copy()

    fast, fast_time, fast_times = timed(
        lambda: dc.fit_dmdc(X, U, r=40, s=50), repeats)
    exact, exact_time, _ = timed(
        lambda: dc.fit_dmdc(X, U, r=40, s=50, svd_method="exact"), peer_repeats)

    peer, peer_time, _ = timed(lambda: pydmd_fit(snapshots, U), peer_repeats)

    markov = {"auto": fast.markov_parameters(count),
              "exact": exact.markov_parameters(count),
              "pydmd": pydmd_markov_parameters(peer, count)}
    # U_r A U_r' applied to the training snapshots (basis invariant, no n x n)
    applied = {"auto": fast.basis @ (fast.A @ (fast.basis.T @ snapshots)),
               "exact": exact.basis @ (exact.A @ (exact.basis.T @ snapshots))}
    peer_A = peer.operator.as_numpy_array
    applied["pydmd"] = peer.basis @ (peer_A @ (peer.basis.T @ snapshots))

    print(f"reference DMDc fit: n = {fast.n_states_full}, m = {m}, "
          f"q = {fast.n_inputs}, r = {fast.r}, s = {fast.s}")
    # timings on a shared machine: say how busy it was
    print(f"load average (1, 5, 15 min): "
          f"{', '.join(f'{v:.1f}' for v in os.getloadavg())}; "
          f"OPENBLAS_NUM_THREADS={os.environ.get('OPENBLAS_NUM_THREADS', 'unset')}")
    print(f"dmdctrl fit_dmdc (auto -> {fast.svd_methods[0]}) : median "
          f"{fast_time:.3f} s over {repeats} runs "
          f"(min {min(fast_times):.3f} s)")
    print(f"dmdctrl fit_dmdc (exact SVD)        : median {exact_time:.3f} s "
          f"over {peer_repeats} runs")
    print(f"PyDMD DMDc(40, 50)                  : median {peer_time:.3f} s "
          f"over {peer_repeats} runs")
    print(f"speed-up PyDMD / dmdctrl auto       : {peer_time / fast_time:.1f}x")
    print(f"speed-up exact / dmdctrl auto       : {exact_time / fast_time:.1f}x")
    print(f"Markov parameters U_r A^k B, k < {count} (max rel. difference):")
    print(f"  auto  vs exact : {relative_difference(markov['auto'], markov['exact']):.2e}")
    print(f"  auto  vs PyDMD : {relative_difference(markov['auto'], markov['pydmd']):.2e}")
    print(f"  exact vs PyDMD : {relative_difference(markov['exact'], markov['pydmd']):.2e}")
    print("U_r A U_r' on the snapshots (max rel. difference):")
    print(f"  auto  vs exact : {relative_difference(applied['auto'], applied['exact']):.2e}")
    print(f"  exact vs PyDMD : {relative_difference(applied['exact'], applied['pydmd']):.2e}")
    print(f"spectral radius: auto {fast.spectral_radius:.6f}, exact "
          f"{exact.spectral_radius:.6f}, PyDMD "
          f"{np.abs(peer.eigs).max():.6f}")
    if noise > 0:
        noisy_case(X, U, noise, {"time": fast_time, "markov": markov["exact"]},
                   repeats, peer_repeats, count)


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--peer-repeats", type=int, default=3)
    parser.add_argument("--noise", type=float, default=0.01)
    options = parser.parse_args()
    main(options.repeats, options.peer_repeats, noise=options.noise)
