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
