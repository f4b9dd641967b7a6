"""Cold start: a new Python process's import + make + reset + first step of
``FTCMecanum-v0`` against the same for ``CartPole-v1``.

What it measures, in one run: the wall time of a NEW Python process (``sys.executable
-c ...``, spawned by this script) that

1. imports ``gymnasium`` and the package (``import ftc_gym``; CartPole: gymnasium only),
2. makes the env: ``gymnasium.make("FTCMecanum-v0")`` (the default: EKF wrapper,
   estimate observation),
3. resets it (``reset(seed=0)``) and
4. takes its first step (constant action ``[0.3] * 4``),

then exits; against a new process doing the same with ``gymnasium.make("CartPole-v1")``
(action 0). The same for the vector envs: ``gymnasium.make_vec("FTCMecanum-v0",
num_envs=64, vectorization_mode="vector_entry_point")`` against ``gymnasium.make_vec(
"CartPole-v1", num_envs=64, vectorization_mode="vector_entry_point")``.

By default the caches start empty: every child gets a fresh temporary directory as
``NUMBA_CACHE_DIR`` (while ``ftc_gym`` ran numba kernels it kept their cache under it;
with the kernels C compiled at install there is no such cache and the variable is simply
irrelevant). With ``--warm`` the children inherit this process's environment (the user's
caches) and one untimed child per case fills them first. Python's own ``__pycache__``
files are kept in both modes (for CartPole alike; with ``PYTHONDONTWRITEBYTECODE`` set,
as the machine info shows, none are written for the package's own modules). This script
never imports numba or ftc_gym itself.

Method: the cases run interleaved (``CartPole, FTC, CartPole vec, FTC vec, CartPole,
...``) for ``--repeats`` rounds, so load from other processes hits all alike. The child
prints monotonic timestamps (``CLOCK_MONOTONIC``, one clock for all processes on Linux)
after each phase; the parent takes one before spawning and one when the child has
exited. Phases: ``startup`` (spawn to the child's first line: interpreter and ``site``
start-up), ``import``, ``make``, ``reset``, ``step`` (the first step: the first-call
checks and cache loading or compiling happen here), ``exit`` (interpreter teardown) and
``total`` (spawn to exit). Per case the median of each phase over the rounds (and the
minimum of the total); the ratio FTC / CartPole of the median totals (and of the minima).

Targets (issue "Core v2"): cold start <= 10x CartPole, for the single env and for the
64-robot vector env (each against its CartPole counterpart). PASS when both the median-
and the minimum-based ratio meet it. The exit code is 0 regardless: a benchmark, not a
test.

Run: ``.venv/bin/python benchmarks/bench_cold_start.py [--repeats R] [--warm]
[--cases single vector] [--json PATH]``.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass, field
from typing import Any

import _common  # noqa: I001  (this folder: python benchmarks/<script>.py)

TARGET_RATIO = 10.0
NUM_ENVS = 64
MARK = "COLDSTART "
PHASES = ("startup", "import", "make", "reset", "step", "exit", "total")

# The child: timestamps after each phase, printed as one JSON line at the end.
CHILD = r"""
import sys, time
try:
    _clock = time.CLOCK_MONOTONIC
    def now(): return time.clock_gettime(_clock)
except AttributeError:
    now = time.time
t = {"start": now()}
kind, env_id, n = sys.argv[1], sys.argv[2], int(sys.argv[3])
import gymnasium as gym
t["import_gymnasium"] = now()
if env_id.startswith("FTC"):
    import ftc_gym
t["import"] = now()
import numpy as np
if kind == "single":
    env = gym.make(env_id)
    act = 0 if env_id.startswith("CartPole") else np.full(4, 0.3, np.float32)
else:
    env = gym.make_vec(env_id, num_envs=n, vectorization_mode="vector_entry_point")
    act = (np.zeros(n, np.int64) if env_id.startswith("CartPole")
           else np.full((n, 4), 0.3, np.float32))
