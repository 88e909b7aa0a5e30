import types

import numpy as np
import pytest
import scipy.sparse.linalg as spla

import dmdctrl as dc
from dmdctrl.bounds import error_bound_terms

TRAINING = 600


@pytest.fixture(scope="module")
def full_view():
    """A 13 x 13 plate whose camera sees the whole interior (121 states)."""
    plant = dc.HeatPlant2D(grid_shape=13, heater_positions=[[2, 3], [4, 9], [7, 5],
                                                            [10, 2], [9, 10], [6, 8]],
                           window=((1, 12), (1, 12)))
    u = dc.random_steps(plant.n_inputs, TRAINING + 300, hold=10, seed=1)
    images = plant.observe(plant.simulate(u))
    a = plant.state_matrix()
    index = ((plant.heater_positions[:, 0] - 1) * plant.interior_shape[1]
             + plant.heater_positions[:, 1] - 1)
    return types.SimpleNamespace(plant=plant, u=u, images=images, A=a, B=a[:, index])


def fit(data, r, s, m=TRAINING):
    model = dc.fit_dmdc(data.images[:m + 1], data.u[:, :m], r=r, s=s)
    return model, error_bound_terms(data.plant, None, model, data.images[:m + 1],
                                    data.u[:, :m])


def dense_estimates(X, U, s):
    """A_hat, B_hat of DMDc formed densely (the independent reference)."""
    n = X.shape[0]
    omega = np.vstack([X[:, :-1], U])
    left, sigma, right_t = np.linalg.svd(omega, full_matrices=False)
    lifted = X[:, 1:] @ right_t[:s].T / sigma[:s]
    return lifted @ left[:n, :s].T, lifted @ left[n:, :s].T


@pytest.mark.parametrize("r, s", [(10, 20), (30, 45), (60, 80)])
def test_actual_error_never_exceeds_the_bound(full_view, r, s):
    model, terms = fit(full_view, r, s)
    for start in (TRAINING, 250):  # after the data, and from inside it
        x_start = full_view.images[start].ravel()
        inputs = full_view.u[:, start:start + 300]
        actual = terms.prediction_error(x_start, inputs)
        bound = terms.bound_curve(x_start, inputs)
        assert actual.shape == bound.shape == (301,)
        assert np.all(actual <= bound * (1 + 1e-12) + 1e-14)
        assert terms.bound(120, x_start, inputs) == pytest.approx(bound[120])
        # prediction_error is the model's own open-loop prediction error.
        truth = full_view.plant.grid_to_state(
            full_view.plant.simulate(inputs, x0=x_start))
        np.testing.assert_allclose(
            actual, np.linalg.norm(truth.T - model.predict(x_start, inputs), axis=0),
            rtol=1e-9, atol=1e-12)
    # A worse starting point raises the bound by M * rho^k * (extra error).
    worse = terms.bound_curve(x_start, inputs, error_start=1.0)
    assert np.all(worse >= bound)


@pytest.mark.slow
def test_terms_shrink_with_r_s_and_m(full_view):
    by_s = [fit(full_view, 20, s)[1] for s in (25, 40, 60, 80)]
    assert all(a.M_s > b.M_s for a, b in zip(by_s, by_s[1:]))
    assert all(a.eps_B_s > b.eps_B_s for a, b in zip(by_s, by_s[1:]))
    by_r = [fit(full_view, r, 60)[1] for r in (10, 20, 40, 60)]
    # eps_r = ||(I - U_r U_r') B_hat|| with nested projections: non-increasing.
    assert all(a.eps_B_r >= b.eps_B_r for a, b in zip(by_r, by_r[1:]))
    assert by_r[-1].eps_B_r < 1e-3 * by_r[0].eps_B_r
    assert by_r[-1].M_r < by_r[0].M_r
    by_m = [fit(full_view, 20, 40, m)[1] for m in (120, 300, 600)]
    assert all(a.M_s > b.M_s for a, b in zip(by_m, by_m[1:]))
    # The k -> inf bound falls as r and s grow together.
    assert by_r[-1].limit(10.0) < by_s[0].limit(10.0)


