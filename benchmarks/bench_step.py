"""Per-step wall time of ``FTCMecanum-v0`` against Gymnasium's ``CartPole-v1``.

What it measures, in one run, in microseconds per ``env.step`` call (resets on episode end
are included in the timed loop, as in a real rollout):

1. ``gymnasium.make("CartPole-v1")``, alternating actions 0/1 (the baseline);
2. ``gymnasium.make("FTCMecanum-v0", observation="raw")``: the bare simulator (10 true
   sub-steps of 1 ms + encoders + camera), constant action ``[0.3, 0.3, 0.3, 0.3]``;
3. ``gymnasium.make("FTCMecanum-v0")``: the default, the EKF wrapper with the estimate
   observation, same action;
4. ``gymnasium.make("FTCMecanum-v0", observation="truth")``: the wrapper with the oracle
   observation (for information; no target).

Method: every env is built through ``gymnasium.make`` (so it carries the same standard
wrappers a user gets), seeded, and warmed up first (first-call checks and cache loading
are excluded). Then the envs are measured round-robin,
``A B C D A B C D ...``, for ``--repeats`` rounds of ``--steps`` steps each, so that load
from other processes on a shared machine hits all envs alike. Per env the median and
the minimum over the rounds are reported, with the ratios to CartPole (median / median
and min / min).

Targets (issue "Core v2"): raw env <= 0.5x CartPole, EKF env (default) <= 0.8x
CartPole. The verdict line says PASS for a target when both the median-based and
the min-based ratio meet it. The exit code is 0 regardless: this is a benchmark, not a
test.

Run: ``.venv/bin/python benchmarks/bench_step.py [--steps N] [--repeats R] [--json PATH]``.
"""

from __future__ import annotations

import argparse
import gc
import platform
import statistics
import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import _common  # noqa: I001  (this folder: python benchmarks/<script>.py)
import gymnasium as gym
import numpy as np

import ftc_gym  # noqa: F401  (registers FTCMecanum-v0)

FTC_ACTION = np.array([0.3, 0.3, 0.3, 0.3], np.float32)


@dataclass
class Case:
    """One env under test: how to build it, the actions it cycles through, its target."""

    label: str
    env_id: str
    kwargs: dict[str, Any]
    actions: Sequence[Any]
    target: float | None = None
    env: gym.Env | None = None
    samples_us: list[float] = field(default_factory=list)
    episodes: int = 0


def make_cases() -> list[Case]:
    """The four envs of the benchmark, CartPole (the baseline) first."""
    return [
        Case("CartPole-v1", "CartPole-v1", {}, (0, 1)),
        Case("FTCMecanum-v0 raw", "FTCMecanum-v0", {"observation": "raw"}, (FTC_ACTION,), 0.5),
        Case("FTCMecanum-v0 (EKF, estimate)", "FTCMecanum-v0", {}, (FTC_ACTION,), 0.8),
        Case(
            "FTCMecanum-v0 (EKF, truth obs)",
            "FTCMecanum-v0",
            {"observation": "truth"},
            (FTC_ACTION,),
        ),
    ]


def run_steps(env: gym.Env, actions: Sequence[Any], n: int) -> tuple[float, int]:
    """Step ``env`` ``n`` times cycling ``actions``, resetting on episode end.

    Returns the elapsed wall time (s, ``time.perf_counter``) and the number of episodes
    that ended. The loop is the same for every env, so its overhead is the same.
    """
    step = env.step
    reset = env.reset
    k = len(actions)
    ended = 0
    t0 = time.perf_counter()
    for i in range(n):
        _, _, terminated, truncated, _ = step(actions[i % k])
        if terminated or truncated:
            reset()
            ended += 1
    return time.perf_counter() - t0, ended


def machine_info() -> dict[str, Any]:
    """Interpreter, library versions and CPU facts of this run (numba's version from its
    installed metadata, without importing it: "absent" once it is gone)."""
    return _common.machine_info(
        "numpy",
        "numba",
        "gymnasium",
        "ftc_gym",
        implementation=platform.python_implementation(),
        platform=platform.platform(),
        processor=platform.processor() or platform.machine(),
    )


