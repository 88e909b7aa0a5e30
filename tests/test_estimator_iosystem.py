"""KalmanFilter.to_iosystem (issue 13): python-control's simulation of the
filter is the filter's own update sequence."""

import control
import numpy as np
import pytest

import dmdctrl as dc


@pytest.fixture
def data(small_plant):
    u = dc.random_steps(3, 300, hold=10, seed=2)
    images = small_plant.observe(small_plant.simulate(u))
    model = dc.fit_dmdc(images[:201], u[:, :200], r=5, dt=small_plant.dt)
    rng = np.random.default_rng(3)
    # Held-out images with camera noise: the filter has work to do.
    y = images[200:260].reshape(60, -1).T + 0.01 * rng.standard_normal((63, 60))
    return model, y, u[:, 200:260]


@pytest.mark.parametrize("steady_state, disturbance", [
    (True, None), (True, "input"), (False, "output")])
def test_simulation_matches_update_sequence(data, steady_state, disturbance):
    model, y, u = data
    kf = dc.KalmanFilter(model, steady_state=steady_state,
                         disturbance=disturbance)
    estimator = kf.to_iosystem("kf")
    times = np.arange(y.shape[1]) * model.dt
    response = control.input_output_response(estimator, times, np.vstack([y, u]))
    twin = dc.KalmanFilter(model, steady_state=steady_state,
                           disturbance=disturbance)
    expected = np.column_stack([
        twin.update(y[:, k], None if k == 0 else u[:, k - 1])
        for k in range(y.shape[1])])
    np.testing.assert_allclose(response.outputs, expected, rtol=0, atol=1e-10)
    assert kf.state is None                 # the filter object is untouched
    # The estimate moved away from the first least-squares start.
    assert np.abs(expected[:, -1] - expected[:, 0]).max() > 1e-2


def test_names_and_sizes(data):
    model, _, _ = data
    kf = dc.KalmanFilter(model, disturbance="input")
    estimator = kf.to_iosystem()
    assert estimator.input_labels[:2] == ["y[0,0]", "y[0,1]"]
    assert estimator.input_labels[-3:] == ["u[0]", "u[1]", "u[2]"]
    assert estimator.output_labels[0] == "xhat[0]"
    assert estimator.noutputs == kf.n_states + kf.n_disturbances
    assert estimator.dt == model.dt
    named = kf.to_iosystem(outputs="z", name="filter")
    assert named.output_labels[-1] == f"z[{named.noutputs - 1}]"
    with pytest.raises(ValueError, match="inputs must have 66 names"):
        kf.to_iosystem(inputs=["a"])
    with pytest.raises(TypeError, match="name must be"):
        kf.to_iosystem(name=["kf"])
