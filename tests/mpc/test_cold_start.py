"""The first step without a prediction: the active set searched from the
empty set (dual active-set steps on the prediction's Riccati store), then
certified by the prediction's KKT check -- against PIQP with every output
row and against Clarabel."""

import numpy as np
import pytest

import dmdctrl as dc
from dmdctrl.mpc import _active_set
from mpc_helpers import cvxpy_tracking, random_system, reference_plate_steps


def all_rows_peer(model, **options):
    """PIQP with every output row and no prediction: the reference QP."""
    return dc.MPC(model, constraints="all", active_set_prediction=False,
                  **options)


@pytest.mark.parametrize("horizon", [10, 20])
def test_first_step_on_the_reference_plate(reference_model, horizon):
    # The README loop's first step from the zero field: the heaters
    # saturate over the first stages, the image corners sit on their lower
    # bound at the first stage and (N = 20) the Gaussian's peak on its upper
    # bound at the late stages.
    plant = dc.HeatPlant2D()
    ours = dc.MPC(reference_model, horizon=horizon)
    peer = all_rows_peer(reference_model, horizon=horizon)
    for mpc in (ours, peer):
        mpc.set_target(dc.gaussian_field())
    y = plant.observe(np.zeros(plant.grid_shape))
    ours.control(y)
    peer.control(y)
    assert ours.last.status == "ACTIVE_SET_VERIFIED"
    assert ours.last.solves == 0 and ours.last.rows >= 3
    assert ours.last.objective == pytest.approx(peer.last.objective, rel=1e-8)
    # The applied input to PIQP's accuracy; the plan's last inputs move the
    # cost so little that PIQP leaves them less accurate.
    scale = max(1.0, np.abs(peer.last.inputs).max())
    np.testing.assert_allclose(ours.last.inputs[:, 0], peer.last.inputs[:, 0],
                               rtol=0, atol=1e-6 * scale)
    np.testing.assert_allclose(ours.last.inputs, peer.last.inputs, rtol=0,
                               atol=1e-4 * scale)
    # The certified set is the next step's prediction: the second step is
    # certified too.
    ours.control(plant.observe(plant.step(np.zeros(plant.grid_shape),
                                          ours.last.inputs[:, 0])))
    assert ours.last.status == "ACTIVE_SET_VERIFIED"


def random_first_step(seed, y_max):
    """A hard-bounded MPC of a random system (N q = 240) and a random
    initial measurement far from its target."""
    system = random_system(seed, r=6, q=12, p=40)
    rng = np.random.default_rng(100 + seed)
    mpc = dc.MPC(system, horizon=20, u_min=-0.3, u_max=0.3, y_min=-y_max,
                 y_max=y_max, soft=False)
    mpc.set_target(system.C @ rng.uniform(-1.0, 1.0, 6))
    return mpc, system.C @ rng.uniform(-3.0, 3.0, 6)


@pytest.mark.parametrize("seed, y_max", [(2, 0.4), (5, 0.4), (3, 0.25),
                                         (5, 0.15)])
def test_first_step_on_random_systems_equals_clarabel(seed, y_max):
    # Saturated inputs and binding output rows at once; the hard QP stated
    # directly in x_k, u_k.
    mpc, y = random_first_step(seed, y_max)
    mpc.control(y)
    assert mpc.last.status == "ACTIVE_SET_VERIFIED"
    u0, objective = cvxpy_tracking(mpc, y, mpc.target.x, mpc.target.u)
    assert mpc.last.objective == pytest.approx(objective, rel=1e-7)
    np.testing.assert_allclose(mpc.last.inputs[:, 0], u0, atol=1e-6)
    inputs = mpc.last.inputs
    saturated = np.isclose(np.abs(inputs), 0.3, atol=1e-9).sum()
    assert saturated > 0 and mpc.last.rows > 0, (saturated, mpc.last.rows)


@pytest.mark.parametrize("seed, y_max", [(0, 0.4), (4, 0.25)])
def test_an_infeasible_hard_qp_is_still_reported(seed, y_max):
    # Every u_0 keeps the first stage within its bounds, a later stage
    # cannot be: the search finds no set and PIQP reports the infeasibility.
    mpc, y = random_first_step(seed, y_max)
    dx0 = mpc.project(y) - mpc.target.x
    assert not mpc._first_stage_infeasible(dx0)
    with pytest.raises(dc.MPCInfeasibleError):
        mpc.control(y)


