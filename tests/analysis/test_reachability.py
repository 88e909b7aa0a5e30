"""Minimum-energy inputs in finite time."""

import control
import numpy as np
import pytest

import dmdctrl as dc
from _analysis_helpers import explicit_sum, random_stable_system
from _analysis_helpers import plate15, plate15_ss  # noqa: F401  (fixtures)


# -------------------------------------------------------- minimum energy
def test_minimum_energy_matches_the_gramian_formula(rng):
    sys = random_stable_system(rng, n=5, q=2, p=5)
    sys = control.ss(sys.A, sys.B, np.eye(5), 0, 1.0)
    target = rng.standard_normal(5)
    horizon = 6
    result = dc.minimum_energy(sys, target, horizon)
    gramian = explicit_sum(sys.A, sys.B @ sys.B.T, horizon)
    np.testing.assert_allclose(result.energy, target @ np.linalg.solve(gramian, target),
                               rtol=1e-8)
    assert result.reachable and result.residual < 1e-9
    # Simulating the returned input reaches the target.
    response = control.forced_response(sys, U=np.hstack([result.inputs,
                                                         np.zeros((2, 1))]))
    np.testing.assert_allclose(response.outputs[:, horizon], target, atol=1e-9)


def test_minimum_energy_unreachable_and_initial_state(plate15, plate15_ss, rng):
    target = np.ones(plate15_ss.noutputs)
    x0 = rng.standard_normal(plate15.n_states)
    result = dc.minimum_energy(plate15, target, horizon=3, x0=x0)
    dense = dc.minimum_energy(plate15_ss, target, horizon=3, x0=x0)
    # 4 heaters x 3 steps cannot set 110 pixels: a least-squares residual.
    assert not result.reachable and result.residual > 0.1
    assert result.rank <= 12
    np.testing.assert_allclose(result.energy, dense.energy, rtol=1e-8)
    np.testing.assert_allclose(result.field.ravel(), dense.field, rtol=1e-8, atol=1e-12)
    assert result.field.shape == plate15.image_shape
    # The field reached is what the plant produces under the returned input.
    fields = plate15.simulate(result.inputs, x0=x0)
    np.testing.assert_allclose(plate15.observe(fields[-1]), result.field, atol=1e-10)
    with pytest.raises(ValueError, match="target"):
        dc.minimum_energy(plate15, np.ones(3), horizon=2)
