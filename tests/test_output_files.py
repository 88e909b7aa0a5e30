"""Outputs that are complete or absent, never mixed, never written through
links (dmdctrl._files, write_case_study, the command line)."""

import dataclasses
import json
import os

import pytest

from dmdctrl import _files, cli, plotting
from dmdctrl.casestudy import CaseStudyConfig, run_case_study, write_case_study


@pytest.fixture(scope="module")
def tiny_study():
    config = CaseStudyConfig.quick(experiment_steps=400, training_pairs=300,
                                   hold=5, r=10, s=20, steps=2, reports=False,
                                   references=("sliced", "gaussian"))
    return run_case_study(config, progress=False)


def snapshot(directory):
    return {name: (directory / name).read_bytes() for name in os.listdir(directory)}


def only_sliced(result):
    return dataclasses.replace(result, references={
        "sliced": result.references["sliced"]})


@pytest.mark.slow
def test_rerun_leaves_exactly_its_own_files(tiny_study, tmp_path):
    out = tmp_path / "out"
    first = write_case_study(tiny_study, out)
    assert "final_gaussian.png" in os.listdir(out)
    second = write_case_study(only_sliced(tiny_study), out)
    names = sorted(os.listdir(out))
    assert names == sorted(path.name for path in second)
    assert "final_gaussian.png" not in names and len(second) < len(first)
    manifest = json.loads((out / "manifest.json").read_text())
    assert sorted([entry["name"] for entry in manifest["files"]]
                  + ["manifest.json"]) == names
    assert all((out / e["name"]).stat().st_size == e["bytes"] for e in manifest["files"])
    assert os.listdir(tmp_path) == ["out"]        # no staging or retired copy


@pytest.mark.slow
def test_interrupted_write_leaves_the_previous_run(tiny_study, tmp_path, monkeypatch):
    out = tmp_path / "out"
    write_case_study(tiny_study, out)
    before = snapshot(out)

    def interrupted(*args, **kwargs):
        raise KeyboardInterrupt
    monkeypatch.setattr(plotting, "plot_tracking_error", interrupted)
    with pytest.raises(KeyboardInterrupt):
        write_case_study(only_sliced(tiny_study), out)
    assert snapshot(out) == before
    assert os.listdir(tmp_path) == ["out"]
    with pytest.raises(KeyboardInterrupt):           # a first run: nothing at all
        write_case_study(tiny_study, tmp_path / "new")
    assert os.listdir(tmp_path) == ["out"]


@pytest.mark.slow
def test_links_in_the_output_are_never_followed(tiny_study, tmp_path):
    out, victim = tmp_path / "out", tmp_path / "victim.txt"
    victim.write_text("keep me")
    write_case_study(tiny_study, out)
    (out / "results.json").unlink()
    (out / "results.json").symlink_to(victim)          # a listed name, now a link
    write_case_study(tiny_study, out)
    assert victim.read_text() == "keep me"
    assert not (out / "results.json").is_symlink()
    json.loads((out / "results.json").read_text())
    (out / "planted.png").symlink_to(victim)            # not ours: refused
    with pytest.raises(ValueError, match="planted.png"):
        write_case_study(tiny_study, out)
    assert victim.read_text() == "keep me"
    link = tmp_path / "link"
    link.symlink_to(out)
    with pytest.raises(ValueError, match="symbolic link"):
        write_case_study(tiny_study, link)


@pytest.mark.slow
def test_foreign_directory_and_empty_name_are_refused(tiny_study, tmp_path):
    (tmp_path / "notes.txt").write_text("mine")
    with pytest.raises(ValueError, match="notes.txt"):
        write_case_study(tiny_study, tmp_path)
    assert os.listdir(tmp_path) == ["notes.txt"]
    with pytest.raises(ValueError, match="out"):
        write_case_study(tiny_study, "")


def writer(text):
    return lambda handle: handle.write(text.encode())


