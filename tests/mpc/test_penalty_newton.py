"""The exact-penalty warm start of the dual active-set method (issue 11):
its pieces against dense computations, and the dual method's answer from
it (or from any guess) against all-rows PIQP."""

import numpy as np
import pytest

from dmdctrl.mpc import _dual_active_set, _penalty_newton
from mpc_helpers import (controllers, hot_start_against, random_system,
                         spread_slack)

DUAL = {"method": "dual_active_set"}
ALL_ROWS = {"constraints": "all", "active_set_prediction": False}
OPTIONS = dict(horizon=6, u_min=-0.3, u_max=0.3, y_min=-0.5, y_max=0.5)


def _hot_case():
    system = random_system(11, p=400)
    rng = np.random.default_rng(1)
    reference = system.C @ rng.uniform(-0.2, 0.2, 4)
    x = 40.0 * np.linalg.lstsq(system.C, np.ones(400), rcond=None)[0]
    return system, reference, x


def _objective_dense(qp, base, g, v, rho):
    """The exact-penalty objective row by row from explicit normals."""
    c = qp.cond
    X = (base + c.Gamma @ v).reshape(qp.N, qp.r)
    total = 0.5 * v @ c.H @ v + g @ v
    for k in range(qp.N):
        for i in range(c.C.shape[0]):
            value = c.C[i] @ X[k]
            total += rho * (max(0.0, value - c.y_max[i])
                            + max(0.0, c.y_min[i] - value))
    return total


def test_batched_objective_equals_the_row_by_row_sum():
    system, reference, x = _hot_case()
    dual, = controllers(system, reference, DUAL, **OPTIONS)
    dual.control(system.C @ x)
    qp, rng = dual._dual, np.random.default_rng(4)
    base = qp.cond.Phi @ rng.standard_normal(qp.r) + qp.cond.D
    g = qp.cond.G @ base
    W = rng.uniform(-0.3, 0.3, (qp.nv, 5))
    # A block narrower than the grid: the blocked loop is exercised too.
    original = _penalty_newton._BLOCK
    try:
        _penalty_newton._BLOCK = 2 * qp.N * qp.p
        values = _penalty_newton._objective(qp, base, g, W, 1e3)
    finally:
        _penalty_newton._BLOCK = original
    expected = [_objective_dense(qp, base, g, W[:, j], 1e3) for j in range(5)]
    np.testing.assert_allclose(values, expected, rtol=1e-12)


def test_guess_descends_and_finds_the_violated_rows():
    """The guess never increases the objective from its start, and its
    saturated set is exactly the rows violated at its last iterate."""
    system, reference, x = _hot_case()
    dual, = controllers(system, reference, DUAL, **OPTIONS)
    dual.control(system.C @ x)
    qp = dual._dual
    dx0 = np.linalg.lstsq(system.C, system.C @ x, rcond=None)[0] - dual.target.x
    base = qp.cond.Phi @ dx0 + qp.cond.D
    g = qp.cond.G @ base
    start = np.zeros(qp.nv)
    saturated, side, v = _penalty_newton.penalty_newton_guess(
        qp, base, g, 1e5, start)
    assert np.all(v >= qp.cond.du_min) and np.all(v <= qp.cond.du_max)
    assert (_objective_dense(qp, base, g, v, 1e5)
            < _objective_dense(qp, base, g, start, 1e5))
    excess, _ = qp._excess(base + qp.cond.Gamma @ v)
    np.testing.assert_array_equal(saturated, excess > 0)
    assert saturated.sum() > 100               # a hot start indeed
    assert np.count_nonzero(side) > 0
    np.testing.assert_array_equal(v[side < 0], qp.cond.du_min[side < 0])
    np.testing.assert_array_equal(v[side > 0], qp.cond.du_max[side > 0])


