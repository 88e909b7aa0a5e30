"""MPC: soft output bounds (exact L1 penalty) against the hard QP."""

import numpy as np
import pytest

import dmdctrl as dc
from mpc_helpers import BOUNDED, controllers, cvxpy_sparse_qp

def test_soft_equals_hard_when_feasible(system, reference):
    soft, hard = controllers(system, reference, {}, {"soft": False}, **BOUNDED)
    y = soft.C @ (1.1 * soft.target.x)
    u_hard = hard.control(y)
    assert hard.last.rows > 0
    np.testing.assert_allclose(soft.control(y), u_hard, atol=1e-9)
    # The penalty is exact: the slack QP itself has the hard optimum.
    qp = soft.to_qp(y, soft=True)
    z, value = cvxpy_sparse_qp(qp)
    assert value == pytest.approx(hard.last.objective, rel=1e-6)
    assert qp.P.shape[0] == soft.variable_index()["x"].max() + 1 + qp.G.shape[0]
    assert np.abs(z[-qp.G.shape[0]:]).max() < 1e-7          # slacks unused
    np.testing.assert_allclose(z[soft.variable_index()["u"][0]] + soft.target.u,
                               u_hard, atol=1e-5)


def test_soft_survives_an_infeasible_start_and_hard_raises(system, reference):
    # PIQP's slack QP on the working set; the default's dual hot step must
    # give the same optimum.
    soft, hard, dual = controllers(system, reference, {"hot_start_method": "piqp"},
                                   {"soft": False}, {}, horizon=5, u_min=-0.1,
                                   u_max=0.1, y_min=-0.5, y_max=0.8)
    # A measured field far above the bound: no input can bring it down in
    # one step, so the hard QP has no solution.
    y = soft.C @ (soft.C.T @ np.full(soft.n_outputs, 5.0))
    with pytest.raises(dc.MPCInfeasibleError, match="infeasible"):
        hard.control(y)
    u0 = soft.control(y)
    info = soft.last
    assert info.relaxed and info.status == "PIQP_SOLVED"
    assert info.slack > 0.1 and info.initial_violation > 1.0
    assert np.all(u0 >= -0.1 - 1e-9) and np.all(u0 <= 0.1 + 1e-9)
    # The soft answer is the optimum of the exported slack QP.
    _, value = cvxpy_sparse_qp(soft.to_qp(y, soft=True))
    assert info.objective == pytest.approx(value, rel=1e-6)
    np.testing.assert_allclose(dual.control(y), u0, atol=1e-6)
    assert dual.last.status == "DUAL_ACTIVE_SET" and dual.last.relaxed
    assert dual.last.objective == pytest.approx(value, rel=1e-6)