def test_plant_path_matches_dense_matrices_and_brute_force(full_view):
    model, terms = fit(full_view, 30, 45)
    X, U = full_view.images[:TRAINING + 1].reshape(TRAINING + 1, -1).T, full_view.u[:, :TRAINING]
    dense = error_bound_terms(full_view.A, full_view.B, model, X, U)
    for name in ("spectral_radius", "M", "M_s", "M_r", "eps_B_s", "eps_B_r",
                 "input_matrix_norm"):
        assert getattr(terms, name) == pytest.approx(getattr(dense, name), rel=1e-9,
                                                     abs=1e-13), name
    a_hat, b_hat = dense_estimates(X, U, 45)
    basis = model.basis
    projected = basis @ model.A @ basis.T
    rho = terms.rho_bar
    powers = [np.linalg.matrix_power(full_view.A, i) for i in range(40)]
    brute_s = max(np.linalg.norm((full_view.A - a_hat) @ p, 2) / rho ** i
                  for i, p in enumerate(powers))
    brute_r = max(np.linalg.norm((a_hat - projected) @ p, 2) / rho ** i
                  for i, p in enumerate(powers))
    brute_m = max(np.linalg.norm(np.linalg.matrix_power(model.A, k), 2) / rho ** k
                  for k in range(400))
    assert terms.M_s == pytest.approx(brute_s, rel=1e-9)
    assert terms.M_r == pytest.approx(brute_r, rel=1e-9)
    assert terms.M == pytest.approx(brute_m, rel=1e-12)
    assert terms.eps_B_s == pytest.approx(np.linalg.norm(full_view.B - b_hat, 2), rel=1e-9)
    assert terms.eps_B_r == pytest.approx(
        np.linalg.norm(b_hat - basis @ basis.T @ b_hat, 2), rel=1e-9)
    # The plate is symmetric: every supremum is attained at power 0.
    assert terms.powers_checked == {"M": 1, "M_s": 1, "M_r": 1} or terms.M > 1


@pytest.fixture(scope="module")
def non_normal():
    """A stable, strongly non-normal 8-state system with rich random data."""
    rng = np.random.default_rng(7)
    n, q = 8, 3
    shear = np.eye(n) + np.diag(np.full(n - 1, 2.5), 1)
    a = shear @ np.diag(np.linspace(0.85, 0.1, n)) @ np.linalg.inv(shear)
    b = rng.standard_normal((n, q))
    u = rng.standard_normal((q, 400))
    x = np.zeros((n, 401))
    for k in range(400):
        x[:, k + 1] = a @ x[:, k] + b @ u[:, k]
    return types.SimpleNamespace(A=a, B=b, X=x, U=u, rng=rng)


def test_exact_suprema_for_a_non_normal_system(non_normal):
    d = non_normal
    model = dc.fit_dmdc(d.X, d.U, r=5, s=7)
    rho = 0.97
    terms = error_bound_terms(d.A, d.B, model, d.X, d.U, rho_bar=rho)
    assert np.linalg.norm(d.A, 2) > 1  # transient growth: p > 1 is exercised
    assert terms.powers_checked["M_s"] > 1
    a_hat, b_hat = dense_estimates(d.X, d.U, 7)
    projected = model.basis @ model.A @ model.basis.T
    powers = [np.linalg.matrix_power(d.A, i) for i in range(300)]
    for value, operator in ((terms.M_s, d.A - a_hat), (terms.M_r, a_hat - projected)):
        brute = max(np.linalg.norm(operator @ p, 2) / rho ** i for i, p in enumerate(powers))
        assert value == pytest.approx(brute, rel=1e-9)
    brute_m = max(np.linalg.norm(np.linalg.matrix_power(model.A, k), 2) / rho ** k
                  for k in range(1000))
    assert terms.M == pytest.approx(brute_m, rel=1e-9)
    # The ARPACK (matrix-free) path and a LinearOperator A give the same terms.
    operator = spla.aslinearoperator(d.A)
    free = error_bound_terms(operator, d.B, model, d.X, d.U, rho_bar=rho, dense_limit=0)
    for name in ("M", "M_s", "M_r", "eps_B_s", "eps_B_r"):
        assert getattr(free, name) == pytest.approx(getattr(terms, name), rel=1e-7), name
    # And the bound holds on fresh data.
    u_new = d.rng.standard_normal((3, 100))
    actual = terms.prediction_error(d.X[:, -1], u_new)
    assert np.all(actual <= terms.bound_curve(d.X[:, -1], u_new) * (1 + 1e-12) + 1e-14)


def test_full_orders_recover_the_system(non_normal):
    d = non_normal
    model = dc.fit_dmdc(d.X, d.U, r=8, s=11)  # r = n, s = n + q
    terms = error_bound_terms(d.A, d.B, model, d.X, d.U)
    for name in ("M_s", "M_r", "eps_B_s", "eps_B_r"):
        assert getattr(terms, name) < 1e-9, name
    assert terms.limit(5.0) < 1e-5


