"""Single-precision products with every pixel row (_layout.SingleRows):
their error bound against the double product, the exact recomputation of
the rows near a decision, the fallbacks, and the dual method's results
equal in both precisions."""

import numpy as np
import pytest

from dmdctrl.mpc import _dual_active_set, _layout
from dmdctrl.mpc._controller import MPC
from mpc_helpers import controllers, random_system

GAMMA = lambda r: (r + 4) * 2.0 ** -24 / (1 - (r + 4) * 2.0 ** -24)


def _rows(seed=0, r=12, p=300):
    """A C (p, r) whose rows span twelve orders of magnitude, its C'."""
    rng = np.random.default_rng(seed)
    C = rng.standard_normal((p, r)) * np.logspace(-6, 6, p)[:, None]
    return C, np.ascontiguousarray(C.T)


def test_products_are_within_their_bound_and_it_is_gamma_r_times_the_norms():
    C, C_rows = _rows()
    single = _layout.SingleRows(C)
    rng = np.random.default_rng(1)
    states = rng.standard_normal((7, C.shape[1])) * np.logspace(-8, 8, 7)[:, None]
    outputs, error = single.outputs(states)
    exact = states @ C_rows
    bound = error.table()
    assert outputs.dtype == np.float32
    assert np.all(np.abs(outputs.astype(float) - exact) <= bound)
    # The bound is gamma_{r+4} ||C_i|| ||x_k|| (Cauchy-Schwarz), not more.
    expected = GAMMA(C.shape[1]) * np.outer(np.linalg.norm(states, axis=1),
                                             np.linalg.norm(C, axis=1))
    np.testing.assert_allclose(bound, expected, rtol=1e-12, atol=1e-16)
    np.testing.assert_allclose(error.at(np.array([3, 6]), np.array([0, 299])),
                               bound[[3, 6], [0, 299]], rtol=0)
    np.testing.assert_allclose(error.stage_largest(), bound.max(axis=1), rtol=0)


def test_prefetched_rows_are_returned_with_their_own_bounds():
    """Consecutive rows of a prefetch come from its product (read-only),
    within their own bounds, which are those of a product of theirs
    alone; other states, and every state after a prefetch out of range,
    are multiplied."""
    C, C_rows = _rows()
    single = _layout.SingleRows(C)
    rng = np.random.default_rng(7)
    states = rng.standard_normal((12, C.shape[1])) * np.logspace(-4, 4, 12)[:, None]
    single.prefetch(states)
    for start, count in ((0, 1), (1, 1), (2, 10), (0, 12), (11, 1)):
        part = states[start:start + count].copy()
        outputs, error = single.outputs(part)
        assert not outputs.flags.writeable
        alone = _layout.SingleRows(C).outputs(part)
        np.testing.assert_allclose(error.table(), alone[1].table(),
                                   rtol=1e-15)
        assert np.all(np.abs(outputs.astype(float) - part @ C_rows)
                      <= error.table())
    for other in (states[:2] * (1 + 1e-15), states[[0, 2]],
                  states[3:1:-1]):
        outputs, error = single.outputs(other)
        assert outputs.flags.writeable
        assert np.all(np.abs(outputs.astype(float) - other @ C_rows)
                      <= error.table())
    single.prefetch(np.full((2, C.shape[1]), 1e30))
    outputs, _ = single.outputs(states[:1])
    assert outputs.flags.writeable


