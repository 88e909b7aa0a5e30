"""The python-control drop-ins hsvd, balred and gram.

python-control's own test cases (tests/modelsimp_test.py, statefbk_test.py),
continuous as there (delegated: the same numbers), and discretised with
``control.c2d`` (zoh), checked against independent computations: SciPy's
discrete Lyapunov solver, the dense square-root algorithm and SLICOT's
discrete (``DICO='D'``) reductions.
"""

import control
import numpy as np
import pytest
import scipy.linalg

import dmdctrl as dc
from _analysis_helpers import random_stable_system

# python-control's testGram* systems
A2 = np.array([[1., -2.], [3., -4.]])
B2, C2, D2 = (np.array([[5., 6.], [7., 8.]]), np.array([[4., 5.], [6., 7.]]),
              np.array([[13., 14.], [15., 16.]]))
B1, C1, D1 = np.array([[5.], [7.]]), np.array([[6., 8.]]), np.array([[9.]])
# python-control's testBalred* system: num [1 11 45 32], den [1 15 60 200 60]
A4 = np.array([[-15., -7.5, -6.25, -1.875], [8., 0., 0., 0.], [0., 4., 0., 0.],
               [0., 0., 1., 0.]])
B4, C4, D4 = (np.array([[2.], [0.], [0.], [0.]]),
              np.array([[0.5, 0.6875, 0.7031, 0.5]]), np.array([[0.]]))


def _transfer(sys, z):
    a, b, c, d = (np.asarray(m) for m in (sys.A, sys.B, sys.C, sys.D))
    return c @ np.linalg.solve(z * np.eye(a.shape[0]) - a, b) + d


def _same_transfer_function(sys, a, b, c, d, rtol=1e-8):
    reference = control.ss(a, b, c, d, sys.dt)
    for z in np.exp(1j * np.linspace(0.0, np.pi, 25)) * 1.05:
        np.testing.assert_allclose(_transfer(sys, z), _transfer(reference, z),
                                   rtol=rtol, atol=1e-12)


# ------------------------------------------------------------------ gram
@pytest.mark.parametrize("b, c, d, kind, expected", [
    (B2, C2, D2, "c", [[3.666767, 4.853625], [4.853625, 6.435233]]),
    (B1, C1, D1, "c", [[1.418978, 1.946180], [1.946180, 2.670758]]),
    (B2, C2, D2, "cf", [[1.91488054, 2.53468814], [0., 0.10290372]]),
    (B2, C2, D2, "o", [[1305.369179, -440.046414], [-440.046414, 333.034844]]),
    (B1, C1, D1, "o", [[1001.835511, -335.337663], [-335.337663, 263.355793]]),
    (B2, C2, D2, "of", [[36.12989315, -12.17956588], [0., 13.59018097]]),
])
def test_gram_of_python_controls_discretised_cases(b, c, d, kind, expected):
    sysd = control.c2d(control.ss(A2, b, c, d), 0.2)
    result = dc.gram(sysd, kind)
    np.testing.assert_array_almost_equal(result, expected)
    a = np.asarray(sysd.A)
    if kind[0] == "c":
        dense = scipy.linalg.solve_discrete_lyapunov(a, sysd.B @ sysd.B.T)
    else:
        dense = scipy.linalg.solve_discrete_lyapunov(a.T, sysd.C.T @ sysd.C)
    if len(kind) == 1:
        np.testing.assert_allclose(result, dense, rtol=1e-10)
    else:
        np.testing.assert_allclose(result.T @ result, dense, rtol=1e-10)
        np.testing.assert_allclose(result, np.linalg.cholesky(dense).T, rtol=1e-10)
        np.testing.assert_array_equal(np.tril(result, -1), 0.0)
    # python-control's own discrete gram agrees (SLICOT SB03MD / SB03OD)
    np.testing.assert_allclose(result, control.gram(sysd, kind), rtol=1e-8)


@pytest.mark.parametrize("kind", ["c", "o", "cf", "of"])
def test_gram_continuous_is_python_controls(kind):
    sys = control.ss(A2, B2, C2, D2)
    np.testing.assert_array_equal(dc.gram(sys, kind), control.gram(sys, kind))
    # a continuous TransferFunction is converted (control.gram refuses it)
    tf = control.tf([1.], [1., 1., 1.])
    np.testing.assert_allclose(dc.gram(tf, kind), control.gram(control.ss(tf), kind))


def test_gram_errors_and_transfer_functions():
    # python-control's testGramsys: a discrete tf is accepted here (converted
    # once, in as_linear_system), an unstable one is refused with ValueError
    stable = control.tf([1.], [1., -0.5], 0.5)
    np.testing.assert_allclose(dc.gram(stable, "c"),
                               control.gram(control.ss(stable), "c"), rtol=1e-12)
    unstable = control.tf([1], [1, -1], 0.5)
    for kind in ("c", "o", "cf", "of"):
        with pytest.raises(ValueError, match="not asymptotically stable"):
            dc.gram(unstable, kind)
    with pytest.raises(ValueError, match="type"):
        dc.gram(stable, "x")