def _closed_loop_against_all_rows(monkeypatch, guess=None, rounds=None):
    system, reference, x = _hot_case()
    calls = []
    original = _dual_active_set._SolveState.presaturate

    def counted(self):
        calls.append(1)
        return original(self)

    monkeypatch.setattr(_dual_active_set._SolveState, "presaturate", counted)
    if guess is not None:
        monkeypatch.setattr(_dual_active_set, "penalty_newton_guess", guess)
    if rounds is not None:
        monkeypatch.setattr(_penalty_newton, "ROUNDS", rounds)
    dual, per_row = controllers(system, reference, DUAL, ALL_ROWS, **OPTIONS)
    records = hot_start_against(dual, per_row, system, x, 6)
    assert all(ours.status == "DUAL_ACTIVE_SET" for ours, _ in records)
    objectives = [ours.objective for ours, _ in records]
    return calls, objectives


def test_warm_start_is_used_and_the_answer_is_unchanged(monkeypatch):
    calls, with_guess = _closed_loop_against_all_rows(monkeypatch)
    assert calls                             # the hot start took the path
    monkeypatch.undo()
    calls, without = _closed_loop_against_all_rows(monkeypatch, rounds=0)
    assert not calls
    np.testing.assert_allclose(with_guess, without, rtol=1e-10)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_any_saturated_guess_is_corrected(monkeypatch, seed):
    """Any saturated set and held inputs are dual feasible starts: a guess
    with 5 % of its rows flipped and a fifth of its held inputs at random
    changes the pivots, not the answer."""
    rng = np.random.default_rng(seed)
    exact_guess = _penalty_newton.penalty_newton_guess

    def perturbed_guess(qp, base, g, rho, v, **options):
        saturated, side, v = exact_guess(qp, base, g, rho, v, **options)
        saturated = saturated ^ (rng.random(saturated.shape) < 0.05)
        change = rng.random(side.size) < 0.2
        side[change] = rng.integers(-1, 2, np.count_nonzero(change))
        return saturated, side, v

    calls, _ = _closed_loop_against_all_rows(monkeypatch, guess=perturbed_guess)
    assert calls


def test_excess_range_from_markov_parameters_equals_the_formed_gains():
    """The hot start's lock: least row values over the box from |C A^d B|
    equal those from the formed gains C_i Gamma_k (a box that differs per
    stage and input), to the single-precision table's and product's
    bounds, from below."""
    system, reference, x = _hot_case()
    dual, = controllers(system, reference, DUAL, **OPTIONS)
    dual.control(system.C @ x)
    qp, rng = dual._dual, np.random.default_rng(2)
    qp.cond.du_min = -rng.uniform(0.1, 0.5, qp.nv)
    qp.cond.du_max = rng.uniform(0.0, 0.5, qp.nv)
    base = qp.cond.Phi @ rng.standard_normal(qp.r) + qp.cond.D
    stage = rng.integers(0, qp.N, 300)
    index = rng.integers(0, 2 * qp.p, 300)
    least, most = qp._excess_range(base)
    at_base = qp.cond.C @ base.reshape(qp.N, qp.r).T           # (p, N)
    at_base = np.concatenate([at_base.T - qp.cond.y_max,
                              qp.cond.y_min - at_base.T], axis=1)
    exact = at_base[stage, index] + qp._least(stage, index)
    # The table is single precision, rounded up, and its product a bound:
    # the least value is a bound below, by at most those
    # (:func:`spread_slack` of the spread).
    spread = (most - least)[stage, index] / 2
    assert np.all(least[stage, index] <= exact + 1e-12)
    assert np.all(least[stage, index]
                  >= exact - spread_slack(qp.nv) * spread - 1e-12)
    qp.cond.du_max = np.full(qp.nv, np.inf)
    assert qp._excess_range(base) is None


def test_block_of_more_normals_than_variables_keeps_an_independent_basis():
    from dmdctrl.mpc._dual_active_set import _Factor
    rng = np.random.default_rng(3)
    n = 6
    factor = _Factor(np.eye(n))
    D = rng.standard_normal((n, 9))
    D[:, 2] = D[:, 0] + D[:, 1]                  # dependent on the first two
    keep = factor.add_block(D.copy())
    assert factor.m == keep.size == n and 2 not in keep
    R = factor.R[:n, :n]
    np.testing.assert_allclose(factor.J.T @ D[:, keep], R, atol=1e-12)
