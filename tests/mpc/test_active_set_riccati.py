"""The active-set prediction's Riccati path against its dense condensed path.

Both solve the same equality QP of a predicted active set: the dense path
with the Cholesky factor of the condensed Hessian's free block, the Riccati
path with LQ solves (linear in the horizon).  Their steps must agree to
round-off, and so must their equality solutions (inputs, multipliers of the
rows and of the fixed inputs) on active sets with fixed inputs.
"""

import numpy as np
import pytest

import dmdctrl as dc
from dmdctrl.mpc import _active_set
from dmdctrl.mpc._active_set import _ActiveSetPredictor

from mpc_helpers import BOUNDED, drifting_closed_loop, random_system


def backend_controller(monkeypatch, backend, *args, **kwargs):
    """An MPC whose predictor uses `backend` ('riccati' or 'dense')."""
    monkeypatch.setattr(_active_set, "_RICCATI_FROM",
                        0 if backend == "riccati" else 10 ** 9)
    mpc = dc.MPC(*args, **kwargs)
    return mpc


def assert_same_step(riccati, dense):
    assert riccati.last.status == dense.last.status
    scale = max(1.0, np.abs(dense.last.inputs).max())
    np.testing.assert_allclose(riccati.last.inputs, dense.last.inputs,
                               rtol=0, atol=1e-10 * scale)
    assert riccati.last.objective == pytest.approx(dense.last.objective,
                                                   rel=1e-10, abs=1e-12)


def test_backends_agree_on_the_reference_plate(monkeypatch, reference_model):
    plant = dc.HeatPlant2D()
    target = dc.gaussian_field()
    controllers = {}
    for backend in ("riccati", "dense"):
        mpc = backend_controller(monkeypatch, backend, reference_model,
                                 horizon=10)
        mpc.set_target(target)
        assert mpc._predictor.riccati == (backend == "riccati")
        controllers[backend] = mpc
    riccati, dense = controllers["riccati"], controllers["dense"]
    x = np.zeros(plant.grid_shape)
    verified = 0
    for _ in range(15):
        y = plant.observe(x)
        u = riccati.control(y)
        dense.control(y)
        assert_same_step(riccati, dense)
        verified += riccati.last.status == "ACTIVE_SET_VERIFIED"
        x = plant.step(x, u)
    # The loop's steps after the first are certified predictions, with
    # active output rows (the field reaches its upper bound).
    assert verified >= 12 and riccati.last.rows > 0
    # The Riccati path never formed the dense condensed matrices.
    assert "H" not in vars(riccati._predictor)
    assert "Gamma" not in vars(riccati._predictor)


@pytest.mark.parametrize("input_constraints", [256, 0])
def test_backends_agree_on_a_small_system_over_a_closed_loop(
        monkeypatch, input_constraints):
    # Fixed inputs as constraints, and (0) always eliminated.
    monkeypatch.setattr(_active_set, "_INPUT_CONSTRAINTS_UP_TO",
                        input_constraints)
    system = random_system(3)
    reference = system.C @ np.random.default_rng(7).uniform(
        0.5, 1.5, system.nstates) + 0.3
    built = []
    for backend in ("riccati", "dense"):
        mpc = backend_controller(monkeypatch, backend, system, **BOUNDED)
        mpc.set_target(reference)
        built.append(mpc)
    riccati, dense = built
    statuses = []
    for y in drifting_closed_loop(riccati):
        dense.control(y)
        assert_same_step(riccati, dense)
        statuses.append(riccati.last.status)
    assert statuses.count("ACTIVE_SET_VERIFIED") > 10


