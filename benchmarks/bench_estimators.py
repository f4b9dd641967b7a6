"""Filter steps per second of the built-in estimators, against the paper's EKF, same run.

What it measures (issue 24's speed targets):

1. ``vector``: env-steps per second of the native vector env at N robots (``--robots``,
   default 1024; every env-step is one filter step of one robot) with ``estimator="ekf"``,
   ``"ukf"`` and ``"pf"`` (``--particles``, default 64 here: a PF over 1024 robots),
   the default ``FTCMecanum-v0`` otherwise, random wheel commands (16 fixed batches in
   [-1, 1], cycled). Target: UKF >= 0.5x the EKF's.
2. ``filter``: the C filter alone (``ftc_gym._ftc_core.Filter.step``) for ONE robot on the
   packets of a recorded episode (the accuracy path driven by pure pursuit: camera fixes
   on about 40 % of the steps), filter steps per second of the EKF, the UKF and the PF
   with 512 particles. Target: PF >= 10 000 filter steps per second (100x real time at
   the 10 ms control period).

Method: each case is built, reset with seed 0 and warmed up, then the cases are timed
round-robin (``A B C A B C ...``, ``gc.collect()`` before each) for ``--repeats`` rounds of
about ``--round-time`` seconds, so load from other processes hits all of them alike; the
median and the best round are reported, and the ratios against the EKF of the same run
(median / median). ``RESULT: PASS`` when both targets are met on the medians. The exit
code is 0 regardless: this is a benchmark, not a test.

Run: ``.venv/bin/python benchmarks/bench_estimators.py [--robots 1024] [--repeats 7]
[--json FILE]``.
"""

from __future__ import annotations

import argparse
import gc
import statistics
import time
from collections.abc import Callable
from typing import Any

import gymnasium as gym
import numpy as np
from _common import machine_info, print_machine, write_json

import ftc_gym  # noqa: F401  (registers FTCMecanum-v0)
from ftc_gym.agents.pure_pursuit import PurePursuit
from ftc_gym.config import EnvConfig, FilterConfig
from ftc_gym.core import PACKET_DTYPE
from ftc_gym.estimation.builtin import ESTIMATORS, CoreEstimator

UKF_TARGET = 0.5  # x the EKF's env-steps/s in the vector env
PF_TARGET = 10_000.0  # filter steps/s, one robot, 512 particles


def vector_case(name: str, n: int, particles: int) -> Callable[[int], None]:
    """``steps`` -> run that many steps of the vector env with estimator ``name``."""
    fc = {"particles": particles} if name == "pf" else None
    env = gym.make_vec(
        "FTCMecanum-v0",
        num_envs=n,
        vectorization_mode="vector_entry_point",
        estimator=name,
        filter_config=fc,
    )
    env.reset(seed=0)
    rng = np.random.default_rng(0)
    batches = [rng.uniform(-1, 1, (n, 4)) for _ in range(16)]
    k = [0]

    def run(steps: int) -> None:
        for _ in range(steps):
            env.step(batches[k[0] % 16])
            k[0] += 1

    return run


def recorded_packets() -> np.ndarray:
    """The packets of one accuracy-path episode driven by pure pursuit (seed 0)."""
    env = gym.make("FTCMecanum-v0", observation="truth", goal_ends_episode=False)
    pp = PurePursuit.for_env(env)
    obs, _ = env.reset(seed=0)
    out, start = [], True
    while True:
        action, _ = pp.predict(obs, episode_start=[start])
        start = False
        obs, _, term, trunc, _ = env.step(action)
        out.append(env.unwrapped.packet.copy())
        if term or trunc:
            return np.array(out, dtype=PACKET_DTYPE)


def filter_case(name: str, packets: np.ndarray) -> Callable[[int], None]:
    """``steps`` -> that many C filter steps of one robot over ``packets`` (cycled, the
    filter restarted at each pass's start)."""
    est = CoreEstimator(EnvConfig(), 1, kind=name, filter_config=FilterConfig(particles=512))
    est.seed(np.zeros(1, dtype=np.int64), [np.random.default_rng(0)])
    one = np.zeros(1, dtype=PACKET_DTYPE)
    flt = est.binding(one)
    mean0 = np.zeros((1, 6))
    cov0 = est.initial_covariance(1)
    pos = [len(packets)]

    def run(steps: int) -> None:
        for _ in range(steps):
            if pos[0] == len(packets):
                est.reset(np.zeros(1, dtype=np.int64), mean0, cov0)
                pos[0] = 0
            one[0] = packets[pos[0]]
            flt.step()
            pos[0] += 1

    return run


def calibrate(run: Callable[[int], None], round_time: float) -> int:
    """Steps per round of about ``round_time`` s (after a warm-up)."""
    run(20)
    t = time.perf_counter()
    run(50)
    per = (time.perf_counter() - t) / 50
    return max(20, int(round_time / per))


def measure(
    cases: dict[str, Callable[[int], None]], per_step: dict[str, float], args: Any
) -> dict[str, dict[str, float]]:
    """Round-robin rounds of each case: its median and best rate (``per_step`` units of
    work per step: robots for the vector env, 1 for the filter alone)."""
    steps = {k: calibrate(r, args.round_time) for k, r in cases.items()}
    rates: dict[str, list[float]] = {k: [] for k in cases}
    for _ in range(args.repeats):
        for k, run in cases.items():
            gc.collect()
            t = time.perf_counter()
            run(steps[k])
            rates[k].append(per_step[k] * steps[k] / (time.perf_counter() - t))
    return {k: {"median": statistics.median(v), "best": max(v)} for k, v in rates.items()}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--robots", type=int, default=1024)
    ap.add_argument("--particles", type=int, default=64, help="the PF's in the vector env")
    ap.add_argument("--repeats", type=int, default=7)
    ap.add_argument("--round-time", type=float, default=0.5)
    ap.add_argument("--json", default=None)
    args = ap.parse_args()
    info = machine_info("gymnasium", "numpy")
    print_machine(info)
    n = args.robots
    vec = {k: vector_case(k, n, args.particles) for k in ESTIMATORS}
    vres = measure(vec, dict.fromkeys(vec, float(n)), args)
    packets = recorded_packets()
    flt = {k: filter_case(k, packets) for k in ESTIMATORS}
    fres = measure(flt, dict.fromkeys(flt, 1.0), args)
    print(f"\nvector env, N = {n} (PF: {args.particles} particles), env-steps/s:")
    for k, v in vres.items():
        ratio = v["median"] / vres["ekf"]["median"]
        print(f"  {k:4s} median {v['median']:12.0f}  best {v['best']:12.0f}  x EKF {ratio:.2f}")
    print(f"\none robot, the C filter alone ({len(packets)} recorded packets), steps/s:")
    for k, v in fres.items():
        ratio = v["median"] / fres["ekf"]["median"]
        print(f"  {k:4s} median {v['median']:12.0f}  best {v['best']:12.0f}  x EKF {ratio:.3f}")
    ukf = vres["ukf"]["median"] / vres["ekf"]["median"]
    pf = fres["pf"]["median"]
    ok = ukf >= UKF_TARGET and pf >= PF_TARGET
    print(f"\nUKF / EKF (vector env, N = {n}): {ukf:.2f} (target >= {UKF_TARGET})")
    print(f"PF, 512 particles, one robot: {pf:.0f} filter steps/s (target >= {PF_TARGET:.0f})")
    print(f"RESULT: {'PASS' if ok else 'FAIL'}")
    if args.json:
        write_json(args.json, {"machine": info, "vector": vres, "filter": fres, "pass": ok})


if __name__ == "__main__":
    main()
