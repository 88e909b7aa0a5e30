"""MPC: the working-set tracking QP against cvxpy/Clarabel and against all rows."""

import numpy as np
import pytest

import dmdctrl as dc
from mpc_helpers import (BOUNDED, controllers, cvxpy_sparse_qp, cvxpy_tracking,
                         drifting_closed_loop)

@pytest.mark.parametrize("constraints, kkt_solver", [
    ("lazy", "multistage"), ("all", "multistage"), ("lazy", "ldlt")])
def test_tracking_qp_matches_cvxpy(system, reference, constraints, kkt_solver):
    mpc = dc.MPC(system, constraints=constraints, kkt_solver=kkt_solver,
                 **BOUNDED)
    target = mpc.set_target(reference)
    # Starting just above the target, the optimal path rides the bounds.
    y = mpc.C @ (1.1 * target.x)
    u0 = mpc.control(y)
    expected, value = cvxpy_tracking(mpc, y, target.x, target.u)
    # PIQP's answer polished on its active set: exact up to round-off.
    assert mpc.last.status == "PIQP_SOLVED" and mpc.last.polished
    np.testing.assert_allclose(u0, expected, atol=1e-8)
    assert mpc.last.objective == pytest.approx(value, rel=1e-8)
    assert mpc.last.max_violation <= 1e-9 and not mpc.last.relaxed
    # Some output rows bind in this problem, so the bounds are really tested.
    assert mpc.last.rows > 0
    # The exported QP has the same optimum.
    qp = mpc.to_qp(y)
    assert all(hasattr(qp, name) and qp.__dict__[name].format == "csc"
               for name in ("P", "A", "G"))
    z, exported = cvxpy_sparse_qp(qp)
    assert exported == pytest.approx(value, rel=1e-7)
    assert qp.objective(z) == pytest.approx(exported, rel=1e-9)
    index = mpc.variable_index()
    np.testing.assert_allclose(z[index["u"][0]] + target.u, u0, atol=1e-6)


def test_lazy_rows_equal_all_rows_over_a_closed_loop(system, reference):
    """The working set gives the all-rows answers, step after step."""
    lazy, full = controllers(system, reference, {}, {"constraints": "all"},
                             active_set_prediction=False, **BOUNDED)
    rows = []
    for y in drifting_closed_loop(lazy):
        u_full = full.control(y)
        np.testing.assert_allclose(lazy.last.inputs[:, 0], u_full, atol=1e-7)
        assert lazy.last.objective == pytest.approx(full.last.objective, rel=1e-8,
                                                    abs=1e-10)
        rows.append(lazy.last.rows)
    assert max(rows) > 0
    assert max(rows) < full.last.rows
