"""Shared helpers of the MPC tests: test systems and independent solutions
(cvxpy/Clarabel) of the MPC's QPs."""

import control
import cvxpy as cp
import numpy as np

import dmdctrl as dc

CLARABEL = dict(solver="CLARABEL", tol_gap_abs=1e-11, tol_gap_rel=1e-11,
                tol_feas=1e-11, max_iter=500)


def random_system(seed, r=4, q=2, p=30):
    """A stable discrete system with orthonormal-column C (like a POD basis)."""
    rng = np.random.default_rng(seed)
    basis = np.linalg.qr(rng.standard_normal((r, r)))[0]
    A = basis @ np.diag(rng.uniform(0.5, 0.95, r)) @ basis.T
    B = rng.standard_normal((r, q))
    C = np.linalg.qr(rng.standard_normal((p, r)))[0]
    return control.ss(A, B, C, 0, 1.0)


def cvxpy_target(mpc, y_ref):
    """The steady-state target QP stated directly in the original variables."""
    A, B, C = mpc.A, mpc.B, mpc.C
    x, u = cp.Variable(mpc.n_states), cp.Variable(mpc.n_inputs)
    x_ref = np.linalg.lstsq(C, y_ref, rcond=None)[0]
    constraints = [x == A @ x + B @ u, u >= mpc.u_min, u <= mpc.u_max,
                   C @ x <= mpc.y_max, C @ x >= mpc.y_min]
    problem = cp.Problem(cp.Minimize(cp.sum_squares(x - x_ref)), constraints)
    problem.solve(**CLARABEL)
    assert problem.status == "optimal"
    return x.value, u.value, problem.value


def cvxpy_tracking(mpc, y, x_s, u_s):
    """The tracking QP (hard bounds) stated directly in x_k, u_k."""
    A, B, C, N = mpc.A, mpc.B, mpc.C, mpc.horizon
    x0 = np.linalg.lstsq(C, np.ravel(y), rcond=None)[0]
    x = cp.Variable((mpc.n_states, N + 1))
    u = cp.Variable((mpc.n_inputs, N))
    constraints = [x[:, 0] == x0, x[:, 1:] == A @ x[:, :-1] + B @ u]
    for low, high, value in ((mpc.u_min, mpc.u_max, u),
                             (mpc.y_min, mpc.y_max, C @ x[:, 1:])):
        if np.all(np.isfinite(low)):
            constraints.append(value >= low[:, None])
        if np.all(np.isfinite(high)):
            constraints.append(value <= high[:, None])
    cost = sum(cp.quad_form(x[:, k] - x_s, mpc.Q) + cp.quad_form(u[:, k] - u_s, mpc.R)
               for k in range(N))
    cost += cp.quad_form(x[:, N] - x_s, mpc.QN)
    problem = cp.Problem(cp.Minimize(cost), constraints)
    problem.solve(**CLARABEL)
    assert problem.status == "optimal"
    return u.value[:, 0], problem.value


def cvxpy_sparse_qp(qp):
    """Solve an exported SparseQP with Clarabel."""
    z = cp.Variable(qp.P.shape[0])
    P = qp.P.toarray()
    constraints = [qp.A @ z == qp.b, qp.G @ z <= qp.h_u]
    for bound, sign in ((qp.x_l, 1), (qp.x_u, -1)):
        finite = np.isfinite(bound)
        constraints.append(sign * z[finite] >= sign * bound[finite])
    problem = cp.Problem(cp.Minimize(0.5 * cp.quad_form(z, cp.psd_wrap(P))
                                     + qp.c @ z), constraints)
    problem.solve(**CLARABEL)
    assert problem.status == "optimal"
    return z.value, problem.value + qp.constant


BOUNDED = dict(horizon=8, u_min=-1.0, u_max=1.0, y_min=-0.5, y_max=0.8)


def controllers(system, reference, *variants, **common):
    """One MPC per dict of options in `variants`, targets set."""
    built = []
    for options in variants:
        mpc = dc.MPC(system, **{**common, **options})
        mpc.set_target(reference)
        built.append(mpc)
    return built


