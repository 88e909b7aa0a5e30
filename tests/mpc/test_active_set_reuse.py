"""The certified path's shortcuts equal the computations they replace."""

import numpy as np
import control
import scipy.linalg

import dmdctrl as dc


def _controller(seed=0):
    rng = np.random.default_rng(seed)
    r, q, p = 4, 3, 30
    A = np.diag(rng.uniform(0.5, 0.95, r))
    B = rng.standard_normal((r, q))
    C = np.linalg.qr(rng.standard_normal((p, r)))[0]
    mpc = dc.MPC(control.ss(A, B, C, 0, 1.0), horizon=6, u_max=1.0,
                 y_min=-0.05, y_max=0.05)
    mpc.set_target(np.zeros(p))
    return mpc, rng


def test_reused_columns_equal_a_fresh_solve():
    # A correction round's factor takes the previous round's columns of
    # H_ff^-1 E_f': the result must be the full solve's.
    mpc, rng = _controller()
    predictor = mpc._predictor
    N, p = predictor.N, predictor.C.shape[0]
    side = np.zeros((N, predictor.q), dtype=np.int8)
    side[0, 1] = 1
    first = np.zeros((N, 2 * p), dtype=bool)
    first[[1, 3, 4], [2, p + 5, 7]] = True
    more = first.copy()
    more[[0, 3, 5], [p + 1, 9, 11]] = True
    more[1, 2] = False                 # a row that left the set
    previous = predictor._factor(side, first)
    reused = predictor._factor(side, more, reuse=previous)
    fresh = predictor._factor(side, more.copy(), reuse=None)
    assert reused is fresh             # cached by the active set: recompute
    predictor._factors.clear()
    fresh = predictor._factor(side, more)
    predictor._factors.clear()
    reused = predictor._factor(side, more, reuse=previous)
    # The copied rows and columns belong together (W = H_ff^-1 E_f' of the
    # factor's own E), and equal the recomputed ones to rounding.
    np.testing.assert_array_equal(reused.index, fresh.index)
    np.testing.assert_array_equal(reused.stage, fresh.stage)
    np.testing.assert_allclose(reused.E, fresh.E, rtol=1e-13, atol=1e-15)
    direct = scipy.linalg.cho_solve(fresh.chol, reused.E[:, reused.free].T)
    np.testing.assert_allclose(reused.W, direct, rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(fresh.W, direct, rtol=1e-12, atol=1e-14)
    # A factor of other free inputs (another Cholesky factor): rows copied,
    # columns solved afresh.
    other = side.copy()
    other[2, 0] = -1
    predictor._factors.clear()
    shifted = predictor._factor(other, more, reuse=previous)
    direct = scipy.linalg.cho_solve(shifted.chol, shifted.E[:, shifted.free].T)
    np.testing.assert_allclose(shifted.W, direct, rtol=1e-12, atol=1e-14)
    assert shifted.W.shape == (int(shifted.free.sum()), shifted.E.shape[0])


def test_check_excess_is_the_engines_violations():
    # The carried working set reads the certificate's excess instead of
    # recomputing the engine's violations of the outputs.
    mpc, rng = _controller(1)
    states = rng.standard_normal((mpc.horizon, mpc.n_states))
    outputs, excess = mpc._predictor._excess(states)
    np.testing.assert_allclose(outputs, states @ mpc.C.T, rtol=1e-13, atol=1e-15)
    engine = mpc._tracking.hard
    np.testing.assert_array_equal(excess, engine.violations(outputs.T))
    # and on a certified step, the carried set is the one from the outputs
    y = mpc.C @ rng.uniform(-0.01, 0.01, mpc.n_states)
    mpc.control(y)
    for _ in range(3):
        certified = mpc._predictor.solve(mpc.project(y) - mpc.target.x)
        if certified is not None:
            break
    assert certified is not None
    np.testing.assert_array_equal(certified.excess,
                                  engine.violations(certified.outputs))
