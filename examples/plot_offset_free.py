"""
Offset-free control with a noisy camera and weak heaters
========================================================

The model is identified on the nominal plate, but the plate under control
has heaters that deliver only 80 % of the commanded power, a camera with
noise of standard deviation 0.01 (0.1 °C) and two dead pixels.  The paper's
MPC settles with a permanent offset; the offset-free MPC estimates the
heaters' offsets with a Kalman filter (``disturbance='input'``), re-solves
the steady-state target every step and tracks from the estimate, with the
output bounds tightened by margins measured on validation data.
"""

# sphinx_gallery_thumbnail_number = 1

import numpy as np

import dmdctrl as dc

plant = dc.HeatPlant2D()
u = dc.random_steps(q=plant.n_inputs, steps=4000, hold=50, seed=0)
images = plant.observe(plant.simulate(u))
model = dc.fit_dmdc(images[:3001], u[:, :3000], r=40, s=50, dt=plant.dt)

# %%
# The plate under control
# -----------------------
# Heaters at 80 % of their command, and a camera with noise and two dead
# pixels.


class WeakHeaters(dc.HeatPlant2D):
    """The reference plate whose heaters deliver 80 % of the command."""

    def step(self, x, u):
        return super().step(x, 0.8 * np.asarray(u))


true_plant = WeakHeaters()
rng = np.random.default_rng(1)


def camera(field, dead=(1234, 2020)):
    image = true_plant.observe(field) + 0.01 * rng.standard_normal((50, 50))
    image.ravel()[list(dead)] = np.nan
    return image


def camera_without_dead_pixels(field):
    # The paper's MPC projects the image and cannot skip a NaN pixel.
    return np.nan_to_num(camera(field, dead=()))


# %%
# Two controllers
# ---------------
# Margins from the 1000 validation steps: the model's steady prediction
# error per pixel (the default statistic).  The filter gets the camera's
# noise level.

margins = dc.constraint_margins(model, images[3000:], u[:, 3000:])
print(f"largest margin {margins.pixel_upper.max():.4f}, on "
      f"{int((margins.pixel_upper > 1e-3).sum())} of 2500 pixels above 1e-3")

target = dc.gaussian_field()
paper = dc.MPC(model)
paper.set_target(target)
estimator = dc.KalmanFilter(model, measurement_std=0.01, disturbance="input")
offset_free = dc.MPC(model, estimator=estimator, output_margin=margins)
offset_free.set_target(target)

runs = {"paper's MPC": dc.closed_loop(true_plant, paper, steps=60,
                                      measure=camera_without_dead_pixels),
        "offset-free + margins": dc.closed_loop(true_plant, offset_free,
                                                steps=60, measure=camera)}
# The best steady state of the TRUE plate: its heaters reach 0.8 * 10.
limit = dc.steady_state_limit(plant, target, u_min=0.0, u_max=8.0,
                              y_min=0.0, y_max=1.0)
for name, run in runs.items():
    print(f"{name:22s} final error / limit {run.final_error / limit.error:.3f}, "
          f"largest violation of 30 °C over the last 20 steps "
          f"{run.max_violation[-20:].max():.4f}, median step "
          f"{1e3 * np.median(run.solve_times):.1f} ms")

figure, ax = dc.plot_tracking_error(runs, limit=limit, logy=True,
                                    limit_label="true plate's limit")

# %%
# The estimated heater offsets
# ----------------------------
# The weak heaters deliver ``0.8 u``: the offset the filter should find is
# ``-0.2 u`` for the applied input.

from matplotlib.figure import Figure  # noqa: E402

figure = Figure(figsize=(6, 3.5), layout="constrained")
ax = figure.add_subplot()
applied = runs["offset-free + margins"].inputs[:, -1]
ax.plot(-0.2 * applied, "o", label="true offset $-0.2\\,u$")
ax.plot(estimator.disturbance, "x", label="estimated $d$")
ax.set_xlabel("heater")
ax.set_ylabel("input offset (scaled units)")
ax.legend()

# %%
# Which heater is weak?
# ---------------------
# The estimated offset ``d`` is also a diagnostic: on the nominal plate with
# only heater 14 at half gain, the heaters' effects relative to the model's,
# ``(u + d) / u``, single it out (``ClosedLoopResult.actuator_report``, or
# :func:`dmdctrl.flag_actuators` on any run).

gain = np.ones(plant.n_inputs)
gain[14] = 0.5
diagnosed = dc.MPC(model, disturbance="input")
diagnosed.set_target(target)
report = dc.closed_loop(plant, diagnosed, steps=40,
                        input_gain=gain).actuator_report(threshold=0.2)
print(f"flagged heaters {report.flagged}, relative effect of heater 14 "
      f"{report.relative_effect[14]:.2f}, of the others "
      f"{np.nanmin(np.delete(report.relative_effect, 14)):.2f} to "
      f"{np.nanmax(np.delete(report.relative_effect, 14)):.2f}")

figure = Figure(figsize=(6, 3.5), layout="constrained")
ax = figure.add_subplot()
ax.bar(np.arange(plant.n_inputs), report.relative_effect)
ax.axhline(1.0, color="k", linewidth=0.8)
ax.set_xlabel("heater")
ax.set_ylabel("relative effect $(u + d) / u$")
