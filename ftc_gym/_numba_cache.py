"""Keep numba's on-disk cache consistent with the source.

numba's ``cache=True`` keys a compiled function on its own file only, so a kernel that
inlines functions from other modules keeps running their old code after those change.
We point numba's cache at a folder named after a hash of every source file of
``ftc_gym`` and ``agents``: any edit gives a fresh cache (a one-off recompile).
"""

from __future__ import annotations

import hashlib
import os
import types
from pathlib import Path
from typing import Any


def configure() -> None:
    """Set ``numba.config.CACHE_DIR`` to ``<base>/<source hash>`` before any kernel is made.

    ``<base>`` is ``$NUMBA_CACHE_DIR`` if set, else ``~/.cache/ftc_gym/numba``.
    """
    import numba

    root = Path(__file__).resolve().parent
    h = hashlib.sha1()
    for d in (root, root.parent / "agents"):
        for f in sorted(d.rglob("*.py")) if d.is_dir() else ():
            h.update(str(f.relative_to(d)).encode())
            h.update(f.read_bytes())
    base = os.environ.get("NUMBA_CACHE_DIR") or str(Path.home() / ".cache" / "ftc_gym" / "numba")
    numba.config.CACHE_DIR = str(Path(base) / h.hexdigest()[:16])


def variant(fn: Any, name: str, **globals_: Any) -> Any:
    """A copy of the plain function ``fn`` named ``name`` (and with some of its globals
    replaced), to compile a second variant of it (e.g. ``parallel=True``): numba names
    its cache files after the function, and two variants sharing one name would overwrite
    each other's cache index. (Closures are no substitute: numba never reloads a cached
    function that closes over a dispatcher.)"""
    g = {**fn.__globals__, **globals_} if globals_ else fn.__globals__
    out = types.FunctionType(fn.__code__, g, name, fn.__defaults__, fn.__closure__)
    out.__qualname__ = name
    out.__doc__ = fn.__doc__
    out.__module__ = fn.__module__
    return out
