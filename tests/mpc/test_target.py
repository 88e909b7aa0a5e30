"""MPC: the steady-state target QP against cvxpy/Clarabel."""

import numpy as np
import pytest

import dmdctrl as dc
from mpc_helpers import cvxpy_target

def test_target_qp_matches_cvxpy(system, reference):
    mpc = dc.MPC(system, u_min=-1.0, u_max=1.0, y_min=-0.5, y_max=0.8)
    target = mpc.set_target(reference)
    x_s, u_s, value = cvxpy_target(mpc, reference)
    np.testing.assert_allclose(target.x, x_s, atol=1e-6)
    np.testing.assert_allclose(target.u, u_s, atol=1e-6)
    assert target.info.objective == pytest.approx(value, rel=1e-7)
    assert target.info.rows > 0          # output bounds shaped the target
    assert target.info.max_violation <= 1e-8
    np.testing.assert_allclose(target.y, mpc.C @ target.x)
    assert target.error == pytest.approx(np.linalg.norm(target.y - reference))


def test_target_quirk_drops_last_coordinate(system, reference):
    exact = dc.MPC(system, u_min=-1.0, u_max=1.0, y_min=-0.5, y_max=0.8)
    quirk = dc.MPC(system, u_min=-1.0, u_max=1.0, y_min=-0.5, y_max=0.8,
                   drop_last_target_coordinate=True)
    a, b = exact.set_target(reference), quirk.set_target(reference)
    x_ref = np.linalg.lstsq(exact.C, reference, rcond=None)[0]
    # Each minimises its own cost: the quirk ignores the last coordinate.
    assert a.info.objective == pytest.approx(np.sum((a.x - x_ref) ** 2), rel=1e-8)
    assert b.info.objective == pytest.approx(np.sum((b.x - x_ref)[:-1] ** 2),
                                             rel=1e-7, abs=1e-10)
    assert np.sum((a.x - x_ref) ** 2) <= np.sum((b.x - x_ref) ** 2) + 1e-9
    assert np.sum((b.x - x_ref)[:-1] ** 2) <= np.sum((a.x - x_ref)[:-1] ** 2) + 1e-9
