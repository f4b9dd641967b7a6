"""The counts of issue 23 ("House in order"), each against its target with PASS/FAIL.

- Python functions over 80 lines in ``ftc_gym/`` and ``agents/``: from the AST, a
  function's length is ``end_lineno - lineno + 1`` (its ``def`` line to its last line,
  decorators excluded; nested functions and methods are counted on their own).
- C functions over 100 lines in ``ftc_gym/_core/*.c`` and ``*.h`` (not the Cython output
  ``_ftc_core.c``, a build product): comments, string and character literals and
  preprocessor lines are blanked, then a brace-matching scan finds every ``{`` at file
  scope whose preceding text ends with ``)``: a function body (a struct, enum or
  initializer brace follows a name or ``=``). Its length runs from the line holding the
  function's name to the line of its closing brace.
- Step paths per env: the binding methods each env's modules call to advance the robots
  (``env.py`` and ``estimation/wrapper.py`` for the single env: calls on ``_stepper``;
  ``vector.py`` and ``estimation/localization.py`` for the vector env: ``step_actions``
  calls), each followed in ``_ftc_core.pyx`` to the function that calls ``_run`` (the one
  caller of the C step ``ftc_pipeline_step``): the number of distinct such functions is
  the env's step paths (target 1 each).
- ``info`` builders: functions in the binding and the env modules that make a new
  ``info`` dict (``info = {...}``, ``dict(...)`` or ``_PyDict_NewPresized``); the end
  entries and the estimate's are added to it by helpers (target 1).
- README.md's line count (target <= 250).
- ``ruff format --check .`` (the ruff beside this interpreter).

``python benchmarks/house_counts.py [--root DIR]``; always exits with 0, as the other
scripts here. The functions return the counts for tests and other scripts.
"""

from __future__ import annotations

import argparse
import ast
import re
import subprocess
import sys
from pathlib import Path
from typing import NamedTuple

PY_LIMIT = 80
C_LIMIT = 100
README_LIMIT = 250
#: Cython's generated binding: a build product, not a source.
C_GENERATED = ("_ftc_core.c",)


class Long(NamedTuple):
    """A function over its limit: its (qualified) name, file and length in lines."""

    name: str
    file: str
    lines: int


def python_functions(source: str) -> list[tuple[str, int]]:
    """``(qualified name, lines)`` of every function and method in ``source``."""
    out: list[tuple[str, int]] = []

    def visit(node: ast.AST, prefix: str) -> None:
        for child in ast.iter_child_nodes(node):
            if isinstance(child, (ast.FunctionDef, ast.AsyncFunctionDef)):
                name = prefix + child.name
                out.append((name, child.end_lineno - child.lineno + 1))
                visit(child, name + ".")
            elif isinstance(child, ast.ClassDef):
                visit(child, prefix + child.name + ".")
            else:
                visit(child, prefix)

    visit(ast.parse(source), "")
    return out


_C_TOKENS = re.compile(
    r"/\*.*?\*/|//[^\n]*|\"(?:\\.|[^\"\\\n])*\"|'(?:\\.|[^'\\\n])*'|^[ \t]*#(?:\\\n|[^\n])*",
    re.DOTALL | re.MULTILINE,
)


def _blank_c(source: str) -> str:
    """``source`` with comments, literals and preprocessor lines replaced by spaces,
    newlines kept (so offsets and line numbers stay)."""
    return _C_TOKENS.sub(lambda m: re.sub(r"[^\n]", " ", m.group()), source)


def c_functions(source: str) -> list[tuple[str, int]]:
    """``(name, lines)`` of every function defined at file scope in C ``source``."""
    text = _blank_c(source)
    out: list[tuple[str, int]] = []
    depth, start, head = 0, 0, 0  # head: where the current file-scope declaration began
    for i, ch in enumerate(text):
        if ch == "{":
            if depth == 0:
                start = i
            depth += 1
        elif ch == "}":
            depth -= 1
            if depth == 0:
                decl = text[head:start].rstrip()
                name = re.search(r"(\w+)\s*\([^()]*(?:\([^()]*\)[^()]*)*\)$", decl)
                if name is not None:
                    first = text.count("\n", 0, head + name.start(1)) + 1
                    out.append((name.group(1), text.count("\n", 0, i) + 2 - first))
                head = i + 1
        elif ch == ";" and depth == 0:
            head = i + 1
    return out