def test_limit_is_the_large_k_value_of_the_bound(full_view):
    _, terms = fit(full_view, 20, 40)
    x_start = full_view.images[TRAINING].ravel()
    steps = 3000
    # Along B's leading right singular vector ||B u|| = ||B|| ||u||: the
    # k -> inf bound is then attained, not just an upper bound.
    u_bar = 3.0
    direction = np.linalg.svd(full_view.B)[2][0]
    inputs = np.tile(u_bar * direction[:, None], (1, steps))
    curve = terms.bound_curve(x_start, inputs)
    assert curve[-1] <= terms.limit(u_bar) * (1 + 1e-9)
    assert curve[-1] == pytest.approx(terms.limit(u_bar), rel=1e-3)
    rho, M = terms.rho_bar, terms.M
    expected = M * u_bar * ((terms.eps_B_s + terms.eps_B_r) / (1 - rho)
                            + terms.input_matrix_norm * (terms.M_s + terms.M_r)
                            / (1 - rho) ** 2)
    assert terms.limit(u_bar) == pytest.approx(expected, rel=1e-12)
    with pytest.raises(ValueError, match="u_bar"):
        terms.limit(-1.0)
    assert f"M_s,m = {terms.M_s:.4g}" in terms.summary()


def test_clear_errors(full_view, non_normal):
    d = full_view
    model = dc.fit_dmdc(d.images[:TRAINING + 1], d.u[:, :TRAINING], r=10, s=20)
    X, U = d.images[:TRAINING + 1], d.u[:, :TRAINING]
    windowed = dc.HeatPlant2D(grid_shape=13, heater_positions=d.plant.heater_positions,
                              window=((2, 11), (2, 11)))
    with pytest.raises(ValueError, match="closed LTI"):
        error_bound_terms(windowed, None, model, X, U)
    with pytest.raises(ValueError, match="closed LTI"):
        error_bound_terms(np.eye(5) * 0.5, np.ones((5, 6)), model, X, U)
    with pytest.raises(ValueError, match="B must have shape"):
        error_bound_terms(d.A, d.B[:5], model, X, U)
    with pytest.raises(ValueError, match="B must be None"):
        error_bound_terms(d.plant, d.B, model, X, U)
    with pytest.raises(ValueError, match="not stable"):
        error_bound_terms(1.01 * d.A / d.A.max(), d.B, model, X, U)
    with pytest.raises(ValueError, match="rho_bar"):
        error_bound_terms(d.plant, None, model, X, U, rho_bar=0.5)
    with pytest.raises(ValueError, match="fitted on"):
        error_bound_terms(d.plant, None, model, d.images[1:TRAINING + 2],
                          d.u[:, 1:TRAINING + 1])
    parts = dc.DMDcModel(A=model.A, B=model.B, basis=model.basis)
    with pytest.raises(ValueError, match="model.s"):
        error_bound_terms(d.plant, None, parts, X, U)
    terms = error_bound_terms(d.plant, None, model, X, U)
    with pytest.raises(ValueError, match="x_start"):
        terms.bound_curve(np.zeros(3), d.u[:, :5])
    with pytest.raises(ValueError, match="inputs"):
        terms.prediction_error(X[-1].ravel(), d.u[:2, :5])
    with pytest.raises(ValueError, match="k must"):
        terms.bound(10, X[-1].ravel(), d.u[:, :5])


def test_terms_hold_numbers_and_pickle(non_normal):
    import dataclasses
    import pickle

    d = non_normal
    model = dc.fit_dmdc(d.X, d.U, r=5, s=7)
    terms = error_bound_terms(d.A, d.B, model, d.X, d.U, rho_bar=0.97)
    again = pickle.loads(pickle.dumps(terms))
    for field in dataclasses.fields(terms):
        if field.repr:
            assert getattr(again, field.name) == getattr(terms, field.name), field.name
    np.testing.assert_array_equal(again.bound_curve(d.X[:, -1], d.U[:, :20]),
                                  terms.bound_curve(d.X[:, -1], d.U[:, :20]))
    np.testing.assert_array_equal(again.prediction_error(d.X[:, -1], d.U[:, :20]),
                                  terms.prediction_error(d.X[:, -1], d.U[:, :20]))
    text = repr(terms)
    assert f"M_s={terms.M_s!r}" in text and "lambda" not in text
    assert "_system" not in text and "_model" not in text
