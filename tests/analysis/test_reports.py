"""Controllability reports, Krylov ranks and the plant-vs-model comparison."""

import control
import numpy as np
import pytest
import scipy.linalg

import dmdctrl as dc
from _analysis_helpers import plate15, plate15_ss  # noqa: F401  (fixtures)


# --------------------------------------------------------------- reports
def test_report_properties(plate15, plate15_ss):
    report = dc.controllability_report(plate15)
    wy = dc.output_controllability_gramian(plate15_ss, method="scipy")
    values = np.linalg.eigvalsh(wy)[::-1]
    assert report.dimension == wy.shape[0] == 110
    np.testing.assert_allclose(report.trace, np.trace(wy), rtol=1e-12)
    np.testing.assert_allclose(report.eigenvalue_max, values[0], rtol=1e-10)
    np.testing.assert_allclose(report.eigenvalues[:5], values[:5], rtol=1e-9)
    for tol, rank in report.ranks.items():
        assert rank == np.sum(values > tol * values[0])
    assert report.ranks[1e-6] <= report.ranks[1e-9] <= report.ranks[1e-12]
    energy = np.cumsum(values) / values.sum()
    assert report.directions_99 == np.argmax(energy >= 0.99) + 1
    assert report.directions_99 <= report.directions_999 <= report.numerical_rank
    # Each weakest direction is a unit eigenvector of Wy, shown as an image.
    assert report.weakest_directions.shape == (4,) + plate15.image_shape
    for value, image in zip(report.weakest_eigenvalues, report.weakest_directions):
        v = image.ravel()
        np.testing.assert_allclose(np.linalg.norm(v), 1.0, rtol=1e-10)
        assert np.linalg.norm(wy @ v - value * v) < 1e-8 * values[0]
    # The plate's modal report and the dense StateSpace report agree.
    dense_report = dc.controllability_report(plate15_ss, method="scipy")
    assert dense_report.numerical_rank == report.numerical_rank
    np.testing.assert_allclose(dense_report.trace, report.trace, rtol=1e-10)
    assert dense_report.krylov_rank == report.krylov_rank
    assert "numerical rank" in report.summary()


def test_krylov_rank_matches_ctrb(rng):
    # A rank-deficient pair: 2 of 6 states are unreachable by construction.
    a = np.diag([0.9, 0.7, 0.5, 0.3, 0.2, 0.1])
    b = np.zeros((6, 2))
    b[:4] = rng.standard_normal((4, 2))
    sys = control.ss(a, b, np.eye(6), 0, 1.0)
    report = dc.controllability_report(sys, horizon=10, space="state")
    assert report.krylov_rank == np.linalg.matrix_rank(control.ctrb(a, b)) == 4
    assert report.numerical_rank == 4
    assert report.log_det == -np.inf and report.condition_number == np.inf


def test_report_on_a_dmd_model_lives_in_pixel_space():
    plant = dc.HeatPlant2D(grid_shape=14, heater_positions=[[3, 3], [7, 9], [10, 4]],
                           window=((2, 12), (2, 12)))
    u = dc.random_steps(3, 400, hold=10, seed=3)
    model = dc.fit_dmdc(plant.observe(plant.simulate(u)), u, r=8, s=11)
    report = dc.controllability_report(model)
    reduced = scipy.linalg.solve_discrete_lyapunov(model.A, model.B @ model.B.T)
    assert report.dimension == 100
    np.testing.assert_allclose(report.eigenvalues[:8], np.linalg.eigvalsh(reduced)[::-1],
                               rtol=1e-9)
    assert np.all(report.eigenvalues[8:] == 0)
    assert report.weakest_directions.shape[1:] == (10, 10)
    lifted = model.basis @ reduced @ model.basis.T
    v = report.weakest_directions[0].ravel()
    assert np.linalg.norm(lifted @ v - report.weakest_eigenvalues[0] * v) < 1e-9


def test_compare_controllability_small_plate():
    plant = dc.HeatPlant2D(grid_shape=16, heater_positions=[[3, 3], [7, 11], [12, 5]],
                           window=((2, 14), (2, 14)))
    u = dc.random_steps(3, 600, hold=15, seed=4)
    images = plant.observe(plant.simulate(u))
    sys = plant.to_statespace()
    wy = sys.C @ scipy.linalg.solve_discrete_lyapunov(sys.A, sys.B @ sys.B.T) @ sys.C.T
    errors = []
    for r in (4, 12):
        model = dc.fit_dmdc(images, u, r=r, s=r + 3)
        result = dc.compare_controllability(plant, model, n_directions=3)
        np.testing.assert_allclose(result.projected_gramian,
                                   model.basis.T @ wy @ model.basis, rtol=1e-9, atol=1e-14)
        np.testing.assert_allclose(
            result.reduced_gramian,
            scipy.linalg.solve_discrete_lyapunov(model.A, model.B @ model.B.T),
            rtol=1e-9, atol=1e-14)
        assert 0 < result.captured_energy <= 1 + 1e-12
        assert np.all((0 <= result.principal_angles)
                      & (result.principal_angles <= np.pi / 2 + 1e-12))
        np.testing.assert_allclose(result.full_eigenvalues,
                                   np.linalg.eigvalsh(wy)[::-1][:r], rtol=1e-8)
        errors.append(result)
    # A richer model sees more of the plant's controllable energy, more accurately.
    assert errors[1].captured_energy > errors[0].captured_energy > 0.8
    assert errors[1].relative_error < 1e-2 < errors[0].relative_error
    assert errors[1].principal_angles.max() < 1e-2
    with pytest.raises(ValueError, match="outputs"):
        dc.compare_controllability(plant.to_statespace("full"), model)


# ------------------------------------------- unstable A without a horizon
def test_report_of_an_unstable_system_gives_the_krylov_rank_only():
    rng = np.random.default_rng(5)
    # unstable, with an uncontrollable direction: Krylov rank 3 of 4
    a = np.diag([1.5, 0.9, 0.5, 0.2])
    b = np.array([[1.0], [1.0], [1.0], [0.0]])
    q = np.linalg.qr(rng.standard_normal((4, 4)))[0]
    sys = control.ss(q @ a @ q.T, q @ b, np.array([[1.0, 0.0, 0.0, 0.0]]) @ q.T,
                     0, 1.0)
    report = dc.controllability_report(sys, space="state")
    # the independent rank: of the dense Krylov matrix [B, AB, A^2 B, A^3 B]
    krylov = np.hstack([np.linalg.matrix_power(sys.A, k) @ sys.B for k in range(4)])
    assert report.krylov_rank == np.linalg.matrix_rank(krylov) == 3
    assert report.numerical_rank is None and report.eigenvalues is None
    assert np.isnan(report.trace) and np.isnan(report.condition_number)
    assert "not asymptotically stable" in report.note and "horizon=N" in report.note
    assert "Krylov rank 3" in report.summary()
    output = dc.controllability_report(sys)
    assert output.dimension == 1 and output.krylov_rank == 1
    # with a horizon the Gramian exists and the report is complete
    finite = dc.controllability_report(sys, horizon=8, space="state")
    assert finite.note is None and finite.numerical_rank == 3
    assert finite.krylov_rank == report.krylov_rank
    # when the Krylov rank is not affordable either, the old error remains
    with pytest.raises(ValueError, match="horizon=N"):
        dc.controllability_report(sys, krylov_max_states=2)
