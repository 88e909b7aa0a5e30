"""The hot start's exact reductions in the dual active-set method: row
ranges over the input box, inputs pinned at a bound for certain, and the
guess's row subset -- each against a dense computation or an independent
solve (Clarabel on the condensed exact-penalty QP, all-rows PIQP)."""

import cvxpy as cp
import numpy as np
import pytest

from dmdctrl.mpc import _dual_active_set, _layout, _penalty_newton
from mpc_helpers import (CLARABEL, controllers, dense_state_weight,
                         hot_start_against, random_system, spread_slack)

DUAL = {"method": "dual_active_set"}
ALL_ROWS = {"constraints": "all", "active_set_prediction": False}
OPTIONS = dict(horizon=6, u_min=-0.3, u_max=0.3, y_min=-0.5, y_max=0.5)
RHO = 1e5


@pytest.fixture(params=["double", "single"])
def precision(request, monkeypatch):
    """Both precisions of the products with every row: single precision
    (_layout.SingleRows, from 2^21 entries of C) forced on these small
    systems."""
    if request.param == "single":
        monkeypatch.setattr(_layout, "_SINGLE_PRODUCT", 0)
    return request.param


def _centre_error(qp, base, lower, upper, precision):
    """Twice the bound on the single-precision centres' error, by its
    definition gamma_{r+4} ||C_i|| ||x_k|| at the box's centre, (N, 2 p)
    (zero in double precision): a range may exceed the exact one by it."""
    if precision == "double":
        return 0.0
    c, N, r = qp.cond, qp.N, qp.r
    states = (base + c.Gamma @ ((lower + upper) / 2)).reshape(N, r)
    gamma = (r + 4) * 2.0 ** -24 / (1 - (r + 4) * 2.0 ** -24)
    error = gamma * np.outer(np.linalg.norm(states, axis=1),
                             np.linalg.norm(c.C, axis=1))
    return 2 * np.tile(error, 2) + 1e-15


def _hot_qp(seed=11, scale=20.0):
    """A dual QP of a plate-like hot start: every output above its bound,
    the deviation QP's free response and linear term at that state."""
    system = random_system(seed, p=200)
    rng = np.random.default_rng(1)
    reference = system.C @ rng.uniform(-0.2, 0.2, 4)
    x = scale * np.linalg.lstsq(system.C, np.ones(200), rcond=None)[0]
    dual, = controllers(system, reference, DUAL, **OPTIONS)
    dual.control(system.C @ x)
    qp = dual._dual
    dx0 = np.linalg.lstsq(system.C, system.C @ x, rcond=None)[0] - dual.target.x
    base = qp.cond.Phi @ dx0 + qp.cond.D
    qp.dx0 = dx0
    return qp, base, qp.cond.G @ base


def _normals(qp):
    """Every row's normal ``s C_i Gamma_k`` and offset, formed densely:
    row (k, i) has excess ``normals[k, i] @ v + offsets[k, i]``."""
    c, N, r, p = qp.cond, qp.N, qp.r, qp.p
    normals = np.empty((N, 2 * p, qp.nv))
    for k in range(N):
        gain = c.C @ c.Gamma[k * r:(k + 1) * r]
        normals[k, :p], normals[k, p:] = gain, -gain
    return normals


def _offsets(qp, base):
    c, N, r = qp.cond, qp.N, qp.r
    outputs = (c.C @ base.reshape(N, r).T).T
    return np.concatenate([outputs - c.y_max, c.y_min - outputs], axis=1)


def _dense_penalty_solution(qp, base, g, rho):
    """The condensed exact-penalty QP by Clarabel, one slack per row."""
    normals = _normals(qp).reshape(-1, qp.nv)
    offsets = _offsets(qp, base).ravel()
    v, slack = cp.Variable(qp.nv), cp.Variable(normals.shape[0])
    H = qp.cond.H
    problem = cp.Problem(
        cp.Minimize(0.5 * cp.quad_form(v, cp.psd_wrap(H)) + g @ v
                    + rho * cp.sum(slack)),
        [slack >= 0, slack >= normals @ v + offsets,
         v >= qp.cond.du_min, v <= qp.cond.du_max])
    problem.solve(**CLARABEL)
    assert problem.status == "optimal"
    return v.value, problem.value


def assert_outer_range(least, most, exact_least, exact_most, terms,
                       centre=0.0):
    """The ranges contain the exact ones and exceed them by at most the
    single-precision bounds of the spread (:func:`spread_slack` of its
    `terms`) and `centre` (:func:`_centre_error`), to double round-off."""
    spread = (exact_most - exact_least) / 2
    slack = spread_slack(terms) * spread + centre + 1e-11
    assert np.all(least <= exact_least + 1e-11)
    assert np.all(most >= exact_most - 1e-11)
    assert np.all(least >= exact_least - slack)
    assert np.all(most <= exact_most + slack)