def test_a_hot_steps_small_products_are_one_after_a_hot_step(monkeypatch):
    """After a relaxed step of the dual method the working set's next step
    multiplies x_0, its free x_1 and the box's centres in one product: the
    initial violation, the first-stage test and the pinning test's first
    centres multiply nothing; every step equals that of the loop without
    the prefetch to round-off."""
    monkeypatch.setattr(_layout, "_SINGLE_PRODUCT", 0)
    # (Few rows count as many: the hot steps lock and pin at once.)
    monkeypatch.setattr(_dual_active_set, "_POOL_PER_STAGE", 1)
    system = random_system(11, p=400)
    rng = np.random.default_rng(1)
    reference = system.C @ rng.uniform(-0.2, 0.2, 4)
    x0 = 40.0 * np.linalg.lstsq(system.C, np.ones(400), rcond=None)[0]
    options = dict(horizon=6, u_min=-0.3, u_max=0.3, y_min=-0.5, y_max=0.5)
    inside, products = [None], []
    product = _layout.SingleRows._product
    monkeypatch.setattr(_layout.SingleRows, "_product",
                        lambda self, states, threads: products.append(
                            (inside[0], states.shape[0]))
                        or product(self, states, threads))
    for owner, name in ((MPC, "_initial_violation"),
                        (MPC, "_first_stage_infeasible"),
                        (_dual_active_set._RowRanges, "__init__")):
        def counted(self, *args, _plain=getattr(owner, name), _name=name):
            inside[0] = _name
            try:
                return _plain(self, *args)
            finally:
                inside[0] = None
        monkeypatch.setattr(owner, name, counted)

    def loop():
        mpc, = controllers(system, reference, {}, **options)
        records, steps, x = [], [], x0
        for _ in range(5):
            products.clear()
            u = mpc.control(system.C @ x)
            records.append(mpc.last)
            steps.append(list(products))
            x = system.A @ x + system.B @ u
        return records, steps

    prefetched, steps = loop()
    after_hot = [k for k in range(1, 5) if prefetched[k - 1].relaxed
                 and prefetched[k - 1].status == "DUAL_ACTIVE_SET"]
    assert len(after_hot) >= 2
    for k in after_hot:
        assert steps[k][0] == (None, 6 + 2)
        assert [owner for owner, _ in steps[k] if owner] == []
    monkeypatch.setattr(MPC, "_prefetch_hot_outputs",
                        lambda self, *args: None)
    plain, plain_steps = loop()
    for ours, peer in zip(prefetched, plain):
        assert ours.status == peer.status
        assert ours.objective == pytest.approx(peer.objective, rel=1e-12)
        assert ours.max_violation == pytest.approx(peer.max_violation,
                                                   rel=1e-12, abs=1e-14)
        assert ours.initial_violation == pytest.approx(
            peer.initial_violation, rel=1e-12, abs=1e-14)
        np.testing.assert_allclose(ours.inputs, peer.inputs, atol=1e-10)
    # Without it each of the three multiplies (the centres in the pinning).
    assert {owner for owner, _ in plain_steps[after_hot[0]] if owner} == {
        "_initial_violation", "_first_stage_infeasible", "__init__"}


@pytest.mark.parametrize("precision", ["single", "double"])
def test_largest_masked_excess_is_the_masks_exact_largest(precision):
    """Over masks from none to every row, with infinite bounds and rows
    whose excess ties with the largest to within the single-precision
    bound: the exact largest of the dense excess (-inf for no row)."""
    C, C_rows = _rows(6, r=10, p=400)
    p = C.shape[0]
    rng = np.random.default_rng(9)
    states = rng.standard_normal((5, C.shape[1]))
    exact = states @ C_rows
    y_high, y_low = exact[1] - 0.5, exact[2] + 0.25
    # Ties: rows of stage 3 whose excess is the largest's within 1e-9.
    y_high[:40] = exact[3, :40] - 40.0 - rng.uniform(0, 1e-9, 40)
    y_high[50:60], y_low[60:70] = np.inf, -np.inf
    dense = np.concatenate([exact - y_high, y_low - exact], axis=1)
    if precision == "single":
        outputs, error = _layout.SingleRows(C).outputs(states)
    else:
        outputs, error = exact, None
    for share in (0.0, 0.002, 0.3, 1.0):
        mask = rng.random(dense.shape) < share
        got = _layout._largest_masked_excess(outputs, error, mask, states, C,
                                             y_low, y_high)
        expected = float(np.max(dense, where=mask, initial=-np.inf))
        if expected == -np.inf:
            assert got == -np.inf
        else:
            assert got == pytest.approx(expected, rel=1e-15, abs=1e-15)
    mask = np.zeros(dense.shape, dtype=bool)
    mask[3, :40] = True
    got = _layout._largest_masked_excess(outputs, error, mask, states, C,
                                         y_low, y_high)
    assert got == pytest.approx(dense[3, :40].max(), rel=1e-15)


