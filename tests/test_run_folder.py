"""A training run's folder (:mod:`ftc_gym.agents.run_folder`) and the ``--out`` checks
(:mod:`ftc_gym.output`) on their own: what stays and what goes when a run fails."""

from __future__ import annotations

from pathlib import Path as FsPath

import pytest

from ftc_gym.agents.run_folder import check_run_folder, run_folder
from ftc_gym.output import check_file, check_folder


def test_a_new_folder_is_written_in_place_and_removed_on_failure(tmp_path: FsPath) -> None:
    out = tmp_path / "a" / "run"
    with run_folder(out) as work:
        assert work == out and out.is_dir()
        (work / "model.zip").write_text("new")
    assert (out / "model.zip").read_text() == "new"
    again = tmp_path / "b" / "run"
    with pytest.raises(KeyboardInterrupt), run_folder(again) as work:
        (work / "monitor.csv").write_text("partial")
        raise KeyboardInterrupt
    assert not (tmp_path / "b").exists()


def test_a_stopped_run_keeps_its_checkpoints(
    tmp_path: FsPath, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "run"
    with pytest.raises(RuntimeError), run_folder(out) as work:
        (work / "checkpoints").mkdir()
        (work / "checkpoints" / "ppo_1000_steps.zip").write_text("hours of work")
        raise RuntimeError("the machine ran out of memory")
    assert (out / "checkpoints" / "ppo_1000_steps.zip").read_text() == "hours of work"
    assert f"checkpoints are kept in {out / 'checkpoints'}" in capsys.readouterr().err
    with pytest.raises(ValueError, match="already holds a training run"):
        check_run_folder(out, overwrite=False)  # and a new train does not mix with them


def test_overwrite_swaps_the_new_run_in_when_done(tmp_path: FsPath) -> None:
    out = tmp_path / "run"
    (out / "best").mkdir(parents=True)
    (out / "training.json").write_text("old")
    with run_folder(out, overwrite=True) as work:
        assert work != out and work.parent == tmp_path
        (work / "training.json").write_text("new")
        assert (out / "training.json").read_text() == "old"  # kept until the new one is done
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run"]
    assert sorted(p.name for p in out.iterdir()) == ["training.json"]
    assert (out / "training.json").read_text() == "new"


def test_output_checks_name_the_parameter(tmp_path: FsPath) -> None:
    afile = tmp_path / "f.txt"
    afile.write_text("x")
    assert check_folder(tmp_path / "new" / "deeper", "--out") == tmp_path / "new" / "deeper"
    assert not (tmp_path / "new").exists()  # checking creates nothing
    assert check_file(afile) == afile  # an existing file is overwritten, as asked
    for call, message in (
        (lambda: check_folder("  ", "out"), "out must be a path, got an empty string"),
        (lambda: check_folder(afile, "--out"), "is a file, not a folder"),
        (lambda: check_file(tmp_path, "--out"), "is a folder, not a file"),
        (lambda: check_file(afile / "r.md", "--out"), "is a file, so no folder can be made"),
    ):
        with pytest.raises(ValueError, match=message):
            call()


def test_overwrite_needs_a_writable_parent(
    tmp_path: FsPath, monkeypatch: pytest.MonkeyPatch
) -> None:
    import os

    from ftc_gym.agents import run_folder as rf

    out = tmp_path / "run"
    out.mkdir()
    (out / "training.json").write_text("old")
    real = os.access
    monkeypatch.setattr(rf.os, "access", lambda p, mode: real(p, mode) and FsPath(p) != tmp_path)
    with pytest.raises(ValueError, match=f"replacing it needs a writable {tmp_path}"):
        check_run_folder(out, overwrite=True)
