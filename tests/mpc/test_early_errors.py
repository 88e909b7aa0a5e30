"""MPC: absurd inputs are refused before any solve (issue 11)."""

import numpy as np
import pytest

import dmdctrl as dc
from dmdctrl.mpc._layout import _step_bytes


@pytest.mark.parametrize("bounds, name", [
    (dict(u_min=np.inf, u_max=np.inf), "u_min must not be inf"),
    (dict(u_max=-np.inf), "u_max must not be -inf"),
    (dict(y_min=-np.inf, y_max=-np.inf), "y_max must not be -inf"),
    (dict(y_min=np.inf, y_max=np.inf), "y_min must not be inf"),
    (dict(u_min=2.0, u_max=1.0), "u_min must not exceed u_max"),
    (dict(y_min=[0.0] * 29 + [2.0]), "y_min must not exceed y_max")])
def test_degenerate_bounds_name_the_argument(system, bounds, name):
    with pytest.raises(ValueError, match=name):
        dc.MPC(system, **bounds)


def test_infinite_bounds_on_the_open_side_still_mean_no_bound(system, reference):
    free = dc.MPC(system, u_min=-np.inf, u_max=np.inf, y_min=-np.inf,
                  y_max=np.inf)
    none = dc.MPC(system, u_min=None, u_max=None, y_min=None, y_max=None)
    for mpc in (free, none):
        mpc.set_target(reference)
    np.testing.assert_array_equal(free.control(reference), none.control(reference))


def test_absurd_measurement_is_refused_before_solving(system, reference):
    mpc = dc.MPC(system)
    with pytest.raises(ValueError, match="y_ref has magnitude 1e"):
        mpc.set_target(np.full(30, 1e300))
    mpc.set_target(reference)
    with pytest.raises(ValueError, match="y has magnitude 1e"):
        mpc.control(np.full(30, 1e300))
    assert mpc.last is None
    # Large but sane values pass: the scale is the bounds' and reference's.
    mpc.control(np.full(30, 1e3))
    # A field of 1e3 is a hot start: the dual method's step.
    assert mpc.last.status == "DUAL_ACTIVE_SET"


def test_horizon_too_large_for_memory_names_horizon(system):
    # A few kB per stage: a billion stages is terabytes.
    assert _step_bytes(4, 2, 30, 10**9, False) > 2**40
    with pytest.raises(ValueError, match=r"horizon=1000000000 needs about .* GiB"):
        dc.MPC(system, horizon=10**9)
