"""Wall time of ``ftc-gym reproduce`` against a paper-style simulation loop.

What it measures, in one run:

0. first, untimed for the verdict, ``reproduce --quick --no-figures``, as a user's first
   run (the C core is compiled at install: nothing is compiled here); its wall time is
   printed as the "cold start";
1. ``ftc-gym reproduce`` with the defaults (100 trials per mode, figures on, all cores),
   as a user runs it: a fresh ``python -m ftc_gym.cli reproduce --out TMP --no-progress``
   subprocess, so interpreter start-up and imports are counted;
2. the same with ``--no-figures`` (the two tables only);
3. per run: the number of episodes (rows of ``trials.csv``), the simulated time (sum of
   its ``time_s``), the wall time per episode and per 15 s of simulated time;
4. the baseline: :func:`paper_style_baseline.run_episode` (a loop in the style of the
   authors' code, see that file), median of 3 episodes of 15 s, in this process after
   the subprocesses finished; and the ratios baseline / ours.

An episode of ``reproduce`` is not always 15 s: accuracy-path episodes end at the goal
(~12.6 s), the figure runs add 120 s cycle episodes and the filter-period sweep. So the
ratio is given both per episode and per 15 s of simulated time.
Our per-episode time is wall time over all episodes, on all cores; the baseline's is one
episode on one core, as the authors' code ran.

Target: the whole default run under 30 s on this 2-core machine; the last line says
``RESULT: PASS`` or ``FAIL``. ``--quick`` passes ``--quick`` through (a fast check; the
target is for the full run). ``--no-warmup`` skips step 0. ``--json [PATH]`` writes the
numbers as JSON to PATH (or to stdout when no PATH is given). The exit code is 0
regardless: this is a benchmark, not a test.

Run: ``.venv/bin/python benchmarks/bench_reproduce.py [--quick] [--no-warmup] [--json [PATH]]``.
"""

from __future__ import annotations

import argparse
import csv
import json
import os
import platform
import statistics
import sys
import tempfile
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import _common  # (this folder: python benchmarks/<script>.py)

sys.path.insert(0, str(Path(__file__).resolve().parent))
import paper_style_baseline  # noqa: E402

TARGET_S = 30.0
EPISODE_S = 15.0


def time_reproduce(extra: Sequence[str]) -> dict[str, Any]:
    """Run ``ftc-gym reproduce`` in a subprocess; wall time and what trials.csv holds."""
    with tempfile.TemporaryDirectory(prefix="bench_reproduce_") as tmp:
        wall, stdout = _common.time_reproduce_cli(tmp, extra)
        with open(Path(tmp) / "trials.csv", newline="") as fh:
            rows = list(csv.DictReader(fh))
        pngs = sorted(p.name for p in Path(tmp).glob("*.png"))
    sim_s = sum(float(r["time_s"]) for r in rows)
    kinds: dict[str, int] = {}
    for r in rows:
        kinds[r["experiment"]] = kinds.get(r["experiment"], 0) + 1
    return {
        "args": " ".join(extra) or "(defaults)",
        "wall_s": wall,
        "episodes": len(rows),
        "episodes_by_experiment": kinds,
        "simulated_s": sim_s,
        "s_per_episode": wall / len(rows),
        "s_per_15s_simulated": wall / sim_s * EPISODE_S,
        "figures": pngs,
        "stdout": stdout.strip(),
    }


def parse_args(argv: Sequence[str] | None = None) -> argparse.Namespace:
    """``--quick`` (pass ``--quick`` through), ``--no-warmup`` and ``--json [PATH]``."""
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--quick", action="store_true", help="pass --quick to reproduce (fast check)")
    p.add_argument(
        "--no-warmup",
        action="store_true",
        help="no untimed cache-filling run first (measure a possibly cold start)",
    )
    p.add_argument(
        "--json",
        nargs="?",
        const="-",
        default=None,
        metavar="PATH",
        help="write the results as JSON to PATH (stdout without PATH)",
    )
    return p.parse_args(argv)


def main(argv: Sequence[str] | None = None) -> int:
    args = parse_args(argv)
    quick = ["--quick"] if args.quick else []
    log = sys.stderr if args.json == "-" else sys.stdout
    print(
        f"python {platform.python_version()}, {os.cpu_count()} CPUs, "
        f"load average {os.getloadavg()[0]:.2f}",
        file=log,
    )
    warm = None
    if not args.no_warmup:
        warm = time_reproduce(["--quick", "--no-figures"])
        print(
            f"cold start (untimed warm-up, reproduce --quick --no-figures): {warm['wall_s']:.1f} s",
            file=log,
        )
    runs = [time_reproduce(quick), time_reproduce([*quick, "--no-figures"])]
    base = [paper_style_baseline.run_episode(seed) for seed in range(3)]
    base_ep = statistics.median(base)
    print("", file=log)
    print(
        "| ftc-gym reproduce | wall (s) | episodes | simulated (s) | s / episode | "
        "s / 15 s simulated | baseline / ours (episode) | baseline / ours (15 s) |",
        file=log,
    )
    print("| --- | --- | --- | --- | --- | --- | --- | --- |", file=log)
    for r in runs:
        r["speedup_per_episode"] = base_ep / r["s_per_episode"]
        r["speedup_per_15s"] = base_ep / r["s_per_15s_simulated"]
        print(
            f"| {r['args']} | {r['wall_s']:.1f} | {r['episodes']} | {r['simulated_s']:.0f} | "
            f"{r['s_per_episode'] * 1e3:.1f} ms | {r['s_per_15s_simulated'] * 1e3:.1f} ms | "
            f"{r['speedup_per_episode']:.0f}x | {r['speedup_per_15s']:.0f}x |",
            file=log,
        )
    print("", file=log)
    for r in runs:
        print(
            f"{r['args']}: episodes by experiment {r['episodes_by_experiment']}, "
            f"{len(r['figures'])} figures",
            file=log,
        )
    print(
        f"paper-style baseline: {base_ep:.3f} s per 15 s episode (median of "
        f"{', '.join(f'{t:.3f}' for t in base)}; one core)",
        file=log,
    )
    wall = runs[0]["wall_s"]
    ok = wall < TARGET_S
    note = " (a --quick run; the target is for the full default run)" if args.quick else ""
    verdict = (
        f"RESULT: {'PASS' if ok else 'FAIL'} -- default reproduce {wall:.1f} s "
        f"{'<' if ok else '>='} {TARGET_S:.0f} s{note}"
    )
    print(verdict, file=log)
    if args.json is not None:
        out = {
            "runs": runs,
            "baseline_s_per_episode": base_ep,
            "baseline_samples_s": base,
            "warmup_s": None if warm is None else warm["wall_s"],
            "target_s": TARGET_S,
            "pass": ok,
            "quick": args.quick,
            "cpus": os.cpu_count(),
            "python": platform.python_version(),
        }
        text = json.dumps(out, indent=2)
        if args.json == "-":
            print(text)
        else:
            Path(args.json).write_text(text)
            print(f"wrote {args.json}", file=log)
    return 0


if __name__ == "__main__":
    sys.exit(main())
