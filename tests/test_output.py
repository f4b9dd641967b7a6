"""Atomic results (:mod:`ftc_gym.output`): the checks of ``out`` and the
staging folder / file that becomes ``out`` only when everything is written."""

from __future__ import annotations

import os
from pathlib import Path

import pytest
from conftest import UNWRITABLE

from ftc_gym.output import (
    check_out_file,
    check_out_folder,
    publish,
    staged_file,
    staged_folder,
)

NAMES = ("report.md", "summary.json")


def _files(folder: Path) -> dict[str, bytes]:
    return {p.name: p.read_bytes() for p in sorted(folder.iterdir())}


@pytest.mark.parametrize("bad", ["", "   ", None, 5, b"x"])
def test_out_must_be_a_non_empty_path(bad: object) -> None:
    for check in (lambda o: check_out_folder(o, NAMES), check_out_file):
        with pytest.raises(ValueError, match=r"out must be a non-empty path"):
            check(bad)


def test_folder_check_refuses_files_and_the_current_folder(tmp_path: Path) -> None:
    f = tmp_path / "a.txt"
    f.write_text("x")
    with pytest.raises(ValueError, match=r"out must be a folder, got the existing file"):
        check_out_folder(f, NAMES)
    with pytest.raises(ValueError, match=r"out '.*a.txt/res' lies under .*a file"):
        check_out_folder(f / "res", NAMES)
    (tmp_path / "mine").mkdir()
    (tmp_path / "mine" / "report.md").write_text("old")
    (tmp_path / "mine" / "notes.txt").write_text("keep me")
    # another command's results or a user's notes beside a previous run's: accepted
    assert check_out_folder(tmp_path / "mine", NAMES) == (tmp_path / "mine").resolve()
    assert _files(tmp_path / "mine") == {"notes.txt": b"keep me", "report.md": b"old"}
    # new, empty, or a previous run's: accepted, as an absolute path
    (tmp_path / "empty").mkdir()
    (tmp_path / "prev").mkdir()
    (tmp_path / "prev" / "summary.json").write_text("{}")
    for ok in ("new/deeper", "empty", "prev"):
        assert check_out_folder(tmp_path / ok, NAMES) == (tmp_path / ok).resolve()
    assert check_out_folder("rel", NAMES) == Path.cwd() / "rel"
    for here in (".", Path.cwd().parent):  # renamed away, it would take the cwd with it
        with pytest.raises(ValueError, match=r"out must not be the current folder"):
            check_out_folder(here, NAMES)


def test_file_check_refuses_folders(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match=r"out must be a file, got the existing folder"):
        check_out_file(tmp_path)
    (tmp_path / "old.md").write_text("x")
    assert check_out_file(tmp_path / "old.md") == tmp_path / "old.md"  # replaced later


def test_staged_folder_replaces_out_only_at_the_end(tmp_path: Path) -> None:
    out = tmp_path / "res"
    out.mkdir()
    (out / "report.md").write_text("old report")
    (out / "summary.json").write_text("old summary")
    (out / "notes.txt").write_text("keep me")
    with staged_folder(out, NAMES) as stage:
        assert stage.parent == tmp_path and stage.name.startswith(".res.partial-")
        (stage / "report.md").write_text("new report")
        assert _files(out) == {
            "notes.txt": b"keep me",
            "report.md": b"old report",
            "summary.json": b"old summary",
        }
    # the old summary is not kept; what the run does not write (notes.txt) is
    assert _files(out) == {"notes.txt": b"keep me", "report.md": b"new report"}
    assert [p.name for p in tmp_path.iterdir()] == ["res"]  # nothing left beside it
    (tmp_path / "plain").mkdir()
    assert out.stat().st_mode == (tmp_path / "plain").stat().st_mode  # not tempfile's 0o700


