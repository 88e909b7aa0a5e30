"""closed_loop's scenarios (disturbance, input_gain, measurement_noise,
dead_pixels) and its failure fallback, against independent computations."""

import numpy as np
import pytest

import dmdctrl as dc


class Sequence:
    """Open loop: plays a fixed input sequence and records what it saw."""

    def __init__(self, u, fail_on_nan=False):
        self.u, self.k, self.seen = u, 0, []
        self.fail_on_nan = fail_on_nan

    def control(self, image):
        self.seen.append(np.array(image))
        if self.fail_on_nan and np.isnan(image).any():
            raise ValueError("measurement contains NaN")
        self.k += 1
        return self.u[:, self.k - 1]


@pytest.fixture
def setup(small_plant):
    u = np.random.default_rng(1).uniform(0, 2, (small_plant.n_inputs, 6))
    reference = np.zeros(small_plant.image_shape)
    return small_plant, u, reference


def run(plant, u, reference, **kwargs):
    controller = Sequence(u, kwargs.pop("fail_on_nan", False))
    return dc.closed_loop(plant, controller, steps=u.shape[1],
                          reference=reference, **kwargs), controller


def test_without_options_the_loop_is_the_open_loop_simulation(setup):
    plant, u, reference = setup
    result, _ = run(plant, u, reference)
    # step by step: equal to the one-shot simulation up to round-off
    np.testing.assert_allclose(result.fields, plant.simulate(u), atol=1e-13)
    np.testing.assert_array_equal(result.applied_inputs, u)
    assert result.failures == [] and result.completed


def test_input_gain_scales_what_the_plate_receives(setup):
    plant, u, reference = setup
    gain = np.array([0.8, 1.2, 1.0])
    result, _ = run(plant, u, reference, input_gain=gain)
    np.testing.assert_allclose(result.fields, plant.simulate(gain[:, None] * u),
                               atol=1e-13)
    np.testing.assert_array_equal(result.inputs, u)      # what was commanded
    scalar, _ = run(plant, u, reference, input_gain=0.5)
    np.testing.assert_allclose(scalar.fields, plant.simulate(0.5 * u),
                               atol=1e-13)


def test_disturbance_once_is_the_superposition_of_its_free_response(setup):
    plant, u, reference = setup
    w = np.random.default_rng(2).standard_normal(plant.n_states)
    result, _ = run(plant, u, reference,
                    disturbance=lambda k: w if k == 2 else np.zeros_like(w))
    nominal = plant.simulate(u)
    free = plant.simulate(np.zeros((plant.n_inputs, 3)), x0=w)
    np.testing.assert_allclose(result.fields[:3], nominal[:3], atol=1e-13)
    np.testing.assert_allclose(result.fields[3:], nominal[3:] + free,
                               atol=1e-12)
    # a constant field is added after every step
    field = plant.state_to_grid(w)
    constant, _ = run(plant, u[:, :2], reference, disturbance=field)
    step1 = plant.step(plant.simulate(u[:, :1])[0], u[:, 0]) + field
    np.testing.assert_allclose(constant.fields[1], step1, atol=1e-13)


def test_measurement_noise_is_seeded_white_noise_on_the_measurement(setup):
    plant, u, reference = setup
    result, seen = run(plant, u, reference, measurement_noise=0.05, seed=7)
    rng = np.random.default_rng(7)
    for k, measured in enumerate(seen.seen):
        expected = result.images[k] + 0.05 * rng.standard_normal(
            plant.image_shape)
        np.testing.assert_allclose(measured, expected, atol=1e-15)
    # the error is measured on the true plate, not on the noisy images
    clean, _ = run(plant, u, reference)
    np.testing.assert_array_equal(result.error, clean.error)


def test_dead_pixels_hold_keeps_the_run(setup):
    plant, u, reference = setup
    dead = [3, 17]
    result, seen = run(plant, u, reference, fail_on_nan=True,
                       on_failure="hold",
                       dead_pixels=lambda k: dead if k in (2, 3) else None)
    assert np.isnan(seen.seen[2].ravel()[dead]).all()
    assert result.completed and [k for k, _ in result.failures] == [2, 3]
    assert all(isinstance(e, ValueError) for _, e in result.failures)
    assert result.statuses == ["n/a", "n/a", "failed", "failed", "n/a", "n/a"]
    # steps 2 and 3 hold the input of step 1; then the sequence resumes
    held = np.column_stack([u[:, 0], u[:, 1], u[:, 1], u[:, 1], u[:, 2],
                            u[:, 3]])
    np.testing.assert_array_equal(result.inputs, held)
    np.testing.assert_allclose(result.fields, plant.simulate(held), atol=1e-13)
    # a mask works like the indices
    mask = np.zeros(plant.image_shape, bool)
    mask.flat[dead] = True
    masked, _ = run(plant, u, reference, fail_on_nan=True, on_failure="hold",
                    dead_pixels=mask)
    assert len(masked.failures) == u.shape[1]
    np.testing.assert_array_equal(masked.inputs, 0.0)


def test_raise_attaches_the_partial_result(setup):
    plant, u, reference = setup
    with pytest.raises(ValueError, match="NaN") as caught:
        run(plant, u, reference, fail_on_nan=True,
            dead_pixels=lambda k: [5] if k == 3 else None)
    partial = caught.value.closed_loop_result
    assert not partial.completed and partial.failures[0][0] == 3
    assert partial.fields.shape[0] == 4 and partial.inputs.shape == (3, 3)
    np.testing.assert_allclose(partial.fields, plant.simulate(u[:, :3]),
                               atol=1e-13)
    assert partial.error.shape == (4,) and len(partial.statuses) == 3


def test_non_finite_input_is_a_failure_under_hold(setup):
    plant, u, reference = setup
    bad = u.copy()
    bad[0, 1] = np.nan
    result, _ = run(plant, bad, reference, on_failure="hold")
    assert [k for k, _ in result.failures] == [1]
    np.testing.assert_array_equal(result.inputs[:, 1], u[:, 0])


@pytest.mark.parametrize("kwargs, match", [
    (dict(on_failure="ignore"), "on_failure"),
    (dict(input_gain=[1.0, 2.0]), "input_gain"),
    (dict(input_gain=np.nan), "input_gain"),
    (dict(disturbance=np.ones(5)), "disturbance"),
    (dict(measurement_noise=-0.1), "measurement_noise"),
    (dict(dead_pixels=np.ones(4, bool)), "dead_pixels"),
    (dict(dead_pixels=[10 ** 6]), "dead_pixels"),
])
def test_bad_scenario_arguments(setup, kwargs, match):
    plant, u, reference = setup
    with pytest.raises(ValueError, match=match):
        run(plant, u, reference, **kwargs)
