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
