"""Progress bars, and one line of notice when a command is slow to show its first one.

A command wraps its start in :func:`slow_start_notice`: if no progress bar
(:func:`progress_bar`) has appeared ``after`` seconds in (loading torch, starting worker
processes, building many envs), one line on stderr says what it is doing, so a user
never watches a silent terminal or a bar stuck at 0 % without a word of why.
"""

from __future__ import annotations

import sys
import threading
from collections.abc import Iterator
from contextlib import contextmanager
from typing import Any, TextIO

__all__ = ["progress_bar", "slow_start_notice"]

_pending: list[threading.Timer] = []


def _cancel_pending() -> None:
    while _pending:
        _pending.pop().cancel()


@contextmanager
def slow_start_notice(
    what: str, after: float = 1.0, stream: TextIO | None = None, enabled: bool = True
) -> Iterator[None]:
    """Within the block, print ``what`` (one line, to ``stream``, default stderr) once if
    ``after`` seconds pass before the first :func:`progress_bar` appears (``enabled``
    False: never, for a run without progress bars)."""
    out = sys.stderr if stream is None else stream
    if not enabled:
        yield
        return

    def say() -> None:
        print(f"{what} ...", file=out, flush=True)

    timer = threading.Timer(after, say)
    timer.daemon = True
    _pending.append(timer)
    timer.start()
    try:
        yield
    finally:
        timer.cancel()
        if timer in _pending:
            _pending.remove(timer)


def progress_bar(iterable: Any = None, **kwargs: Any) -> Any:
    """A ``tqdm`` bar (same arguments); a pending :func:`slow_start_notice` is cancelled."""
    _cancel_pending()
    from tqdm import tqdm

    return tqdm(iterable, **kwargs)


def optional_bar(enabled: bool, total: int, desc: str, unit: str) -> Any:
    """A :func:`progress_bar` of ``total`` ``unit`` named ``desc`` to ``update`` by hand,
    or None when not ``enabled``."""
    if not enabled:
        return None
    return progress_bar(total=total, desc=desc, unit=unit, dynamic_ncols=True)
