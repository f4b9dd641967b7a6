"""Keep numba's on-disk cache consistent with the source.

numba's ``cache=True`` keys a compiled function on its own file only, so a kernel that
inlines functions from other modules keeps running their old code after those change.
We point numba's cache at a folder named after a hash of every source file a kernel can
depend on: the modules that import numba and, transitively, every ``ftc_gym`` (and
``ftc_gym.agents``) module they import (a kernel reads its module's globals, which may
come from any of them). Any edit of those gives a fresh cache (a one-off recompile);
editing the CLI, the experiments or the RL training code does not.
"""

from __future__ import annotations

import hashlib
import os
import re
import types
from pathlib import Path
from typing import Any


def configure() -> None:
    """Set ``numba.config.CACHE_DIR`` to ``<base>/<source hash>`` before any kernel is made.

    ``<base>`` is ``$NUMBA_CACHE_DIR`` if set, else ``~/.cache/ftc_gym/numba``.
    """
    import numba

    root = Path(__file__).resolve().parent.parent
    h = hashlib.sha1()
    for f in kernel_sources(root):
        h.update(str(f.relative_to(root)).encode())
        h.update(f.read_bytes())
    base = os.environ.get("NUMBA_CACHE_DIR") or str(Path.home() / ".cache" / "ftc_gym" / "numba")
    numba.config.CACHE_DIR = str(Path(base) / h.hexdigest()[:16])


def _module_file(root: Path, name: str) -> Path | None:
    parts = name.split(".")
    if parts[:2] == ["ftc_gym", "agents"]:  # installed from the top-level agents/ folder
        parts = parts[1:]
    elif parts[0] != "ftc_gym":
        return None
    p = root.joinpath(*parts)
    for f in (p / "__init__.py", p.with_suffix(".py")):
        if f.is_file():
            return f
    return None


_IMPORT = re.compile(
    r"^[ \t]*(?:from[ \t]+(ftc_gym[\w.]*)[ \t]+import[ \t]+(?:\(([^)]*)\)|([\w \t,]+))"
    r"|^[ \t]*import[ \t]+(ftc_gym[\w.]*))",
    re.M,
)
_USES_NUMBA = re.compile(r"^\s*(?:import numba|from numba)", re.M)


def kernel_sources(root: Path) -> list[Path]:
    """The source files numba kernels can depend on (see the module docstring), sorted."""
    files = [f for d in ("ftc_gym", "agents") for f in (root / d).rglob("*.py")]
    todo = [f for f in files if _USES_NUMBA.search(f.read_text())]
    seen = set(todo)
    while todo:
        for m in _IMPORT.finditer(todo.pop().read_text()):
            if m.group(4):
                names = [m.group(4)]
            else:
                subs = (m.group(2) or m.group(3)).replace("\n", ",").split(",")
                names = [m.group(1)] + [f"{m.group(1)}.{n.split()[0]}" for n in subs if n.strip()]
            for n in names:
                f = _module_file(root, n)
                if f is not None and f not in seen:
                    seen.add(f)
                    todo.append(f)
    return sorted(seen)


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