def test_small_or_out_of_range_rows_and_states_stay_double(monkeypatch):
    C, C_rows = _rows()
    assert _layout.SingleRows.of(C) is None           # below 2^21 entries
    monkeypatch.setattr(_layout, "_SINGLE_PRODUCT", 0)
    assert _layout.SingleRows.of(C) is not None
    assert _layout.SingleRows.of(C * 1e30) is None    # beyond its range
    single = _layout.SingleRows(C)
    for states in (np.full((2, C.shape[1]), 1e30),
                   np.full((2, C.shape[1]), np.nan)):
        assert single.outputs(states) is None
        y_low, y_high = -np.ones(C.shape[0]), np.ones(C.shape[0])
        outputs, excess, error = _layout._checked_stage_excess(
            states, C, single, y_low, y_high, 1e-6)
        expected = _layout._stage_excess(states, C_rows, y_low, y_high)
        assert error is None
        np.testing.assert_array_equal(outputs, expected[0])
        np.testing.assert_array_equal(excess, expected[1])


@pytest.mark.parametrize("infinite", [False, True])
def test_rows_near_a_bound_are_exact_and_every_decision_is_the_exact_one(
        infinite, monkeypatch):
    # Bounds placed at the outputs plus offsets from 1e-13 to 1e-2 (inside,
    # on and beyond the bound): every row within its error bound and the
    # band of its bound has its double value (to double round-off of the
    # extended-precision one), and every comparison with a threshold in
    # [-band, band] is the exact one's but where double round-off decides.
    # (Rows of twelve orders of magnitude: by the largest row's bound most
    # are near; recomputed all the same, not by the double product.)
    monkeypatch.setattr(_layout, "_NEAR_SHARE", 1.0)
    C, C_rows = _rows(2, r=10, p=400)
    single = _layout.SingleRows(C)
    rng = np.random.default_rng(3)
    N, p, band = 5, C.shape[0], 1e-7
    states = rng.standard_normal((N, C.shape[1]))
    exact_outputs = states @ C_rows
    offsets = rng.choice([-1.0, 1.0], p) * np.logspace(-13, -2, p)
    y_high = exact_outputs[2] + offsets
    y_low = exact_outputs[3] - offsets[::-1]
    if infinite:
        y_high[::5], y_low[1::5] = np.inf, -np.inf
    outputs, excess, error = _layout._checked_stage_excess(
        states, C, single, y_low, y_high, band)
    wide = states.astype(np.longdouble) @ C_rows.astype(np.longdouble)
    exact = np.concatenate([wide - y_high, y_low - wide], axis=1)
    exact = exact.astype(np.float64)
    finite = np.isfinite(exact)
    # Double round-off of a row's value: a relative 1e-14 of |C_i| . |x_k|.
    round_off = 1e-14 * np.tile(np.abs(states) @ np.abs(C_rows), 2)
    np.testing.assert_array_equal(np.isfinite(excess), finite)
    bound = np.tile(error.table(), 2)
    difference = np.abs(excess - np.where(finite, exact, 0.0))
    assert np.all(difference[finite] <= bound[finite] + round_off[finite])
    near = finite & (np.abs(exact) <= band + bound)
    assert near.sum() > 50
    assert np.all(difference[near] <= round_off[near])
    for threshold in (-band, -band / 2, 0.0, band / 3, band):
        tie = np.abs(exact - threshold) <= round_off
        decided = finite & ~tie
        np.testing.assert_array_equal(excess[decided] > threshold,
                                      exact[decided] > threshold)
        np.testing.assert_array_equal(excess[decided] < threshold,
                                      exact[decided] < threshold)