@pytest.mark.parametrize("seed", range(3))
@pytest.mark.parametrize("input_constraints", [256, 0])
def test_equality_solutions_agree_with_fixed_inputs(seed, input_constraints,
                                                    monkeypatch):
    # A non-diagonal input weight couples fixed and free inputs; rows at
    # several stages, inputs fixed at both bounds: as equality constraints
    # on the factor with every input free, and eliminated (a factor of the
    # free inputs).
    monkeypatch.setattr(_active_set, "_INPUT_CONSTRAINTS_UP_TO",
                        input_constraints)
    rng = np.random.default_rng(seed)
    r, q, p, N = 5, 3, 40, 7
    system = random_system(seed, r=r, q=q, p=p)
    A, B, C = system.A, system.B, system.C
    F = rng.standard_normal((r, r))
    Q = F @ F.T / r + 0.1 * np.eye(r)
    QN = 2 * Q
    F = rng.standard_normal((q, q))
    R = F @ F.T / q + 0.2 * np.eye(q)
    residual = 0.05 * rng.standard_normal(r)
    arguments = (A, B, C, Q, QN, R, N, -np.ones(q), 0.5 * np.ones(q),
                 -0.3 * np.ones(p), 0.2 * np.ones(p), residual, 1e-9)
    riccati = _ActiveSetPredictor(*arguments, backend="riccati")
    dense = _ActiveSetPredictor(*arguments, backend="dense")
    side = np.zeros((N, q), dtype=np.int8)
    side[rng.random((N, q)) < 0.25] = 1
    side[rng.random((N, q)) < 0.15] = -1
    side[0, 0] = 1
    rows = np.zeros((N, 2 * p), dtype=bool)
    rows[rng.integers(1, N, 6), rng.integers(0, 2 * p, 6)] = True
    dx0 = rng.standard_normal(r)
    base = dense.Phi @ dx0 + dense.D
    factor_dense = dense._factor(side, rows)
    factor_riccati = riccati._riccati_factor(side, rows)
    np.testing.assert_array_equal(factor_riccati.index, factor_dense.index)
    v_d, lam_d, mu_d = dense._equality_solution(factor_dense, side,
                                                dense.G @ base, base)
    assert factor_riccati.eliminated.any() == (input_constraints == 0)
    v_r, lam_r, mu_r, states, consistent = riccati._riccati_equality_solution(
        factor_riccati, side, dx0, riccati._riccati_unconstrained(dx0))
    assert consistent          # a consistent set: its inputs are the states'
    np.testing.assert_allclose(v_r, v_d, rtol=1e-10, atol=1e-11)
    np.testing.assert_allclose(lam_r, lam_d, rtol=1e-9, atol=1e-10)
    np.testing.assert_allclose(mu_r, mu_d, rtol=1e-9, atol=1e-10)
    np.testing.assert_allclose(states.ravel(), base + dense.Gamma @ v_d,
                               rtol=1e-10, atol=1e-11)
    # The active rows hold as equalities.
    bound = np.where(factor_riccati.sign > 0,
                     dense.y_max[factor_riccati.pixel],
                     -dense.y_min[factor_riccati.pixel])
    values = np.einsum("ar,ar->a", factor_riccati.normals,
                       states[factor_riccati.stage])
    np.testing.assert_allclose(values, bound, atol=1e-11)


