"""Benchmark: the camera Kalman filter and offset-free, tightened MPC.

1. One :class:`~dmdctrl.KalmanFilter` update on the reference model (r = 40,
   p = 2500 pixels, input disturbance: 76 states), all pixels valid and with
   25 dead pixels, against the naive dense Kalman update that works with the
   pixel covariance ``C P C' + R`` (2500 x 2500), as a ratio; the two
   estimates are compared.
2. The gain-mismatch scenarios of issue 10 on the reference plate: the
   model fitted on the nominal plate, the true plant's heaters delivering
   0.8 / 1.0 / 1.2 times the command, 100 closed-loop steps to the Gaussian
   reference; final error over the TRUE plant's steady-state limit, the
   largest violation of ``y_max = 1`` on the true plate (over the run and
   over the last 20 steps) and the median / worst ``mpc.control`` time, for
   the plain MPC, the plain MPC with steady margins, the offset-free MPC
   (``disturbance='input'``) and both together.  The steady-state limit of
   the true plant is the nominal limit with ``u_max`` scaled by the gain.
3. Each disturbance model (``'input'``, ``'input_gain'``, ``'output'``,
   ``'combined'``, with constraint adaptation and the adapted margins; and
   ``'combined'`` with its uncertainty back-off, the robustness study's
   controller): one
   filter update and the median / worst MPC step on the nominal plate,
   each as a ratio to the plain MPC's median step in the same run
   (``--rounds`` rounds, every controller on its own plate and all of them
   in lockstep, step by step, so that the machine's load reaches them
   alike: the ratio's range over the rounds shows what noise is left; "per
   step" is the median of the step-by-step ratios), and the peak RSS.

Run: ``PYTHONPATH=. python benchmarks/bench_estimation.py [--steps 100] [--only-models]``
"""

import argparse
import time
import os

import numpy as np

import dmdctrl as dc
from _timing import timed


class ScaledInputs:
    """A controller whose inputs reach the plant scaled by `gain` (heaters
    weaker or stronger than the model's); everything else is the MPC's."""

    def __init__(self, mpc, gain):
        self.mpc, self.gain = mpc, gain

    def control(self, y):
        return self.gain * self.mpc.control(y)

    def __getattr__(self, name):
        return getattr(self.mpc, name)


def reference_data():
    plant = dc.HeatPlant2D()
    inputs = dc.random_steps(36, 4000, hold=50, seed=0)
    images = plant.observe(plant.simulate(inputs))
    model = dc.fit_dmdc(images[:3001], inputs[:, :3000], r=40, s=50)
    return model, images, inputs


def dense_update(x, P, C_aug, sigma, y):
    """The textbook update with the p x p innovation covariance."""
    S = C_aug @ P @ C_aug.T + sigma ** 2 * np.eye(C_aug.shape[0])
    K = np.linalg.solve(S, C_aug @ P).T
    return x + K @ (y - C_aug @ x)


