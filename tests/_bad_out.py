"""Bad ``out`` arguments of the functions that write results (``reproduce``,
``reference_check``), each with the start of the message it must raise."""

from __future__ import annotations

from pathlib import Path

import pytest

#: A location no one can write, root included (Linux).
UNWRITABLE = "/proc/ftc_gym_out"


def bad_out(kind: str, tmp_path: Path) -> tuple[object, str]:
    """A bad ``out`` of ``kind`` in ``tmp_path`` (which gets ``f.txt`` and ``theirs/``
    holding ``notes.txt``) and a regex of the ``ValueError`` it must raise."""
    f = tmp_path / "f.txt"
    f.write_text("x")
    (tmp_path / "theirs").mkdir()
    (tmp_path / "theirs" / "notes.txt").write_text("keep")
    if kind == "unwritable" and not Path("/proc").is_dir():
        pytest.skip("no /proc here")
    return {
        "empty": ("", r"out must be a non-empty path"),
        "file": (f, r"out must be a folder, got the existing file"),
        "folder": (tmp_path / "theirs", r"out must be a file, got the existing folder"),
        "under a file": (f / "out", r"out '.*f.txt/out' lies under .*f.txt', a file"),
        "foreign": (tmp_path / "theirs", r"out '.*theirs' holds 1 entries .*\(notes.txt\)"),
        "unwritable": (UNWRITABLE, r"out '/proc/ftc_gym_out' cannot be written"),
    }[kind]


def listing(tmp_path: Path) -> list[str]:
    """Every path under ``tmp_path`` (to check that a refused call wrote nothing)."""
    return sorted(str(p.relative_to(tmp_path)) for p in tmp_path.rglob("*"))
