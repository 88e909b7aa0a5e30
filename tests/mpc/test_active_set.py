"""MPC: the certified active-set prediction against plain PIQP."""

import numpy as np
import pytest

from mpc_helpers import BOUNDED, controllers, drifting_closed_loop

def test_active_set_prediction_equals_piqp_over_a_closed_loop(system, reference):
    predicted, plain = controllers(system, reference, {},
                                   {"active_set_prediction": False}, **BOUNDED)
    statuses, verified_rows = [], 0
    for y in drifting_closed_loop(predicted):
        u_plain = plain.control(y)
        np.testing.assert_allclose(predicted.last.inputs[:, 0], u_plain, atol=1e-7)
        assert predicted.last.objective == pytest.approx(plain.last.objective,
                                                         rel=1e-8, abs=1e-10)
        assert predicted.last.max_violation <= 1e-9
        statuses.append(predicted.last.status)
        if predicted.last.status == "ACTIVE_SET_VERIFIED":
            verified_rows = max(verified_rows, predicted.last.rows)
    # The shortcut is taken, with output rows among the equalities, and
    # PIQP still solves the steps where the active set changes too much.
    assert statuses.count("ACTIVE_SET_VERIFIED") > 10 and verified_rows > 0
    assert "PIQP_SOLVED" in statuses


@pytest.mark.parametrize("horizon", [1, 2, 7])
def test_condensed_matrices_equal_the_dense_products(horizon):
    # Gamma, H = 2 (Gamma' Qbar Gamma + Rbar) and G = 2 Gamma' Qbar are built
    # from their block structure; the dense products are the reference, and
    # Gamma against a simulation of the stacked inputs.
    from dmdctrl.mpc._active_set import _ActiveSetPredictor
    from mpc_helpers import dense_state_weight, random_system

    rng = np.random.default_rng(horizon)
    r, q, p = 4, 3, 20
    system = random_system(horizon, r=r, q=q, p=p)
    F = rng.standard_normal((r, r))
    Q, QN = F @ F.T + np.eye(r), 3 * np.eye(r)
    F = rng.standard_normal((q, q))
    R = F @ F.T + 0.1 * np.eye(q)
    c = _ActiveSetPredictor(system.A, system.B, system.C, Q, QN, R, horizon,
                            -np.ones(q), np.ones(q), -np.ones(p), np.ones(p),
                            np.zeros(r), 1e-9, backend="dense")
    v = rng.standard_normal(horizon * q)
    x, states = np.zeros(r), []
    for k in range(horizon):
        x = system.A @ x + system.B @ v[k * q:(k + 1) * q]
        states.append(x)
    np.testing.assert_allclose(c.Gamma @ v, np.concatenate(states), atol=1e-12)
    Qbar = dense_state_weight(c)
    dense = 2 * (c.Gamma.T @ Qbar @ c.Gamma + c.Rbar)
    np.testing.assert_allclose(c.H, dense, rtol=1e-13, atol=1e-12)
    assert np.array_equal(c.H, c.H.T)
    np.testing.assert_allclose(c.G, 2 * c.Gamma.T @ Qbar, rtol=1e-13,
                               atol=1e-12)
