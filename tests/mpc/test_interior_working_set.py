"""The interior-point method on a working set of rows: the same optimum as
with every row, the rows it needs only; and the large-image steps that use
it (a cold step, a failed dual step)."""

import numpy as np
import pytest

from dmdctrl.mpc import _controller
from dmdctrl.mpc._dual_active_set import _DualActiveSetQP
from mpc_helpers import controllers, held_on_bound, random_system

OPTIONS = dict(horizon=6, u_min=-0.3, u_max=0.3, y_min=-0.5, y_max=0.5)


def _problem(seed, scale, soft, reach=0.2):
    """An MPC on 400 outputs whose first step starts `scale` times beyond
    the output bounds, and the arguments of its interior-point QP (the
    reference's modes drawn from +-`reach`)."""
    system = random_system(seed, p=400)
    rng = np.random.default_rng(seed)
    reference = system.C @ rng.uniform(-reach, reach, 4)
    mpc, = controllers(system, reference, {"soft": soft}, **OPTIONS)
    x = scale * np.linalg.lstsq(system.C, np.ones(400), rcond=None)[0]
    dx0 = mpc._output_pinv @ (system.C @ x) - mpc.target.x
    u_s, y_s = mpc.target.u, mpc.target.y
    (u_low, u_high), (y_low, y_high) = mpc._u_bounds, mpc._y_bounds
    arguments = (dx0, u_low - u_s, u_high - u_s, y_low - y_s, y_high - y_s,
                 mpc._residual, mpc.penalty if soft else None)
    return mpc, arguments


@pytest.mark.parametrize("seed, scale, soft", [(11, 0.8, False), (12, 1.5, True),
                                                (13, 40.0, True)])
def test_working_set_equals_every_row(seed, scale, soft):
    mpc, arguments = _problem(seed, scale, soft)
    every = mpc._new_interior().solve(*arguments)
    working = mpc._new_interior().solve_working_set(*arguments)
    assert working.objective == pytest.approx(every.objective, rel=1e-9)
    np.testing.assert_allclose(working.inputs, every.inputs, atol=1e-5)
    assert working.slack == pytest.approx(every.slack, abs=1e-7)
    assert working.relaxed == every.relaxed
    # Every row was checked at the optimum: none violated beyond what the
    # every-row solve pays for.
    assert working.max_violation == pytest.approx(every.max_violation, abs=1e-7)
    assert working.excess.shape == (6, 800)


def test_working_set_grows_from_a_guess():
    mpc, arguments = _problem(12, 1.5, True)
    cold = mpc._new_interior().solve_working_set(*arguments)
    # Started from the optimum's binding and paid rows, one round suffices.
    warm = mpc._new_interior().solve_working_set(
        *arguments, guess=cold.binding | cold.saturated)
    assert cold.rounds > 1 and warm.rounds == 1
    assert warm.objective == pytest.approx(cold.objective, rel=1e-9)


@pytest.mark.parametrize("seed, scale", [(12, 1.5), (13, 40.0)])
def test_dual_method_warmed_by_the_interior_point_sets(seed, scale):
    """The dual method started from the interior point's sets of a step
    (input sides, binding and saturated rows) solves the next step to the
    same optimum as from its own sets."""
    mpc, arguments = _problem(seed, scale, True)
    solution = mpc._new_interior().solve_working_set(*arguments)
    own = _DualActiveSetQP(mpc._predictor, mpc.tolerance, 10_000)
    warmed = _DualActiveSetQP(mpc._predictor, mpc.tolerance, 10_000)
    assert own.is_cold and warmed.is_cold
    own.solve(arguments[0], mpc.penalty)
    warmed.warm_from(solution.input_side, solution.binding, solution.saturated)
    assert not warmed.is_cold
    following = mpc.A @ arguments[0] * 0.9
    expected = own.solve(following, mpc.penalty)
    result = warmed.solve(following, mpc.penalty)
    assert result.objective == pytest.approx(expected.objective, rel=1e-9)
    np.testing.assert_allclose(result.inputs, expected.inputs, atol=1e-6)


def test_cold_large_image_step_by_the_interior_point(monkeypatch):
    """A field held on its bound (most rows on the bound dependent), with the
    large-image path from 199 pixels: the cold step is the interior point's,
    polished, and equals Clarabel's (held_on_bound checks every step)."""
    monkeypatch.setattr(_controller, "_LARGE_IMAGE_PIXELS", 199)
    statuses = []
    for mpc in held_on_bound({"active_set_prediction": True}, steps=5):
        statuses.append(mpc.last.status)
    assert "INTERIOR_POINT" in statuses or "ACTIVE_SET_VERIFIED" in statuses
    assert "PIQP_SOLVED" not in statuses
