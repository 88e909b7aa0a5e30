"""The interior-point method of the multistage tracking QP against
Clarabel (cvxpy), all-rows PIQP, the working set and the dual method."""

import control
import cvxpy as cp
import numpy as np
import pytest

import dmdctrl as dc
from dmdctrl.mpc import _active_set
from dmdctrl.mpc._interior_point import _InteriorPointQP
from mpc_helpers import (BOUNDED, CLARABEL, controllers, cvxpy_tracking,
                         drifting_closed_loop, held_on_bound, input_offset_loop,
                         hot_start_against, random_system)

INTERIOR = {"method": "interior_point"}
ALL_ROWS = {"constraints": "all", "active_set_prediction": False}


def random_multistage_qp(seed, soft, r=4, q=2, p=30, N=6):
    """A deviation QP with an unbounded input side and some infinite
    output bounds; soft ones start far outside the bounds."""
    rng = np.random.default_rng(seed)
    basis = np.linalg.qr(rng.standard_normal((r, r)))[0]
    A = basis @ np.diag(rng.uniform(0.5, 1.05, r)) @ basis.T
    B = rng.standard_normal((r, q))
    C = np.linalg.qr(rng.standard_normal((p, r)))[0]
    weights = dict(Q=np.eye(r), QN=2 * np.eye(r), R=0.1 * np.eye(q))
    du_min, du_max = np.full(q, -0.5), np.full(q, 0.5)
    du_max[0] = np.inf
    y_low = -0.2 - 0.1 * rng.random(p)
    y_high = 0.2 + 0.1 * rng.random(p)
    y_low[:3] = -np.inf
    data = dict(A=A, B=B, C=C, N=N,
                dx0=rng.standard_normal(r) * (3.0 if soft else 0.7),
                du_min=du_min, du_max=du_max, y_low=y_low, y_high=y_high,
                residual=0.01 * rng.standard_normal(r), **weights)
    return data


def clarabel(data, penalty):
    """The same QP stated directly in x_k, u_k (L1 penalty by cvxpy's pos)."""
    A, B, C, N = data["A"], data["B"], data["C"], data["N"]
    r, q = B.shape
    x, u = cp.Variable((r, N + 1)), cp.Variable((q, N))
    constraints = [x[:, 0] == data["dx0"],
                   x[:, 1:] == A @ x[:, :-1] + B @ u + data["residual"][:, None]]
    for bound, sign in ((data["du_min"], 1), (data["du_max"], -1)):
        finite = np.isfinite(bound)
        constraints.append(sign * u[finite, :] >= sign * bound[finite, None])
    cost = (sum(cp.quad_form(x[:, k], data["Q"]) for k in range(N))
            + cp.quad_form(x[:, N], data["QN"])
            + sum(cp.quad_form(u[:, k], data["R"]) for k in range(N)))
    Y = C @ x[:, 1:]
    low, high = np.isfinite(data["y_low"]), np.isfinite(data["y_high"])
    over = Y[high, :] - data["y_high"][high, None]
    under = data["y_low"][low, None] - Y[low, :]
    if penalty is None:
        constraints += [over <= 0, under <= 0]
    else:
        cost = cost + penalty * (cp.sum(cp.pos(over)) + cp.sum(cp.pos(under)))
    problem = cp.Problem(cp.Minimize(cost), constraints)
    problem.solve(**CLARABEL)
    return problem.status, problem.value, None if u.value is None else u.value.T


def solve(data, penalty):
    qp = _InteriorPointQP(data["A"], data["B"], data["C"], data["Q"],
                          data["QN"], data["R"], data["N"], 1e-9)
    return qp.solve(data["dx0"], data["du_min"], data["du_max"],
                    data["y_low"], data["y_high"], data["residual"], penalty)


@pytest.mark.parametrize("seed", [1, 4, 7, 10, 15, 19])
def test_hard_qp_equals_clarabel(seed):
    """Some with output rows at their bound, some with inputs at theirs."""
    data = random_multistage_qp(seed, soft=False)
    status, value, inputs = clarabel(data, None)
    assert status == "optimal"
    solution = solve(data, None)
    assert solution.objective == pytest.approx(value, rel=1e-8, abs=1e-10)
    np.testing.assert_allclose(solution.inputs, inputs, atol=1e-6)
    assert solution.max_violation <= 1e-9 and not solution.relaxed


@pytest.mark.parametrize("seed", range(6))
def test_soft_qp_equals_clarabel(seed):
    """Rows violated at the start, some priced (violated whatever the inputs
    do), some at their kink, inputs at their bounds."""
    data = random_multistage_qp(seed, soft=True)
    status, value, inputs = clarabel(data, 1e3)
    assert status == "optimal"
    solution = solve(data, 1e3)
    assert solution.objective == pytest.approx(value, rel=1e-8)
    np.testing.assert_allclose(solution.inputs, inputs, atol=1e-5)
    at_bound = (np.isclose(solution.inputs, data["du_min"], atol=1e-7)
                | np.isclose(solution.inputs, data["du_max"], atol=1e-7))
    assert solution.relaxed and at_bound.any()


def test_some_rows_at_their_kink_and_some_priced():
    data = random_multistage_qp(2, soft=True)
    solution = solve(data, 1e3)
    outputs = solution.outputs.T                              # (N, p)
    at_kink = (np.isclose(outputs, data["y_high"], atol=1e-7)
               | np.isclose(outputs, data["y_low"], atol=1e-7))
    assert solution.priced > 0 and at_kink.any()
    assert solution.candidates.shape == (data["N"], 2 * data["C"].shape[0])