def _sources(root: Path, dirs: tuple[str, ...], patterns: tuple[str, ...]) -> list[Path]:
    """Files under ``root/dirs`` matching ``patterns``, each once (symlinks resolved)."""
    found: dict[Path, Path] = {}
    for d in dirs:
        for pattern in patterns:
            for p in sorted((root / d).rglob(pattern)):
                found.setdefault(p.resolve(), p)
    return sorted(found.values())


def long_python_functions(root: Path, limit: int = PY_LIMIT) -> list[Long]:
    """Functions over ``limit`` lines in ``root``'s ``ftc_gym/`` and ``agents/``."""
    out = []
    for p in _sources(root, ("ftc_gym", "agents"), ("*.py",)):
        rel = str(p.relative_to(root))
        out += [Long(n, rel, k) for n, k in python_functions(p.read_text()) if k > limit]
    return sorted(out, key=lambda f: -f.lines)


def long_c_functions(root: Path, limit: int = C_LIMIT) -> list[Long]:
    """Functions over ``limit`` lines in ``root/ftc_gym/_core``'s C sources and headers."""
    out = []
    for p in _sources(root, ("ftc_gym/_core",), ("*.c", "*.h")):
        if p.name in C_GENERATED:
            continue
        rel = str(p.relative_to(root))
        out += [Long(n, rel, k) for n, k in c_functions(p.read_text()) if k > limit]
    return sorted(out, key=lambda f: -f.lines)


_PYX = "ftc_gym/_core/_ftc_core.pyx"
_DEF = re.compile(r"^([ \t]*)(?:cdef|cpdef|def)[ \t]+(?:[\w.*]+[ \t]+)*?(\w+)[ \t]*\(", re.M)
_CLASS = re.compile(r"^cdef class (\w+)|^class (\w+)", re.M)


def pyx_functions(text: str) -> dict[str, str]:
    """Every function of a Cython source by qualified name (``Class.method`` inside a
    class) with its body's text (up to the next definition at its indentation or less)."""
    heads = []
    for m in _DEF.finditer(text):
        heads.append((m.start(), len(m.group(1)), m.group(2)))
    classes = [(m.start(), m.group(1) or m.group(2)) for m in _CLASS.finditer(text)]
    out: dict[str, str] = {}
    for k, (start, indent, name) in enumerate(heads):
        end = len(text)
        for s2, ind2, _ in heads[k + 1 :]:
            if ind2 <= indent:
                end = s2
                break
        if indent:
            owner = [c for pos, c in classes if pos < start]
            name = f"{owner[-1]}.{name}" if owner else name
        else:
            later = [pos for pos, _ in classes if pos > start]
            end = min([end, *later])
        out[name] = text[start:end]
    return out


def _implementation(funcs: dict[str, str], name: str, seen: tuple[str, ...] = ()) -> str | None:
    """The function ``name`` reaches that calls ``_run(`` itself (following the module's
    other functions it calls), or None."""
    body = funcs.get(name, "")
    if re.search(r"\b_run\(", body.split("\n", 1)[-1]):
        return name
    for other in funcs:
        short = other.rsplit(".", 1)[-1]
        if other not in seen and other != name and "." not in other:
            if re.search(rf"\b{short}\(", body.split("\n", 1)[-1]):
                found = _implementation(funcs, other, (*seen, name))
                if found:
                    return found
    return None


