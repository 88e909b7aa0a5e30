"""DMDcModel storage that loses nothing: atomic save, consistent names,
validated content on load (dmdctrl.dmd._model, dmdctrl._files)."""

import os
import signal
import subprocess
import sys
import textwrap

import numpy as np
import pytest

import dmdctrl as dc

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))


def small_model(value=0.5):
    return dc.DMDcModel(A=[[value]], B=[[2.0]], basis=[[1.0]], dt=0.1)


CHILD = textwrap.dedent("""
    import sys, time
    import numpy as np
    import dmdctrl as dc

    io = getattr(np.lib, "_npyio_impl", None) or np.lib.npyio
    original = io.format.write_array

    def slow_write_array(*args, **kwargs):
        # The first array is in the file; stop here until killed.
        original(*args, **kwargs)
        print("writing", flush=True)
        time.sleep(60)

    io.format.write_array = slow_write_array
    rng = np.random.default_rng(0)
    big = dc.DMDcModel(A=0.5 * np.eye(50), B=np.ones((50, 3)),
                       basis=rng.standard_normal((20000, 50)))
    big.save(sys.argv[1])
""")


def test_killed_save_leaves_the_old_model_loadable(tmp_path):
    path = tmp_path / "model.npz"
    small_model().save(path)
    child = subprocess.Popen([sys.executable, "-c", CHILD, str(path)],
                             stdout=subprocess.PIPE, text=True,
                             env={**os.environ, "PYTHONPATH": ROOT})
    try:
        assert child.stdout.readline().strip() == "writing"
    finally:
        child.send_signal(signal.SIGKILL)
        child.wait(timeout=30)
        child.stdout.close()
    assert child.returncode == -signal.SIGKILL
    loaded = dc.DMDcModel.load(path)           # the old model, intact
    np.testing.assert_array_equal(loaded.A, [[0.5]])
    assert loaded.dt == 0.1
    # only the old file and (at most) one hidden partial file are left
    names = sorted(os.listdir(tmp_path))
    assert names[-1] == "model.npz" and all(
        name.startswith(".model.npz.") for name in names[:-1])
    # The killed writer's temporary is removed by the next save.
    small_model(0.25).save(path)
    assert os.listdir(tmp_path) == ["model.npz"]


def test_save_over_an_existing_model_replaces_it(tmp_path):
    path = tmp_path / "model.npz"
    small_model(0.5).save(path)
    small_model(0.25).save(path)
    np.testing.assert_array_equal(dc.DMDcModel.load(path).A, [[0.25]])
    assert os.listdir(tmp_path) == ["model.npz"]     # no temporary left


def test_save_and_load_agree_on_names_without_extension(tmp_path):
    small_model().save(tmp_path / "noext")
    assert os.listdir(tmp_path) == ["noext.npz"]
    assert dc.DMDcModel.load(tmp_path / "noext").dt == 0.1
    assert dc.DMDcModel.load(str(tmp_path / "noext.npz")).dt == 0.1


def test_save_into_a_directory_raises(tmp_path):
    (tmp_path / "existing").mkdir()
    with pytest.raises(IsADirectoryError, match="existing"):
        small_model().save(tmp_path / "existing")
    assert os.listdir(tmp_path) == ["existing"]


def test_save_replaces_a_link_instead_of_writing_through_it(tmp_path):
    victim = tmp_path / "victim.txt"
    victim.write_text("keep me")
    link = tmp_path / "model.npz"
    link.symlink_to(victim)
    small_model().save(link)
    assert victim.read_text() == "keep me"
    assert not link.is_symlink()
    assert dc.DMDcModel.load(link).dt == 0.1


def test_object_exact_mode_basis_is_saved_as_floats(tmp_path):
    model = dc.DMDcModel(A=np.eye(2), B=np.ones((2, 1)), basis=np.eye(3)[:, :2],
                         exact_mode_basis=np.eye(3)[:, :2].astype(object))
    model.save(tmp_path / "m.npz")
    with np.load(tmp_path / "m.npz", allow_pickle=False) as data:
        assert data["exact_mode_basis"].dtype == np.float64
    np.testing.assert_array_equal(dc.DMDcModel.load(tmp_path / "m.npz").exact_mode_basis,
                                  np.eye(3)[:, :2])


def test_truncated_file_raises_value_error_naming_it(tmp_path):
    path = tmp_path / "model.npz"
    small_model().save(path)
    path.write_bytes(path.read_bytes()[:100])
    with pytest.raises(ValueError, match="model.npz"):
        dc.DMDcModel.load(path)
