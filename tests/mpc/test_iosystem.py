"""The MPC as a python-control I/O system (issue 13): the loop closed by
``control.interconnect`` and ``control.input_output_response`` is the loop
of :func:`dmdctrl.closed_loop`."""

import control
import numpy as np
import pytest

import dmdctrl as dc


@pytest.fixture
def loop_setup(small_plant):
    """The 9 x 12 plate with three heaters and a 6-mode DMDc model of it."""
    u = dc.random_steps(3, 400, hold=10, seed=0)
    images = small_plant.observe(small_plant.simulate(u))
    model = dc.fit_dmdc(images, u, r=6, dt=small_plant.dt)
    # Above y_max = 0.35: the output bounds are active in the target too.
    reference = np.full(small_plant.image_shape, 0.5)
    return small_plant, model, reference


def _mpc(model, reference, disturbance=None, **keywords):
    # y_max = 0.35 makes output bounds active: the working set and the
    # active-set prediction carry state from step to step.
    mpc = dc.MPC(model, horizon=5, u_max=3.0, y_max=0.35,
                 disturbance=disturbance, **keywords)
    mpc.set_target(reference)
    return mpc


def _simulate(plant, controller, steps):
    sys = plant.to_statespace(name="plant")
    loop = control.interconnect(
        [sys, controller], inplist=[],
        outlist=controller.output_labels + sys.output_labels)
    times = np.arange(steps + 1) * plant.dt
    response = control.input_output_response(loop, times)
    q = plant.n_inputs
    return response.outputs[:q], response.outputs[q:]


@pytest.mark.parametrize("disturbance", [None, "output", "input"])
def test_interconnected_loop_reproduces_closed_loop(loop_setup, disturbance):
    plant, model, reference = loop_setup
    steps = 15
    expected = dc.closed_loop(plant, _mpc(model, reference, disturbance),
                              steps=steps)
    mpc = _mpc(model, reference, disturbance)
    inputs, images = _simulate(plant, mpc.to_iosystem("mpc"), steps)
    np.testing.assert_allclose(inputs[:, :steps], expected.inputs, rtol=0,
                               atol=1e-8)
    np.testing.assert_allclose(images.T.reshape(expected.images.shape),
                               expected.images, rtol=0, atol=1e-8)
    assert np.abs(expected.inputs).max() > 0.5          # not a trivial loop
    if disturbance is not None:
        # input_output_response also asks for the input at the last time
        # point: the filter has seen steps + 1 images, once each.
        twin = _mpc(model, reference, disturbance)
        dc.closed_loop(plant, twin, steps=steps + 1)
        np.testing.assert_allclose(mpc.estimator.state, twin.estimator.state,
                                   rtol=0, atol=1e-10)


def test_estimator_matters_in_the_comparison(loop_setup):
    """The offset-free loop differs from the plain one by far more than the
    tolerance, so the comparison above does test the estimator."""
    plant, model, reference = loop_setup
    plain = dc.closed_loop(plant, _mpc(model, reference), steps=15)
    filtered = dc.closed_loop(plant, _mpc(model, reference, "output"), steps=15)
    assert np.abs(plain.inputs - filtered.inputs).max() > 1e-4


def test_signal_names_connect_the_loop(loop_setup):
    plant, model, reference = loop_setup
    controller = _mpc(model, reference).to_iosystem("mpc")
    sys = plant.to_statespace()
    assert controller.input_labels == sys.output_labels      # y[row,col]
    assert controller.output_labels == sys.input_labels      # u[i]
    assert controller.dt == plant.dt and controller.name == "mpc"
    assert (controller.ninputs, controller.noutputs, controller.nstates) == (
        plant.image_shape[0] * plant.image_shape[1], 3, 3)
    assert isinstance(controller, control.NonlinearIOSystem)


def test_model_names_carry_to_the_iosystem(loop_setup):
    plant, _, reference = loop_setup
    u = dc.random_steps(3, 400, hold=10, seed=0)
    model = dc.fit_dmdc(plant.observe(plant.simulate(u)), u, r=6,
                        dt=plant.dt, inputs="heater")
    controller = dc.create_image_mpc_iosystem(model, reference, horizon=5,
                                              u_max=3.0, y_max=0.35)
    assert controller.output_labels == ["heater[0]", "heater[1]", "heater[2]"]
    expected = dc.closed_loop(plant, _mpc(model, reference), steps=6)
    sys = plant.to_statespace(inputs="heater")
    loop = control.interconnect([sys, controller], inplist=[],
                                outlist=controller.output_labels)
    response = control.input_output_response(loop, np.arange(7) * plant.dt)
    np.testing.assert_allclose(response.outputs[:, :6], expected.inputs,
                               rtol=0, atol=1e-8)


def test_statespace_model_names_pass_through():
    sys = control.ss([[0.9, 0.1], [0.0, 0.8]], [[1.0], [0.5]],
                     [[1.0, 0.0], [0.0, 1.0], [1.0, 1.0]], 0, 1.0,
                     inputs="f", outputs=["a", "b", "c"])
    mpc = dc.MPC(sys, horizon=5, u_max=1.0, y_max=2.0)
    controller = mpc.to_iosystem()
    assert controller.input_labels == ["a", "b", "c"]
    assert controller.output_labels == ["f"]           # python-control's name
    # Its output is the controller's control of the current input.
    mpc.set_target([1.0, 0.5, 1.5])
    twin = dc.MPC(sys, horizon=5, u_max=1.0, y_max=2.0)
    twin.set_target([1.0, 0.5, 1.5])
    y = np.array([0.2, 0.1, 0.3])
    np.testing.assert_allclose(controller.output(0.0, np.zeros(1), y),
                               twin.control(y), rtol=0, atol=1e-12)


def test_controller_failure_is_raised_by_the_simulation(loop_setup):
    plant, model, _ = loop_setup
    controller = dc.MPC(model, horizon=5).to_iosystem()     # no set_target
    with pytest.raises(RuntimeError, match="set_target"):
        _simulate(plant, controller, 3)


@pytest.mark.parametrize("keywords, error, match", [
    (dict(name=3), TypeError, "name must be"),
    (dict(inputs=["a"]), ValueError, "inputs must have 63 names"),
    (dict(outputs=7), TypeError, "outputs must be None"),
    (dict(outputs="u[1]"), ValueError, "outputs as a string"),
])
def test_bad_arguments_rejected(loop_setup, keywords, error, match):
    _, model, reference = loop_setup
    with pytest.raises(error, match=match):
        _mpc(model, reference).to_iosystem(**keywords)


def test_output_alone_changes_nothing(loop_setup):
    """An output evaluation is a trial: the filter and the record stay, and
    a later simulation is still the closed loop's."""
    plant, model, reference = loop_setup
    mpc = _mpc(model, reference, "output")
    controller = mpc.to_iosystem()
    probe = np.full(controller.ninputs, 0.1)
    u = controller.output(0.0, np.zeros(3), probe)
    assert mpc.estimator.state is None and mpc.last is None
    np.testing.assert_allclose(u, _mpc(model, reference, "output").control(probe),
                               rtol=0, atol=1e-12)
    twin = _mpc(model, reference, "output")
    for controller_ in (mpc, twin):   # used directly: the trial is stale now
        controller_.control(probe)
        controller_.estimator.reset()
    expected = dc.closed_loop(plant, twin, steps=8)
    inputs, _ = _simulate(plant, controller, 8)
    np.testing.assert_allclose(inputs[:, :8], expected.inputs, rtol=0, atol=1e-8)
