"""MPC method='dual_active_set' against Clarabel, all-rows PIQP and dense
linear algebra (issue 11)."""

import control
import numpy as np
import pytest

import dmdctrl as dc
from dmdctrl.mpc._dual_active_set import _Factor
from dmdctrl.mpc._layout import (_most_violated_rows, _signed_row_sums,
                                 _stage_counts)
from mpc_helpers import (BOUNDED, controllers, cvxpy_sparse_qp, cvxpy_tracking,
                         held_on_bound, hot_start_against, input_offset_loop,
                         drifting_closed_loop, random_system)

DUAL = {"method": "dual_active_set"}
ALL_ROWS = {"constraints": "all", "active_set_prediction": False}


def test_factor_updates_keep_the_goldfarb_idnani_invariants():
    """After adds and removes, J' H J = I and J' N = [R; 0] (a dense check)."""
    rng = np.random.default_rng(0)
    n = 12
    M = rng.standard_normal((n, n))
    H = M @ M.T + n * np.eye(n)
    L = np.linalg.cholesky(H)
    factor = _Factor(np.linalg.inv(L).T)
    normals = []
    for step in range(9):
        a = rng.standard_normal(n)
        factor.add(factor.project(a))
        normals.append(a)
        if step in (3, 6):
            factor.remove(1)
            del normals[1]
    J, R, m = factor.J, factor.R[:factor.m, :factor.m], factor.m
    assert m == len(normals) == 7
    np.testing.assert_allclose(J.T @ H @ J, np.eye(n), atol=1e-10)
    product = J.T @ np.array(normals).T
    np.testing.assert_allclose(product[:m], R, atol=1e-10)
    np.testing.assert_allclose(product[m:], 0.0, atol=1e-10)
    assert np.allclose(R, np.triu(R))
    # The equality-constrained minimiser against a dense KKT solve.
    g, b = rng.standard_normal(n), rng.standard_normal(m)
    v, mu = factor.equality_solution(g, b)
    N = np.array(normals).T
    kkt = np.block([[H, N], [N.T, np.zeros((m, m))]])
    expected = np.linalg.solve(kkt, np.concatenate([-g, b]))
    np.testing.assert_allclose(v, expected[:n], atol=1e-10)
    np.testing.assert_allclose(mu, expected[n:], atol=1e-10)


@pytest.mark.parametrize("count", [1, 3, 50])
def test_pool_rows_are_the_most_violated_of_each_stage_and_side(count):
    """Against a brute-force sort of each stage's and side's rows: the
    `count` largest violations above the tolerance, none below it."""
    rng = np.random.default_rng(count)
    N, p, tol = 4, 30, 1e-9
    violation = rng.standard_normal((N, 2 * p))
    violation[2] = -1.0                         # a stage with none violated
    violation[0, :p] = -np.inf                  # a side blocked entirely
    stage, index = _most_violated_rows(violation, p, count, tol)
    chosen = set(zip(stage.tolist(), index.tolist()))
    expected = set()
    for k in range(N):
        for start in (0, p):
            block = violation[k, start:start + p]
            order = np.argsort(-block)[:count]
            expected |= {(k, start + int(i)) for i in order if block[i] > tol}
    assert chosen == expected
    assert len(chosen) == stage.size


def test_stage_counts_count_each_stages_rows():
    # Against a loop over the stages and the axis count, empty stages and an
    # empty mask included.
    mask = np.random.default_rng(3).random((5, 40)) < 0.3
    mask[2] = False
    counts = _stage_counts(mask)
    assert counts.tolist() == [int(row.sum()) for row in mask]
    assert counts[2] == 0 and counts.dtype == np.intp
    assert _stage_counts(np.zeros((0, 8), dtype=bool)).shape == (0,)


