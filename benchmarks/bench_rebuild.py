"""Rebuild time of the C extension ``ftc_gym._ftc_core`` after an edit of one kernel.

What it measures, in a copy of the repository (the files ``git ls-files`` lists, as they
are in the working tree, copied to a temporary directory; the source tree and the
running environment are never touched):

1. ``first build``: ``python setup.py build_ext --inplace`` in the fresh copy (cythonize
   ``_ftc_core.pyx`` to the generated ``_ftc_core.c``, 43-52k lines, compile every
   source, link);
2. ``no-op``: the same again with nothing changed (setup.py's fixed cost: importing
   setuptools and Cython, the dependency checks);
3. ``edit``: ``touch ftc_gym/_core/ekf.c`` (an edit of one kernel), then ``python setup.py
   build_ext --inplace``, timed, ``--repeats`` times (median, min) -- **the target**;
4. ``pip``: the same edit, then ``pip install --no-build-isolation --no-deps -e .``,
   timed, into a throw-away venv (``--without-pip``; it sees this interpreter's
   site-packages, for setuptools, Cython and pip, through a ``.pth`` file; ``-I``, so pip
   never uninstalls anything outside it); a first untimed install builds once
   (``--no-pip`` skips this part);
5. ``per source``: every compile command setuptools ran in the first build (taken from its
   log, so with exactly its flags: ``-O3`` and Python's ``CFLAGS``, which include ``-g``)
   is re-run alone, timed (``--file-repeats``, min), and so is the link; the binding
   ``_ftc_core.c`` also with ``-g0`` and with ``-O1`` / ``-O0`` (the last flag wins), to
   show what its flags cost.

From the build logs: which sources each rebuild recompiled (setuptools' ``build_ext``
checks one date for the whole extension: if any source or ``depends`` file is newer than
the ``.so``, it recompiles every source of the extension) and whether cythonize ran.
The split of the edit rebuild: setup.py's fixed cost (the no-op time), the recompiled
sources (their isolated compile times, one after another as setuptools runs them), the
link, and the rest; the part that dominates is named.

Target (issue "Core v2"): an edit of one kernel rebuilds in <= 20 s (``build_ext
--inplace``; the ``pip install -e .`` figure is judged against the same). PASS when both
the median and the min meet it. The exit code is 0 regardless: a benchmark, not a test.

Needs Cython (``>=3.0``), setuptools (``>=77``) and wheel importable by this interpreter
(``.venv/bin/pip install "Cython>=3.0" wheel``: a plain ``pip install -e .`` builds in an
isolated environment and leaves none of them in ``.venv``), and a C compiler.

Run: ``.venv/bin/python benchmarks/bench_rebuild.py [--repeats R] [--file-repeats K]
[--no-pip] [--keep] [--json PATH]``.
"""

from __future__ import annotations

import argparse
import os
import re
import shlex
import shutil
import statistics
import subprocess
import sys
import sysconfig
import tempfile
import time
from dataclasses import dataclass, field
from importlib import util
from pathlib import Path
from typing import Any

import _common  # noqa: I001  (this folder: python benchmarks/<script>.py)

TARGET_S = 20.0
EDITED = "ftc_gym/_core/ekf.c"
BINDING = "ftc_gym/_core/_ftc_core.c"
ROOT = Path(__file__).resolve().parent.parent
# what a git-less copy leaves out (build products, caches, environments)
IGNORE = shutil.ignore_patterns(
    ".git",
    ".venv",
    "build",
    "dist",
    "*.egg-info",
    "__pycache__",
    "*.so",
    "_ftc_core.c",
    "results",
    "runs",
    ".*_cache",
)


@dataclass
class Build:
    """One timed build command and what its log says it did."""

    label: str
    seconds: float
    returncode: int
    compiled: list[str] = field(default_factory=list)  # sources compiled, in order
    compile_cmds: list[list[str]] = field(default_factory=list)
    link_cmd: list[str] | None = None
    cythonized: bool = False
    tail: str = ""

    @property
    def objects_in(self) -> str:
        """Where the objects went (the folder of the first ``-o``): a persistent
        ``build/temp.*`` can be reused by a later build, a fresh temporary one cannot."""
        if not self.compile_cmds:
            return ""
        return str(Path(_after(self.compile_cmds[0], "-o")).parent)