def drifting_closed_loop(mpc, steps=25):
    """Measurements of the model plus a small unmodelled drift under `mpc`,
    so that the active constraints keep moving; yields each measurement
    after `mpc` has acted on it."""
    x = 1.1 * mpc.target.x
    for k in range(steps):
        y = mpc.C @ x
        u = mpc.control(y)
        yield y
        x = mpc.A @ x + mpc.B @ u + 0.01 * np.sin(k)


def input_offset_loop(mpc, steps, offset=0.05):
    """The model under `mpc` from 1.1 times its target state, every applied
    input delivered with `offset` added (an unmodelled input disturbance);
    yields each measurement and the input `mpc` chose for it."""
    x = 1.1 * mpc.target.x
    for _ in range(steps):
        y = mpc.C @ x
        u = mpc.control(y)
        yield y, u
        x = mpc.A @ x + mpc.B @ (u + offset)


def held_on_bound(variant, steps=5, seed=5):
    """A field held on the lower bound of every output, under an MPC with
    the options `variant`; yields the MPC after each step, which is checked
    against Clarabel (u to 1e-6, objective to 1e-8, no violation).

    200 non-negative outputs of 4 non-negative modes and 2 heaters, as for a
    plate held at ambient: p >> r, so most rows on the bound are dependent.
    """
    import pytest
    rng = np.random.default_rng(seed)
    C = np.abs(rng.standard_normal((200, 4)))
    system = control.ss(np.diag([0.6, 0.7, 0.8, 0.9]),
                        np.abs(rng.standard_normal((4, 2))), C, 0, 1.0)
    mpc, = controllers(system, np.zeros(200), variant, horizon=8, u_min=0.0,
                       u_max=1.0, y_min=0.0, y_max=1.0)
    for k in range(steps):
        # Exactly on the bound, then a little above it.
        y = C @ (0.01 * k * np.abs(rng.standard_normal(4)))
        u0 = mpc.control(y)
        # Clarabel, not all-rows PIQP: with 1600 rows on their bound PIQP's
        # own answer is off by 1e-4 (relative) here.
        expected, value = cvxpy_tracking(mpc, y, mpc.target.x, mpc.target.u)
        np.testing.assert_allclose(u0, expected, atol=1e-6)
        assert mpc.last.objective == pytest.approx(value, rel=1e-8, abs=1e-10)
        assert mpc.last.max_violation <= 1e-9
        yield mpc


def hot_start_against(ours, peer, system, x, steps):
    """Run `ours` from state `x` (every output far above its bound) and check
    each step against `peer` (u to 1e-6, objective to 1e-8, slack to 1e-6);
    returns the pairs of step records."""
    import pytest
    records = []
    for _ in range(steps):
        y = system.C @ x
        u = ours.control(y)
        np.testing.assert_allclose(u, peer.control(y), atol=1e-6)
        assert ours.last.objective == pytest.approx(peer.last.objective,
                                                    rel=1e-8)
        assert ours.last.slack == pytest.approx(peer.last.slack, abs=1e-6)
        records.append((ours.last, peer.last))
        x = system.A @ x + system.B @ u
    return records


def reference_plate_steps(mpc, steps, plant=None):
    """`steps` closed-loop steps of `mpc` on `plant` (default the reference
    plate) from the zero field; returns the plant and the field after them."""
    plant = dc.HeatPlant2D() if plant is None else plant
    x = np.zeros(plant.grid_shape)
    for _ in range(steps):
        x = plant.step(x, mpc.control(plant.observe(x)))
    return plant, x


def dense_state_weight(condensed):
    """``Qbar``, the block-diagonal state weight of a condensed QP (an
    ``_ActiveSetPredictor``) as a dense ``(N r, N r)`` matrix: the reference
    its stage-by-stage products are checked against."""
    import scipy.linalg

    N = condensed.N
    return scipy.linalg.block_diag(*([condensed.Q] * (N - 1) + [condensed._QN]))


def spread_slack(terms):
    """Relative amount by which a pinning range's spread may exceed the
    exact one: the single-precision |G| table rounded up (2^-23 an entry,
    twice for slack) and the bound of its single-precision product of
    `terms` terms (_dual_active_set._table_bound: 2 gamma_{K+2})."""
    n = terms + 2
    return 2.0 ** -22 + 2 * n * 2.0 ** -24 / (1 - n * 2.0 ** -24)
