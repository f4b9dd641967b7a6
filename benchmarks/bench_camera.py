"""What today's camera costs the filter, and what compensation and gating buy (issue 25).

Accuracy, in one run, on the same seeded trials (the accuracy path, pure pursuit driving
on the truth so every row sees the same robot path; the paper's EKF in the camera mode):
true position RMSE (in, mean +- s.e.m. over the trials), each row against its table's
first row.

Latency (30 Hz camera): 1. no latency (the reference); 2. the paper's camera (a fix at
every control step's end; for information); 3. 60 ms latency, the naive filter (a late
fix fused as if current); 4. 60 ms, ``FilterConfig(latency_compensation=True)``.
Target: row 4 within 10 % of row 1.

Outliers (the paper's camera): 1. none (the reference); 2. 5 % outliers
(``Camera(outlier_rate=0.05)``), no gate; 3. the same with ``FilterConfig(gate=0.999)``.
Target: row 3 within 10 % of row 1.

Speed, alternating the variants round by round in one run: the EKF-wrapped single env's
step with compensation on at 30 Hz / 60 ms against CartPole's (target <= 1.0x), and the
vector env (N robots, driving) with it on against off (target >= 0.8x).

Run: ``.venv/bin/python benchmarks/bench_camera.py [--trials 100] [--n 1024] [--repeats 5]``.
"""

from __future__ import annotations

import argparse
import statistics
import time
from typing import Any

import gymnasium as gym
import numpy as np
from _common import machine_info, print_machine

import ftc_gym  # noqa: F401  (registers FTCMecanum-v0)
from ftc_gym import Timing
from ftc_gym.agents.pure_pursuit import PurePursuit
from ftc_gym.experiments.runner import mean_sem, run_episodes
from ftc_gym.vector import FTCMecanumVectorEnv

CAMERA = {"rate": 30.0}
LATENCY_ROWS = (
    ("30 Hz, no latency", {**CAMERA, "latency": 0.0}, {}),
    ("paper's camera (every step)", {}, {}),
    ("30 Hz, 60 ms, naive", {**CAMERA, "latency": 0.06}, {}),
    ("30 Hz, 60 ms, compensated", {**CAMERA, "latency": 0.06}, {"latency_compensation": True}),
)
OUTLIER_ROWS = (
    ("no outliers", {}, {}),
    ("5 % outliers, no gate", {"outlier_rate": 0.05}, {}),
    ("5 % outliers, gate 0.999", {"outlier_rate": 0.05}, {"gate": 0.999}),
)


def accuracy(rows_of: Any, trials: int, seed: int) -> list[dict[str, Any]]:
    out = []
    for label, camera, flt in rows_of:
        venv = FTCMecanumVectorEnv(
            trials, observation="truth", path="accuracy", camera=camera, filter_config=flt
        )
        pp = PurePursuit(venv.config.path, geometry=venv.config.geometry, n_envs=trials)
        rows = run_episodes(venv, pp, [seed + i for i in range(trials)])
        venv.close()
        out.append(
            {
                "label": label,
                "rmse_xy": mean_sem([r["rmse_xy"] for r in rows]),
                "late": sum(int(r["late_fixes"]) for r in rows),
                "stale": sum(int(r["stale_fixes"]) for r in rows),
                "fixes": sum(int(r["camera_fixes"]) for r in rows),
                "gated": sum(int(r["gated_fixes"]) for r in rows),
            }
        )
    return out


def per_step_us(env: Any, steps: int, actions: Any) -> float:
    """Microseconds per ``env.step`` over ``steps`` steps cycling through ``actions``; a
    single env is reset at an episode's end (inside the timing, as in a rollout), the
    vector env resets itself."""
    vector = isinstance(env, FTCMecanumVectorEnv)
    n = len(actions)
    t0 = time.perf_counter()
    for k in range(steps):
        _, _, term, trunc, _ = env.step(actions[k % n])
        if not vector and (term or trunc):
            env.reset()
    return 1e6 * (time.perf_counter() - t0) / steps


