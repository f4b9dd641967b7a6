"""A training run's folder: a previous run is never replaced unless asked, never mixed
with the new one, and a failed run leaves nothing behind but its checkpoints.

:func:`run_folder` gives the folder to write in. A new or empty ``out`` is written in
place (its files appear as training goes). With ``overwrite``, a previous run is kept
until the new one is done: the new run is written beside it under a temporary name and
renamed into place, so none of the old run's files (``best/``, ``checkpoints/``,
``evaluations.npz``) survive into the new one.
"""

from __future__ import annotations

import os
import shutil
import sys
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path as FsPath

from ftc_gym.output import check_folder, publish, stage_name

__all__ = ["RUN_MARKERS", "check_run_folder", "run_folder"]

#: What marks a folder as a training run's (``overwrite`` replaces only such a folder).
RUN_MARKERS = ("training.json", "policy.json", "model.zip", "checkpoints")


def check_run_folder(out: str | os.PathLike[str], overwrite: bool, name: str = "out") -> FsPath:
    """``out`` as a run folder: new, empty, or (with ``overwrite``) a previous run.
    ``ValueError`` naming ``name`` otherwise (a file, not writable, a run without
    ``overwrite``, a folder of other files)."""
    p = check_folder(out, name)
    held = sorted(c.name for c in p.iterdir()) if p.is_dir() else []
    if not held:
        return p
    if not any(m in held for m in RUN_MARKERS):
        shown = ", ".join(held[:5]) + (", ..." if len(held) > 5 else "")
        raise ValueError(
            f"{name} {p} holds other files ({shown}) and no training run (none of "
            f"{', '.join(RUN_MARKERS)}): not writing a run there; choose a new or empty folder"
        )
    if not overwrite:
        raise ValueError(
            f"{name} {p} already holds a training run: to replace it pass --overwrite "
            "(ftc-gym train) or overwrite=True (train), or choose another folder"
        )
    if not os.access(p.absolute().parent, os.W_OK | os.X_OK):  # the new run goes beside it
        raise ValueError(f"{name} {p}: replacing it needs a writable {p.absolute().parent}")
    return p


def _highest_missing(p: FsPath) -> FsPath | None:
    """The highest folder of ``p``'s that does not exist yet (None: ``p`` exists)."""
    missing = None
    while not p.exists():
        missing, p = p, p.parent
    return missing


def _has_checkpoints(work: FsPath) -> bool:
    ck = work / "checkpoints"
    return ck.is_dir() and any(ck.iterdir())


def _clean_up(work: FsPath, made: FsPath | None) -> None:
    """Remove what a failed run wrote: ``made`` (the folders it created) or, in a folder
    that was empty before, everything in it; a run with checkpoints keeps them all."""
    if _has_checkpoints(work):
        print(
            f"the run stopped; its checkpoints are kept in {work / 'checkpoints'}", file=sys.stderr
        )
        return
    if made is not None:
        shutil.rmtree(made, ignore_errors=True)
        return
    for child in work.iterdir():
        if child.is_dir() and not child.is_symlink():
            shutil.rmtree(child, ignore_errors=True)
        else:
            child.unlink(missing_ok=True)


@contextmanager
def run_folder(out: str | os.PathLike[str], overwrite: bool = False) -> Iterator[FsPath]:
    """The folder to write a run in (see the module docstring), checked by
    :func:`check_run_folder`; on failure what the run created is removed (the previous
    run, if any, stays as it was)."""
    final = check_run_folder(out, overwrite)
    replacing = final.is_dir() and any(final.iterdir())
    if replacing:
        work = stage_name(final.absolute())
        work.mkdir()
        made: FsPath | None = work
    else:
        made = _highest_missing(final)
        final.mkdir(parents=True, exist_ok=True)
        work = final
    try:
        yield work
    except BaseException:
        _clean_up(work, made)
        raise
    if replacing:
        publish(work, final.absolute())
