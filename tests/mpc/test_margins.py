"""Constraint tightening from data: margins and the tightened MPC."""

import numpy as np
import pytest

import dmdctrl as dc
from mpc_helpers import drifting_closed_loop, random_system


def _validation_data(system, steps=300, hold=15, seed=0):
    """Held random inputs through the system plus an unmodelled output part."""
    rng = np.random.default_rng(seed)
    A, B, C = (np.asarray(M) for M in (system.A, system.B, system.C))
    u = np.repeat(rng.uniform(-1, 1, (system.ninputs, steps // hold)), hold, axis=1)
    x = np.zeros(system.nstates)
    Y = np.empty((system.noutputs, steps + 1))
    # A slow unmodelled mode on the outputs makes the model's errors real.
    extra, ghost = rng.standard_normal(system.noutputs), 0.0
    for t in range(steps + 1):
        Y[:, t] = C @ x + 0.005 * ghost * extra
        if t < steps:
            ghost = 0.9 * ghost + u[0, t]
            x = A @ x + B @ u[:, t]
    return Y, u


def _errors(system, Y, u, k):
    """k-step prediction errors of every window, by a plain loop."""
    A, B, C = (np.asarray(M) for M in (system.A, system.B, system.C))
    errors = []
    for t in range(Y.shape[1] - k):
        x = np.linalg.lstsq(C, Y[:, t], rcond=None)[0]
        for j in range(k):
            x = A @ x + B @ u[:, t + j]
        errors.append(Y[:, t + k] - C @ x)
    return np.array(errors).T


def test_max_margins_cover_every_validation_error():
    system = random_system(1)
    Y, u = _validation_data(system)
    margins = dc.constraint_margins(system, Y, u, horizon=4, statistic="max")
    assert margins.upper.shape == (4, system.noutputs) == margins.lower.shape
    for k in range(1, 5):
        error = _errors(system, Y, u, k)
        assert np.all(error <= margins.upper[k - 1][:, None] + 1e-12)
        assert np.all(-error <= margins.lower[k - 1][:, None] + 1e-12)
        # ... and are attained: the margin is the largest error, no more.
        np.testing.assert_allclose(margins.upper[k - 1],
                                   np.maximum(error.max(axis=1), 0), atol=1e-12)
    assert margins.samples.tolist() == [300, 299, 298, 297]


def test_statistics_are_ordered():
    system = random_system(2)
    Y, u = _validation_data(system, seed=1)
    get = lambda statistic, **kw: dc.constraint_margins(  # noqa: E731
        system, Y, u, horizon=3, statistic=statistic, **kw)
    largest, q90, q50 = get("max"), get(0.9), get(0.5)
    steady = get("steady", settle=5)
    np.testing.assert_allclose(get(1.0).upper, largest.upper)
    assert np.all(q50.upper <= q90.upper + 1e-15)
    assert np.all(q90.upper <= largest.upper + 1e-15)
    assert np.all(steady.upper <= largest.upper + 1e-15)
    # 20 holds of 15 steps: a k-step window starts 5 (settle) to 15 - k
    # steps after a switch, 15 - 5 - k + 1 starts per hold.
    assert steady.samples.tolist() == [200, 180, 160]
    # The steady windows' errors, picked by hand for k = 2.
    error = _errors(system, Y, u, 2)
    starts = [t for t in range(error.shape[1]) if 5 <= t % 15 <= 13]
    np.testing.assert_allclose(steady.upper[1],
                               np.maximum(error[:, starts].max(axis=1), 0), atol=1e-12)
    with pytest.raises(ValueError, match="settle"):
        get("steady", settle=20)
    with pytest.raises(ValueError, match="statistic"):
        get("median")
    with pytest.raises(ValueError, match="statistic"):
        get(1.5)


def test_tightened_mpc_respects_the_tightened_bounds():
    system = random_system(3)
    Y, u = _validation_data(system, seed=2)
    margins = dc.constraint_margins(system, Y, u, horizon=5, statistic="max")
    y_ref = system.C @ np.full(system.nstates, 2.0)        # beyond y_max
    mpc = dc.MPC(system, horizon=5, u_min=-1.0, u_max=1.0, y_min=-0.5,
                 y_max=0.6, output_margin=margins)
    target = mpc.set_target(y_ref)
    high = 0.6 - margins.pixel_upper
    low = -0.5 + margins.pixel_lower
    assert np.all(target.y <= high + 1e-8) and np.all(target.y >= low - 1e-8)
    # The tightened bounds bind (so the margins matter).
    assert np.min(np.minimum(high - target.y, target.y - low)) < 1e-6
    # The problem keeps the bounds as given (the closed-loop metric uses them).
    assert np.all(mpc.y_max == 0.6) and np.all(mpc.problem.y_min == -0.5)
    touched = False
    for _ in drifting_closed_loop(mpc, steps=15):
        outputs = system.C @ mpc.last.states[:, 1:]
        assert np.all(outputs <= high[:, None] + 1e-7)
        assert np.all(outputs >= low[:, None] - 1e-7)
        touched |= bool(np.any(outputs > high[:, None] - 1e-6)
                        or np.any(outputs < low[:, None] + 1e-6))
    assert touched


def test_output_margin_arguments():
    system = random_system(4)
    options = dict(horizon=3, y_min=0.0, y_max=1.0)
    mpc = dc.MPC(system, output_margin=0.1, **options)
    assert mpc._y_bounds[0].tolist() == [0.1] * 30
    per_pixel = np.linspace(0, 0.2, 30)
    np.testing.assert_allclose(dc.MPC(system, output_margin=per_pixel,
                                      **options)._y_bounds[1], 1 - per_pixel)
    with pytest.raises(ValueError, match="output_margin"):
        dc.MPC(system, output_margin=-0.1, **options)
    with pytest.raises(ValueError, match="output_margin"):
        dc.MPC(system, output_margin=np.zeros(7), **options)
    with pytest.raises(ValueError, match="no room"):
        dc.MPC(system, output_margin=0.6, **options)
    with pytest.raises(ValueError, match="inputs must have shape"):
        dc.constraint_margins(system, np.zeros((30, 11)), np.zeros((2, 9)))
