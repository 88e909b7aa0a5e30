"""MPC: dependent active rows, a field held on its bound, hot starts (issue 11)."""

import control
import numpy as np
import pytest

from mpc_helpers import (BOUNDED, controllers, cvxpy_tracking, held_on_bound,
                         random_system)


def test_duplicated_binding_rows_are_certified(reference):
    """Each output three times: every binding row has two dependent twins."""
    base = random_system(3)
    C = np.vstack([base.C] * 3)
    system = control.ss(base.A, base.B, C, 0, 1.0)
    mpc, full = controllers(system, np.tile(reference, 3), {},
                            {"constraints": "all", "active_set_prediction": False},
                            **BOUNDED)
    y = C @ (1.1 * mpc.target.x)
    statuses = []
    for _ in range(3):
        u0 = mpc.control(y)
        statuses.append((mpc.last.status, mpc.last.polished))
        expected, value = cvxpy_tracking(mpc, y, mpc.target.x, mpc.target.u)
        np.testing.assert_allclose(u0, expected, atol=1e-7)
        assert mpc.last.objective == pytest.approx(value, rel=1e-8)
        full.control(y)
        assert mpc.last.objective == pytest.approx(full.last.objective, rel=1e-8)
    # Dependent rows no longer send the step to PIQP unpolished.
    assert mpc.last.rows > 0
    assert statuses[0] == ("PIQP_SOLVED", True)
    assert statuses[-1][0] == "ACTIVE_SET_VERIFIED"


def test_field_held_on_its_bound_stays_small():
    """Target on the lower bound of every output (p = 200 >> r = 4), as for
    a plate held at ambient: non-negative modes, heaters and dynamics."""
    for mpc in held_on_bound({}):
        assert not mpc.last.relaxed
        # At most 2 r (and 32) rows per stage are carried, not all p.
        assert mpc._tracking.hard.members.sum(axis=1).max() <= 32
    assert mpc.last.status == "ACTIVE_SET_VERIFIED"


def test_hot_start_split_penalty_equals_per_row_slacks():
    """Every output far above its bound: the linear pricing of the violated
    rows (few slack rows) gives the per-row-slack QP's solution."""
    system = random_system(11, p=120)
    options = dict(horizon=6, u_min=-0.3, u_max=0.3, y_min=-0.5, y_max=0.5)
    rng = np.random.default_rng(1)
    reference = system.C @ rng.uniform(-0.2, 0.2, 4)
    split, per_row = controllers(system, reference, {},
                                 {"constraints": "all", "active_set_prediction": False},
                                 **options)
    x = 40.0 * np.linalg.lstsq(system.C, np.ones(120), rcond=None)[0]
    relaxed = []
    for _ in range(6):
        y = system.C @ x
        u = split.control(y)
        u_reference = per_row.control(y)
        np.testing.assert_allclose(u, u_reference, atol=1e-6)
        assert split.last.objective == pytest.approx(per_row.last.objective,
                                                     rel=1e-8)
        assert split.last.slack == pytest.approx(per_row.last.slack, abs=1e-6)
        if split.last.relaxed:
            outputs = system.C @ split.last.states[:, 1:]
            violated = int(np.sum(np.abs(outputs) > 0.5 + 1e-6))
            relaxed.append((split.last.rows, violated))
        x = system.A @ x + system.B @ u
    assert len(relaxed) >= 2
    # The violated rows are priced in the cost, not handed to PIQP.
    rows, violated = relaxed[0]
    assert violated > 100 and rows < violated / 4


def test_first_stage_reach_is_the_box_corners_extremes():
    from itertools import product

    from dmdctrl.mpc._working_set import first_stage_reach

    rng = np.random.default_rng(4)
    C, B = rng.standard_normal((7, 4)), rng.standard_normal((4, 3))
    B[:, 2] = 0.0                       # an input with no effect, unbounded
    du_min, du_max = np.array([-1.0, 0.0, -np.inf]), np.array([2.0, 0.5, np.inf])
    low, high = first_stage_reach(C @ B, du_min, du_max)
    corners = np.array([C @ B @ np.array([a, b, 0.0])
                        for a, b in product((-1.0, 2.0), (0.0, 0.5))])
    np.testing.assert_allclose(low, corners.min(axis=0), atol=1e-12)
    np.testing.assert_allclose(high, corners.max(axis=0), atol=1e-12)


def test_first_stage_reach_split_gain_equals_the_elementwise_extremes():
    from dmdctrl.mpc._working_set import FirstStageReach, first_stage_reach

    rng = np.random.default_rng(5)
    gain = rng.standard_normal((9, 4))
    reach = FirstStageReach(gain)
    du_min, du_max = -rng.random(4), rng.random(4)
    for got, want in zip(reach(du_min, du_max),
                         first_stage_reach(gain, du_min, du_max)):
        np.testing.assert_allclose(got, want, atol=1e-12)
    # Infinite bounds go through the elementwise form (0 * inf = 0).
    du_max[1] = np.inf
    gain[:, 1] = 0.0
    reach = FirstStageReach(gain)
    for got, want in zip(reach(du_min, du_max),
                         first_stage_reach(gain, du_min, du_max)):
        np.testing.assert_allclose(got, want, atol=1e-12)
