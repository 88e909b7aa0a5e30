"""Benchmark: the MPC in python-control's loop against :func:`closed_loop`.

The same plate, model and controller run ``--steps`` steps twice: by
``dmdctrl.closed_loop`` (the plate stepped by its DST solver) and as
``control.interconnect([plant.to_statespace(), mpc.to_iosystem()])``
simulated by ``control.input_output_response`` (the plate as a dense
``StateSpace``; the controller solves python-control's zero first guess of
each sample as a second QP, and the interconnection's fixed-point
iteration and per-call overhead come on top).  Prints both times, their
ratio, the seconds per step spent inside ``mpc.control`` in each run and
the largest input difference of the two runs.

Run: ``PYTHONPATH=. python benchmarks/bench_iosystem.py [--steps 40] [--grid 31]``
"""

import argparse
import time

import control
import numpy as np

import dmdctrl as dc


class Counted:
    """``mpc.control`` with its time and calls counted."""

    def __init__(self, mpc):
        self.mpc, self.seconds, self.calls = mpc, 0.0, 0
        self._control = mpc.control
        mpc.control = self.control

    def control(self, y):
        start = time.perf_counter()
        try:
            return self._control(y)
        finally:
            self.seconds += time.perf_counter() - start
            self.calls += 1


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=40)
    parser.add_argument("--grid", type=int, default=31)
    parser.add_argument("--disturbance", default=None)
    args = parser.parse_args()
    n = args.grid
    lines = [n // 4, n // 2, 3 * n // 4]
    plant = dc.HeatPlant2D(grid_shape=n, length=40.0 * (n - 1) / 70,
                           heater_rows=lines, heater_cols=lines,
                           window=((n // 5, n - n // 5), (n // 5, n - n // 5)))
    u = dc.random_steps(plant.n_inputs, 1500, hold=50, seed=0)
    model = dc.fit_dmdc(plant.observe(plant.simulate(u)), u, r=20, s=30)
    reference = 0.8 * dc.gaussian_field(plant.image_shape)

    def make():
        mpc = dc.MPC(model, horizon=10, disturbance=args.disturbance)
        mpc.set_target(reference)
        return mpc

    direct = Counted(make())
    start = time.perf_counter()
    expected = dc.closed_loop(plant, direct.mpc, steps=args.steps)
    t_direct = time.perf_counter() - start

    inside = Counted(make())
    start = time.perf_counter()
    sys = plant.to_statespace()
    controller = inside.mpc.to_iosystem("mpc")
    loop = control.interconnect([sys, controller], inplist=[],
                                outlist=controller.output_labels)
    t_build = time.perf_counter() - start
    response = control.input_output_response(
        loop, np.arange(args.steps + 1) * plant.dt)
    t_loop = time.perf_counter() - start
    difference = np.abs(response.outputs[:, :args.steps] - expected.inputs).max()
    print(f"plate {plant.grid_shape}, {plant.n_states} states, {plant.n_inputs}"
          f" heaters, window {plant.image_shape}, r = {model.r}, N = 10, "
          f"{args.steps} steps, disturbance={args.disturbance}")
    print(f"closed_loop:                {t_direct:8.3f} s "
          f"({direct.calls} control calls, {direct.seconds / args.steps * 1e3:.2f}"
          " ms/step in control)")
    print(f"interconnect + io_response: {t_loop:8.3f} s "
          f"(build {t_build:.3f} s; {inside.calls} control calls, "
          f"{inside.seconds / (args.steps + 1) * 1e3:.2f} ms/step in control)")
    print(f"ratio io_response / closed_loop: {t_loop / t_direct:.2f}")
    print(f"max |u_io - u_closed_loop| = {difference:.2e}")


if __name__ == "__main__":
    main()