def copy_repo(dst: Path) -> str:
    """Copy the repository's tracked files (working-tree contents) to ``dst``."""
    try:
        out = subprocess.run(
            ["git", "-C", str(ROOT), "ls-files", "-z"], check=True, capture_output=True
        ).stdout
        files = [f for f in out.decode().split("\0") if f]
    except (OSError, subprocess.CalledProcessError):
        files = []
    if not files:
        shutil.copytree(ROOT, dst, ignore=IGNORE, dirs_exist_ok=True)
        return "copytree (no git)"
    for f in files:
        src = ROOT / f
        if not src.is_file():  # deleted in the working tree
            continue
        (dst / f).parent.mkdir(parents=True, exist_ok=True)
        shutil.copy2(src, dst / f)
    return f"git ls-files ({len(files)} files)"


def _split(line: str) -> list[str]:
    try:
        return shlex.split(line)
    except ValueError:
        return line.split()


def parse_log(text: str) -> tuple[list[list[str]], list[str] | None, bool]:
    """The compile commands (``... -c SRC -o OBJ``), the link command (``-shared``) and
    whether cythonize ran, from a setuptools (or pip ``-v``) build log."""
    compiles: list[list[str]] = []
    link = None
    cythonized = bool(re.search(r"Compiling \S+\.pyx because", text)) or "Cythonizing" in text
    for raw in text.splitlines():
        line = raw.strip()
        if not line or line.startswith(("running ", "copying ", "creating ")):
            continue
        args = _split(line)
        if not args or not re.search(r"(^|/|-)(gcc|cc|clang|icx|c\+\+|g\+\+)(-[\d.]+)?$", args[0]):
            continue
        if "-c" in args and "-o" in args:
            compiles.append(args)
        elif "-shared" in args and "-o" in args:
            link = args
    return compiles, link, cythonized


def _after(args: list[str], flag: str) -> str:
    return args[args.index(flag) + 1]


def run_build(label: str, cmd: list[str], cwd: Path, env: dict[str, str] | None = None) -> Build:
    t0 = time.perf_counter()
    p = subprocess.run(cmd, cwd=cwd, env=env, capture_output=True, text=True)
    dt = time.perf_counter() - t0
    text = p.stdout + "\n" + p.stderr
    compiles, link, cyth = parse_log(text)
    b = Build(label, dt, p.returncode, [_after(c, "-c") for c in compiles], compiles, link, cyth)
    if p.returncode != 0:
        b.tail = " | ".join(text.strip().splitlines()[-6:])
    return b


def touch(path: Path, newer_than: Path | None) -> None:
    """Set ``path``'s mtime to now (and strictly after ``newer_than``'s)."""
    t = time.time()
    if newer_than is not None and newer_than.exists():
        t = max(t, newer_than.stat().st_mtime + 1.0)
    os.utime(path, (t, t))


def extension_file(tree: Path) -> Path | None:
    found = sorted(tree.glob("ftc_gym/_ftc_core*.so")) + sorted(tree.glob("ftc_gym/_ftc_core*.pyd"))
    return found[0] if found else None


def time_command(args: list[str], cwd: Path, out: Path, repeats: int) -> float | None:
    """Min wall time (s) of ``args`` with its ``-o`` pointed at ``out``; None on failure."""
    cmd = list(args)
    cmd[cmd.index("-o") + 1] = str(out)
    best = None
    for _ in range(repeats):
        t0 = time.perf_counter()
        p = subprocess.run(cmd, cwd=cwd, capture_output=True)
        dt = time.perf_counter() - t0
        if p.returncode != 0:
            return None
        best = dt if best is None else min(best, dt)
    return best