def _hot_loop(precision, monkeypatch, steps=5):
    """A hot-started dual-method loop's records in one precision."""
    if precision == "single":
        monkeypatch.setattr(_layout, "_SINGLE_PRODUCT", 0)
    system = random_system(11, p=400)
    rng = np.random.default_rng(1)
    reference = system.C @ rng.uniform(-0.2, 0.2, 4)
    x = 40.0 * np.linalg.lstsq(system.C, np.ones(400), rcond=None)[0]
    mpc, = controllers(system, reference, {"method": "dual_active_set"},
                       horizon=6, u_min=-0.3, u_max=0.3, y_min=-0.5, y_max=0.5)
    records = []
    for _ in range(steps):
        u = mpc.control(system.C @ x)
        records.append(mpc.last)
        x = system.A @ x + system.B @ u
    monkeypatch.undo()
    return records


def test_the_dual_methods_steps_are_those_of_double_precision(monkeypatch):
    """Objective, maxima and slack of each step exact in single precision
    (the slack total from the saturated rows' sums, the maxima recomputed):
    those of the double products to round-off; the same inputs."""
    double = _hot_loop("double", monkeypatch)
    single = _hot_loop("single", monkeypatch)
    assert any(record.relaxed for record in double)
    for ours, peer in zip(single, double):
        assert ours.status == peer.status == "DUAL_ACTIVE_SET"
        assert ours.objective == pytest.approx(peer.objective, rel=1e-12)
        assert ours.max_violation == pytest.approx(peer.max_violation,
                                                   rel=1e-11, abs=1e-14)
        assert ours.slack == pytest.approx(peer.slack, rel=1e-11, abs=1e-14)
        assert ours.relaxed == peer.relaxed
        assert ours.initial_violation == pytest.approx(
            peer.initial_violation, rel=1e-12, abs=1e-14)
        np.testing.assert_allclose(ours.inputs, peer.inputs, atol=1e-10)


def test_the_first_stage_test_is_that_of_double_precision(monkeypatch):
    # MPC._first_stage_infeasible (hot or not: whatever u_0 does, some
    # output of x_1 misses its bound) in single precision, on states from
    # far inside to far beyond the bounds, equals the double test.
    system = random_system(12, p=400)
    rng = np.random.default_rng(6)
    reference = system.C @ rng.uniform(-0.2, 0.2, 4)
    options = dict(horizon=6, u_min=-0.3, u_max=0.3, y_min=-0.5, y_max=0.5)
    double, = controllers(system, reference, {}, **options)
    monkeypatch.setattr(_layout, "_SINGLE_PRODUCT", 0)
    single, = controllers(system, reference, {}, **options)
    assert single._single_rows() is not None and double._single is None
    direction = np.linalg.lstsq(system.C, np.ones(400), rcond=None)[0]
    answers = []
    for scale in np.linspace(0.0, 60.0, 61):
        dx0 = scale * direction - double.target.x
        answers.append(double._first_stage_infeasible(dx0))
        assert single._first_stage_infeasible(dx0) == answers[-1]
    assert any(answers) and not all(answers)


def test_any_above_asks_only_for_the_undecided_entries():
    values = np.array([0.0, 0.5, 0.95, 1.04, 2.0])
    bound = np.full(5, 0.1)
    asked = []

    def exact(index):
        asked.append(index.tolist())
        return np.array([0.0, 0.5, 1.0, 1.05, 2.0])[index]

    assert _layout._any_above(values, bound, 1.5, exact)      # 2.0 - 0.1
    assert asked == []
    assert not _layout._any_above(values[:4], bound[:4], 1.06, exact)
    assert asked == [[3]]                           # 1.04 + 0.1 > 1.06
    assert _layout._any_above(values[:4], bound[:4], 1.0, exact)
    assert asked[-1] == [2, 3]                      # 1.05 > 1.0
    assert not _layout._any_above(values, None, 2.0, exact)