@pytest.mark.parametrize("seed", [0, 2, 6, 8, 13])
def test_infeasible_hard_qp_raises(seed):
    data = random_multistage_qp(seed, soft=False)
    status, _, _ = clarabel(data, None)
    assert status == "infeasible"
    with pytest.raises(dc.MPCInfeasibleError, match="infeasible"):
        solve(data, None)


def test_cost_is_linear_in_the_horizon():
    """The same QP at N = 8 and N = 32: Riccati factors per stage, so the
    Newton iteration's flop count grows like N (checked through the factor
    count, not a timing)."""
    from dmdctrl.mpc import _riccati
    counts = {}
    original = _riccati.RiccatiFactor.__init__

    def counting(self, A, B, Q_stages, R_stages, free=None):
        counts[len(Q_stages)] = counts.get(len(Q_stages), 0) + 1
        original(self, A, B, Q_stages, R_stages, free)

    _riccati.RiccatiFactor.__init__ = counting
    try:
        for N in (8, 32):
            data = random_multistage_qp(3, soft=False, N=N)
            assert solve(data, None).iterations < 40
    finally:
        _riccati.RiccatiFactor.__init__ = original
    assert set(counts) == {8, 32}


@pytest.mark.parametrize("soft", [False, True])
def test_closed_loop_equals_the_working_set(system, reference, soft):
    """Step by step the same inputs and objectives as PIQP's working set
    (and Clarabel on some steps)."""
    ours, working = controllers(system, reference, INTERIOR, {}, soft=soft,
                                **BOUNDED)
    statuses = set()
    for k, y in enumerate(drifting_closed_loop(ours)):
        working.control(y)
        statuses.add(ours.last.status)
        np.testing.assert_allclose(ours.last.inputs, working.last.inputs,
                                   atol=1e-6)
        assert ours.last.objective == pytest.approx(working.last.objective,
                                                    rel=1e-8, abs=1e-10)
        if k % 8 == 0:
            _, value = cvxpy_tracking(ours, y, ours.target.x, ours.target.u)
            assert ours.last.objective == pytest.approx(value, rel=1e-8,
                                                        abs=1e-10)
        assert ours.last.max_violation <= 1e-9
    assert "INTERIOR_POINT" in statuses


def test_field_held_on_its_bound():
    """1600 rows on their bound (r = 4): Clarabel's answer (the helper's
    checks), and the polish certifies an independent subset."""
    for mpc in held_on_bound(INTERIOR):
        assert mpc.last.status in ("INTERIOR_POINT", "ACTIVE_SET_VERIFIED")


def test_hot_start_equals_the_dual_method_and_per_row_slacks():
    """Every output far above its bound: the same soft answers as the dual
    method and as PIQP with one slack per row."""
    system = random_system(11, p=120)
    options = dict(horizon=6, u_min=-0.3, u_max=0.3, y_min=-0.5, y_max=0.5)
    rng = np.random.default_rng(1)
    reference = system.C @ rng.uniform(-0.2, 0.2, 4)
    x = 40.0 * np.linalg.lstsq(system.C, np.ones(120), rcond=None)[0]
    ours, dual = controllers(system, reference, INTERIOR,
                             {"method": "dual_active_set"}, **options)
    relaxed = 0
    for mine, theirs in hot_start_against(ours, dual, system, x, 6):
        assert mine.relaxed == theirs.relaxed
        assert mine.status == "INTERIOR_POINT" or not mine.relaxed
        relaxed += mine.relaxed
    assert relaxed >= 2
    ours, per_row = controllers(system, reference, INTERIOR, ALL_ROWS,
                                **options)
    hot_start_against(ours, per_row, system, x, 3)


def test_hard_controller_raises_infeasible(system, reference):
    hard, = controllers(system, reference, {**INTERIOR, "soft": False},
                        horizon=5, u_min=-0.1, u_max=0.1, y_min=-0.5,
                        y_max=0.8)
    y = hard.C @ (hard.C.T @ np.full(hard.n_outputs, 5.0))
    with pytest.raises(dc.MPCInfeasibleError, match="infeasible"):
        hard.control(y)


def test_iteration_cap_raises_a_clear_error(system, reference):
    ours, = controllers(system, reference, INTERIOR, **BOUNDED)
    ours._interior.max_iterations = 1
    ours.active_set_prediction = False
    ours._predictor = None
    with pytest.raises(dc.MPCError, match="did not converge in 1 iterations"):
        ours.control(ours.C @ (3.0 * ours.target.x))


def test_offset_free_tracking_moves_the_bounds(system, reference):
    """With an input-disturbance estimator the target and the deviation
    bounds move every step: same inputs as the working set."""
    ours, working = controllers(system, reference, INTERIOR, {},
                                disturbance="input", **BOUNDED)
    for y, u in input_offset_loop(ours, 6):
        np.testing.assert_allclose(u, working.control(y), atol=1e-7)


def test_long_horizon_without_the_condensed_prediction(monkeypatch):
    """N q > 2000: no condensed matrices; the interior point and the
    prediction's Riccati path (both linear in N)."""
    # The first step by the interior point, not the prediction's cold start.
    monkeypatch.setattr(_active_set, "_COLD_START_FROM", 10 ** 9)
    system = control.ss([[0.9, 0.1], [0.0, 0.8]], [[1.0], [0.5]],
                        [[1.0, 0.0], [0.0, 1.0], [1.0, 1.0]], 0, 1.0)
    long, short = (dc.MPC(system, horizon=N, u_max=1.0, y_max=2.0, **INTERIOR)
                   for N in (2100, 40))
    for mpc in (long, short):
        mpc.set_target([1.0, 0.5, 1.5])
    assert long._predictor.riccati
    u_long, u_short = long.control([0.0, 0.0, 0.0]), short.control([0.0] * 3)
    assert long.last.status == "INTERIOR_POINT"
    np.testing.assert_allclose(u_long, u_short, atol=1e-6)
