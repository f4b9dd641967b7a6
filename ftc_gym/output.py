"""Output locations (a command's ``--out``) checked before any work is done.

Each check raises ``ValueError`` naming the parameter (``--out`` for the CLI) and what is
wrong: an empty path, a file where a folder belongs (or the reverse), a folder that cannot
be made because a file is in the way, or a folder the user cannot write in. Nothing is
created: a command that fails later leaves no empty folder behind.
"""

from __future__ import annotations

import os
from pathlib import Path as FsPath

__all__ = ["check_folder", "check_file"]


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