def test_a_check_with_most_rows_near_their_bounds_is_the_double_product():
    # Every output on its bound (a plate at ambient on its lower bound):
    # recomputing them would cost more than the double product, which is
    # the check (no error bound).
    C, C_rows = _rows(4, r=10, p=400)
    single = _layout.SingleRows(C)
    states = np.random.default_rng(5).standard_normal((3, C.shape[1]))
    outputs = states @ C_rows
    y_low, y_high = outputs[0].copy(), outputs[0] + 1.0
    checked = _layout._checked_stage_excess(states, C, single, y_low, y_high,
                                            1e-9, C_rows=C_rows)
    expected = _layout._stage_excess(states, C_rows, y_low, y_high)
    assert checked[2] is None
    np.testing.assert_array_equal(checked[0], expected[0])
    np.testing.assert_array_equal(checked[1], expected[1])


def _gain_table(seed=0, p=500, columns=36):
    """The pinning test's |G| gains (_gain_tables) of a random C and Markov
    table spanning twenty orders of magnitude, with the column-major copy."""
    from dmdctrl.mpc import _dual_active_set
    rng = np.random.default_rng(seed)
    C = rng.standard_normal((p, 6)) * np.logspace(-10, 10, p)[:, None]
    markov = rng.standard_normal((6, columns))
    return _dual_active_set._gain_tables(C, markov, 4)


@pytest.mark.parametrize("subset", [False, True])
def test_table_bounds_hold_from_above_and_below_and_are_tight(subset):
    """_table_bound's single-precision product bounds the exact (extended
    precision) product of the table's entries from the side asked, within
    2 gamma_{K+2} of it relative (plus underflow); zero weights outside a column
    subset add nothing, so the subset's product equals the full one's."""
    from dmdctrl.mpc import _dual_active_set
    gains = _gain_table()
    table = gains["absolute"]
    assert table.dtype == np.float32 and "columns" in gains
    rng = np.random.default_rng(3)
    # (Row 0 underflows single precision.)
    weights = rng.random((7, table.shape[1])) * np.logspace(-42, 5, 7)[:, None]
    columns = None
    if subset:
        columns = np.flatnonzero(rng.random(table.shape[1]) < 0.3)
        outside = np.ones(table.shape[1], bool)
        outside[columns] = False
        weights[:, outside] = 0.0
    exact = (weights.astype(np.longdouble)
             @ table.astype(np.longdouble).T)
    K = table.shape[1] if columns is None else columns.size
    gamma = 2 * (K + 2) * 2.0 ** -24 / (1 - (K + 2) * 2.0 ** -24)
    above = _dual_active_set._table_bound(weights, gains, columns=columns)
    below = _dual_active_set._table_bound(weights, gains, up=False,
                                          columns=columns)
    assert above.dtype == below.dtype == np.float64
    assert np.all(above >= exact) and np.all(below <= exact)
    assert np.all(below >= 0)
    slack = 2 * gamma * exact + K * 2.0 ** -148 * (1 + gains["largest"])
    assert np.all(above - exact <= slack) and np.all(exact - below <= slack)
    # The bounds are needed: the single product itself misses the exact one
    # on both sides.
    plain = (weights.astype(np.float32) @ table.T).astype(np.longdouble)
    assert np.any(plain < exact) and np.any(plain > exact)


def test_table_bounds_beyond_single_range_or_of_a_double_table_are_double():
    from dmdctrl.mpc import _dual_active_set
    gains = _gain_table()
    table = gains["absolute"]
    weights = np.full((2, table.shape[1]), 1e35)
    expected = weights @ table.astype(float).T
    for up in (True, False):
        np.testing.assert_allclose(
            _dual_active_set._table_bound(weights, gains, up=up), expected,
            rtol=1e-12)
    double = dict(gains, absolute=table.astype(float))
    weights = np.ones((2, table.shape[1]))
    np.testing.assert_allclose(_dual_active_set._table_bound(weights, double),
                               weights @ table.astype(float).T, rtol=1e-12)
