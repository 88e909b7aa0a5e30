"""`dmdctrl identify` and `dmdctrl plant --save-images` end to end."""

import numpy as np
import pytest

import dmdctrl as dc
from dmdctrl.cli import main

pytest.importorskip("h5py")
pytest.importorskip("zarr")


@pytest.fixture(scope="module")
def small_run():
    # a 12 x 12 camera on a 14 x 14 plate with 2 heaters, 300 steps
    plant = dc.HeatPlant2D(grid_shape=14, length=8.0, alpha=1.0,
                           heater_positions=[[4, 4], [9, 9]],
                           window=(slice(1, 13), slice(1, 13)))
    u = dc.random_steps(2, 300, hold=20, seed=1)
    return plant.observe(plant.simulate(u)), u


def test_identify_equals_fit_dmdc_bit_for_bit(tmp_path, small_run, capsys):
    images, u = small_run
    dc.write_images(tmp_path / "run.h5", images)
    np.save(tmp_path / "u.npy", u)
    out = tmp_path / "model.npz"
    code = main(["identify", str(tmp_path / "run.h5"), "--inputs",
                 str(tmp_path / "u.npy"), "--r", "6", "--s", "8", "--out", str(out)])
    assert code == 0 and "r = 6, s = 8" in capsys.readouterr().out
    model = dc.DMDcModel.load(out)
    expected = dc.fit_dmdc(images, u, 6, 8)
    assert np.array_equal(model.A, expected.A)
    assert np.array_equal(model.B, expected.B)
    assert model.image_shape == (12, 12)
    # a frame range takes the inputs between those frames
    code = main(["identify", str(tmp_path / "run.h5"), "--inputs",
                 str(tmp_path / "u.npy"), "--r", "5", "--s", "7", "--frames",
                 "10:200", "--out", str(out)])
    assert code == 0
    expected = dc.fit_dmdc(images[10:200], u[:, 10:199], 5, 7)
    assert np.array_equal(dc.DMDcModel.load(out).A, expected.A)


def test_identify_bad_arguments_name_themselves(tmp_path, small_run, capsys):
    images, u = small_run
    dc.write_images(tmp_path / "run.npy", images)
    np.save(tmp_path / "u.npy", u[:, :50])
    base = ["identify", str(tmp_path / "run.npy"), "--out", str(tmp_path / "m")]
    with pytest.raises(SystemExit) as exit_:
        main(base + ["--inputs", str(tmp_path / "u.npy")])
    assert exit_.value.code == 2 and "--inputs" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(base + ["--inputs", str(tmp_path / "u.npy"), "--frames", "1-3"])
    assert "--frames" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(base + ["--inputs", str(tmp_path / "u.npy"), "--r", "many"])
    assert "--r" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(["identify", str(tmp_path / "none.h5"), "--inputs",
              str(tmp_path / "u.npy")])
    assert "path_or_pattern" in capsys.readouterr().err


def test_plant_save_images_writes_the_experiment(tmp_path, capsys):
    run = tmp_path / "run.zarr"
    code = main(["plant", "--steps", "40", "--frames", "2", "--out",
                 str(tmp_path / "fig"), "--save-images", str(run)])
    assert code == 0
    plant = dc.HeatPlant2D()
    u = dc.random_steps(plant.n_inputs, 40, hold=50, seed=0)
    np.testing.assert_array_equal(
        dc.read_images(run, dtype=np.float64)[:], plant.observe(plant.simulate(u)))
    np.testing.assert_array_equal(dc.read_inputs(tmp_path / "run.inputs.npy"), u)
    # file in, file out: identify the saved run
    code = main(["identify", str(run), "--inputs", str(tmp_path / "run.inputs.npy"),
                 "--r", "5", "--s", "6", "--out", str(tmp_path / "m.npz")])
    assert code == 0
    expected = dc.fit_dmdc(plant.observe(plant.simulate(u)), u, 5, 6)
    assert np.array_equal(dc.DMDcModel.load(tmp_path / "m.npz").A, expected.A)