def test_gram_of_a_plate_and_a_dmd_model(rng):
    plant = dc.HeatPlant2D(grid_shape=7, heater_positions=[[2, 2], [4, 4]],
                           window=((1, 6), (1, 6)))
    np.testing.assert_allclose(dc.gram(plant, "c"), dc.controllability_gramian(plant))
    sys = random_stable_system(rng, n=5, q=2, p=3)
    model = dc.DMDcModel(A=np.asarray(sys.A), B=np.asarray(sys.B),
                         basis=np.linalg.qr(rng.standard_normal((9, 5)))[0])
    r = dc.gram(model, "of")
    np.testing.assert_allclose(r.T @ r, dc.observability_gramian(model), rtol=1e-9,
                               atol=1e-12)


def test_upper_cholesky_factor_of_a_low_rank_smith_factor(rng):
    sys = random_stable_system(rng, n=9, q=1, p=2, radius=0.6)
    z = dc.controllability_gramian_factor(sys)
    r = dc.upper_cholesky_factor(factor=z)
    np.testing.assert_allclose(r.T @ r, z @ z.T, atol=1e-12)
    np.testing.assert_array_equal(np.tril(r, -1), 0.0)
    assert np.all(np.diag(r) >= 0)
    # a wide factor (more columns than states) works too
    wide = rng.standard_normal((3, 7))
    r = dc.upper_cholesky_factor(factor=wide)
    np.testing.assert_allclose(r.T @ r, wide @ wide.T, atol=1e-12)
    np.testing.assert_allclose(r, np.linalg.cholesky(wide @ wide.T).T, atol=1e-12)
    with pytest.raises(ValueError, match="gramian"):
        dc.upper_cholesky_factor(np.ones((2, 3)))
    with pytest.raises(ValueError, match="exactly one"):
        dc.upper_cholesky_factor()


# ------------------------------------------------------------------ hsvd
def test_hsvd_continuous_is_python_controls_and_discrete_is_square_root():
    sys = control.ss(A2, B1, C1, D1)
    # python-control's testHSVD (values from MATLAB)
    np.testing.assert_array_almost_equal(dc.hsvd(sys), [24.42686, 0.5731395])
    assert isinstance(dc.hsvd(sys), np.ndarray)
    sysd = control.c2d(sys, 0.2)
    with pytest.raises(NotImplementedError):
        control.hsvd(sysd)
    a = np.asarray(sysd.A)
    wc = scipy.linalg.solve_discrete_lyapunov(a, sysd.B @ sysd.B.T)
    wo = scipy.linalg.solve_discrete_lyapunov(a.T, sysd.C.T @ sysd.C)
    dense = np.sqrt(np.sort(np.linalg.eigvals(wc @ wo).real)[::-1])
    np.testing.assert_allclose(dc.hsvd(sysd), dense, rtol=1e-9)
    # the Hankel singular values do not depend on the sampling's realisation
    np.testing.assert_allclose(dc.hsvd(control.tf(sysd)), dense, rtol=1e-7)


# ---------------------------------------------------------------- balred
def test_balred_continuous_is_python_controls():
    sys = control.ss(A4, B4, C4, D4)
    for method in ("truncate", "matchdc"):
        ours, theirs = (dc.balred(sys, 2, method=method),
                        control.balred(sys, 2, method=method))
        np.testing.assert_array_equal(ours.A, theirs.A)
        np.testing.assert_array_equal(ours.D, theirs.D)
    # python-control's testBalredMatchDC: Dr from MATLAB
    np.testing.assert_array_almost_equal(dc.balred(sys, 2, method="matchdc").D,
                                         [[-0.08383902]], decimal=4)