def make_pip_venv(where: Path) -> Path:
    """A venv without pip that sees this interpreter's site-packages (a ``.pth``): pip,
    setuptools and Cython come from there, installs go into the venv."""
    subprocess.run([sys.executable, "-m", "venv", "--without-pip", str(where)], check=True)
    py = where / ("Scripts/python.exe" if os.name == "nt" else "bin/python")
    site = subprocess.run(
        [str(py), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
        check=True,
        capture_output=True,
        text=True,
    ).stdout.strip()
    paths = {sysconfig.get_paths()["purelib"], sysconfig.get_paths()["platlib"]}
    Path(site, "_bench_rebuild_parent.pth").write_text("\n".join(sorted(paths)) + "\n")
    return py


def machine_info() -> dict[str, Any]:
    """Interpreter, build tools and compiler of this run."""
    try:
        cc = subprocess.run(
            [sysconfig.get_config_var("CC").split()[0], "--version"], capture_output=True, text=True
        ).stdout.splitlines()[0]
    except (OSError, IndexError, AttributeError):
        cc = "?"
    return _common.machine_info(
        "setuptools",
        "Cython",
        "pip",
        compiler=cc,
        **{
            "CC (sysconfig)": sysconfig.get_config_var("CC"),
            "CFLAGS (sysconfig)": sysconfig.get_config_var("CFLAGS"),
            "CC / CFLAGS (environment)": f"{os.environ.get('CC')} / {os.environ.get('CFLAGS')}",
        },
    )


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--repeats", type=int, default=3, help="timed edit rebuilds (each kind)")
    p.add_argument(
        "--file-repeats", type=int, default=2, help="runs of each isolated compile command (min)"
    )
    p.add_argument("--no-pip", action="store_true", help="skip the pip install -e . part")
    p.add_argument("--keep", action="store_true", help="keep the temporary copy")
    p.add_argument("--json", default=None, metavar="PATH", help="also write JSON to PATH")
    args = p.parse_args(argv)
    if args.repeats < 1 or args.file_repeats < 1:
        p.error("--repeats and --file-repeats must be >= 1")
    return args


def verdict(label: str, times: list[float]) -> tuple[bool, str]:
    if not times:
        return False, f"{label}: FAIL (no successful run)"
    med, mn = statistics.median(times), min(times)
    ok = med <= TARGET_S and mn <= TARGET_S
    return ok, (
        f"{label} {med:.1f} s (median) / {mn:.1f} s (min) <= {TARGET_S:.0f} s: "
        f"{'PASS' if ok else 'FAIL'}"
    )


def main(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    info = machine_info()
    print("machine:")
    for k, v in info.items():
        print(f"  {k:<26} {v}")
    missing = [m for m in ("Cython", "setuptools", "wheel") if util.find_spec(m) is None]
    if missing:
        print(
            f"\nRESULT: FAIL -- not measured: {', '.join(missing)} not importable by "
            f'{sys.executable} (pip install "Cython>=3.0" wheel)'
        )
        return 0
    tmp = Path(tempfile.mkdtemp(prefix="ftc_rebuild_"))
    tree = tmp / "repo"
    tree.mkdir()
    out: dict[str, Any] = {"machine": info, "settings": vars(args)}
    try:
        how = copy_repo(tree)
        print(
            f"settings: repeats={args.repeats} file-repeats={args.file_repeats} "
            f"edit=touch {EDITED}; copy: {how} -> {tree}"
        )
        build_cmd = [sys.executable, "setup.py", "build_ext", "--inplace"]
        builds: list[Build] = []

        def step(label: str, cmd: list[str], env: dict[str, str] | None = None) -> Build:
            b = run_build(label, cmd, tree, env)
            builds.append(b)
            what = f"{len(b.compiled)} source(s) compiled" + (
                ", cythonized" if b.cythonized else ""
            )
            status = "" if b.returncode == 0 else f"  FAILED (exit {b.returncode}): {b.tail}"
            where = f" (objects in {b.objects_in})" if b.objects_in else ""
            print(f"  {label:<34} {b.seconds:7.2f} s  {what}{where}{status}", flush=True)
            return b

        first = step("first build (build_ext --inplace)", build_cmd)
        if first.returncode != 0:
            print("\nRESULT: FAIL -- the first build failed")
            return 0
        noop = step("no-op (build_ext --inplace)", build_cmd)
        edits: list[Build] = []
        for r in range(args.repeats):
            touch(tree / EDITED, extension_file(tree))
            edits.append(step(f"edit {r + 1}: touch ekf.c, build_ext", build_cmd))
        pips: list[Build] = []
        if not args.no_pip:
            py = make_pip_venv(tmp / "venv")
            pip_cmd = [
                str(py),
                "-m",
                "pip",
                "install",
                "-v",
                "--no-build-isolation",
                "--no-deps",
                "-I",
                "--disable-pip-version-check",
                "-e",
                ".",
            ]
            env = dict(os.environ, PIP_NO_INPUT="1")
            pfirst = step("pip: first install -e . (untimed)", pip_cmd, env)
            if pfirst.returncode == 0:
                for r in range(args.repeats):
                    touch(tree / EDITED, extension_file(tree))
                    pips.append(step(f"pip {r + 1}: touch ekf.c, install -e .", pip_cmd, env))

        # -- isolated compile commands (setuptools' own, from the first build's log)
        objs = tmp / "objs"
        objs.mkdir()
        per_file: dict[str, float | None] = {}
        print()
        print(f"per source, its setuptools compile command alone (min of {args.file_repeats}):")
        for c in first.compile_cmds:
            src = _after(c, "-c")
            dt = time_command(c, tree, objs / (Path(src).stem + ".o"), args.file_repeats)
            per_file[src] = dt
            lines = sum(1 for _ in open(tree / src, "rb")) if (tree / src).exists() else 0
            shown = "failed" if dt is None else f"{dt:7.2f} s"
            print(f"  {src:<32} {lines:>7} lines  {shown}", flush=True)
        variants: dict[str, float | None] = {}
        bind = next((c for c in first.compile_cmds if _after(c, "-c").endswith(BINDING)), None)
        if bind is not None:
            for name, extra in (
                ("-g0 (no debug info)", ["-g0"]),
                ("-O1", ["-O1"]),
                ("-O1 -g0", ["-O1", "-g0"]),
                ("-O0", ["-O0"]),
            ):
                dt = time_command(bind + extra, tree, objs / "variant.o", 1)
                variants[name] = dt
                print(
                    f"  {BINDING} with {name:<20} " + ("failed" if dt is None else f"{dt:7.2f} s"),
                    flush=True,
                )
        link_s = None
        if first.link_cmd is not None:
            link_s = time_command(first.link_cmd, tree, objs / "link.so", args.file_repeats)
            print(
                f"  {'link (-shared)':<32} {'':>13}  "
                + ("failed" if link_s is None else f"{link_s:7.2f} s")
            )

        # -- the split of the edit rebuild
        ok_edits = [b for b in edits if b.returncode == 0]
        et = [b.seconds for b in ok_edits]
        pt = [b.seconds for b in pips if b.returncode == 0]
        print()
        if ok_edits:
            e = ok_edits[-1]
            recompiled = e.compiled
            n_all = len(first.compiled)
            print(
                f"edit of {EDITED}: build_ext recompiled {len(recompiled)} of {n_all} "
                f"sources"
                + (" (every source of the extension)" if len(recompiled) == n_all else "")
                + f"; cythonize {'ran' if e.cythonized else 'skipped'}"
            )
            med = statistics.median(et)
            parts = [("setup.py fixed cost (the no-op rebuild)", noop.seconds)]
            for src in recompiled:
                dt = next((v for k, v in per_file.items() if k == src), None)
                if dt is not None:
                    parts.append((f"compile {src}", dt))
            if link_s is not None:
                parts.append(("link", link_s))
            rest = med - sum(v for _, v in parts)
            print(f"split of the median edit rebuild, {med:.2f} s (isolated timings):")
            for name, v in parts:
                print(f"  {name:<44} {v:7.2f} s  {v / med * 100:5.1f}%")
            print(f"  {'rest (measured - parts)':<44} {rest:7.2f} s  {rest / med * 100:5.1f}%")
            top = max(parts, key=lambda kv: kv[1])
            print(f"dominant part: {top[0]} ({top[1]:.2f} s of {med:.2f} s)")
            bkey = None if bind is None else _after(bind, "-c")
            kernels = sum(v for k, v in per_file.items() if v is not None and k != bkey)
            bv = per_file.get(bkey) if bkey is not None else None
            if bv is not None:
                print(
                    f"  the binding {BINDING}: {bv:.2f} s; all other sources together: "
                    f"{kernels:.2f} s"
                )
            edited = next((v for k, v in per_file.items() if k.endswith(EDITED)), None)
            if edited is not None and link_s is not None:
                proj = noop.seconds + edited + link_s
                print(
                    f"projection, if only the edited source were recompiled (per-object "
                    f"dates, e.g. the kernels in their own objects / static library): "
                    f"{noop.seconds:.2f} + {edited:.2f} + {link_s:.2f} (link) = "
                    f"{proj:.2f} s"
                )
                out["projected_per_object_s"] = proj
        if pips:
            good = [b for b in pips if b.returncode == 0]
            if good:
                last = good[-1]
                print(
                    f"pip install -e . after the edit: recompiled {len(last.compiled)} "
                    f"source(s); cythonize {'ran' if last.cythonized else 'skipped'}"
                )

        print()
        print(f"target: an edit of one kernel rebuilds in <= {TARGET_S:.0f} s")
        ok1, v1 = verdict("build_ext --inplace", et)
        print(f"  {v1}")
        verdicts, ok = [v1], ok1
        if not args.no_pip:
            ok2, v2 = verdict("pip install --no-build-isolation -e .", pt)
            print(f"  {v2}")
            verdicts.append(v2)
            ok = ok and ok2
        print()
        print(f"RESULT: {'PASS' if ok else 'FAIL'} -- " + "; ".join(verdicts))
        out.update(
            {
                "builds": [
                    {
                        "label": b.label,
                        "seconds": b.seconds,
                        "returncode": b.returncode,
                        "compiled": b.compiled,
                        "cythonized": b.cythonized,
                    }
                    for b in builds
                ],
                "per_source_compile_s": per_file,
                "binding_variants_s": variants,
                "link_s": link_s,
                "edit_build_ext_s": et,
                "edit_pip_s": pt,
                "pass": ok,
            }
        )
    finally:
        if args.keep:
            print(f"kept {tmp}")
        else:
            shutil.rmtree(tmp, ignore_errors=True)
    if args.json:
        _common.write_json(args.json, out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