t["make"] = now()
env.reset(seed=0)
t["reset"] = now()
env.step(act)
t["step"] = now()
import json
print("COLDSTART " + json.dumps(t), flush=True)
"""


def now() -> float:
    """The clock the child uses (``CLOCK_MONOTONIC`` is system-wide on Linux)."""
    try:
        return time.clock_gettime(time.CLOCK_MONOTONIC)
    except AttributeError:  # not on every platform
        return time.time()


@dataclass
class Case:
    """One kind of child process."""

    label: str
    kind: str  # "single" | "vector"
    env_id: str
    baseline: str | None = None  # label of the CartPole case it is compared with
    runs: list[dict[str, float]] = field(default_factory=list)  # phase -> seconds
    errors: list[str] = field(default_factory=list)

    def median(self, phase: str) -> float:
        return statistics.median(r[phase] for r in self.runs)

    def minimum(self, phase: str) -> float:
        return min(r[phase] for r in self.runs)


def make_cases(kinds: list[str]) -> list[Case]:
    cases = []
    if "single" in kinds:
        cases.append(Case("CartPole-v1", "single", "CartPole-v1"))
        cases.append(Case("FTCMecanum-v0", "single", "FTCMecanum-v0", "CartPole-v1"))
    if "vector" in kinds:
        cp = f"CartPole-v1 vec{NUM_ENVS}"
        cases.append(Case(cp, "vector", "CartPole-v1"))
        cases.append(Case(f"FTCMecanum-v0 vec{NUM_ENVS}", "vector", "FTCMecanum-v0", cp))
    return cases


def run_child(case: Case, cold: bool, timeout: float) -> dict[str, float]:
    """Spawn one child for ``case``; its phases in seconds. Raises RuntimeError."""
    env = dict(os.environ)
    tmp = tempfile.mkdtemp(prefix="ftc_cold_cache_") if cold else None
    if tmp is not None:
        env["NUMBA_CACHE_DIR"] = tmp
    cmd = [sys.executable, "-c", CHILD, case.kind, case.env_id, str(NUM_ENVS)]
    try:
        t0 = now()
        p = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=timeout)
        t1 = now()
    except subprocess.TimeoutExpired:
        raise RuntimeError(f"timed out after {timeout:.0f} s") from None
    finally:
        if tmp is not None:
            shutil.rmtree(tmp, ignore_errors=True)
    lines = [ln for ln in p.stdout.splitlines() if ln.startswith(MARK)]
    if p.returncode != 0 or not lines:
        tail = " | ".join(p.stderr.strip().splitlines()[-3:])
        raise RuntimeError(f"exit code {p.returncode}: {tail}")
    t = json.loads(lines[-1][len(MARK) :])
    return {
        "startup": t["start"] - t0,
        "import": t["import"] - t["start"],
        "import_gymnasium": t["import_gymnasium"] - t["start"],
        "make": t["make"] - t["import"],
        "reset": t["reset"] - t["make"],
        "step": t["step"] - t["reset"],
        "exit": t1 - t["step"],
        "total": t1 - t0,
    }


def machine_info() -> dict[str, Any]:
    """Interpreter, library versions (read from the installed metadata: nothing is
    imported) and CPU facts of this run."""
    # PYTHONDONTWRITEBYTECODE set: no __pycache__ is written, so an editable install's
    # modules are compiled from source by every child (CartPole's came with .pyc files)
    return _common.machine_info(
        "numpy",
        "numba",
        "gymnasium",
        "ftc_gym",
        PYTHONDONTWRITEBYTECODE=os.environ.get("PYTHONDONTWRITEBYTECODE", ""),
    )


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument(
        "--repeats", type=int, default=3, help="interleaved rounds (each spawns one child per case)"
    )
    p.add_argument(
        "--warm",
        action="store_true",
        help="keep the caches (inherit NUMBA_CACHE_DIR; one untimed child "
        "per case fills them first)",
    )
    p.add_argument(
        "--cases",
        nargs="+",
        choices=("single", "vector"),
        default=["single", "vector"],
        help="which pairs to run",
    )
    p.add_argument("--timeout", type=float, default=1800.0, help="seconds per child")
    p.add_argument("--json", default=None, metavar="PATH", help="also write JSON to PATH")
    args = p.parse_args(argv)
    if args.repeats < 1 or args.timeout <= 0:
        p.error("--repeats >= 1, --timeout > 0")
    return args


def main(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    cold = not args.warm
    info = machine_info()
    _common.print_machine(info)
    caches = (
        "empty (a fresh NUMBA_CACHE_DIR per child)"
        if cold
        else "warm (inherited; filled by one untimed child per case)"
    )
    print(f"settings: repeats={args.repeats} caches={caches} order=interleaved")
    cases = make_cases(args.cases)
    t_start = now()
    if not cold:
        for c in cases:
            try:
                run_child(c, False, args.timeout)
            except RuntimeError as e:
                c.errors.append(f"warm-up: {e}")
    for r in range(args.repeats):
        for c in cases:
            try:
                ph = run_child(c, cold, args.timeout)
            except RuntimeError as e:
                c.errors.append(str(e))
                print(f"  round {r + 1}: {c.label}: FAILED ({e})", flush=True)
                continue
            c.runs.append(ph)
            print(
                f"  round {r + 1}: {c.label:<22} total {ph['total']:7.3f} s "
                f"(first step {ph['step']:7.3f} s)",
                flush=True,
            )
    print(f"(all rounds: {now() - t_start:.1f} s)")

    print()
    head = f"{'case':<22} " + " ".join(f"{p:>8}" for p in PHASES) + f" {'min total':>10}"
    print(
        f"median seconds per phase over {args.repeats} rounds "
        f"(caches {'empty' if cold else 'warm'}):"
    )
    print(head)
    print("-" * len(head))
    for c in cases:
        if not c.runs:
            print(f"{c.label:<22} (no successful run)")
            continue
        print(
            f"{c.label:<22} "
            + " ".join(f"{c.median(p):>8.3f}" for p in PHASES)
            + f" {c.minimum('total'):>10.3f}"
        )
    print()
    print("import split (median s): gymnasium / the rest (the package)")
    for c in cases:
        if c.runs:
            g = c.median("import_gymnasium")
            print(f"  {c.label:<22} {g:.3f} / {c.median('import') - g:.3f}")
    print()
    print("per-round totals (s, in measured order):")
    for c in cases:
        print(f"  {c.label:<22} " + " ".join(f"{r['total']:7.3f}" for r in c.runs))
    for c in cases:
        for e in c.errors:
            print(f"  error: {c.label}: {e}")

    by = {c.label: c for c in cases}
    verdicts = []
    results = []
    print()
    print(
        f"target: cold start <= {TARGET_RATIO:.0f}x CartPole "
        f"(measured with caches {'empty' if cold else 'warm'})"
    )
    for c in cases:
        if c.baseline is None:
            continue
        b = by[c.baseline]
        if not c.runs or not b.runs:
            verdicts.append(f"{c.label}: FAIL (no run)")
            results.append({"case": c.label, "pass": False})
            continue
        rm = c.median("total") / b.median("total")
        rn = c.minimum("total") / b.minimum("total")
        ok = rm <= TARGET_RATIO and rn <= TARGET_RATIO
        word = "PASS" if ok else "FAIL"
        phases = ", ".join(f"{p} {c.median(p) - b.median(p):+.3f}" for p in PHASES[:-1])
        print(
            f"  {c.label:<22} {c.median('total'):.3f} s vs {b.median('total'):.3f} s: "
            f"{rm:.2f}x (median) / {rn:.2f}x (min): {word}"
        )
        print(f"  {'':<22} difference per phase (s): {phases}")
        verdicts.append(f"{c.label} {rm:.2f}x / {rn:.2f}x <= {TARGET_RATIO:.0f}x: {word}")
        results.append(
            {"case": c.label, "baseline": b.label, "ratio_median": rm, "ratio_min": rn, "pass": ok}
        )
    overall = bool(results) and all(r["pass"] for r in results)
    print()
    print(f"RESULT: {'PASS' if overall else 'FAIL'} -- " + "; ".join(verdicts))
    if args.json:
        out = {
            "machine": info,
            "settings": {**vars(args), "caches": "warm" if args.warm else "empty"},
            "cases": [
                {
                    "label": c.label,
                    "kind": c.kind,
                    "env_id": c.env_id,
                    "runs": c.runs,
                    "errors": c.errors,
                }
                for c in cases
            ],
            "results": results,
            "pass": overall,
        }
        _common.write_json(args.json, out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