def test_excess_range_equals_the_dense_box_extremes(precision):
    qp, base, _ = _hot_qp()
    rng = np.random.default_rng(3)
    lower = -rng.uniform(0.0, 0.4, qp.nv)
    upper = rng.uniform(0.0, 0.4, qp.nv)
    upper[::7] = lower[::7]                       # some inputs fixed
    least, most = qp._excess_range(base, lower, upper)
    normals, offsets = _normals(qp), _offsets(qp, base)
    dense_least = offsets + np.minimum(normals * lower, normals * upper).sum(axis=2)
    dense_most = offsets + np.maximum(normals * lower, normals * upper).sum(axis=2)
    assert_outer_range(least, most, dense_least, dense_most, qp.nv,
                       _centre_error(qp, base, lower, upper, precision))


@pytest.mark.parametrize("last_share", [0.6, 1.0])
def test_narrowed_ranges_equal_ranges_of_the_narrowed_box(precision,
                                                          last_share):
    """Ranges narrowed in place (by shrinks bounded from below, the last
    round afresh over the inputs left free, or none left) contain the
    narrowed box's exact ranges, and the narrowed spreads exceed the exact
    ones by at most their single-precision bounds: 2 gamma_{K+2} of the
    first box's spread a narrowing (the shrinks' sum is at most it), plus
    the table's rounding."""
    qp, base, _ = _hot_qp()
    rng = np.random.default_rng(4)
    lower, upper = qp.cond.du_min.copy(), qp.cond.du_max.copy()
    ranges = _dual_active_set._RowRanges(qp, base, lower, upper)
    first_spread = ranges.spread.copy()
    shares = (0.2, 0.2, 0.2, last_share)
    for share in shares:
        fixed = rng.random(qp.nv) < share
        at_upper = rng.random(qp.nv) < 0.5
        lower[fixed & at_upper] = upper[fixed & at_upper]
        upper[fixed & ~at_upper] = lower[fixed & ~at_upper]
        ranges.narrow(lower, upper)
    assert (np.count_nonzero(lower < upper) > 0) == (last_share < 1)
    normals, offsets = _normals(qp), _offsets(qp, base)
    exact_least = offsets + np.minimum(normals * lower,
                                       normals * upper).sum(axis=2)
    exact_most = offsets + np.maximum(normals * lower,
                                      normals * upper).sum(axis=2)
    least, most = ranges.ranges()
    first = _centre_error(qp, base, qp.cond.du_min, qp.cond.du_max, precision)
    last = _centre_error(qp, base, lower, upper, precision)
    slack = (spread_slack(qp.nv) * len(shares)
             * np.concatenate([first_spread, first_spread], axis=1)
             + first + last + 1e-11)
    assert np.all(least <= exact_least + first + last + 1e-11)
    assert np.all(most >= exact_most - first - last - 1e-11)
    assert np.all(exact_least - least <= slack)
    assert np.all(most - exact_most <= slack)


def test_row_subset_penalty_equals_every_row_inside_the_box():
    qp, base, g = _hot_qp()
    c = qp.cond
    least, most = qp._excess_range(base)
    rows = _penalty_newton.RowSubset(qp, least > qp.tolerance, most > 0)
    # A hot start: the subset leaves rows out on both ends.
    assert (least > qp.tolerance).any() and (most <= 0).any()
    W = np.random.default_rng(5).uniform(c.du_min[:, None], c.du_max[:, None],
                                         (qp.nv, 7))
    np.testing.assert_allclose(
        _penalty_newton._objective(qp, base, g, W, RHO, rows),
        _penalty_newton._objective(qp, base, g, W, RHO), rtol=1e-12)


def test_row_subset_violated_rows_equal_every_row_inside_the_box():
    # The guess's linearisation from the subset alone: the certain rows and
    # the others found violated, with their summed output rows, equal the
    # mask and the sums of a check of every row at points in the box.
    qp, base, _ = _hot_qp()
    c, N, r = qp.cond, qp.N, qp.r
    least, most = qp._excess_range(base)
    rows = _penalty_newton.RowSubset(qp, least > qp.tolerance, most > 0)
    rng = np.random.default_rng(6)
    found = 0
    for _ in range(4):
        v = rng.uniform(c.du_min, c.du_max)
        X = base + c.Gamma @ v
        violated, sums = rows.violated_at(X)
        excess, _ = qp._excess(X)
        expected = excess > 0
        np.testing.assert_array_equal(violated, expected)
        signs = np.concatenate([np.ones(qp.p), -np.ones(qp.p)])
        dense = np.stack([(expected[k] * signs) @ np.vstack([c.C, c.C])
                          for k in range(N)])
        np.testing.assert_allclose(sums.reshape(N, r), dense, rtol=1e-12,
                                   atol=1e-12)
        found += int((violated & ~(least > qp.tolerance)).sum())
    assert found > 0        # rows decided by the point, not the box


@pytest.mark.parametrize("dense_from", [1e-9, 1e9])
def test_delay_sums_equal_the_full_sums_on_the_reachable_delays(dense_from):
    # Stage k's sums of |G_d| rows over delays d <= k (the products for the
    # delays beyond the stage, whose inputs do not exist, left 0), on the
    # dense and the gathered route.
    rng = np.random.default_rng(7)
    N, q, p = 5, 3, 40
    table = rng.uniform(0.0, 1.0, (p, N * q))
    stage = rng.integers(0, N, 60)
    pixel = rng.integers(0, p, 60)
    full = _dual_active_set._stage_sums(table, stage, pixel, None, N, 8)
    sums = _dual_active_set._stage_sums(table, stage, pixel, None, N,
                                        dense_from, delays=q)
    reachable = np.arange(N * q)[None, :] < (np.arange(N)[:, None] + 1) * q
    np.testing.assert_allclose(sums, np.where(reachable, full, 0.0),
                               rtol=1e-13)


