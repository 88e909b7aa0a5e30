"""MPC(hot_start_method='dual_active_set'): the working set's hot-start
steps by the dual active-set method, against all-rows PIQP (issue 11)."""

import numpy as np
import pytest

import dmdctrl as dc
from mpc_helpers import controllers, hot_start_against, random_system

ALL_ROWS = {"constraints": "all", "active_set_prediction": False}
OPTIONS = dict(horizon=6, u_min=-0.3, u_max=0.3, y_min=-0.5, y_max=0.5)


def _hot_loop(variant, steps=12):
    system = random_system(11, p=400)
    rng = np.random.default_rng(1)
    reference = system.C @ rng.uniform(-0.2, 0.2, 4)
    ours, peer = controllers(system, reference, variant, ALL_ROWS, **OPTIONS)
    x = 40.0 * np.linalg.lstsq(system.C, np.ones(400), rcond=None)[0]
    statuses = [record.status for record, _ in
                hot_start_against(ours, peer, system, x, steps)]
    return statuses


@pytest.mark.parametrize("variant", [{}, {"hot_start_method": "dual_active_set"}])
def test_hot_steps_by_the_dual_method_equal_all_rows_piqp(variant):
    # The default takes hot steps to the dual method.
    statuses = _hot_loop(variant)
    assert statuses[0] == "DUAL_ACTIVE_SET"
    # Once the first stage can meet its bounds, the working set takes over.
    assert statuses[-1] != "DUAL_ACTIVE_SET"


def test_piqp_hot_steps_equal_all_rows_piqp():
    statuses = _hot_loop({"hot_start_method": "piqp"})
    assert "DUAL_ACTIVE_SET" not in statuses


def test_hot_start_method_is_checked(system):
    with pytest.raises(ValueError, match="hot_start_method"):
        dc.MPC(system, hot_start_method="simplex")
    options = dc.MPCSolverOptions(hot_start_method="dual_active_set")
    assert dc.MPC(system, solver=options).hot_start_method == "dual_active_set"
