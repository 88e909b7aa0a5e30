"""Benchmark: an ambient offset present during identification, plain vs affine DMDc.

The true plate has its boundary 1 °C warmer or colder (``HeatPlant2D(boundary=
+-0.1)``) and starts at its ambient equilibrium; the reference experiment
(36 heaters, 3000 steps) is recorded on it and fitted with ``fit_dmdc(r=40,
s=50)`` (the peer: the plain fit) and with ``affine=True``.  Each model runs
the paper's MPC for 30 steps on the true plate; the table gives the final
window error over the true plate's controllability limit (its
``steady_state_limit`` with the offset) and the steady (k >= 10) maximum
violation of ``0 <= y <= 1``.

The MPC does not know about ``DMDcModel.offset`` yet, so the affine model is
run in deviation coordinates from its own zero-input steady state ``z_o =
(I - A)^-1 c``: measurement, target and bounds shifted by ``U_r z_o`` --
exactly what an MPC whose target equation is ``x_s = A x_s + B u_s + c``
computes (in deviation variables the tracking QP is the linear one).

Run: ``python benchmarks/bench_ambient_identification.py``
"""
import os

import numpy as np

import dmdctrl as dc
from dmdctrl.analysis.steady_state import steady_state_limit


def main():
    print(f"load average (1, 5, 15 min): {os.getloadavg()}")
    u = dc.random_steps(36, 4000, hold=50, seed=0)
    nominal = dc.HeatPlant2D()
    G = nominal.steady_state_gain()
    for b in (0.1, -0.1):
        plant = dc.HeatPlant2D(boundary=b)
        start = plant.steady_state_offset
        images = plant.observe(plant.simulate(u[:, :3000], x0=start))
        o = plant.observe(start).ravel()
        fits = {"plain": dc.fit_dmdc(images, u[:, :3000], r=40, s=50),
                "affine": dc.fit_dmdc(images, u[:, :3000], r=40, s=50,
                                      affine=True)}
        for name, m in fits.items():
            print(f"boundary {b:+.1f} {name}: spectral radius "
                  f"{m.spectral_radius:.4f}", flush=True)
        for ref_name in ("gaussian", "constant", "sliced"):
            ref = dc.reference_field(ref_name)
            # the true plate's limit: its steady output is G u + o
            limit = steady_state_limit(G, ref.ravel() - o, 0.0, 10.0,
                                       -o, 1.0 - o).error
            row = []
            # plain model, plain MPC (the paper's set-up)
            mpc = dc.MPC(fits["plain"]); mpc.set_target(ref)
            res = dc.closed_loop(plant, mpc, steps=30, x0=start, y_min=0.0,
                                 y_max=1.0)
            row.append(("plain", res.final_error, res.max_violation[10:].max()))
            # affine model: the MPC in deviation coordinates from the model's
            # own zero-input steady state z_o = (I - A)^-1 c (what an MPC
            # honouring the offset computes): measurement, target and bounds
            # shifted by U_r z_o
            m = fits["affine"]
            z_o = np.linalg.solve(np.eye(m.r) - m.A, m.offset)
            y_o = m.basis @ z_o
            mpc = dc.MPC(m, y_min=-y_o, y_max=1.0 - y_o,
                         measure=lambda f: plant.observe(f).ravel() - y_o)
            mpc.set_target(ref.ravel() - y_o)
            res = dc.closed_loop(plant, mpc, steps=30, x0=start,
                                 reference=ref, y_min=0.0, y_max=1.0)
            row.append(("affine", res.final_error, res.max_violation[10:].max()))
            print(f"  {ref_name}: true limit {limit:.4f}; " + "; ".join(
                f"{n}: final {e:.4f} ratio {e / limit:.3f} steady max viol "
                f"{v:.4f}" for n, e, v in row), flush=True)


if __name__ == "__main__":
    main()