def test_signed_row_sums_equal_the_loop_either_way_round():
    # sum_i s_i C_i per stage (s = +1 upper, -1 lower), by the product with
    # C and by the one with C' (C_rows), against a loop over the rows; a
    # pixel set on both sides cancels.
    rng = np.random.default_rng(4)
    C = rng.standard_normal((30, 4))
    mask = rng.random((3, 60)) < 0.4
    mask[1, 5] = mask[1, 35] = True
    expected = np.array([sum((1.0 if j < 30 else -1.0) * C[j % 30]
                             for j in np.flatnonzero(row)) for row in mask])
    np.testing.assert_allclose(_signed_row_sums(mask, C), expected,
                               atol=1e-13)
    transposed = _signed_row_sums(mask, C, C_rows=np.ascontiguousarray(C.T))
    assert transposed.flags.c_contiguous
    np.testing.assert_allclose(transposed, expected, atol=1e-13)


@pytest.mark.parametrize("active", [0, 1, 5, 9])
def test_added_variable_equals_a_fresh_factorisation(active):
    """A released input grows the factor (no re-factorisation): the grown
    J, R keep J' H J = I and J' N = [R; 0] on the enlarged variables, and
    the equality-constrained minimiser equals a dense KKT solve."""
    rng = np.random.default_rng(active)
    n = 11
    M = rng.standard_normal((n + 1, n + 1))
    H = M @ M.T + np.eye(n + 1)
    # The released variable is index 4 of the full problem; the factor's
    # rows follow the free list, the new variable last.
    order = np.array([j for j in range(n + 1) if j != 4] + [4])
    free = order[:n]
    U = np.linalg.cholesky(H[np.ix_(free, free)]).T
    factor = _Factor(np.linalg.inv(U))
    normals = rng.standard_normal((active, n + 1))
    for a in normals:
        factor.add(factor.project(a[free]))
    factor.add_variable(H[free, 4], H[4, 4], normals[:, 4])
    H_new, N_new = H[np.ix_(order, order)], normals[:, order].T
    J, R, m = factor.J, factor.R[:active, :active], factor.m
    assert J.shape == (n + 1, n + 1) and m == active and J.flags.f_contiguous
    np.testing.assert_allclose(J.T @ H_new @ J, np.eye(n + 1), atol=1e-10)
    product = J.T @ N_new
    np.testing.assert_allclose(product[:m], R, atol=1e-10)
    np.testing.assert_allclose(product[m:], 0.0, atol=1e-10)
    assert np.allclose(R, np.triu(R))
    g, b = rng.standard_normal(n + 1), rng.standard_normal(m)
    v, mu = factor.equality_solution(g, b)
    kkt = np.block([[H_new, N_new], [N_new.T, np.zeros((m, m))]])
    expected = np.linalg.solve(kkt, np.concatenate([-g, b]))
    np.testing.assert_allclose(v, expected[:n + 1], atol=1e-9)
    np.testing.assert_allclose(mu, expected[n + 1:], atol=1e-9)
    # Further updates work on the grown factor.
    a = rng.standard_normal(n + 1)
    factor.add(factor.project(a[order]))
    factor.remove(0)
    N_after = np.column_stack([N_new, a[order]])[:, 1:]
    product = factor.J.T @ N_after
    np.testing.assert_allclose(product[factor.m:], 0.0, atol=1e-10)
    np.testing.assert_allclose(factor.J.T @ H_new @ factor.J, np.eye(n + 1),
                               atol=1e-10)


def test_added_variable_on_an_empty_free_set():
    """Every input fixed, one released: the factor of the 1 x 1 Hessian."""
    factor = _Factor(np.zeros((0, 0)))
    factor.add_variable(np.zeros(0), 4.0, np.zeros(0))
    np.testing.assert_allclose(factor.J, [[0.5]])
    assert factor.m == 0 and factor.J.flags.f_contiguous
    with pytest.raises(np.linalg.LinAlgError, match="positive definite"):
        _Factor(np.eye(1)).add_variable(np.ones(1), 1.0, np.zeros(0))


@pytest.mark.parametrize("soft", [False, True])
def test_dual_equals_clarabel_and_all_rows_over_a_closed_loop(system, reference,
                                                              soft):
    dual, full = controllers(system, reference, DUAL, ALL_ROWS, soft=soft,
                             **BOUNDED)
    rows = []
    for k, y in enumerate(drifting_closed_loop(dual)):
        full.control(y)
        assert dual.last.status == "DUAL_ACTIVE_SET"
        assert dual.last.objective == pytest.approx(full.last.objective,
                                                    rel=1e-6, abs=1e-10)
        if k % 6 == 0:
            expected, value = cvxpy_tracking(dual, y, dual.target.x,
                                             dual.target.u)
            np.testing.assert_allclose(dual.last.inputs[:, 0], expected,
                                       atol=1e-6)
            assert dual.last.objective == pytest.approx(value, rel=1e-8)
        assert dual.last.max_violation <= 1e-9 and not dual.last.relaxed
        rows.append(dual.last.rows)
    assert max(rows) > 0          # the output bounds really bind


