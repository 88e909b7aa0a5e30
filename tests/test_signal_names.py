"""Signal names (issue 13): fit_dmdc, DMDcModel storage and .ss, the plant."""

import numpy as np
import pytest

import dmdctrl as dc


@pytest.fixture
def images_and_inputs(small_plant):
    u = dc.random_steps(3, 200, hold=10, seed=1)
    return small_plant.observe(small_plant.simulate(u)), u


def test_names_reach_ss_and_survive_save_load(images_and_inputs, tmp_path):
    images, u = images_and_inputs
    model = dc.fit_dmdc(images, u, r=5, inputs=["left", "middle", "right"],
                        outputs="T", name="plate")
    assert model.ss.input_labels == ["left", "middle", "right"]
    assert model.ss.output_labels[:2] == ["T[0,0]", "T[0,1]"]
    assert model.ss.output_labels[-1] == "T[6,8]"        # image (7, 9)
    assert model.ss.name == "plate" and model.reduced_ss.name == "plate"
    assert model.reduced_ss.input_labels == ["left", "middle", "right"]
    model.save(tmp_path / "named")
    loaded = dc.DMDcModel.load(tmp_path / "named")
    assert (loaded.inputs, loaded.outputs, loaded.name) == (
        model.inputs, model.outputs, model.name)
    assert loaded.ss.output_labels == model.ss.output_labels
    # The numbers are those of the unnamed fit.
    plain = dc.fit_dmdc(images, u, r=5)
    np.testing.assert_array_equal(plain.A, model.A)
    assert plain.inputs is None and plain.name is None


def test_default_names(images_and_inputs, tmp_path):
    images, u = images_and_inputs
    model = dc.fit_dmdc(images, u, r=5)
    assert model.ss.input_labels == ["u[0]", "u[1]", "u[2]"]
    assert model.ss.output_labels[:3] == ["y[0,0]", "y[0,1]", "y[0,2]"]
    flat = dc.fit_dmdc(images.reshape(len(images), -1).T, u, r=5)
    assert flat.ss.output_labels[:2] == ["y[0]", "y[1]"]
    model.save(tmp_path / "plain")
    assert dc.DMDcModel.load(tmp_path / "plain").inputs is None


def test_plant_statespace_names(small_plant):
    sys = small_plant.to_statespace()
    assert sys.input_labels == ["u[0]", "u[1]", "u[2]"]
    rows, cols = small_plant.image_shape
    assert sys.output_labels == [f"y[{i},{j}]" for i in range(rows)
                                 for j in range(cols)]
    named = small_plant.to_statespace("full", inputs="heater", name="plate")
    assert named.input_labels[0] == "heater[0]" and named.name == "plate"
    assert named.output_labels[-1] == "y[{},{}]".format(
        *(n - 1 for n in small_plant.interior_shape))


@pytest.mark.parametrize("keywords, match", [
    (dict(inputs=["a", "b"]), "inputs must have 3 names"),
    (dict(inputs=["a", "a", "b"]), "inputs must be distinct"),
    (dict(inputs=3), "inputs must be None"),
    (dict(outputs="y[0]"), "outputs as a string"),
    (dict(name=5), "name must be None"),
])
def test_bad_names_rejected(images_and_inputs, keywords, match):
    images, u = images_and_inputs
    with pytest.raises((TypeError, ValueError), match=match):
        dc.fit_dmdc(images, u, r=5, **keywords)


def test_bad_plant_names_rejected(small_plant):
    with pytest.raises(ValueError, match="inputs must have 3 names"):
        small_plant.to_statespace(inputs=["a"])
    with pytest.raises(TypeError, match="name must be"):
        small_plant.to_statespace(name=1)
