"""Output locations: checked before any work is done, written atomically.

The checks raise ``ValueError`` naming the parameter (``--out`` for the CLI, ``out`` for
the Python functions) and what is wrong: an empty path, a file where a folder belongs (or
the reverse), a folder that cannot be made because a file is in the way, or one the user
cannot write in. Nothing is created by a check, so a command that fails later leaves no
empty folder behind.

Results that must not mix with a previous run's (``reproduce``, ``reference_check``, a
replaced training run) are written into a staging folder (or file) beside ``out`` and
renamed into place when everything is written (:func:`staged_folder`,
:func:`staged_file`, :func:`publish`): an interrupted run leaves the previous results
whole, and a results folder keeps the entries another command wrote there.
"""

from __future__ import annotations

import os
import secrets
import shutil
from collections.abc import Collection, Iterator
from contextlib import contextmanager
from pathlib import Path as FsPath

__all__ = [
    "check_folder",
    "check_file",
    "check_out_folder",
    "check_out_file",
    "staged_folder",
    "staged_file",
    "stage_name",
    "publish",
    "publish_entries",
]


def _nearest_existing(p: FsPath) -> FsPath:
    """``p`` or its nearest parent that exists (``.`` at worst, for a relative path)."""
    while not p.exists() and p != p.parent:
        p = p.parent
    return p


def _check_text(path: str | os.PathLike[str], name: str) -> FsPath:
    text = os.fspath(path)
    if not text.strip():
        raise ValueError(f"{name} must be a path, got an empty string")
    return FsPath(text)


def _check_parent(p: FsPath, name: str) -> None:
    """The folder ``p`` goes in can be made and written in."""
    base = _nearest_existing(p.parent)
    if not base.is_dir():
        raise ValueError(f"{name} {p}: {base} is a file, so no folder can be made in it")
    if not os.access(base, os.W_OK | os.X_OK):
        raise ValueError(f"{name} {p}: the folder {base} is not writable")


def check_folder(path: str | os.PathLike[str], name: str = "--out") -> FsPath:
    """``path`` as an output folder: an existing folder the user can write in, or a new one
    that can be made (its nearest existing parent is a writable folder)."""
    p = _check_text(path, name)
    if p.exists() and not p.is_dir():
        raise ValueError(f"{name} {p} is a file, not a folder")
    if p.is_dir():
        if not os.access(p, os.W_OK | os.X_OK):
            raise ValueError(f"{name} {p}: the folder is not writable")
        return p
    _check_parent(p, name)
    return p


def check_file(path: str | os.PathLike[str], name: str = "--out") -> FsPath:
    """``path`` as an output file: not a folder, writable if it exists, and its folder
    exists or can be made."""
    p = _check_text(path, name)
    if p.is_dir():
        raise ValueError(f"{name} {p} is a folder, not a file")
    if p.exists():
        if not os.access(p, os.W_OK):
            raise ValueError(f"{name} {p}: the file is not writable")
        return p
    _check_parent(p, name)
    return p


def _out_path(out: object) -> FsPath:
    """``out`` as an absolute path whose nearest existing ancestor is a folder."""
    text = os.fspath(out) if isinstance(out, str | os.PathLike) else None
    if not isinstance(text, str) or not text.strip():
        raise ValueError(f"out must be a non-empty path (str or os.PathLike), got {out!r}")
    path = FsPath(text).resolve()
    if not path.name:
        raise ValueError(f"out must name a folder or file below the root, got {text!r}")
    above = _nearest_existing(path.parent)
    if not above.is_dir():
        raise ValueError(f"out {text!r} lies under {str(above)!r}, a file, not a folder")
    return path


def check_out_folder(out: object, names: Collection[str]) -> FsPath:
    """``out`` (a folder) as an absolute path; ``ValueError`` for an empty path, an
    existing file, or the current folder or one above it. A run replaces the entries
    ``names`` of an existing folder (a previous run's results) and leaves any other entry
    (another command's results, a user's notes) as it is."""
    path = _out_path(out)
    cwd = FsPath.cwd()
    if path == cwd or path in cwd.parents:
        raise ValueError(
            f"out must not be the current folder or one above it (the results go in a "
            f"folder of their own), got {os.fspath(out)!r}"
        )
    if path.exists() and not path.is_dir():
        raise ValueError(f"out must be a folder, got the existing file {os.fspath(out)!r}")
    return path


