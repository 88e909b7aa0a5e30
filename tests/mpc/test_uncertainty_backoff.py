"""The offset-free MPC's uncertainty back-off is exact only near the bounds
(dmdctrl/mpc/_uncertainty_backoff.py): the same steps as the exact back-off
on every pixel."""

import numpy as np
import pytest

import dmdctrl as dc
from dmdctrl.mpc import _uncertainty_backoff


def _loop(model, steps=30):
    """The robustness study's offset-free MPC on the reference plate; the
    inputs, the controller, the exact pixels per step and the input the
    last back-off was computed at (the previous target's, as commanded)."""
    kf = dc.KalmanFilter(model, disturbance="combined",
                         residual_std=dc.estimation.residual_walk_std(2.5e-3, 0.01),
                         uncertainty_backoff=2.0)
    mpc = dc.MPC(model, estimator=kf)
    mpc.set_target(dc.gaussian_field())
    plant = dc.HeatPlant2D()
    x = np.zeros(plant.grid_shape)
    inputs, exact = [], []
    for _ in range(steps):
        previous_target = mpc.target.u.copy()
        u = mpc.control(plant.observe(x))
        x = plant.step(x, u)
        inputs.append(u)
        state = mpc._offset_free._backoff
        exact.append(None if state.exact is None else state.exact.copy())
    return (np.array(inputs), mpc, exact,
            mpc._offset_free.command(previous_target))


@pytest.fixture(scope="module")
def exact_everywhere(reference_model):
    """The loop with the exact back-off on every pixel at every step."""
    patch = pytest.MonkeyPatch()
    original = _uncertainty_backoff.UncertaintyBackoff._set_exact
    patch.setattr(_uncertainty_backoff.UncertaintyBackoff, "_set_exact",
                  lambda self, exact: original(self, None))
    try:
        return _loop(reference_model)
    finally:
        patch.undo()


def test_backoff_on_the_bound_gives_the_exact_steps(reference_model,
                                                    exact_everywhere):
    inputs, mpc, exact, backoff_input = _loop(reference_model)
    # (To the single precision of the every-pixel product: about 1e-7 of
    # the largest variance, 2e-8 on inputs of up to 10.)
    np.testing.assert_allclose(inputs, exact_everywhere[0], rtol=0, atol=1e-6)
    # Most pixels did take the bound by the end (the point of it) ...
    assert exact[-1] is not None and np.count_nonzero(exact[-1]) < 50
    # ... a proven upper bound of the exact back-off, equal to it on the
    # exact pixels.
    kf = mpc.estimator
    state = mpc._offset_free._backoff
    full = np.minimum(kf.output_backoff(backoff_input), state._gap)
    assert np.all(state.values >= full - 1e-9)
    np.testing.assert_allclose(state.values[exact[-1]], full[exact[-1]],
                               rtol=1e-6, atol=1e-12)


def test_pixels_that_reach_their_bound_are_solved_again_exactly(
        reference_model, exact_everywhere, monkeypatch):
    # No pixel is predicted exact: every one that binds must be found by
    # the check after the step, and the step solved again.
    monkeypatch.setattr(_uncertainty_backoff, "_NEAR", -np.inf)
    solves = []
    original = _uncertainty_backoff.UncertaintyBackoff.unresolved

    def counted(self, target_excess, plan_excess, rounds):
        again = original(self, target_excess, plan_excess, rounds)
        solves.append(again)
        return again

    monkeypatch.setattr(_uncertainty_backoff.UncertaintyBackoff, "unresolved",
                        counted)
    inputs = _loop(reference_model)[0]
    np.testing.assert_allclose(inputs, exact_everywhere[0], rtol=0, atol=1e-6)
    assert any(solves)
