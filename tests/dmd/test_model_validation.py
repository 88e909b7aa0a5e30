"""Nothing silently wrong: complex data refused everywhere, model content
validated on construction and load, frozen arrays (dmdctrl._validation,
dmdctrl.dmd._model)."""

import numpy as np
import pytest

import dmdctrl as dc


def parts(**changes):
    base = dict(A=0.5 * np.eye(2), B=np.ones((2, 1)), basis=np.eye(4)[:, :2],
                dt=0.5, s=2, image_shape=(2, 2))
    return {**base, **changes}


@pytest.mark.parametrize("changes, field", [
    (dict(A=np.array([[np.nan, 0], [0, 0.5]])), "A"),
    (dict(B=np.array([[np.inf], [0.0]])), "B"),
    (dict(basis=np.full((4, 2), np.nan)), "basis"),
    (dict(A=0.5j * np.eye(2)), "A"),
    (dict(dt=-3), "dt"),
    (dict(dt=0), "dt"),
    (dict(dt=np.nan), "dt"),
    (dict(dt=True), "dt"),
    (dict(s=-1), "s"),
    (dict(s=0), "s"),
    (dict(image_shape=(-2, -2)), "image_shape"),
    (dict(image_shape=(2.5, 1.6)), "image_shape"),
    (dict(exact_mode_basis=np.ones((4, 3))), "exact_mode_basis"),
    (dict(exact_mode_basis=np.full((4, 2), np.nan)), "exact_mode_basis"),
    (dict(singular_values_y=[-1.0, 2.0]), "singular_values_y"),
    (dict(total_energy_y=(1.0,)), "total_energy_y"),
    (dict(svd_methods=("exact",)), "svd_methods"),
])
def test_invalid_content_is_refused_on_construction_and_load(tmp_path, changes, field):
    with pytest.raises(ValueError, match=field):
        dc.DMDcModel(**parts(**changes))
    # The same content in a file: the error names the file and the field.
    fields = {key: np.asarray(value) for key, value in parts(**changes).items()}
    path = tmp_path / "bad.npz"
    np.savez(path, format_version=1, **fields)
    with pytest.raises(ValueError, match=rf"bad\.npz.*{field}"):
        dc.DMDcModel.load(path)


@pytest.mark.parametrize("missing", ["A", "B", "basis", "dt"])
def test_missing_field_names_field_and_file(tmp_path, missing):
    fields = {key: np.asarray(value) for key, value in parts().items()
              if key != missing}
    np.savez(tmp_path / "partial.npz", format_version=1, **fields)
    with pytest.raises(ValueError, match=rf"partial\.npz.*{missing}"):
        dc.DMDcModel.load(tmp_path / "partial.npz")


def test_valid_parts_round_trip(tmp_path):
    model = dc.DMDcModel(**parts())
    model.save(tmp_path / "ok.npz")
    loaded = dc.DMDcModel.load(tmp_path / "ok.npz")
    np.testing.assert_array_equal(loaded.A, model.A)
    assert (loaded.dt, loaded.s, loaded.image_shape) == (0.5, 2, (2, 2))
    assert loaded.ss.dt == 0.5 and loaded.ss.isdtime(strict=True)


def test_model_arrays_are_read_only_and_not_shared():
    A = 0.5 * np.eye(2)
    model = dc.DMDcModel(**parts(A=A))
    assert model.spectral_radius == 0.5
    for name in ("A", "B", "basis", "singular_values_y"):
        with pytest.raises(ValueError, match="read-only"):
            getattr(model, name)[...] = 2.0
    A[:] = 2.0                      # the caller's array stays the caller's
    assert model.spectral_radius == 0.5
    np.testing.assert_array_equal(model.ss.A, 0.5 * np.eye(2))


def test_complex_data_is_refused_everywhere(tmp_path):
    model = dc.DMDcModel(**parts())
    mpc = dc.MPC(model, horizon=3, u_min=0, u_max=1, y_min=None, y_max=None)
    with pytest.raises(ValueError, match="y_ref must be real"):
        mpc.set_target(np.full(4, 0.1 + 0.1j))
    mpc.set_target(np.full(4, 0.1))
    with pytest.raises(ValueError, match="y must be real"):
        mpc.control(np.full((2, 2), 0.1j))
    plant = dc.HeatPlant2D(grid_shape=(6, 6), heater_positions=[[2, 2]],
                           window=((1, 5), (1, 5)))
    with pytest.raises(ValueError, match="x0 must be real"):
        plant.simulate(np.zeros((1, 2)), x0=np.full(plant.n_states, 1j))
    with pytest.raises(ValueError, match="u must be real"):
        plant.simulate(np.full((1, 2), 1j))
    with pytest.raises(ValueError, match="fields must be real"):
        plant.observe(np.full((6, 6), 1j))
    with pytest.raises(ValueError, match="X must be real"):
        dc.fit_dmdc(np.full((3, 5), 1j), np.zeros((1, 4)), r=1, s=1)
    np.savez(tmp_path / "c.npz", format_version=1, A=0.5j * np.eye(2),
             B=np.ones((2, 1)), basis=np.eye(4)[:, :2], dt=np.asarray(0.5))
    with pytest.raises(ValueError, match=r"c\.npz.*A must be real"):
        dc.DMDcModel.load(tmp_path / "c.npz")
    np.savez(tmp_path / "cdt.npz", format_version=1, A=0.5 * np.eye(2),
             B=np.ones((2, 1)), basis=np.eye(4)[:, :2], dt=np.asarray(0.5 + 1j))
    with pytest.raises(ValueError, match=r"cdt\.npz.*dt"):
        dc.DMDcModel.load(tmp_path / "cdt.npz")
