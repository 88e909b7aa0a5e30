"""Steady-state gain and the steady-state limit."""

import numpy as np
import pytest
from scipy.optimize import lsq_linear

import dmdctrl as dc


# ------------------------------------------------------ steady-state limit
@pytest.mark.parametrize("name, expected", [("gaussian", 1.609), ("constant", 6.75),
                                            ("sliced", 1.583)])
def test_steady_state_limit_on_the_reference_plate(reference_plant, name, expected):
    import cvxpy as cp

    gain = reference_plant.steady_state_gain()
    target = dc.reference_field(name)
    limit = dc.steady_state_limit(reference_plant, target, 0.0, 10.0,
                                  y_min=0.0, y_max=1.0)
    assert limit.status == "PIQP_SOLVED"
    np.testing.assert_allclose(limit.error, expected, atol=5e-3)
    assert limit.field.shape == (50, 50)
    assert np.all(limit.input >= -1e-8) and np.all(limit.input <= 10 + 1e-8)
    assert limit.field.min() >= -1e-7 and limit.field.max() <= 1 + 1e-7
    # Independent solve of the same QP.
    u = cp.Variable(gain.shape[1])
    problem = cp.Problem(cp.Minimize(cp.sum_squares(gain @ u - target.ravel())),
                         [u >= 0, u <= 10, gain @ u >= 0, gain @ u <= 1])
    problem.solve(solver=cp.CLARABEL)
    np.testing.assert_allclose(limit.error, np.sqrt(problem.value), rtol=1e-5)
    # Without output bounds: bounded least squares.
    free = dc.steady_state_limit(gain, target, 0.0, 10.0)
    reference = lsq_linear(gain, target.ravel(), bounds=(0, 10), method="bvls",
                           tol=1e-14)
    np.testing.assert_allclose(free.error, np.linalg.norm(gain @ reference.x
                                                          - target.ravel()), rtol=1e-7)
    assert free.error <= limit.error * (1 + 1e-7)


def test_steady_state_limit_model_gain_and_errors():
    model = dc.DMDcModel(A=[[0.5]], B=[[1.0]], basis=[[0.6], [0.8]])
    # DC gain of the model: basis * 1 / (1 - 0.5) = [1.2, 1.6].
    np.testing.assert_allclose(dc.steady_state_gain(model), [[1.2], [1.6]])
    limit = dc.steady_state_limit(model, [1.2, 1.6], 0, 10)
    np.testing.assert_allclose(limit.input, [1.0], atol=1e-8)
    assert limit.error < 1e-7
    capped = dc.steady_state_limit(model, [1.2, 1.6], 0, 10, y_max=0.8)
    np.testing.assert_allclose(capped.input, [0.5], atol=1e-7)
    with pytest.raises(ValueError, match="y_ref"):
        dc.steady_state_limit(model, [1.0, 2.0, 3.0], 0, 1)
    with pytest.raises(ValueError, match="u_min"):
        dc.steady_state_limit(model, [1.0, 2.0], 2, 1)
    with pytest.raises(RuntimeError, match="PIQP"):
        dc.steady_state_limit(model, [1.0, 2.0], 1, 2, y_max=0.1)


# ------------------------------------------------------ a pole at z = 1
def _integrators():
    import control

    return {
        "siso": control.ss([[1.0]], [[1.0]], [[1.0]], 0, 1.0),
        "mimo": control.ss([[1.0, 0.0], [0.0, 0.5]], [[1.0, 0.0], [0.0, 1.0]],
                           [[1.0, 1.0], [0.0, 1.0]], 0, 1.0),
        # the integrator is unobservable: z = 1 is also a zero -> nan
        "cancelled": control.ss([[1.0, 0.0], [0.0, 0.5]], [[1.0], [1.0]],
                                [[0.0, 1.0]], 0, 1.0),
        "tf": control.tf([1.0, 0.2], [1.0, -1.5, 0.5], 0.1),
    }


@pytest.mark.parametrize("name", ["siso", "mimo", "cancelled", "tf"])
def test_steady_state_gain_at_a_pole_at_one_matches_control_dcgain(name):
    import warnings

    import control

    system = _integrators()[name]
    with pytest.warns(dc.UnstableModelWarning, match="z = 1"):
        gain = dc.steady_state_gain(system)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        expected = np.reshape(control.dcgain(system),
                              (system.noutputs, system.ninputs))
    assert gain.shape == expected.shape
    np.testing.assert_array_equal(gain, expected)
    assert not np.all(np.isfinite(gain))
    if name == "cancelled":
        assert np.all(np.isnan(gain))
    else:
        assert np.all(np.isposinf(gain))


def test_steady_state_gain_at_one_of_a_modal_system_and_the_limit_refuses_it():
    modal = dc.SymmetricModalSystem.from_matrices(
        np.diag([1.0, 0.5]), np.array([[1.0], [1.0]]), np.eye(2), 1.0)
    with pytest.warns(dc.UnstableModelWarning, match="z = 1"):
        gain = dc.steady_state_gain(modal)
    assert np.all(np.isposinf(gain))
    with pytest.warns(dc.UnstableModelWarning), \
            pytest.raises(ValueError, match="pole at z = 1"):
        dc.steady_state_limit(modal, [1.0, 1.0], 0.0, 1.0)