@pytest.mark.parametrize("gather_bytes", [1, 200, 2 ** 20])
def test_sums_gathered_in_blocks_equal_the_dense_product(monkeypatch,
                                                         gather_bytes):
    # Gathered a row (1 byte), a few rows or the whole stage at a time
    # (_layout._row_blocks), the weighted and the delay sums are the dense
    # product's (the counts per pixel times the table).
    monkeypatch.setattr(_layout, "_GATHER_BYTES", gather_bytes)
    rng = np.random.default_rng(17)
    N, q, p, rows = 4, 3, 30, 90
    table = rng.standard_normal((p, N * q))
    stage = np.sort(rng.integers(0, N, rows))
    pixel = rng.integers(0, p, rows)
    weight = rng.choice([-1.0, 1.0], rows)
    for weights, delays in ((weight, None), (None, q)):
        dense = _dual_active_set._stage_sums(table, stage, pixel, weights, N,
                                             1e-9, delays=delays)
        gathered = _dual_active_set._stage_sums(table, stage, pixel, weights,
                                                N, 1e9, delays=delays)
        np.testing.assert_allclose(gathered, dense, rtol=1e-12, atol=1e-12)
    blocks = {1: rows, 200: rows // 2, 2 ** 20: 1}[gather_bytes]
    assert len(_layout._row_blocks(rows, 8 * N * q)) == blocks


@pytest.mark.parametrize("dense_from", [1e-9, 1e9])
def test_single_precision_sums_bound_the_exact_sums(monkeypatch, dense_from):
    # The |G| table's row sums (single precision, in blocks of pixels):
    # along a gather summed in double precision; the dense product's bound
    # above and below brackets the exact sum of the table's entries within
    # the blocks' error bound.
    monkeypatch.setattr(_dual_active_set, "_TABLE_BLOCK", 16)
    rng = np.random.default_rng(8)
    N, q, p = 4, 3, 50
    table = rng.uniform(0.0, 1.0, (p, N * q)).astype(np.float32)
    stage = rng.integers(0, N, 120)
    pixel = rng.integers(0, p, 120)
    exact = _dual_active_set._stage_sums(table.astype(np.float64), stage,
                                         pixel, None, N, dense_from, delays=q)
    above = _dual_active_set._stage_sums(table, stage, pixel, None, N,
                                         dense_from, delays=q)
    below = _dual_active_set._stage_sums(table, stage, pixel, None, N,
                                         dense_from, delays=q, upper=False)
    assert np.all(below <= exact) and np.all(exact <= above)
    gamma = 16 * 2.0 ** -24 / (1 - 16 * 2.0 ** -24)
    np.testing.assert_allclose(above, exact, rtol=3 * gamma, atol=0)
    np.testing.assert_allclose(below, exact, rtol=3 * gamma, atol=0)


def test_a_table_beyond_single_precision_stays_double(monkeypatch):
    # Rounded up, an entry beyond single precision's range would be
    # infinite (and an infinite entry times a zero width no bound): such a
    # table is kept in double precision, exactly; an ordinary one is single
    # precision, rounded up.  (Chunks of 8 pixels: the overflow is in the
    # second.)
    monkeypatch.setattr(_dual_active_set, "_TABLE_BLOCK", 8)
    rng = np.random.default_rng(9)
    C = rng.standard_normal((30, 3))
    markov = rng.standard_normal((3, 8))
    small = _dual_active_set._gain_tables(C, markov, 4)["absolute"]
    assert small.dtype == np.float32
    assert np.all(small >= np.abs(C @ markov))
    markov[1, 5] = 1e39
    C[:8, 1] = 0.0
    large = _dual_active_set._gain_tables(C, markov, 4)["absolute"]
    assert large.dtype == np.float64
    np.testing.assert_array_equal(large, np.abs(C @ markov))


@pytest.mark.parametrize("block", [1, 4, 8])
def test_block_table_is_the_least_negative_part_of_each_block(block,
                                                               monkeypatch):
    # Blocks of consecutive pixels (30 pixels: the last block shorter),
    # across chunks of 8 pixels: the least min(0, G) of each column,
    # against a loop over the blocks.
    monkeypatch.setattr(_dual_active_set, "_TABLE_BLOCK", 8)
    rng = np.random.default_rng(10)
    C = rng.standard_normal((30, 3))
    markov = rng.standard_normal((3, 8))
    table = _dual_active_set._gain_tables(C, markov, block)["block_negative"]
    G = C @ markov
    np.testing.assert_array_equal(table, np.array(
        [np.minimum(G[b:b + block], 0).min(axis=0)
         for b in range(0, 30, block)]).T)
    assert _dual_active_set._pixel_block(30) == 1
    monkeypatch.setattr(_dual_active_set, "_PIXEL_BLOCKS", 4)
    assert _dual_active_set._pixel_block(30) == 8        # 4 blocks of <= 8


def _exact_first_prices(rows):
    """:meth:`_UndecidedRows.prices` from the rows' own sums from the
    first round on."""
    rows.tighten()
    return _ORIGINAL_PRICES(rows)


_ORIGINAL_PRICES = _dual_active_set._UndecidedRows.prices


def _exact_prices(qp, stage, column):
    """``sum_i min(0, a_ij)`` and ``sum_i max(0, a_ij)`` over rows, dense."""
    rows = _normals(qp)[stage, column]
    return np.minimum(rows, 0).sum(axis=0), np.maximum(rows, 0).sum(axis=0)


@pytest.mark.parametrize("blocks", [1, 4, 2048])
def test_first_rounds_prices_bound_the_exact_ones(blocks, monkeypatch):
    # The undecided rows of the full box (337, more than the blocks):
    # priced by their blocks' bound (one block of all 200 pixels, 4 of 64,
    # or 200 of one) below the exact least prices, no upper prices; once
    # their sums are formed, the exact prices to the table's rounding.
    monkeypatch.setattr(_dual_active_set, "_PIXEL_BLOCKS", blocks)
    qp, base, _ = _hot_qp()
    tol = qp.tolerance
    parts = _dual_active_set._RowRanges(qp, base, qp.cond.du_min,
                                        qp.cond.du_max)
    least, most = parts.ranges()
    rows = _dual_active_set._UndecidedRows(qp, parts, _dual_active_set._mask_rows(
        (least <= tol) & (most > -tol)))
    assert rows.stage.size == 337 and rows.sums is None
    exact_low, exact_high = _exact_prices(qp, rows.stage, rows.column)
    bound, none = rows.prices()
    assert none is None and np.all(bound <= exact_low + 1e-12)
    if blocks == 2048:                        # blocks of one pixel: exact
        np.testing.assert_allclose(bound, exact_low, rtol=1e-12, atol=1e-12)
    assert rows.tighten() and not rows.tighten()
    low_price, high_price = rows.prices()
    # (Within the single-precision sums' bound: gamma of the 200 pixels'
    # terms, times the rows' |G| sums, high - low.)
    gamma = 200 * 2.0 ** -24 / (1 - 200 * 2.0 ** -24)
    slack = 2 * gamma * (exact_high - exact_low) + 1e-12
    assert np.all(low_price <= exact_low + 1e-12)
    assert np.all(low_price >= exact_low - slack)
    assert np.all(high_price >= exact_high - 1e-12)
    assert np.all(high_price <= exact_high + slack)


@pytest.mark.parametrize("blocks", [1, 2048])
@pytest.mark.parametrize("gather_cost", [np.inf, 4.0, 0.0])
@pytest.mark.parametrize("scale", [10.0, 20.0])
def test_pinned_inputs_sit_at_their_bound_at_the_optimum(scale, gather_cost,
                                                         blocks, monkeypatch,
                                                         precision):
    """Every pinned input is at its bound in the independent optimum, and
    the dual method (which eliminates them) reaches that optimum.  The
    undecided rows followed through whole tables, gathers, or the default
    switch between them give the same rows; a first round priced by one or
    200 pixel blocks pins what the exact prices from the first round pin."""
    # Whole tables throughout, the default switch, gathers throughout.
    monkeypatch.setattr(_dual_active_set, "_GATHER_COST", gather_cost)
    if gather_cost == 0:
        # Gathers of a few rows at a time (_layout._row_blocks).
        monkeypatch.setattr(_layout, "_GATHER_BYTES", 100)
    qp, base, g = _hot_qp(scale=scale)
    with monkeypatch.context() as exact:
        exact.setattr(_dual_active_set._UndecidedRows, "prices",
                      _exact_first_prices)
        exact_side, exact_rows = qp._pinned(base, g, RHO)
    monkeypatch.setattr(_dual_active_set, "_PIXEL_BLOCKS", blocks)
    qp.tables.clear()
    side, rows = qp._pinned(base, g, RHO)
    assert np.count_nonzero(side) > 0             # the test pins something
    np.testing.assert_array_equal(side, exact_side)
    np.testing.assert_array_equal(rows.certain, exact_rows.certain)
    np.testing.assert_array_equal(rows.possible, exact_rows.possible)
    v, objective = _dense_penalty_solution(qp, base, g, RHO)
    c = qp.cond
    np.testing.assert_allclose(v[side < 0], c.du_min[side < 0], atol=1e-6)
    np.testing.assert_allclose(v[side > 0], c.du_max[side > 0], atol=1e-6)
    # The rows are those of the box with the pinned inputs fixed (only the
    # undecided rows were followed after the first round), and the certain
    # rows' linear part is their signed output rows' sum.
    lower = np.where(side > 0, c.du_max, c.du_min)
    upper = np.where(side < 0, c.du_min, c.du_max)
    least, most = qp._excess_range(base, lower, upper)
    np.testing.assert_array_equal(rows.certain, least > qp.tolerance)
    np.testing.assert_array_equal(rows.possible, most > 0)
    assert rows.certain.any() and not rows.possible.all()
    p = qp.p
    signs = rows.certain[:, :p].astype(float) - rows.certain[:, p:]
    np.testing.assert_allclose(rows.weights, signs @ c.C, atol=1e-12)
    # The dual method's whole cost: the condensed objective plus the
    # constant terms dx0' Q dx0 + base' Qbar base.
    qp.forget()
    solution = qp.solve(qp.dx0, RHO)
    assert solution is not None
    constant = float(qp.dx0 @ c.Q @ qp.dx0
                     + base @ dense_state_weight(c) @ base)
    assert solution.objective == pytest.approx(objective + constant, rel=1e-8)
    np.testing.assert_allclose(solution.inputs.ravel(), v, atol=1e-6)


@pytest.mark.parametrize("scale", [20.0, 40.0])
def test_slack_total_after_pinning_is_every_saturated_rows_excess(
        scale, monkeypatch, precision):
    """The solve's slack total with v in the pinning test's box (the
    locked rows' total from the row subset's linear part, the other
    saturated rows gathered) equals the sum of max(0, excess) over the
    saturated rows of the dense excess, and the total without the box's
    shortcut; its largest violation and slack are the dense ones.  (From these hot starts the solve locks rows: at scale 10
    it does not.)"""
    qp, base, _ = _hot_qp(scale=scale)
    seen = []
    result = _dual_active_set._SolveState.result

    def recording(self, dx0, iterations, checks):
        X, _, _ = self.rows_at_v()
        exact = _offsets(qp, self.base) + _normals(qp) @ self.v
        # (An infinite bound's excess is -inf: never saturated.)
        dense = float(np.maximum(exact, 0.0)[self.saturated].sum())
        in_box = self._in_box()
        ours = self._exact_slack_total(self.checked[2], X)
        monkeypatch.setattr(type(self), "_in_box", lambda self: False)
        without = self._exact_slack_total(self.checked[2], X)
        monkeypatch.undo()
        # In the box the rows on the wrong side are among the few it reads
        # (at random points of the box, and at the optimum).
        lower, upper = self.box
        rng = np.random.default_rng(5)
        optimum = self.v.copy()
        points = [optimum] + [rng.uniform(lower, upper) for _ in range(4)]
        free = np.flatnonzero(lower < upper)
        # (At scale 20 two inputs stay free, at 40 none.)
        assert (free.size > 0) == (scale == 20.0)
        if free.size:
            # A free input beyond its bound by round-off (as the dual
            # method's iterates end up: the check still reads only those
            # rows) and by much more (every row read).
            beyond = optimum.copy()
            beyond[free[0]] = np.nextafter(upper[free[0]], np.inf)
            self.v = beyond
            assert self._in_box(round_off=True) and not self._in_box()
            self.v = optimum.copy()
            self.v[free[0]] = upper[free[0]] + 1e-3
            assert not self._in_box(round_off=True)
            points.append(beyond)
        for point in points:
            self.v = point
            excess = self.rows_at_v()[1]
            full = self._wrong_rows(excess, self.N) & ~(self.in_set
                                                         | self.locked)
            flat, values = self._wrong_in_box()
            np.testing.assert_array_equal(flat, np.flatnonzero(full))
            at_point = (_offsets(qp, self.base)
                        + _normals(qp) @ point).ravel()
            np.testing.assert_allclose(values, at_point[flat], rtol=1e-12,
                                       atol=1e-12)
            found.append(bool(full.any()))
        self.v = optimum
        self.rows_at_v()
        solution = result(self, dx0, iterations, checks)
        # The maxima too (in single precision: the largest violation from
        # the saturated rows' and the undecided rows' own).
        largest = max(float(exact.max()), 0.0)
        most_slack = max(float(exact[self.saturated].max()), 0.0)
        seen.append((in_box, ours, without, dense, largest, most_slack,
                     solution))
        return solution

    found = []
    monkeypatch.setattr(_dual_active_set._SolveState, "result", recording)
    qp.forget()
    assert qp.solve(qp.dx0, RHO, hot=True) is not None
    (in_box, ours, without, dense, largest, most_slack, solution), = seen
    # (The comparison has rows to find; at scale 40 the box decides every
    # row.)
    assert any(found) == (scale == 20.0)
    assert in_box and dense > 0
    assert ours == pytest.approx(dense, rel=1e-10)
    assert ours == pytest.approx(without, rel=1e-10)
    assert solution.max_violation == pytest.approx(largest, rel=1e-12)
    assert solution.slack == pytest.approx(most_slack, rel=1e-12)


def test_no_pinning_without_a_finite_box_or_penalty(precision):
    qp, base, g = _hot_qp()
    side, rows = qp._pinned(base, g, np.inf)
    least, most = qp._excess_range(base)
    assert not side.any()
    np.testing.assert_array_equal(rows.certain, least > qp.tolerance)
    # (Rows within the tolerance of their bound may count as possible.)
    assert np.all(rows.possible >= (most > 0))
    assert np.all(rows.possible <= (most > -qp.tolerance))
    qp.cond.du_max = np.full(qp.nv, np.inf)
    side, rows = qp._pinned(base, g, RHO)
    assert not side.any() and rows is None


def test_hot_closed_loop_pins_and_matches_all_rows_piqp(monkeypatch,
                                                        precision):
    """From a hot start the dual method pins inputs and still agrees with
    PIQP on every row (inputs 1e-6, objective 1e-8, slack 1e-6)."""
    pinned_counts = []
    original = _dual_active_set._DualActiveSetQP._pinned

    def counted(self, *args):
        side, rows = original(self, *args)
        pinned_counts.append(np.count_nonzero(side))
        return side, rows

    monkeypatch.setattr(_dual_active_set._DualActiveSetQP, "_pinned", counted)
    system = random_system(11, p=400)
    rng = np.random.default_rng(1)
    reference = system.C @ rng.uniform(-0.2, 0.2, 4)
    x = 40.0 * np.linalg.lstsq(system.C, np.ones(400), rcond=None)[0]
    dual, per_row = controllers(system, reference, DUAL, ALL_ROWS, **OPTIONS)
    hot_start_against(dual, per_row, system, x, 6)
    assert max(pinned_counts, default=0) > 0


def test_cached_sums_follow_the_rows_that_changed(monkeypatch):
    """The saturated rows' signed sums, updated by the rows that changed
    since the last call (few: an update; many: afresh), equal the dense
    product every time, and an update multiplies only the changed rows."""
    qp, _, _ = _hot_qp()
    c, p = qp.cond, qp.p
    rng = np.random.default_rng(8)
    saturated = rng.random((qp.N, 2 * p)) < 0.3
    summed = []
    original = qp._row_sums
    monkeypatch.setattr(qp, "_row_sums",
                        lambda stage, column, *weight: summed.append(stage.size)
                        or original(stage, column, *weight))
    for flips in (0, 3, 40, saturated.size // 2, 5):
        saturated = saturated.copy()
        saturated.flat[rng.choice(saturated.size, flips, replace=False)] ^= True
        summed.clear()
        dense = (saturated[:, :p].astype(float) - saturated[:, p:]) @ c.C
        np.testing.assert_allclose(qp._cached_sums(saturated), dense,
                                   atol=1e-12)
        if 0 < flips <= 40:
            assert sum(summed) == flips
    # The last sets shifted one stage (a warm start's): an update as well.
    shifted = np.concatenate([saturated[1:], np.zeros_like(saturated[:1])])
    summed.clear()
    dense = (shifted[:, :p].astype(float) - shifted[:, p:]) @ c.C
    np.testing.assert_allclose(qp._cached_sums(shifted), dense, atol=1e-12)
    assert sum(summed) == 0
    # Another mask in between (a pinning test's certain rows): the earlier
    # one is still kept, and a mask near it is its update.
    other = rng.random(saturated.shape) < 0.6
    qp._cached_sums(other)
    near = shifted.copy()
    near.flat[:7] ^= True
    summed.clear()
    dense = (near[:, :p].astype(float) - near[:, p:]) @ c.C
    np.testing.assert_allclose(qp._cached_sums(near), dense, atol=1e-12)
    assert sum(summed) == 7


def test_cached_sums_update_from_the_mask_nearest_the_rows(monkeypatch):
    """Of the remembered masks, as they are and shifted one stage, the
    update starts from the one with the fewest changed rows, not from the
    first within the limit: a hot step's certain rows are the last step's
    shifted with the last stage repeated, and a few rows changed."""
    qp, _, _ = _hot_qp()
    c, p, N = qp.cond, qp.p, qp.N
    rng = np.random.default_rng(4)
    # Stages alike but not equal: the unshifted mask is within the limit.
    stage = rng.random(2 * p) < 0.5
    before = np.array([stage ^ (rng.random(2 * p) < 0.01) for _ in range(N)])
    qp._cached_sums(before)
    rows = np.concatenate([before[1:], before[-1:]])
    rows.flat[rng.choice(rows.size, 5, replace=False)] ^= True
    assert np.count_nonzero(rows != before) <= rows.size // 32
    summed = []
    original = qp._row_sums
    monkeypatch.setattr(qp, "_row_sums",
                        lambda stage, column, *weight: summed.append(stage.size)
                        or original(stage, column, *weight))
    dense = (rows[:, :p].astype(float) - rows[:, p:]) @ c.C
    np.testing.assert_allclose(qp._cached_sums(rows), dense, atol=1e-12)
    assert summed == [5]


def test_hot_steps_after_many_locked_rows_skip_the_count(monkeypatch):
    """A hot step after a solve that locked ten times the rows that count
    as many locks again without counting the violated rows (one check of
    every row fewer), and the loop still equals all-rows PIQP; with the
    count's threshold out of reach every hot step counts."""
    monkeypatch.setattr(_dual_active_set, "_POOL_PER_STAGE", 1)
    system = random_system(11, p=400)
    rng = np.random.default_rng(1)
    reference = system.C @ rng.uniform(-0.2, 0.2, 4)
    x = 40.0 * np.linalg.lstsq(system.C, np.ones(400), rcond=None)[0]
    counted = []
    original = _dual_active_set._SolveState.many_violated
    monkeypatch.setattr(_dual_active_set._SolveState, "many_violated",
                        lambda self: counted.append(1) or original(self))
    ours, peer = controllers(system, reference, {}, ALL_ROWS, **OPTIONS)
    records = hot_start_against(ours, peer, system, x, 6)
    hot = sum(record.status == "DUAL_ACTIVE_SET" for record, _ in records)
    assert hot >= 3
    assert ours._hot._locked_last > 0
    assert 1 <= len(counted) < hot
    # Every soft solve counts when the lock is never large enough.
    solves = []
    solve = _dual_active_set._DualActiveSetQP._solve
    monkeypatch.setattr(_dual_active_set._DualActiveSetQP, "_solve",
                        lambda self, *args: solves.append(1)
                        or solve(self, *args))
    monkeypatch.setattr(_dual_active_set._SolveState, "many_rows",
                        property(lambda self: 10 ** 9))
    counted.clear()
    ours, peer = controllers(system, reference, {}, ALL_ROWS, **OPTIONS)
    hot_start_against(ours, peer, system, x, 6)
    assert len(counted) == len(solves) >= hot


def test_locked_result_is_that_of_a_check_of_every_row(monkeypatch,
                                                        precision):
    """A result with v in the pinning test's box and rows locked (no check
    of every row, no outputs) has the objective, largest violation and
    slack of the result from a check of every row, and is relaxed."""
    monkeypatch.setattr(_dual_active_set, "_POOL_PER_STAGE", 1)
    State = _dual_active_set._SolveState
    result, compared = State.result, []

    def both(self, dx0, iterations, checks):
        ours = result(self, dx0, iterations, checks)
        if ours.outputs is None:
            full = self._checked_result(dx0, iterations, checks)
            assert full.relaxed and ours.relaxed
            assert ours.objective == pytest.approx(full.objective, rel=1e-13)
            assert ours.max_violation == pytest.approx(full.max_violation,
                                                       rel=1e-13)
            assert ours.slack == pytest.approx(full.slack, rel=1e-13)
            np.testing.assert_array_equal(ours.inputs, full.inputs)
            compared.append(ours.slack)
            # Its most violated locked rows unlocked (still saturated): the
            # same slack, from the other saturated rows.
            X = (self.base + self.qp.cond.Gamma @ self.v).reshape(self.N, -1)
            excess = np.where(self.locked, _offsets(self.qp, X.ravel()),
                              -np.inf)
            self.locked = self.locked & (excess < excess.max() - 1e-9)
            unlocked = self._locked_result(dx0, iterations, checks)
            assert unlocked.slack == pytest.approx(full.slack, rel=1e-13)
        return ours

    monkeypatch.setattr(State, "result", both)
    system = random_system(11, p=400)
    rng = np.random.default_rng(1)
    reference = system.C @ rng.uniform(-0.2, 0.2, 4)
    x = 40.0 * np.linalg.lstsq(system.C, np.ones(400), rcond=None)[0]
    ours, peer = controllers(system, reference, {}, ALL_ROWS, **OPTIONS)
    hot_start_against(ours, peer, system, x, 6)
    assert len(compared) >= 2 and min(compared) > 0


@pytest.mark.parametrize("shift", [True, False])
def test_warm_start_with_inputs_defers_its_factor(shift):
    """A warm start with the last inputs keeps the sets unfactored, ``v``
    those inputs shifted one stage (not with `shift` False) and clipped to
    the box; made dual feasible afterwards, its sets and ``v`` are those of
    the warm start without inputs."""
    qp, base, g = _hot_qp()
    assert qp.solve(qp.dx0, RHO, hot=True) is not None
    sets = (qp._warm_side, qp._warm_rows, qp._saturated)
    assert sets[1] and sets[2].any()
    inputs = np.random.default_rng(3).uniform(-0.5, 0.5, qp.nv)
    State = _dual_active_set._SolveState
    deferred = State(qp, base, g, RHO)
    deferred.warm_start(*sets, shift=shift, inputs=inputs)
    moved = inputs.reshape(qp.N, qp.q)
    if shift:
        moved = np.concatenate([moved[1:], moved[-1:]])
    np.testing.assert_array_equal(
        deferred.v, np.clip(moved.ravel(), qp.cond.du_min, qp.cond.du_max))
    assert deferred._unfactored is not None
    deferred.factor_warm_sets()
    assert deferred._unfactored is None
    plain = State(qp, base, g, RHO)
    plain.warm_start(*sets, shift=shift)
    np.testing.assert_allclose(deferred.v, plain.v, atol=1e-12)
    assert deferred.kinds == plain.kinds
    np.testing.assert_array_equal(deferred.in_set, plain.in_set)
    np.testing.assert_array_equal(deferred.saturated, plain.saturated)


def test_forced_hot_steps_guess_from_the_last_inputs(monkeypatch):
    """A hot step that locks without counting does not factor the warm
    sets first: its guess starts from the last optimum's inputs, shifted
    one stage and clipped to the box.  Its steps equal those of the warm
    start made dual feasible first (inputs 1e-9, objective 1e-12), and the
    loop equals all-rows PIQP."""
    monkeypatch.setattr(_dual_active_set, "_POOL_PER_STAGE", 1)
    system = random_system(11, p=400)
    rng = np.random.default_rng(1)
    reference = system.C @ rng.uniform(-0.2, 0.2, 4)
    x = 40.0 * np.linalg.lstsq(system.C, np.ones(400), rcond=None)[0]
    State = _dual_active_set._SolveState
    warm_start, factor = State.warm_start, State._dual_feasible
    starts = []

    def recorded(self, side, rows, saturated, shift=True, inputs=None):
        warm_start(self, side, rows, saturated, shift=shift, inputs=inputs)
        if inputs is not None:
            N, q = self.N, self.qp.q
            moved = inputs.reshape(N, q)
            if shift:
                moved = np.concatenate([moved[1:], moved[-1:]])
            # Not factored, v the shifted inputs in the box.
            assert self._unfactored is not None
            np.testing.assert_array_equal(
                self.v, np.clip(moved.ravel(), self.lower, self.upper))
        starts.append(inputs is not None)

    factored_before_lock = []
    lock = State.lock_certain

    def locking(self):
        factored_before_lock.append(self._unfactored is None)
        return lock(self)

    monkeypatch.setattr(State, "warm_start", recorded)
    monkeypatch.setattr(State, "lock_certain", locking)
    ours, peer = controllers(system, reference, {}, ALL_ROWS, **OPTIONS)
    guessed = hot_start_against(ours, peer, system, x, 6)
    assert sum(starts) >= 2
    assert factored_before_lock.count(False) == sum(starts)
    # The same loop with every warm start factored first.
    monkeypatch.setattr(State, "warm_start",
                        lambda self, side, rows, saturated, shift=True,
                        inputs=None: warm_start(self, side, rows, saturated,
                                                shift=shift))
    factored = []
    monkeypatch.setattr(State, "_dual_feasible",
                        lambda self, *args, **kwargs: factored.append(1)
                        or factor(self, *args, **kwargs))
    ours, peer = controllers(system, reference, {}, ALL_ROWS, **OPTIONS)
    for (a, _), (b, _) in zip(guessed,
                              hot_start_against(ours, peer, system, x, 6)):
        np.testing.assert_allclose(a.inputs, b.inputs, atol=1e-9)
        assert a.objective == pytest.approx(b.objective, rel=1e-12)
    assert factored


@pytest.mark.parametrize("many", [1, 500, 10 ** 9])
def test_many_violated_from_the_first_stage_equals_the_full_count(many,
                                                                 monkeypatch):
    # At points of a hot start (about 185 of the first stage's rows and
    # 1,000 of all on the wrong side): the answer is the full count's, and
    # the check of every row is skipped when the first stage's rows alone
    # are more than `many` (1: skipped; 500: checked, many; 10^9: not).
    monkeypatch.setattr(_dual_active_set._SolveState, "many_rows",
                        property(lambda self: many))
    qp, base, g = _hot_qp()
    tol = qp.tolerance
    rng = np.random.default_rng(12)
    for _ in range(3):
        s = _dual_active_set._SolveState(qp, base, g, RHO)
        s.v = rng.uniform(qp.cond.du_min, qp.cond.du_max)
        s.saturated = rng.random((qp.N, 2 * qp.p)) < 0.3
        excess, _ = qp._excess(base + qp.cond.Gamma @ s.v)
        wrong = np.where(s.saturated, excess < -tol, excess > tol)
        first = int(np.count_nonzero(wrong[0]))
        assert s.many_violated() == (np.count_nonzero(wrong) > many)
        assert (s.checked is None) == (first > many)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_warm_sets_made_dual_feasible_on_one_factor(seed):
    # A guess of fixed inputs and rows (some wrong), made dual feasible by
    # updating one factorisation: every multiplier in [0, cap], and the
    # iterate that of the final sets factored afresh.
    qp, base, g = _hot_qp()
    rng = np.random.default_rng(seed)
    s = _dual_active_set._SolveState(qp, base, g, RHO)
    # The hot step's own optimum (its inputs at a bound, its rows, its
    # saturated rows), some inputs flipped or freed and rows added.
    s.saturated = qp._saturated.copy()
    want = qp._warm_side.copy()
    changed = rng.choice(qp.nv, 4, replace=False)
    want[changed] = rng.choice(np.array([-1, 0, 1], dtype=np.int8), 4)
    kept = [(1, k, i, sign) for k, i, sign in qp._warm_rows]
    for k, i in zip(rng.integers(0, qp.N, 4), rng.integers(0, 2 * qp.p, 4)):
        if not s.saturated[k, i]:
            kept.append((1, int(k), int(i), 1.0))
    s._dual_feasible(want, kept)
    tol = 1e-9 * max(1.0, np.abs(s.mu).max(initial=0.0))
    assert np.all(s.mu >= -tol) and np.all(s.mu <= s.caps + tol)
    assert np.all(s.mu_fixed[~s.fixed_pinned] >= -tol)
    fresh = _dual_active_set._SolveState(qp, base, g, RHO)
    fresh.saturated = s.saturated.copy()
    fresh._rebuild(s.wanted(), [kind for kind in s.kinds if kind[0] == 1])
    fresh.exact()
    np.testing.assert_allclose(fresh.v, s.v, atol=1e-9)
    # (The same sets; a held input may be a general constraint on one
    # factor and eliminated by a stored basis on the other.)
    np.testing.assert_array_equal(fresh.wanted(), s.wanted())
    rows = sorted(kind for kind in s.kinds if kind[0] == 1)
    assert sorted(kind for kind in fresh.kinds if kind[0] == 1) == rows