def test_a_search_that_runs_out_falls_back_to_piqp(monkeypatch,
                                                   reference_model):
    plant = dc.HeatPlant2D()
    y = plant.observe(np.zeros(plant.grid_shape))
    searched = dc.MPC(reference_model, horizon=10)
    searched.set_target(dc.gaussian_field())
    searched.control(y)
    monkeypatch.setattr(_active_set, "_COLD_START_STEPS_PER_STAGE", 0)
    capped = dc.MPC(reference_model, horizon=10)
    capped.set_target(dc.gaussian_field())
    dx0 = capped.project(y) - capped.target.x
    assert capped._predictor.solve_cold(dx0) is None
    assert capped._predictor.rejection == "cold start not found"
    assert capped._predictor.prediction is None
    capped.control(y)
    assert capped.last.status == "PIQP_SOLVED" and capped.last.polished
    assert capped.last.objective == pytest.approx(searched.last.objective,
                                                  rel=1e-10)


def test_reset_searches_again(reference_model):
    mpc = dc.MPC(reference_model, horizon=10)
    fresh = dc.MPC(reference_model, horizon=10)
    for controller in (mpc, fresh):
        controller.set_target(dc.gaussian_field())
    plant, x = reference_plate_steps(mpc, 3)
    mpc.reset()
    mpc.control(plant.observe(x))
    fresh.control(plant.observe(x))
    assert mpc.last.status == fresh.last.status == "ACTIVE_SET_VERIFIED"
    np.testing.assert_allclose(mpc.last.inputs, fresh.last.inputs, atol=1e-10)


def test_small_problems_keep_piqp_first_step():
    # Below N q = 200 PIQP's step is cheap: no search.
    system = random_system(0)
    mpc = dc.MPC(system, horizon=8, u_min=-1.0, u_max=1.0)
    mpc.set_target(system.C @ np.ones(4))
    mpc.control(np.zeros(30))
    assert mpc.last.status == "PIQP_SOLVED"


def test_a_new_target_keeps_the_factors_and_searches_again(reference_model):
    # The LQ factor and the stored Schur entries depend on the model, the
    # weights and the horizon only: a new target takes them over, and its
    # first step equals a fresh controller's.
    mpc = dc.MPC(reference_model, horizon=10)
    mpc.set_target(dc.gaussian_field())
    plant, x = reference_plate_steps(mpc, 3)
    stores = mpc._predictor._stores
    mpc.set_target(0.8 * dc.gaussian_field())
    assert mpc._predictor._stores is stores and mpc._predictor.prediction is None
    fresh = dc.MPC(reference_model, horizon=10)
    fresh.set_target(0.8 * dc.gaussian_field())
    mpc.control(plant.observe(x))
    fresh.control(plant.observe(x))
    assert mpc.last.status == fresh.last.status == "ACTIVE_SET_VERIFIED"
    np.testing.assert_allclose(mpc.last.inputs, fresh.last.inputs, atol=1e-10)
    assert mpc.last.objective == pytest.approx(fresh.last.objective, rel=1e-12)


def _optimal_sets(mpc):
    """The last certified step's active set as a guess ``(side, rows)``:
    inputs at a bound and output rows on theirs, unshifted."""
    predictor, tol = mpc._predictor, 1e3 * mpc.tolerance
    inputs = mpc.last.inputs.T.ravel() - np.tile(mpc.target.u, mpc.horizon)
    side = np.zeros(inputs.size, dtype=np.int8)
    side[inputs <= predictor.du_min + tol] = -1
    side[inputs >= predictor.du_max - tol] = 1
    # (last.states holds x_0 .. x_N, one per column)
    stages = (mpc.C @ (mpc.last.states[:, 1:] - mpc.target.x[:, None])).T
    rows = np.concatenate([stages >= predictor.y_max - tol,
                           stages <= predictor.y_min + tol], axis=1)
    return side.reshape(mpc.horizon, -1), rows