def test_duplicated_rows_never_enter_the_active_set_twice(reference):
    """Each output three times: the active set stays independent."""
    base = random_system(3)
    C = np.vstack([base.C] * 3)
    system = control.ss(base.A, base.B, C, 0, 1.0)
    dual, = controllers(system, np.tile(reference, 3), DUAL, **BOUNDED)
    y = C @ (1.1 * dual.target.x)
    for _ in range(3):
        u0 = dual.control(y)
        expected, value = cvxpy_tracking(dual, y, dual.target.x, dual.target.u)
        np.testing.assert_allclose(u0, expected, atol=1e-7)
        assert dual.last.objective == pytest.approx(value, rel=1e-8)
        # At most one of three identical rows is active.
        active = dual._dual._warm_rows
        pixels = {(k, i % system.noutputs % 30, i >= system.noutputs)
                  for k, i, _ in active}
        assert len(pixels) == len(active) > 0


def test_field_held_on_its_bound():
    """Target on the lower bound of all 200 outputs (r = 4): 1600 rows
    touch their bound, the active set has at most N q = 16 constraints."""
    for dual in held_on_bound(DUAL):
        side, rows = dual._dual._warm_side, dual._dual._warm_rows
        assert np.count_nonzero(side) + len(rows) <= 16


def test_hot_start_equals_the_per_row_slack_qp():
    """Every output far above its bound: the soft answer (rows certainly
    violated priced linearly, others by box-bounded multipliers) equals
    PIQP's with one slack per row."""
    system = random_system(11, p=120)
    options = dict(horizon=6, u_min=-0.3, u_max=0.3, y_min=-0.5, y_max=0.5)
    rng = np.random.default_rng(1)
    reference = system.C @ rng.uniform(-0.2, 0.2, 4)
    dual, per_row = controllers(system, reference, DUAL, ALL_ROWS, **options)
    x = 40.0 * np.linalg.lstsq(system.C, np.ones(120), rcond=None)[0]
    relaxed = 0
    for ours, theirs in hot_start_against(dual, per_row, system, x, 6):
        assert ours.relaxed == theirs.relaxed
        relaxed += ours.relaxed
    assert relaxed >= 2
    # The exported slack QP (Clarabel) has the same optimum.
    y = system.C @ (40.0 * np.linalg.lstsq(system.C, np.ones(120), rcond=None)[0])
    fresh, = controllers(system, reference, DUAL, **options)
    fresh.control(y)
    _, value = cvxpy_sparse_qp(fresh.to_qp(y, soft=True))
    assert fresh.last.objective == pytest.approx(value, rel=1e-6)


def test_hard_infeasible_raises(system, reference):
    hard, = controllers(system, reference, {**DUAL, "soft": False}, horizon=5,
                        u_min=-0.1, u_max=0.1, y_min=-0.5, y_max=0.8)
    y = hard.C @ (hard.C.T @ np.full(hard.n_outputs, 5.0))
    hard._dual.solve(hard.project(y) - hard.target.x)
    assert hard._dual.reason == "infeasible"     # the dual method's proof
    with pytest.raises(dc.MPCInfeasibleError, match="infeasible"):
        hard.control(y)                          # PIQP confirms, raises


def test_warm_start_round_trip(system, reference):
    """The warm-started answer equals a cold one (reset) at every step."""
    warm, cold = controllers(system, reference, DUAL, DUAL, **BOUNDED)
    for y in drifting_closed_loop(warm, steps=12):
        cold.reset()
        cold.control(y)
        np.testing.assert_allclose(warm.last.inputs, cold.last.inputs,
                                   atol=1e-9)
        assert warm.last.objective == pytest.approx(cold.last.objective,
                                                    rel=1e-10, abs=1e-12)


