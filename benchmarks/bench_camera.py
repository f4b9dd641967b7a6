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

Kidnap (the paper's camera, gate 0.999): at 5 s each robot is moved 30 in and turned
1 rad, to a pose inside the walls with an image in view; the share of robots whose
position error comes back under 2 in within 2 s (and the median time it takes), and the
share under 2 in at 2 s, without and with ``FilterConfig(recovery=5)`` (and without a
gate). Target: with recovery, back under 2 in within 2 s (read as 90 % of the robots).

Speed, alternating the variants round by round in one run: the EKF-wrapped single env's
step with compensation on at 30 Hz / 60 ms against CartPole's (target <= 1.0x), and the
vector env (N robots, driving) with it on against off (target >= 0.8x).

Run: ``.venv/bin/python benchmarks/bench_camera.py [--trials 100] [--n 1024] [--repeats 5]``.
"""

from __future__ import annotations

import argparse
import itertools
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
from ftc_gym.sensors import camera_select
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


KIDNAP_ROWS = (
    ("gate 0.999, no recovery", {"gate": 0.999}, True),
    ("gate 0.999, recovery 5", {"gate": 0.999, "recovery": 5}, True),
    ("no gate", {}, True),
    ("not kidnapped (for scale)", {"gate": 0.999, "recovery": 5}, False),
)
KIDNAP_STEP = 500  # 5 s into the episode
KIDNAP_WINDOW = 300  # steps watched after it


def kidnap_offsets(venv: FTCMecanumVectorEnv) -> np.ndarray:
    """Per robot a kidnap of 30 in and 1 rad (the first of 16 directions and both turns)
    that leaves it 12 in inside the walls with an image in view of its new true pose."""
    cfg = venv.config
    fld, images, half = cfg.field, cfg.field.images_array, cfg.camera.half_fov
    out = np.zeros((venv.num_envs, 3))
    for i, (x, y, th) in enumerate(venv.states[:, :3]):
        for a, turn in itertools.product(np.linspace(0, 2 * np.pi, 16, endpoint=False), (1, -1)):
            nx, ny, nth = x + 30 * np.cos(a), y + 30 * np.sin(a), th + turn
            inside = fld.xmin + 12 < nx < fld.xmax - 12 and fld.ymin + 12 < ny < fld.ymax - 12
            if inside and camera_select(nx, ny, nth, images, half)[0] >= 0:
                out[i] = (nx - x, ny - y, turn)
                break
    return out


def kidnap(flt: dict[str, Any], trials: int, seed: int, move: bool = True) -> dict[str, Any]:
    """Position error after a 30 in / 1 rad kidnap at 5 s, controller on the truth (with
    ``move`` False the kidnap is chosen but not made: the same robots' errors for scale)."""
    venv = FTCMecanumVectorEnv(trials, observation="truth", path="accuracy", filter_config=flt)
    pp = PurePursuit(venv.config.path, geometry=venv.config.geometry, n_envs=trials)
    obs, _ = venv.reset(seed=[seed + i for i in range(trials)])
    start, errors, offsets = np.ones(trials, dtype=bool), [], None
    for k in range(KIDNAP_STEP + KIDNAP_WINDOW):
        if k == KIDNAP_STEP:
            offsets = kidnap_offsets(venv)
            venv.kidnap(offsets if move else np.zeros_like(offsets))
        action, _ = pp.predict(obs, episode_start=start)
        start[:] = False
        obs, _, _, _, info = venv.step(action)
        if k >= KIDNAP_STEP:
            errors.append(np.hypot(info["error"][:, 0], info["error"][:, 1]))
    venv.close()
    picked = np.any(offsets != 0.0, axis=1)
    e = np.array(errors)[:, picked]
    under = e < 2.0
    first = np.where(under.any(axis=0), under.argmax(axis=0), e.shape[0]) * 0.01  # s
    return {
        "robots": int(picked.sum()),
        "back_within_2s": float(np.mean(first <= 2.0)),
        "median_time": float(np.median(first)),
        "under_at_2s": float(np.mean(e[200] < 2.0)),
        "median_at_2s": float(np.median(e[200])),
    }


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
    print("\nkidnap: 30 in and 1 rad at 5 s, an image in view of the new pose (same trials)")
    print(
        f"{'row':28s} {'back under 2 in within 2 s':>27s} {'median time':>12s} "
        f"{'under 2 in at 2 s':>18s} {'median at 2 s':>14s}"
    )
    kid = {label: kidnap(flt, args.trials, args.seed, m) for label, flt, m in KIDNAP_ROWS}
    for label, r in kid.items():
        print(
            f"{label:28s} {r['back_within_2s']:27.0%} {r['median_time']:10.2f} s "
            f"{r['under_at_2s']:18.0%} {r['median_at_2s']:11.2f} in ({r['robots']} robots)"
        )
    ok = kid[KIDNAP_ROWS[1][0]]["back_within_2s"] >= 0.9
    print(
        f"target: with recovery, back under 2 in within 2 s (90 % of robots): "
        f"{'PASS' if ok else 'FAIL'}"
    )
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