def parse_args(argv: Sequence[str] | None = None) -> argparse.Namespace:
    """The command line: ``--steps``, ``--repeats``, ``--warmup``, ``--seed``, ``--json``."""
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--steps", type=int, default=20000, help="steps per env per round")
    p.add_argument("--repeats", type=int, default=5, help="interleaved rounds (A B C D ...)")
    p.add_argument("--warmup", type=int, default=500, help="untimed steps per env first")
    p.add_argument("--seed", type=int, default=0, help="seed of the first reset")
    p.add_argument(
        "--json",
        type=str,
        default=None,
        metavar="PATH",
        help="also write the results as JSON to PATH",
    )
    args = p.parse_args(argv)
    if args.steps < 1 or args.repeats < 1 or args.warmup < 0:
        p.error("--steps and --repeats must be >= 1, --warmup >= 0")
    return args


def fmt_ratio(x: float) -> str:
    """A ratio to two decimals."""
    return f"{x:.2f}"


def main(argv: Sequence[str] | None = None) -> int:
    """Build, warm up and time the envs round-robin; print the table and the verdict."""
    args = parse_args(argv)
    info = machine_info()
    _common.print_machine(info)
    print(
        f"settings: steps={args.steps} per round, repeats={args.repeats}, "
        f"warmup={args.warmup}, seed={args.seed}, order=round-robin"
    )
    sys.stdout.flush()

    cases = make_cases()
    for c in cases:
        c.env = gym.make(c.env_id, **c.kwargs)
        c.env.reset(seed=args.seed)
        c.env.action_space.seed(args.seed)
        if args.warmup:
            run_steps(c.env, c.actions, args.warmup)

    for _ in range(args.repeats):
        for c in cases:
            assert c.env is not None
            gc.collect()
            elapsed, ended = run_steps(c.env, c.actions, args.steps)
            c.samples_us.append(elapsed / args.steps * 1e6)
            c.episodes += ended

    for c in cases:
        assert c.env is not None
        c.env.close()

    base = cases[0]
    base_med = statistics.median(base.samples_us)
    base_min = min(base.samples_us)
    rows: list[dict[str, Any]] = []
    for c in cases:
        med = statistics.median(c.samples_us)
        mn = min(c.samples_us)
        r_med, r_min = med / base_med, mn / base_min
        ok = None if c.target is None else (r_med <= c.target and r_min <= c.target)
        rows.append(
            {
                "env": c.label,
                "make": {"id": c.env_id, **c.kwargs},
                "samples_us_per_step": [round(s, 3) for s in c.samples_us],
                "median_us": med,
                "min_us": mn,
                "ratio_median": r_med,
                "ratio_min": r_min,
                "target_ratio": c.target,
                "pass": ok,
                "episodes_ended": c.episodes,
            }
        )

    header = (
        f"{'env':<32}  {'median us/step':>14}  {'min us/step':>11}  "
        f"{'ratio vs CartPole (median / min)':>32}  {'target':>7}  {'episodes':>8}"
    )
    print()
    print(header)
    print("-" * len(header))
    for r in rows:
        ratio = f"{fmt_ratio(r['ratio_median'])} / {fmt_ratio(r['ratio_min'])}"
        target = "" if r["target_ratio"] is None else f"<= {r['target_ratio']:.1f}"
        print(
            f"{r['env']:<32}  {r['median_us']:>14.2f}  {r['min_us']:>11.2f}  "
            f"{ratio:>32}  {target:>7}  {r['episodes_ended']:>8}"
        )
    print()
    print("per-round us/step (in measured order):")
    for r in rows:
        print(f"  {r['env']:<32}  " + "  ".join(f"{s:7.2f}" for s in r["samples_us_per_step"]))

    verdicts = []
    for r in rows:
        if r["target_ratio"] is None:
            continue
        word = "PASS" if r["pass"] else "FAIL"
        verdicts.append(
            f"{r['env']} {fmt_ratio(r['ratio_median'])}x (median) / "
            f"{fmt_ratio(r['ratio_min'])}x (min) <= {r['target_ratio']:.1f}x: "
            f"{word}"
        )
    overall = all(r["pass"] for r in rows if r["target_ratio"] is not None)
    print()
    print(f"RESULT: {'PASS' if overall else 'FAIL'} -- " + "; ".join(verdicts))

    if args.json:
        out = {
            "machine": info,
            "settings": {
                "steps": args.steps,
                "repeats": args.repeats,
                "warmup": args.warmup,
                "seed": args.seed,
            },
            "baseline": base.label,
            "results": rows,
            "pass": overall,
        }
        _common.write_json(args.json, out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