def test_stored_schur_entries_equal_a_fresh_computation():
    # The store keeps the Schur entries of every constraint it met (rows
    # and fixed inputs): an active set assembled from them equals C H^-1 C'
    # formed densely, C the constraints' normals in the stacked inputs.
    r, q, p, N = 4, 2, 30, 6
    system = random_system(4, r=r, q=q, p=p)
    arguments = (system.A, system.B, system.C, np.eye(r), np.eye(r),
                 0.1 * np.eye(q), N, -np.ones(q), np.ones(q), -np.ones(p),
                 np.ones(p), np.zeros(r), 1e-9)
    predictor = _ActiveSetPredictor(*arguments, backend="riccati")
    side = np.zeros((N, q), dtype=np.int8)
    side[2, 1] = -1
    first = np.zeros((N, 2 * p), dtype=bool)
    first[[1, 3, 4], [2, p + 5, 7]] = True
    second = first.copy()
    second[[0, 5], [p + 1, 11]] = True
    second[1, 2] = False
    predictor._riccati_factor(side, first)
    store = predictor._constraint_store()
    assert len(store.position) == 4             # three rows, one input
    side[4, 0] = 1
    stage, index = predictor._stage_rows(second)
    sign = np.where(index < p, 1.0, -1.0)
    normals = sign[:, None] * system.C[index % p]
    inputs = np.flatnonzero(side.ravel())
    input_sign = side.ravel()[inputs].astype(float)
    m, n = stage.size, inputs.size
    keys = (stage * 2 * p + index).tolist() + (
        -1 - 2 * inputs - (input_sign > 0)).tolist()
    _, S = store.schur(keys, np.concatenate([stage, np.full(n, -1)]),
                       np.concatenate([normals, np.zeros((n, r))]),
                       np.concatenate([np.full(m, -1), inputs]),
                       np.concatenate([np.zeros(m), input_sign]))
    assert len(store.position) == 7     # two rows and an input new to it
    rows = [normal @ predictor.Gamma[k * r:(k + 1) * r]
            for k, normal in zip(stage, normals)]
    units = [s * np.eye(N * q)[j] for j, s in zip(inputs, input_sign)]
    constraints = np.stack(rows + units)
    np.testing.assert_allclose(
        S, constraints @ np.linalg.solve(predictor.H, constraints.T),
        rtol=1e-11, atol=1e-13)


def test_prediction_beyond_the_dense_limit_certifies_the_piqp_optimum():
    """N q > 2000 (the dense condensed Hessian's limit): the prediction runs
    on its Riccati path, certifies steps, and each certified step is the
    optimum PIQP finds with every output row."""
    system = random_system(5, r=4, q=2, p=30)
    rng = np.random.default_rng(2)
    y_ref = system.C @ rng.uniform(0.5, 1.5, 4) + 0.3
    options = dict(horizon=1001, u_min=-1.0, u_max=1.0, y_min=-0.5, y_max=0.8)
    mpc = dc.MPC(system, **options)
    peer = dc.MPC(system, constraints="all", active_set_prediction=False,
                  **options)
    for controller in (mpc, peer):
        controller.set_target(y_ref)
    assert mpc._predictor is not None and mpc._predictor.riccati
    x, statuses = np.zeros(4), []
    for _ in range(4):
        y = system.C @ x
        u = mpc.control(y)
        statuses.append(mpc.last.status)
        peer.control(y)
        assert abs(mpc.last.objective - peer.last.objective) <= 1e-8 * max(
            1.0, abs(peer.last.objective))
        x = system.A @ x + system.B @ u
    assert "ACTIVE_SET_VERIFIED" in statuses


def test_a_round_with_an_inconsistent_dependent_input_is_not_certified(
        reference_model, monkeypatch):
    # Horizon 40, camera noise 0.03: at the second step one round's reduced
    # set drops a fixed input as dependent whose bound the other rows do not
    # hold.  That round must not certify (its states are not those of the
    # inputs snapped to their bounds); a later round does, and equals PIQP
    # with every output row.
    from dmdctrl.mpc._active_set import _ActiveSetPredictor

    flags = []
    original = _ActiveSetPredictor._riccati_equality_solution

    def recorded(self, *args):
        solution = original(self, *args)
        flags.append(solution[4])
        return solution

    monkeypatch.setattr(_ActiveSetPredictor, "_riccati_equality_solution",
                        recorded)
    plant = dc.HeatPlant2D()
    mpc = dc.MPC(reference_model, horizon=40)
    peer = dc.MPC(reference_model, horizon=40, constraints="all",
                  active_set_prediction=False)
    for controller in (mpc, peer):
        controller.set_target(dc.gaussian_field())
    rng = np.random.default_rng(0)
    x = np.zeros(plant.grid_shape)
    for _ in range(2):
        y = plant.observe(x)
        y = y + 0.03 * rng.standard_normal(y.shape)
        flags.clear()
        u = mpc.control(y)
        x = plant.step(x, u)
    assert False in flags and flags[-1]
    peer.control(y)
    assert mpc.last.status == "ACTIVE_SET_VERIFIED"
    assert mpc.last.objective == pytest.approx(peer.last.objective, rel=1e-8)