def bench_update(model, images, repeats):
    kf = dc.KalmanFilter(model, disturbance="input")
    C_aug = np.hstack([kf.C, np.zeros((kf.n_outputs, kf.n_disturbances))])
    y = images[3100].ravel()
    kf.update(images[3099].ravel())
    prior = kf.state.copy()
    u = np.zeros(kf.n_inputs)
    dead = y.copy()
    dead[np.random.default_rng(0).choice(y.size, 25, replace=False)] = np.nan

    def ours(image):
        kf.state = prior.copy()
        return kf.update(image, u)

    x_prior = kf.A_aug @ prior + kf.B_aug @ u
    for name, image in (("all pixels", y), ("25 dead pixels", dead)):
        estimate, ours_time, _ = timed(lambda: ours(image), repeats)
        valid = np.isfinite(image)
        reference, dense_time, _ = timed(
            lambda: dense_update(x_prior, kf.steady_covariance, C_aug[valid],
                                 0.01, image[valid]), max(3, repeats // 50))
        print(f"  {name:15s} ours {1e3 * ours_time:8.3f} ms   dense p x p "
              f"{1e3 * dense_time:8.1f} ms   ratio {dense_time / ours_time:7.0f}x"
              f"   max |difference| {np.abs(estimate - reference).max():.1e}")


def scenarios(model, images, inputs, steps):
    target = dc.gaussian_field()
    margins = dc.constraint_margins(model, images[3000:], inputs[:, 3000:])
    nominal = dc.HeatPlant2D()
    controllers = [("plain", {}), ("plain + steady margins", {"output_margin": margins}),
                   ("offset-free", {"disturbance": "input"}),
                   ("offset-free + margins", {"disturbance": "input",
                                              "output_margin": margins})]
    print(f"  {'gain':>4s}  {'controller':24s} {'final/limit':>11s} "
          f"{'viol (run)':>10s} {'viol (last 20)':>14s} {'median':>8s} {'worst':>8s}")
    for gain in (1.0, 0.8, 1.2):
        limit = dc.steady_state_limit(nominal, target, u_min=0.0, u_max=10.0 * gain,
                                      y_min=0.0, y_max=1.0).error
        medians = {}
        for name, options in controllers:
            mpc = dc.MPC(model, **options)
            mpc.set_target(target)
            run = dc.closed_loop(nominal, ScaledInputs(mpc, gain), steps=steps,
                                 y_min=0.0, y_max=1.0)
            medians[name] = np.median(run.solve_times)
            print(f"  {gain:4.1f}  {name:24s} {run.final_error / limit:11.4f} "
                  f"{run.max_violation.max():10.4f} "
                  f"{run.max_violation[-20:].max():14.4f} "
                  f"{1e3 * medians[name]:6.2f}ms {1e3 * run.solve_times.max():6.1f}ms")
        print(f"        median step offset-free / plain: "
              f"{medians['offset-free'] / medians['plain']:.2f}x")


def interleaved_loops(controllers, steps):
    """Per-step control times of `controllers` (name -> MPC), each on its
    own nominal plate from the zero field, run in lockstep: step k of every
    controller, then step k + 1, so that a change of the machine's load
    reaches all of them alike."""
    plants = {name: dc.HeatPlant2D() for name in controllers}
    states = {name: np.zeros(plants[name].grid_shape) for name in controllers}
    times = {name: np.empty(steps) for name in controllers}
    for k in range(steps):
        for name, mpc in controllers.items():
            plant = plants[name]
            y = plant.observe(states[name])
            start = time.perf_counter()
            u = mpc.control(y)
            times[name][k] = time.perf_counter() - start
            states[name] = plant.step(states[name], u)
    return times


def bench_models(model, images, inputs, steps, repeats, rounds=3):
    """Each disturbance model: one filter update (its time-varying
    covariance included) and the median / worst MPC step on the nominal
    plate, as ratios to the plain MPC's step.  `rounds` rounds, each
    running the plain MPC and every model in lockstep
    (:func:`interleaved_loops`); the medians are over the steps of all
    rounds, the ratio's range over the rounds' own ratios, and "per step"
    is the median over steps of the step's time over the plain MPC's at the
    same step (the least sensitive to a shared machine)."""
    import resource

    target = dc.gaussian_field()
    margins = dc.constraint_margins(model, images[3000:], inputs[:, 3000:],
                                    adapted=True)
    y, y_next = images[3099].ravel(), images[3100].ravel()
    # 'combined + back-off': the study's default filter, its output bounds
    # tightened by its own disturbance uncertainty (uncertainty_backoff).
    models = {"input": {}, "input_gain": {}, "output": {}, "combined": {},
              "combined + back-off": dict(
                  uncertainty_backoff=dc.robustness.UNCERTAINTY_BACKOFF)}
    names = tuple(models)
    filters, updates = {}, {}
    for name in names:
        kf = dc.KalmanFilter(model, disturbance=name.split()[0],
                             residual_std=dc.estimation.residual_walk_std(2.5e-3, 0.01),
                             **models[name])
        kf.update(y)
        start = (kf.state.copy(), kf.covariance.copy())

        def one_update():
            kf.state, kf.covariance = start[0].copy(), start[1].copy()
            return kf.update(y_next, inputs[:, 3099])

        updates[name] = timed(one_update, repeats)[1]
        filters[name] = kf
    times = {name: [] for name in ("plain",) + names}
    for _ in range(rounds):
        controllers = {"plain": dc.MPC(model)}
        for name in names:
            filters[name].reset()
            controllers[name] = dc.MPC(model, estimator=filters[name],
                                       output_margin=margins)
        for mpc in controllers.values():
            mpc.set_target(target)
        for name, run in interleaved_loops(controllers, steps).items():
            times[name].append(run)
    base = np.median(np.concatenate(times["plain"]))
    base_rounds = [np.median(t) for t in times["plain"]]
    plain_steps = np.concatenate(times["plain"])
    print(f"  {'model':19s} {'states':>6s} {'update':>9s} {'median step':>12s} "
          f"{'/ plain':>8s} {'(rounds)':>13s} {'per step':>9s} {'worst':>8s}")
    for name in ("plain",) + names:
        steps_all = np.concatenate(times[name])
        median = np.median(steps_all)
        ratios = [np.median(t) / b for t, b in zip(times[name], base_rounds)]
        per_step = np.median(steps_all / plain_steps)
        states = (model.A.shape[0] if name == "plain"
                  else filters[name].A_aug.shape[0])
        update = "" if name == "plain" else f"{1e3 * updates[name]:6.3f} ms"
        print(f"  {name:19s} {states:6d} {update:>9s} {1e3 * median:9.2f} ms "
              f"{median / base:7.2f}x  {min(ratios):5.2f}-{max(ratios):4.2f}x "
              f"{per_step:8.2f}x {1e3 * steps_all.max():6.1f}ms")
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    print(f"  peak RSS {peak:.0f} MB")


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=100)
    parser.add_argument("--repeats", type=int, default=200)
    parser.add_argument("--rounds", type=int, default=3,
                        help="rounds of section 3 (plain and every model each)")
    parser.add_argument("--only-models", action="store_true",
                        help="only section 3 (the disturbance models)")
    args = parser.parse_args()
    print(f"load average {os.getloadavg()[0]:.2f}")
    model, images, inputs = reference_data()
    if args.only_models:
        print(f"Disturbance models, adapted margins, nominal plate ({args.steps} steps):")
        bench_models(model, images, inputs, args.steps, args.repeats, args.rounds)
        return
    print("Kalman update (r = 40, q = 36 input disturbances, p = 2500):")
    bench_update(model, images, args.repeats)
    print(f"Gain mismatch on the reference plate ({args.steps} steps, Gaussian):")
    scenarios(model, images, inputs, args.steps)
    print(f"Disturbance models, adapted margins, nominal plate ({args.steps} steps):")
    bench_models(model, images, inputs, args.steps, args.repeats, args.rounds)


if __name__ == "__main__":
    main()