@pytest.mark.parametrize("method", ["truncate", "matchdc"])
def test_balred_discretised_against_slycot_dico_d(method):
    from slycot import ab09ad, ab09nd

    sysd = control.c2d(control.ss(A4, B4, C4, D4), 0.1)
    a, b, c, d = (np.asarray(m) for m in (sysd.A, sysd.B, sysd.C, sysd.D))
    reduced = dc.balred(sysd, 2, method=method)
    assert reduced.nstates == 2 and reduced.dt == sysd.dt
    if method == "truncate":
        _, ar, br, cr, _ = ab09ad("D", "B", "N", 4, 1, 1, a, b, c, nr=2, tol=0.0)
        dr = d
        # the richer result object gives the same system
        _same_transfer_function(reduced, *(np.asarray(m) for m in (
            dc.balanced_truncation(sysd, 2).system.A,
            dc.balanced_truncation(sysd, 2).system.B,
            dc.balanced_truncation(sysd, 2).system.C, d)), rtol=1e-10)
    else:
        # JOB='N' (balancing-free): with JOB='B' and DICO='D' AB09ND does
        # not keep the DC gain (0.611 for 0.533 here); the balancing-free
        # reduction spans the same subspaces, so the same transfer function
        _, ar, br, cr, dr, _, _ = ab09nd("D", "N", "N", 4, 1, 1, a, b, c, d,
                                         alpha=1.0, nr=2, tol1=0.0, tol2=0.0)
        # singular perturbation keeps the DC gain exactly
        np.testing.assert_allclose(control.dcgain(reduced), control.dcgain(sysd),
                                   rtol=1e-10)
    _same_transfer_function(reduced, ar, br, cr, dr, rtol=1e-7)
    # python-control's continuous reduction of the discrete system is wrong
    wrong = control.balred(sysd, 2, method=method)
    assert wrong.dt == 0


def test_balred_orders_list_and_errors(rng):
    sys = random_stable_system(rng, n=6, q=2, p=2)
    models = dc.balred(sys, [1, 3, 6], method="matchdc")
    assert [m.nstates for m in models] == [1, 3, 6]
    for model in models:
        np.testing.assert_allclose(control.dcgain(model), control.dcgain(sys),
                                   rtol=1e-9, atol=1e-12)
    # full order: the same transfer function
    _same_transfer_function(models[-1], sys.A, sys.B, sys.C, sys.D)
    # a one-element list gives the model, as control.balred
    assert isinstance(dc.balred(sys, [2]), control.StateSpace)
    with pytest.raises(ValueError, match="method"):
        dc.balred(sys, 2, method="sqrt")
    with pytest.raises(ValueError, match="alpha"):
        dc.balred(sys, 2, alpha=1.5)
    with pytest.raises(ValueError, match="orders"):
        dc.balred(sys, 0)
    with pytest.raises(ValueError, match="numerical order"):
        dc.balred(control.ss(np.diag([0.5, 0.2]), [[1.0], [0.0]], [[1.0, 1.0]], 0, 1.0),
                  2)


@pytest.mark.parametrize("method", ["truncate", "matchdc"])
def test_balred_unstable_keeps_the_unstable_modes(rng, method):
    from slycot import ab09md, ab09nd

    stable = random_stable_system(rng, n=5, q=1, p=2, radius=0.8)
    a = scipy.linalg.block_diag(np.asarray(stable.A), [[1.3]])
    b = np.vstack([stable.B, [[1.0]]])
    c = np.hstack([stable.C, [[1.0], [0.5]]])
    q = np.linalg.qr(rng.standard_normal((6, 6)))[0]   # hide the structure
    sys = control.ss(q @ a @ q.T, q @ b, c @ q.T, np.zeros((2, 1)), 1.0)
    reduced = dc.balred(sys, 3, method=method)
    assert reduced.nstates == 3
    assert np.isclose(np.max(np.abs(reduced.poles())), 1.3)
    a, b, c, d = (np.asarray(m) for m in (sys.A, sys.B, sys.C, sys.D))
    if method == "truncate":
        _, ar, br, cr, _, _ = ab09md("D", "B", "N", 6, 1, 2, a, b, c, alpha=1.0,
                                     nr=3, tol=0.0)
        dr = d
    else:
        _, ar, br, cr, dr, _, _ = ab09nd("D", "N", "N", 6, 1, 2, a, b, c, d,
                                         alpha=1.0, nr=3, tol1=0.0, tol2=0.0)
    _same_transfer_function(reduced, ar, br, cr, dr, rtol=1e-6)
    with pytest.raises(ValueError, match="orders"):
        dc.balred(sys, 0)
    # alpha = 0.5: every mode with |z| >= 0.5 is kept as it is
    moduli = np.abs(np.linalg.eigvals(a))
    kept = int(np.count_nonzero(moduli >= 0.5))
    assert 1 < kept < 6
    only_slow = dc.balred(sys, kept, alpha=0.5, method=method)
    np.testing.assert_allclose(np.sort(np.abs(only_slow.poles())),
                               np.sort(moduli[moduli >= 0.5]), rtol=1e-9)
    with pytest.raises(ValueError, match="orders"):
        dc.balred(sys, kept - 1, alpha=0.5, method=method)


def test_continuous_systems_elsewhere_are_told_to_discretise():
    continuous = control.tf([1.0], [1.0, 1.0])
    with pytest.raises(ValueError, match=r"discrete-time.*control\.c2d"):
        dc.steady_state_gain(continuous)
    # the drop-ins hand it to python-control instead
    np.testing.assert_allclose(dc.hsvd(continuous), control.hsvd(control.ss(continuous)))
