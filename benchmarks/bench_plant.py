"""Benchmark: the reference 4000-step identification experiment.

Compares :meth:`dmdctrl.HeatPlant2D.simulate` (DST-I eigenbasis recursion)
with the obvious peer, a per-step ``scipy.sparse.linalg.spsolve`` loop on the
same inputs, and checks that both give the same fields.

Run: ``python benchmarks/bench_plant.py``
"""


import numpy as np
import scipy.sparse.linalg as spla

import dmdctrl as dc
from _timing import timed


def main(steps=4000, repeats=5):
    plant = dc.HeatPlant2D()
    u = dc.random_steps(plant.n_inputs, steps, hold=50, seed=0)
    plant.simulate(u[:, :10])  # warm up FFT plans and BLAS threads

    fields, median, times = timed(lambda: plant.simulate(u), repeats)
    best = min(times)

    operator = plant.implicit_euler_matrix().tocsc()
    heaters = plant.implicit_euler_input_matrix()

    def spsolve_loop():
        state = np.zeros(plant.n_states)
        states = [state]
        for k in range(steps):
            state = spla.spsolve(operator, state + heaters @ u[:, k])
            states.append(state)
        return np.array(states)

    states, peer, _ = timed(spsolve_loop, 1)
    error = np.abs(plant.grid_to_state(fields) - states).max()
    print(f"reference experiment: {steps} steps, {plant.n_states} states, "
          f"{plant.n_inputs} heaters")
    print(f"dmdctrl HeatPlant2D.simulate : best {best:.3f} s, median {median:.3f} s "
          f"over {repeats} runs")
    print(f"per-step sparse spsolve loop : {peer:.3f} s")
    print(f"speed-up (peer / best)       : {peer / best:.1f}x")
    print(f"max |difference| of fields   : {error:.2e}")


if __name__ == "__main__":
    main()
