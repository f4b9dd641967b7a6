"""How fast a log replays (issue 26): a 150 s match at 100 Hz, read from CSV and run
through the paper's EKF.

One run: a 150 s episode of the simulator (15 000 packets, the camera on) is recorded and
written as CSV; then, ``--repeats`` times, ``read_log`` + ``replay`` of that file (the
CSV reading included), best and median. Target: >= 200 000 packets per second (under
0.1 s for the match). The first call of the run, which also imports pyarrow, is printed
apart. Baselines from the same run: the same replay with a Python estimator (the EKF
behind a delegate, row by row), and the online env that made the log (its step rate).

Run: ``.venv/bin/python benchmarks/bench_replay.py [--repeats 7] [--seconds 150]``.
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
import time
from pathlib import Path

import gymnasium as gym
import numpy as np
from _common import machine_info, print_machine

import ftc_gym  # noqa: F401 - registers the env
from ftc_gym.estimation.paper_ekf import PaperEKF
from ftc_gym.replay.format import read_log, write_log
from ftc_gym.replay.record import RecordLog
from ftc_gym.replay.run import replay

TARGET = 200_000.0


class Delegate:
    """The paper's EKF behind a plain Python estimator (replayed row by row)."""

    def __init__(self, config, n):  # noqa: ANN001 - the factory's signature
        self.num_robots = n
        self._ekf = PaperEKF(config, n)

    def reset(self, rows, mean0, cov0):  # noqa: ANN001, ANN201
        self._ekf.reset(rows, mean0, cov0)

    def step(self, packets):  # noqa: ANN001, ANN201
        self._ekf.step(np.array(packets))

    @property
    def mean(self):  # noqa: ANN201
        return self._ekf.mean

    @property
    def covariance(self):  # noqa: ANN201
        return self._ekf.covariance


def record_match(seconds: float, folder: Path) -> tuple[Path, int, float]:
    """A ``seconds`` episode of gentle random driving written as CSV; its path, rows and
    the online env's seconds per step."""
    env = RecordLog(
        gym.make(
            "FTCMecanum-v0",
            timing={"episode_time": seconds},
            off_field_ends_episode=False,
            goal_ends_episode=False,
        )
    )
    env.reset(seed=1)
    rng = np.random.default_rng(0)
    actions = rng.uniform(-0.3, 0.3, (int(round(seconds * 100)) + 1, 4)).astype(np.float32)
    t0 = time.perf_counter()
    k = 0
    while True:
        *_, term, trunc, _ = env.step(actions[k])
        k += 1
        if term or trunc:
            break
    online = (time.perf_counter() - t0) / k
    env.close()
    path = folder / "match.csv"
    write_log(env.logs[0], path)
    return path, len(env.logs[0]), online


def timed(path: Path, estimator: object = "ekf") -> float:
    t0 = time.perf_counter()
    replay(read_log(path), estimator=estimator)
    return time.perf_counter() - t0


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=7)
    ap.add_argument("--seconds", type=float, default=150.0)
    args = ap.parse_args()
    print_machine(machine_info())
    with tempfile.TemporaryDirectory() as d:
        path, rows, online = record_match(args.seconds, Path(d))
        cold = timed(path)
        runs = [timed(path) for _ in range(args.repeats)]
        t0 = time.perf_counter()
        log = read_log(path)
        read_s = time.perf_counter() - t0
        t0 = time.perf_counter()
        replay(log)
        replay_s = time.perf_counter() - t0
        python = timed(path, Delegate)
    best, med = min(runs), statistics.median(runs)
    print(f"log: {rows} packets ({args.seconds:g} s at 100 Hz), {path.name}")
    print(f"first call (imports pyarrow): {cold * 1e3:8.1f} ms  {rows / cold:>10,.0f} packets/s")
    print(f"read + replay, best         : {best * 1e3:8.1f} ms  {rows / best:>10,.0f} packets/s")
    print(f"read + replay, median       : {med * 1e3:8.1f} ms  {rows / med:>10,.0f} packets/s")
    print(f"  of which read_log {read_s * 1e3:.1f} ms, replay {replay_s * 1e3:.1f} ms")
    print(
        f"target >= {TARGET:,.0f} packets/s: median {rows / med / TARGET:.2f}x "
        f"-> {'PASS' if rows / med >= TARGET else 'FAIL'}"
    )
    print(
        f"baseline, a Python estimator row by row: {python * 1e3:8.1f} ms "
        f"({python / med:.1f}x the built-in's time)"
    )
    print(
        f"baseline, the online env that made it : {online * rows * 1e3:8.1f} ms "
        f"({online * rows / med:.1f}x the replay's time)"
    )


if __name__ == "__main__":
    main()
