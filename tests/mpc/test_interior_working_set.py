"""The interior-point method on a working set of rows: the same optimum as
with every row, the rows it needs only; and the large-image steps that use
it (a cold step the prediction does not certify, a failed dual step).

The problems are the reference plate's (2500 pixels, horizon 10, the
Gaussian target): from its zero field (the plate at its lower bound, rows
nearly parallel and degenerate there) and from hot starts (thousands of
pixels above ``y_max``, only the soft QP has a solution)."""

import numpy as np
import pytest

import dmdctrl as dc
from dmdctrl.mpc import _controller, _interior_point
from dmdctrl.mpc._dual_active_set import _DualActiveSetQP


def _hot(edge):
    field = np.full((50, 50), 1.2)
    if edge:
        field[[0, -1]] = field[:, [0, -1]] = 0.0
    return field


FIELDS = {"zero": np.zeros((50, 50)), "hot": _hot(edge=True),
          "hot everywhere": _hot(edge=False)}


def _problem(model, field):
    """The reference MPC and the arguments of its interior-point QP at
    the state of `field`."""
    mpc = dc.MPC(model, horizon=10)
    mpc.set_target(dc.gaussian_field())
    dx0 = mpc._output_pinv @ field.ravel() - mpc.target.x
    u_s, y_s = mpc.target.u, mpc.target.y
    (u_low, u_high), (y_low, y_high) = mpc._u_bounds, mpc._y_bounds
    return mpc, (dx0, u_low - u_s, u_high - u_s, y_low - y_s, y_high - y_s,
                 mpc._residual, mpc.penalty)


@pytest.fixture(scope="module")
def solved(reference_model):
    """Per field: the MPC, the QP's arguments, the every-row and the
    working-set solutions."""
    out = {}
    for name, field in FIELDS.items():
        mpc, arguments = _problem(reference_model, field)
        every = mpc._new_interior().solve(*arguments)
        working = mpc._new_interior().solve_working_set(*arguments)
        out[name] = (mpc, arguments, every, working)
    return out


@pytest.mark.parametrize("name", list(FIELDS))
def test_working_set_equals_every_row(solved, name):
    mpc, arguments, every, working = solved[name]
    assert working.rounds > 1              # the rows had to be found
    assert working.relaxed == every.relaxed == (name != "zero")
    assert working.objective == pytest.approx(every.objective, rel=1e-9)
    assert working.slack == pytest.approx(every.slack, rel=1e-8, abs=1e-9)
    # Every row was checked at the optimum: none violated beyond what the
    # every-row solve pays for.
    assert working.max_violation == pytest.approx(every.max_violation,
                                                  rel=1e-8, abs=1e-9)
    assert working.excess.shape == (10, 2 * 2500)


def test_zero_field_equals_the_exact_active_set_optimum(solved):
    """Unrelaxed, the every-row and working-set optima are the certified
    active-set optimum of the default controller (its exact KKT solve)."""
    mpc, _, every, working = solved["zero"]
    mpc.control(FIELDS["zero"])
    assert mpc.last.status == "ACTIVE_SET_VERIFIED"
    exact = mpc.last.objective
    assert every.objective == pytest.approx(exact, rel=1e-10)
    assert working.objective == pytest.approx(exact, rel=1e-9)


@pytest.mark.parametrize("name", list(FIELDS))
def test_working_set_started_from_its_optimum_rows(solved, name):
    mpc, arguments, _, working = solved[name]
    warm = mpc._new_interior().solve_working_set(
        *arguments, guess=working.binding | working.saturated)
    assert warm.rounds < working.rounds
    assert warm.objective == pytest.approx(working.objective, rel=1e-9)


@pytest.mark.parametrize("name", list(FIELDS))
def test_dual_method_warmed_by_the_interior_point_sets(solved, name):
    """The dual method started from the interior point's sets of a step
    (input sides, binding and saturated rows) solves the next step to the
    same optimum as from its own sets."""
    mpc, arguments, _, working = solved[name]
    own = _DualActiveSetQP(mpc._predictor, mpc.tolerance, 10_000)
    warmed = _DualActiveSetQP(mpc._predictor, mpc.tolerance, 10_000)
    assert own.is_cold and warmed.is_cold
    assert own.solve(arguments[0], mpc.penalty) is not None
    warmed.warm_from(working.input_side, working.binding, working.saturated)
    assert not warmed.is_cold
    following = 0.95 * mpc.A @ arguments[0]
    expected = own.solve(following, mpc.penalty)
    result = warmed.solve(following, mpc.penalty)
    assert result.objective == pytest.approx(expected.objective, rel=1e-9)
    np.testing.assert_allclose(result.inputs, expected.inputs, atol=1e-6)


def _large_controllers(monkeypatch, model):
    """The reference MPC with the large-image route from 2000 pixels and
    a prediction that never certifies a cold step, and the default MPC."""
    monkeypatch.setattr(_controller, "_LARGE_IMAGE_PIXELS", 2000)
    monkeypatch.setattr(_controller, "_COLD_DUAL_PIXELS", 2000)
    large = dc.MPC(model, horizon=10)
    default = dc.MPC(model, horizon=10)
    for mpc in (large, default):
        mpc.set_target(dc.gaussian_field())
    monkeypatch.setattr(large._predictor, "solve_cold", lambda dx0, start=None: None)
    return large, default


def _default_objective(monkeypatch, default, image):
    with monkeypatch.context() as unpatched:
        unpatched.setattr(_controller, "_LARGE_IMAGE_PIXELS", 4096)
        default.control(image)
    return default.last.objective


def test_uncertified_cold_step_by_the_interior_point(monkeypatch,
                                                     reference_model,
                                                     reference_experiment):
    """A large image (the thresholds lowered to the reference plate's) whose
    cold step the prediction does not certify and whose dual method is cold:
    the interior point's working set takes it, polished to the exact
    optimum, and its sets warm the dual method of the next step.  Each step
    equals the default controller's (the prediction's certified optimum)."""
    large, default = _large_controllers(monkeypatch, reference_model)
    statuses = []
    for image in reference_experiment.images[:4]:
        large.control(image)
        statuses.append((large.last.status, large.last.polished))
        assert large.last.objective == pytest.approx(
            _default_objective(monkeypatch, default, image), rel=1e-8)
        assert large.last.max_violation <= 1e-7
    assert statuses[0] == ("INTERIOR_POINT", True)          # polished
    assert all(status != "PIQP_SOLVED" for status, _ in statuses)


@pytest.mark.parametrize("failing, status", [
    (("solve_working_set",), "INTERIOR_POINT"),
    (("solve_working_set", "solve"), "PIQP_SOLVED")])
def test_a_failed_interior_point_falls_back(monkeypatch, reference_model,
                                            failing, status):
    """A working set that does not converge: every row at once; that
    failing too, PIQP's working set -- not an error."""
    large, default = _large_controllers(monkeypatch, reference_model)

    def fails(*args, **kwargs):
        raise dc.MPCError("the interior-point method did not converge")

    for name in failing:
        monkeypatch.setattr(_interior_point._InteriorPointQP, name, fails)
    image = np.zeros((50, 50))
    large.control(image)
    assert large.last.status == status
    assert large.last.objective == pytest.approx(
        _default_objective(monkeypatch, default, image), rel=1e-8)