def speed(n: int, repeats: int, steps: int, vector_steps: int) -> dict[str, list[float]]:
    on = {
        "camera": {"rate": 30.0, "latency": 0.06},
        "filter_config": {"latency_compensation": True},
    }
    off = {"camera": {"rate": 30.0, "latency": 0.06}}
    a = [np.full(4, 0.3, np.float32)]
    envs = {
        "CartPole-v1": (gym.make("CartPole-v1"), [0, 1]),  # as bench_step.py: alternating
        "EKF env, compensation on": (gym.make("FTCMecanum-v0", **on), a),
        "EKF env, compensation off": (gym.make("FTCMecanum-v0", **off), a),
        "EKF env, paper's camera": (gym.make("FTCMecanum-v0"), a),
    }
    t = Timing(episode_time=15.0)
    rng = np.random.default_rng(0)
    drive = [rng.uniform(-0.5, 0.5, (n, 4)).astype(np.float32) for _ in range(8)]
    vec = {
        "vector on": FTCMecanumVectorEnv(n, timing=t, **on),
        "vector off": FTCMecanumVectorEnv(n, timing=t, **off),
    }
    for env, _ in envs.values():
        env.reset(seed=0)
    for v in vec.values():
        v.reset(seed=0)
    times: dict[str, list[float]] = {k: [] for k in (*envs, *vec)}
    for _ in range(repeats):
        for k, (env, a) in envs.items():
            times[k].append(per_step_us(env, steps, a))
        for k, v in vec.items():
            times[k].append(per_step_us(v, vector_steps, drive) / n)
    return times


def table(rows: list[dict[str, Any]], counts: str, count: Any) -> None:
    ref = rows[0]["rmse_xy"]["mean"]
    print(f"\n{'row':28s} {'position RMSE (in)':>22s} {'vs row 1':>10s}  {counts}")
    for r in rows:
        m = r["rmse_xy"]
        ratio = m["mean"] / ref
        print(f"{r['label']:28s} {m['mean']:12.4f} +- {m['sem']:.4f} {ratio:9.3f}x  {count(r)}")


def verdict(row: dict[str, Any], ref: dict[str, Any], what: str) -> None:
    ok = row["rmse_xy"]["mean"] <= 1.1 * ref["rmse_xy"]["mean"]
    print(f"target: {what}: {'PASS' if ok else 'FAIL'}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--trials", type=int, default=100)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--n", type=int, default=1024, help="vector env robots")
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--steps", type=int, default=20000, help="single-env steps per round")
    ap.add_argument("--vector-steps", type=int, default=300, help="vector steps per round")
    args = ap.parse_args()
    print_machine(machine_info("numpy", "gymnasium", "ftc_gym"))
    print(f"\naccuracy path, {args.trials} trials, EKF camera mode, controller on the truth")
    rows = accuracy(LATENCY_ROWS, args.trials, args.seed)
    table(rows, "late/stale/fixes", lambda r: f"{r['late']}/{r['stale']}/{r['fixes']}")
    verdict(rows[3], rows[0], "compensated within 10 % of no latency")
    rows = accuracy(OUTLIER_ROWS, args.trials, args.seed)
    table(rows, "gated/fixes", lambda r: f"{r['gated']}/{r['fixes']}")
    verdict(rows[2], rows[0], "gated within 10 % of no outliers")
    times = speed(args.n, args.repeats, args.steps, args.vector_steps)
    med = {k: statistics.median(v) for k, v in times.items()}
    print(f"\nspeed, median of {args.repeats} alternating rounds (us per step, per robot)")
    for k, v in med.items():
        print(f"  {k:28s} {v:8.3f}")
    cp = med["CartPole-v1"]
    r1 = med["EKF env, compensation on"] / cp
    r2 = med["vector off"] / med["vector on"]
    print(
        f"EKF env with compensation / CartPole: {r1:.2f}x (target <= 1.0: "
        f"{'PASS' if r1 <= 1.0 else 'FAIL'})"
    )
    print(
        f"vector env N={args.n} rate with compensation / without: {r2:.2f}x (target >= 0.8: "
        f"{'PASS' if r2 >= 0.8 else 'FAIL'})"
    )


if __name__ == "__main__":
    main()