def check_out_file(out: object) -> FsPath:
    """``out`` (a file, replaced if it exists) as an absolute path; ``ValueError`` for
    an empty path or an existing folder."""
    path = _out_path(out)
    if path.is_dir():
        raise ValueError(f"out must be a file, got the existing folder {os.fspath(out)!r}")
    return path


def stage_name(out: FsPath) -> FsPath:
    """A fresh hidden name beside ``out`` (made with the usual permissions, unlike
    ``tempfile``'s private 0o700 / 0o600, since it becomes ``out``)."""
    return out.with_name(f".{out.name}.partial-{os.getpid()}-{secrets.token_hex(4)}")


def _unwritable(out: FsPath, exc: OSError) -> ValueError:
    return ValueError(
        f"out {str(out)!r} cannot be written: making a file beside it in "
        f"{str(out.parent)!r} failed ({exc.strerror or exc})"
    )


@contextmanager
def staged_folder(out: FsPath, names: Collection[str]) -> Iterator[FsPath]:
    """A new empty folder beside ``out`` (checked by :func:`check_out_folder`) to write a
    run's results in: when the block ends normally its entries replace the entries
    ``names`` of ``out`` (:func:`publish_entries`; a new ``out`` is the staging folder
    renamed), when it raises it is removed and ``out`` is left as it was. ``ValueError``
    naming ``out`` when the folder cannot be made there."""
    try:
        out.parent.mkdir(parents=True, exist_ok=True)
        stage = stage_name(out)
        stage.mkdir()
    except OSError as exc:
        raise _unwritable(out, exc) from exc
    try:
        yield stage
    except BaseException:
        shutil.rmtree(stage, ignore_errors=True)
        raise
    if out.exists():
        publish_entries(stage, out, names)
    else:
        publish(stage, out)


def publish_entries(stage: FsPath, out: FsPath, names: Collection[str]) -> None:
    """Move the finished ``stage``'s entries into the existing folder ``out``: first the
    entries ``names`` of a previous run are moved aside (into a hidden folder beside
    ``out``), then the new ones are renamed in, then the old ones are removed; entries of
    ``out`` not in ``names`` are left alone. A failed rename puts the previous entries
    back and raises ``OSError`` saying where this run's files are."""
    old = stage.with_name(stage.name.replace(".partial-", ".old-"))
    old.mkdir()
    moved: list[str] = []
    try:
        for name in sorted(set(names) & {p.name for p in out.iterdir()}):
            os.rename(out / name, old / name)
        for entry in sorted(stage.iterdir()):
            os.rename(entry, out / entry.name)
            moved.append(entry.name)
    except OSError as exc:
        for name in moved:
            os.rename(out / name, stage / name)
        for entry in old.iterdir():
            os.rename(entry, out / entry.name)
        old.rmdir()
        raise OSError(
            f"out {str(out)!r} was not updated ({exc.strerror or exc}); this run's files "
            f"are in {str(stage)!r}"
        ) from exc
    shutil.rmtree(old)
    stage.rmdir()


def publish(stage: FsPath, out: FsPath) -> None:
    """Rename the finished ``stage`` to ``out``: a previous ``out`` is renamed aside first
    (whole under that name for the instant between the renames) and removed after. If a
    rename fails, ``out`` is put back and ``OSError`` says where this run's files are."""
    old = stage.with_name(stage.name.replace(".partial-", ".old-"))
    had_old = out.exists()
    try:
        if had_old:
            os.rename(out, old)
        try:
            os.rename(stage, out)
        except OSError:
            if had_old:
                os.rename(old, out)
            raise
    except OSError as exc:
        raise OSError(
            f"out {str(out)!r} was not replaced ({exc.strerror or exc}); this run's files "
            f"are in {str(stage)!r}"
        ) from exc
    if had_old:
        shutil.rmtree(old)


@contextmanager
def staged_file(out: FsPath) -> Iterator[FsPath]:
    """A new empty file beside ``out`` (checked by :func:`check_out_file`); when the block
    ends normally it replaces ``out`` (one rename), when it raises it is removed.
    ``ValueError`` naming ``out`` when the file cannot be made there."""
    try:
        out.parent.mkdir(parents=True, exist_ok=True)
        stage = stage_name(out)
        stage.open("x").close()
    except OSError as exc:
        raise _unwritable(out, exc) from exc
    try:
        yield stage
    except BaseException:
        stage.unlink(missing_ok=True)
        raise
    os.replace(stage, out)