def step_paths(root: Path) -> dict[str, list[str]]:
    """Per env, the distinct binding functions its steps run through (see the docstring)."""
    funcs = pyx_functions((root / _PYX).read_text())
    envs = {
        "single env": (
            ("ftc_gym/env.py", "ftc_gym/estimation/wrapper.py"),
            r"_stepper\.(\w+)\(",
            "Stepper",
        ),
        "vector env": (
            ("ftc_gym/vector.py", "ftc_gym/estimation/localization.py"),
            r"\.(step_actions)\(",
            None,
        ),
    }
    out: dict[str, list[str]] = {}
    for env, (files, pattern, owner) in envs.items():
        called = set()
        for f in files:
            called.update(re.findall(pattern, (root / f).read_text()))
        paths = set()
        for method in called:
            names = [n for n in funcs if n.rsplit(".", 1)[-1] == method]
            if owner is not None:
                names = [n for n in names if n.startswith(owner + ".")]
            for n in names:
                impl = _implementation(funcs, n)
                if impl:
                    paths.add(impl)
        out[env] = sorted(paths)
    return out


def info_builders(root: Path) -> list[str]:
    """``file:function`` of every function that makes a new ``info`` dict."""
    new_info = re.compile(r"\binfo\s*(?::\s*[\w\[\], ]+)?=\s*(?:\{|dict\(|_PyDict_NewPresized)")
    found = [
        f"{_PYX}:{n}"
        for n, body in pyx_functions((root / _PYX).read_text()).items()
        if new_info.search(body)
    ]
    for f in ("ftc_gym/env.py", "ftc_gym/vector.py", "ftc_gym/estimation/wrapper.py"):
        tree = ast.parse((root / f).read_text())
        for node in ast.walk(tree):
            if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
                src = ast.get_source_segment((root / f).read_text(), node) or ""
                if new_info.search(src):
                    found.append(f"{f}:{node.name}")
    return found


def readme_lines(root: Path) -> int:
    """Lines of ``root/README.md``."""
    return len((root / "README.md").read_text().splitlines())


def ruff_format_check(root: Path) -> tuple[bool, str]:
    """Whether ``ruff format --check .`` passes in ``root``, and ruff's last line."""
    ruff = Path(sys.executable).with_name("ruff")
    if not ruff.exists():
        return False, f"ruff not found at {ruff}"
    run = subprocess.run(
        [str(ruff), "format", "--check", "."], cwd=root, capture_output=True, text=True
    )
    lines = (run.stdout + run.stderr).strip().splitlines()
    return run.returncode == 0, lines[-1] if lines else f"exit code {run.returncode}"


def _verdict(ok: bool) -> str:
    return "PASS" if ok else "FAIL"


def _report_long(what: str, longs: list[Long], limit: int) -> bool:
    print(f"{what} over {limit} lines: {len(longs)} (target 0): {_verdict(not longs)}")
    for f in longs:
        print(f"  {f.lines:5d}  {f.file}  {f.name}")
    return not longs


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--root", type=Path, default=Path(__file__).resolve().parents[1])
    root = ap.parse_args(argv).root.resolve()
    print(f"house counts in {root}")
    results = {
        "python": _report_long("Python functions", long_python_functions(root), PY_LIMIT),
        "c": _report_long("C functions", long_c_functions(root), C_LIMIT),
    }
    paths = step_paths(root)
    for env, impl in paths.items():
        ok = len(impl) == 1
        results[env] = ok
        print(f"{env} step paths: {len(impl)} ({', '.join(impl)}) (target 1): {_verdict(ok)}")
    builders = info_builders(root)
    results["info"] = len(builders) == 1
    print(
        f"info builders: {len(builders)} ({', '.join(builders)}) (target 1): "
        f"{_verdict(results['info'])}"
    )
    n = readme_lines(root)
    results["readme"] = n <= README_LIMIT
    print(f"README.md: {n} lines (target <= {README_LIMIT}): {_verdict(results['readme'])}")
    ok, line = ruff_format_check(root)
    results["format"] = ok
    print(f"ruff format --check: {line}: {_verdict(ok)}")
    summary = "; ".join(f"{k}: {_verdict(v)}" for k, v in results.items())
    print(f"RESULT: {_verdict(all(results.values()))} -- {summary}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