def test_the_same_state_again_starts_from_its_own_sets(reference_model):
    """The reference plate's hot start solved twice from the same state (a
    loop that does not move, a frame read twice): the second solve starts
    from the first's sets unshifted -- no pivot -- and has its optimum; a
    state beyond 1e3 tolerances away is the next step (shifted sets), and
    equals a cold solve."""
    from dmdctrl.mpc._dual_active_set import _DualActiveSetQP
    mpc = dc.MPC(reference_model, horizon=10)
    mpc.set_target(dc.gaussian_field())
    hot = np.full((50, 50), 1.2)
    hot[[0, -1]] = hot[:, [0, -1]] = 0.0
    dx0 = mpc.project(hot.ravel()) - mpc.target.x
    qp = _DualActiveSetQP(mpc._predictor, mpc.tolerance, 20_000)
    first = qp.solve(dx0, mpc.penalty)
    assert first.relaxed and first.iterations > 50
    nudge = np.zeros_like(dx0)
    nudge[0] = 0.5e3 * mpc.tolerance
    assert qp._repeats(dx0 + nudge, mpc.penalty)
    assert not qp._repeats(dx0 + 3 * nudge, mpc.penalty)
    assert not qp._repeats(dx0, 2 * mpc.penalty)
    again = qp.solve(dx0, mpc.penalty)
    assert again.iterations == 0
    assert again.objective == pytest.approx(first.objective, rel=1e-12)
    np.testing.assert_allclose(again.inputs, first.inputs, atol=1e-9)
    moved = 0.9 * dx0
    warm = qp.solve(moved, mpc.penalty)
    cold = _DualActiveSetQP(mpc._predictor, mpc.tolerance, 20_000).solve(
        moved, mpc.penalty)
    assert warm.objective == pytest.approx(cold.objective, rel=1e-10)


def test_method_is_checked(system):
    with pytest.raises(ValueError, match="method must be"):
        dc.MPC(system, method="simplex")
    with pytest.raises(ValueError, match="horizon \\* n_inputs"):
        dc.MPC(system, method="dual_active_set", horizon=1001)


def test_iteration_cap_falls_back_on_piqp(system, reference):
    """A dual solve that runs out of iterations hands the step to PIQP's
    working set, with the same answer."""
    capped, plain = controllers(system, reference, DUAL, {}, **BOUNDED)
    capped._dual.max_iterations = 0
    y = capped.C @ (1.1 * capped.target.x)
    np.testing.assert_allclose(capped.control(y), plain.control(y), atol=1e-9)
    assert capped.last.status == "PIQP_SOLVED"
    assert capped._dual.reason == "iterations"


def test_offset_free_tracking_moves_the_dual_bounds(system, reference):
    """With an input-disturbance estimator the target (and the deviation
    bounds the dual method reads) move every step: same inputs as the
    working set."""
    dual, plain = controllers(system, reference, DUAL, {},
                              disturbance="input", **BOUNDED)
    for y, u in input_offset_loop(dual, 8):
        np.testing.assert_allclose(u, plain.control(y), atol=1e-7)
        assert dual.last.status == "DUAL_ACTIVE_SET"


@pytest.mark.slow
def test_closed_loop_on_a_plate_equals_the_working_set():
    """The README loop on a small plate: the same inputs as the default."""
    plant = dc.HeatPlant2D(grid_shape=12, length=6.0, alpha=0.5,
                           heater_positions=[[3, 3], [4, 7], [8, 5]],
                           window=((1, 11), (1, 11)))
    u = dc.random_steps(3, 400, hold=10, seed=0)
    model = dc.fit_dmdc(plant.observe(plant.simulate(u)), u, r=6)
    runs = []
    for method in ("working_set", "dual_active_set"):
        mpc = dc.MPC(model, horizon=6, u_max=5.0, y_max=0.3, method=method)
        mpc.set_target(np.full((10, 10), 0.25))
        runs.append(dc.closed_loop(plant, mpc, steps=12))
    np.testing.assert_allclose(runs[1].inputs, runs[0].inputs, atol=1e-7)
    np.testing.assert_allclose(runs[1].error, runs[0].error, rtol=1e-9)