@pytest.mark.parametrize("exc", [RuntimeError, KeyboardInterrupt])
def test_an_interrupted_staged_folder_leaves_out_whole(tmp_path: Path, exc: type) -> None:
    out = tmp_path / "res"
    out.mkdir()
    (out / "report.md").write_text("old report")
    with pytest.raises(exc), staged_folder(out, NAMES) as stage:
        (stage / "fig.png").write_bytes(b"new figure")
        (stage / "report.md").write_text("half a rep")
        raise exc()
    assert _files(out) == {"report.md": b"old report"}
    assert [p.name for p in tmp_path.iterdir()] == ["res"]
    # no previous folder: none after the interruption either
    with pytest.raises(exc), staged_folder(tmp_path / "new", NAMES) as stage:
        raise exc()
    assert not (tmp_path / "new").exists() and not stage.exists()


def test_staging_makes_missing_parents_and_names_an_unwritable_out(tmp_path: Path) -> None:
    with staged_folder(tmp_path / "a" / "b" / "res", NAMES) as stage:
        (stage / "report.md").write_text("r")
    assert _files(tmp_path / "a" / "b" / "res") == {"report.md": b"r"}
    if not Path("/proc").is_dir():
        pytest.skip("no /proc here")
    for staged in (lambda out: staged_folder(out, NAMES), staged_file):
        with pytest.raises(ValueError, match=r"out '/proc/ftc_gym_out' cannot be written"):
            with staged(Path(UNWRITABLE)):
                pytest.fail("the block must not run")


def test_staged_file_replaces_out_or_leaves_it(tmp_path: Path) -> None:
    out = tmp_path / "check.md"
    out.write_text("old")
    with pytest.raises(KeyboardInterrupt), staged_file(out) as stage:
        stage.write_text("half")
        raise KeyboardInterrupt
    assert out.read_text() == "old" and os.listdir(tmp_path) == ["check.md"]
    with staged_file(out) as stage:
        assert stage.parent == tmp_path and stage.exists() and out.read_text() == "old"
        stage.write_text("new")
    assert out.read_text() == "new" and os.listdir(tmp_path) == ["check.md"]
    plain = tmp_path / "plain.md"
    plain.write_text("")
    assert out.stat().st_mode == plain.stat().st_mode  # not tempfile's private 0o600


def test_a_failed_rename_keeps_both_runs(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """The previous entries are put back and the error says where the new files are."""
    out = tmp_path / "res"
    out.mkdir()
    (out / "report.md").write_text("old")
    (out / "notes.txt").write_text("keep me")
    rename = os.rename

    def fail_into_out(src: str | Path, dst: str | Path) -> None:
        if Path(dst).parent == out and ".partial-" in Path(src).parent.name:
            raise OSError(18, "Invalid cross-device link")
        rename(src, dst)

    monkeypatch.setattr(os, "rename", fail_into_out)
    with pytest.raises(
        OSError, match=r"out '.*res' was not updated .*files are in '.*\.res\.partial-"
    ):
        with staged_folder(out, NAMES) as stage:
            (stage / "report.md").write_text("new")
    monkeypatch.undo()
    assert _files(out) == {"notes.txt": b"keep me", "report.md": b"old"}
    assert _files(stage) == {"report.md": b"new"}
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(["res", stage.name])


def test_a_failed_whole_swap_puts_out_back(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """:func:`publish` (a replaced training run): a failed rename of the new folder onto
    ``out`` renames the previous one back."""
    out, stage = tmp_path / "run", tmp_path / ".run.partial-1"
    out.mkdir()
    (out / "model.zip").write_text("old")
    stage.mkdir()
    (stage / "model.zip").write_text("new")
    rename = os.rename

    def fail_onto_out(src: str | Path, dst: str | Path) -> None:
        if Path(dst) == out and Path(src) == stage:
            raise OSError(18, "Invalid cross-device link")
        rename(src, dst)

    monkeypatch.setattr(os, "rename", fail_onto_out)
    with pytest.raises(OSError, match=r"out '.*run' was not replaced"):
        publish(stage, out)
    monkeypatch.undo()
    assert _files(out) == {"model.zip": b"old"} and _files(stage) == {"model.zip": b"new"}