def test_directory_swap_without_figures(tmp_path):
    """The same guarantees on plain files (fast; the slow tests above go
    through write_case_study)."""
    out, victim = tmp_path / "out", tmp_path / "victim.txt"
    victim.write_text("keep me")
    _files.write_directory_atomically(out, [("a.txt", writer("1")), ("b.txt", writer("1"))])
    (out / "b.txt").unlink()
    (out / "b.txt").symlink_to(victim)
    written = _files.write_directory_atomically(out, [("b.txt", writer("2"))])
    assert [path.name for path in written] == ["b.txt", "manifest.json"]
    assert sorted(os.listdir(out)) == ["b.txt", "manifest.json"]     # a.txt gone
    assert (out / "b.txt").read_text() == "2" and victim.read_text() == "keep me"

    def items():
        yield "c.txt", writer("3")
        raise KeyboardInterrupt
    with pytest.raises(KeyboardInterrupt):
        _files.write_directory_atomically(out, items())
    assert sorted(os.listdir(out)) == ["b.txt", "manifest.json"]
    assert sorted(os.listdir(tmp_path)) == ["out", "victim.txt"]
    with pytest.raises(ValueError, match="twice"):
        _files.write_directory_atomically(out, [("x", writer("")), ("x", writer(""))])


@pytest.mark.parametrize("name", ["../escape.txt", "a/b", "..", "", "/abs"])
def test_names_cannot_leave_the_directory(tmp_path, name):
    with pytest.raises(ValueError, match="plain file name"):
        _files.write_directory_atomically(
            tmp_path / "out", [(name, lambda handle: handle.write(b"x"))])
    assert os.listdir(tmp_path) == []


def test_cli_probe_does_not_write_through_links(tmp_path):
    victim = tmp_path / "victim.txt"
    victim.write_text("keep me")
    out = tmp_path / "out"
    out.mkdir()
    (out / ".dmdctrl-write-test").symlink_to(victim)
    (out / "plant_frames.png").symlink_to(victim)
    assert cli.main(["plant", "--out", str(out), "--steps", "20", "--frames", "1"]) == 0
    assert victim.read_text() == "keep me"
    assert not (out / "plant_frames.png").is_symlink()


@pytest.mark.parametrize("argv", [
    ["casestudy", "--out", ""],
    ["plant", "--out", ""],
    ["plant", "--steps", "1000000000000"],
    ["casestudy", "--steps", "99999999999"],
])
def test_cli_refuses_empty_out_and_absurd_steps(argv, capsys, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    with pytest.raises(SystemExit) as exit_info:
        cli.main(argv)
    assert exit_info.value.code == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "error" in err
    assert os.listdir(tmp_path) == []


def test_cli_ctrl_c_prints_one_line_and_exits_130(capsys, tmp_path, monkeypatch):
    import dmdctrl.casestudy

    def interrupted(*args, **kwargs):
        raise KeyboardInterrupt
    monkeypatch.setattr(dmdctrl.casestudy, "run_case_study", interrupted)
    assert cli.main(["casestudy", "--quick", "--out", str(tmp_path / "o")]) == 130
    err = capsys.readouterr().err.strip()
    assert err == "dmdctrl: interrupted"
    assert not (tmp_path / "o").exists()


def _dead_pid():
    import subprocess
    import sys
    child = subprocess.Popen([sys.executable, "-c", "pass"])
    child.wait()
    return child.pid


def test_next_write_removes_temporaries_of_dead_writers_only(tmp_path):
    import os
    import socket
    import re as _re

    from dmdctrl._files import remove_stale_siblings, write_file_atomically

    host = _re.sub(r"[^A-Za-z0-9_]", "_", socket.gethostname())
    dead, alive = _dead_pid(), os.getppid()
    stale = [f".out.bin.{host}-{dead}.abc.partial", f".out.bin.partial-{host}-{dead}-x1",
             f".out.bin.old-{host}-{dead}-x2"]
    kept = [f".out.bin.{host}-{alive}.abc.partial",          # a live writer
            f".out.bin.otherhost-{dead}.abc.partial",       # another machine
            f".other.bin.{host}-{dead}.abc.partial",        # another target
            ".out.bin.abc.partial"]                         # an old-style name
    for name in stale + kept:
        if "partial-" in name or ".old-" in name:
            (tmp_path / name).mkdir()
            (tmp_path / name / "file").write_bytes(b"x")
        else:
            (tmp_path / name).write_bytes(b"x")
    write_file_atomically(tmp_path / "out.bin", lambda handle: handle.write(b"new"))
    assert sorted(os.listdir(tmp_path)) == sorted(kept + ["out.bin"])
    assert (tmp_path / "out.bin").read_bytes() == b"new"
    assert remove_stale_siblings(tmp_path, "out.bin") == []