@pytest.mark.parametrize("seed, y_max", [(2, 0.4), (5, 0.4), (3, 0.25)])
def test_a_search_from_any_guess_equals_clarabel(monkeypatch, seed, y_max):
    # The optimum's own set starts the search as it is; that set with
    # every input flipped to its other bound, and a guess with rows that
    # do not bind, lose their constraints with negative multipliers (down
    # to the box optimum's start if none is left).  Each search ends at the
    # one optimum.
    from dmdctrl.mpc import _cold_start
    mpc, y = random_first_step(seed, y_max)
    mpc.control(y)
    _, objective = cvxpy_tracking(mpc, y, mpc.target.x, mpc.target.u)
    side, rows = _optimal_sets(mpc)
    assert side.any() and rows.any()
    # One row that does not bind joins each stage with room for it (the
    # model has r = 6 states: more rows per stage would be dependent).
    wrong_rows = rows.copy()
    for stage in np.flatnonzero(rows.sum(axis=1) < 5):
        wrong_rows[stage, np.flatnonzero(~rows[stage])[stage]] = True
    boxes = []
    original = _cold_start._box_optimum
    monkeypatch.setattr(_cold_start, "_box_optimum",
                        lambda *args: boxes.append(1) or original(*args))
    dx0 = mpc.project(y) - mpc.target.x
    for number, guess in enumerate(((side, rows), (-side, rows),
                                    (np.zeros_like(side), wrong_rows))):
        found = mpc._predictor.solve_cold(dx0, start=guess)
        assert found is not None
        assert found.objective == pytest.approx(objective, rel=1e-7)
        if number == 0:
            assert not boxes


def test_a_singular_guess_falls_back_to_the_box_start(monkeypatch):
    # A row guessed twice over (upper and lower side of one pixel at one
    # stage) makes the guess's Schur complement singular: the search starts
    # from the box optimum instead and still finds the optimum.
    mpc, y = random_first_step(2, 0.4)
    mpc.control(y)
    cold = mpc.last.objective
    side, rows = _optimal_sets(mpc)
    p = mpc.C.shape[0]
    rows = rows.copy()
    rows[3, 0] = rows[3, p] = True
    from dmdctrl.mpc import _cold_start
    boxes = []
    original = _cold_start._box_optimum
    monkeypatch.setattr(_cold_start, "_box_optimum",
                        lambda *args: boxes.append(1) or original(*args))
    dx0 = mpc.project(y) - mpc.target.x
    found = mpc._predictor.solve_cold(dx0, start=(side, rows))
    assert boxes and found is not None
    assert found.objective == pytest.approx(cold, rel=1e-9)


def test_rounds_that_cycle_hand_over_to_the_search(monkeypatch,
                                                   reference_model):
    # The reference plate recovering from a hot start (1.2 everywhere,
    # above y_max = 1): as the heaters come on again, the prediction's
    # primal-dual rounds do not certify some steps; the dual search from
    # the same guess does, with all-rows PIQP's objective (no PIQP step).
    # The first step after the hot ones is the dual method's, also equal to
    # all-rows PIQP.
    from dmdctrl.mpc._active_set import _ActiveSetPredictor
    searched = []
    original = _ActiveSetPredictor.solve_cold

    def counted(self, dx0, max_steps=None, start=None):
        if start is not None:
            searched.append(dx0)
        return original(self, dx0, max_steps, start)

    monkeypatch.setattr(_ActiveSetPredictor, "solve_cold", counted)
    plant = dc.HeatPlant2D()
    mpc = dc.MPC(reference_model, horizon=10)
    mpc.set_target(dc.gaussian_field())
    x = np.full(plant.grid_shape, 1.2)
    x[[0, -1]] = x[:, [0, -1]] = 0.0
    statuses, checked, after_hot = [], 0, None
    for _ in range(11):
        y = plant.observe(x)
        before = len(searched)
        x = plant.step(x, mpc.control(y))
        statuses.append(mpc.last.status)
        if after_hot is None and not mpc.last.relaxed:
            # The first step after the hot ones: the dual method's, warm
            # from the last hot step (no prediction to start from).
            after_hot = mpc.last
            assert after_hot.status == "DUAL_ACTIVE_SET"
            peer = all_rows_peer(reference_model, horizon=10)
            peer.set_target(dc.gaussian_field())
            peer.control(y)
            assert after_hot.objective == pytest.approx(peer.last.objective,
                                                        rel=1e-8)
        if len(searched) > before and checked < 2:
            assert mpc.last.status == "ACTIVE_SET_VERIFIED"
            peer = all_rows_peer(reference_model, horizon=10)
            peer.set_target(dc.gaussian_field())
            peer.control(y)
            assert mpc.last.objective == pytest.approx(peer.last.objective,
                                                       rel=1e-8)
            checked += 1
    assert checked == 2, statuses
    assert "PIQP_SOLVED" not in statuses, statuses
