"""The paper EKF's inconsistency: its two leads measured on the same seeded runs.

Runs (all on the accuracy path, the controller's pure pursuit acting on the TRUE pose,
so every row sees the same robot path and the same packets; checked): ``--robots``
trials, trial i on seed ``--seed + i``, as one batch of the vector env, in the
localization modes ``model+odometry+camera`` and ``model+odometry``. Rows:

(i) ``paper``: the paper's filter (``FilterConfig()``).
(ii) ``substep``: ``prediction="substep"`` only: the mean and P predicted in the
     truth's ten 1 ms steps, Q of eq. 26 of one 1 ms step added at each.
(iii) ``Q scaled``: the paper's one-step prediction, Q scaled only.
(iv) ``both``: (ii) and (iii).

The factor of (iii), from reference-parameters.md ("Noise") and
``ftc_gym/_core/simulate.c``: the truth takes n = T / dt = 10 steps of dt = 1 ms per
filter step of T = 10 ms. At each, the body velocity is set from the wheels (eq. 24) and
N(0, 0.45) added on top (white at 1 ms, it does not accumulate); the position moves by
dt times that step's velocity, plus N(0, 0.002 dt). Over one period the ten velocity
redraws therefore add n dt^2 sigma_v^2 = T dt sigma_v^2 to the position (4.5e-6 in^2),
the position noise n 0.002 dt = 0.002 T (2e-5 in^2). The paper's filter adds Q once per
T: velocity_var sigma_v^2 on the velocity, which the next prediction carries into the
position as T^2 sigma_v^2 (4.5e-5 in^2, ten times the truth's), and position_var_rate *
T on the position (already the truth's). One 10 ms step's Q matches the ten redraws when
T^2 velocity_var' = T dt sigma_v^2:

    velocity_var' = velocity_var * dt / T = 0.45 * 0.1 = 0.045 ((in/s)^2, (rad/s)^2)
    position_var_rate' = position_var_rate * 1 = 0.002 (in^2/s, rad^2/s)

(``--velocity-factor``, ``--position-factor`` override the two factors.)

Per row: the position RMSE (in) and the heading RMSE (rad), mean over the runs; ANEES
(the mean over runs and steps of the 6-state NEES) with its two-sided 95 % band for that
many runs (:func:`ftc_gym.estimation.consistency.nees_band`); the fraction of steps whose
NEES lies in the per-step 95 % band (``nees_in_band``); and, to tell the leads apart,
the ANEES of the pose alone and of the velocity alone (3 states each, from the filter's
full covariance after each step, band for 3 states) and the mean position error along
the robot's own x and y axes (in: a bias the noise cannot explain).

Run: ``python benchmarks/leads_nees.py [--robots 100] [--seed 0] [--json FILE]``.
"""

from __future__ import annotations

import argparse
import dataclasses
import hashlib
import time
from typing import Any

import numpy as np
from _common import machine_info, print_machine, write_json

from ftc_gym.agents.pure_pursuit import PurePursuit
from ftc_gym.config import FilterConfig, Timing
from ftc_gym.estimation.consistency import monte_carlo, nees_band
from ftc_gym.experiments.profiles import Profile
from ftc_gym.progress import progress_bar
from ftc_gym.vector import FTCMecanumVectorEnv

MODES = ("model+odometry+camera", "model+odometry")
ROWS = ("paper", "substep", "Q scaled", "both")


def q_factors(timing: Timing) -> tuple[float, float]:
    """The factors on ``velocity_var`` and ``position_var_rate`` that make one filter
    step's Q equal the truth's ``substeps`` redraws (module docstring): dt / T and 1."""
    return timing.dt / timing.control_period, 1.0


def row_config(row: str, velocity_factor: float, position_factor: float) -> FilterConfig:
    """The FilterConfig of a row (:data:`ROWS`)."""
    base = FilterConfig()
    kw: dict[str, Any] = {}
    if row in ("substep", "both"):
        kw["prediction"] = "substep"
    if row in ("Q scaled", "both"):
        kw["velocity_var"] = base.velocity_var * velocity_factor
        kw["position_var_rate"] = base.position_var_rate * position_factor
    return dataclasses.replace(base, **kw)


def split_nees(err: np.ndarray, cov: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per robot: the 6-state NEES e^T P^-1 e and those of the pose (x, y, theta) and of
    the velocity alone (their own 3x3 blocks of P)."""
    full = np.einsum("ni,ni->n", err, np.linalg.solve(cov, err[..., None])[..., 0])
    out = [full]
    for s in (slice(0, 3), slice(3, 6)):
        e, p = err[:, s], cov[:, s, s]
        out.append(np.einsum("ni,ni->n", e, np.linalg.solve(p, e[..., None])[..., 0]))
    return out[0], out[1], out[2]


def run_row(cfg: FilterConfig, mode: str, args: Any, bar: Any) -> dict[str, Any]:
    """One row: the trials in ``mode`` with filter ``cfg``; the runs' summaries, the pose
    and velocity NEES sums, the body-frame position error sums and the truth digest."""
    profile = Profile()
    n = args.robots
    venv = FTCMecanumVectorEnv(
        n,
        localization=mode,
        observation="truth",
        filter_config=profile.filter_config(base=cfg),
        **dict(profile.env_kwargs(Timing())),
    )
    c = venv.config
    pp = PurePursuit(c.path, profile.controller(), c.geometry, n_envs=n)
    obs, _ = venv.reset(seed=[args.seed + i for i in range(n)])
    start, done = np.ones(n, dtype=bool), np.zeros(n, dtype=bool)
    state, rows = None, [{} for _ in range(n)]
    acc = {k: np.zeros(n) for k in ("pose", "vel", "along", "across", "steps", "worst")}
    digest = hashlib.sha256()
    while not done.all():
        action, state = pp.predict(obs, state=state, episode_start=start)
        obs, _, term, trunc, info = venv.step(action)
        live = ~done
        start = ~live
        err, cov = info["error"], venv._loc.ekf["cov"]
        full, pose, vel = split_nees(err, cov)
        acc["worst"] = np.maximum(acc["worst"], np.where(live, np.abs(full / info["nees"] - 1), 0))
        th = info["state"][:, 2]  # the error in the robot's own frame (x forward)
        c_, s_ = np.cos(th), np.sin(th)
        for k, v in (
            ("pose", pose),
            ("vel", vel),
            ("along", c_ * err[:, 0] + s_ * err[:, 1]),
            ("across", -s_ * err[:, 0] + c_ * err[:, 1]),
            ("steps", 1.0),
        ):
            acc[k] += np.where(live, v, 0.0)
        digest.update(np.ascontiguousarray(info["state"][live]).tobytes())
        ended = (term | trunc) & live
        for i in np.flatnonzero(ended):
            rows[i] = {k: v[i].item() for k, v in info["localization"].items()}
        done |= ended
        bar.update(1)
    venv.close()
    return {"rows": rows, "acc": acc, "digest": digest.hexdigest()}


def summarize(out: dict[str, Any]) -> dict[str, Any]:
    """A row's table entries from :func:`run_row`'s output."""
    rows, acc = out["rows"], out["acc"]
    cons = monte_carlo(rows)
    runs = len(rows)
    steps = acc["steps"]
    return {
        "rmse_xy": float(np.mean([r["rmse_xy"] for r in rows])),
        "rmse_theta": float(np.mean([r["rmse_theta"] for r in rows])),
        "anees": cons["anees"],
        "anees_band": list(cons["nees_band"]),
        "nees_in_band": cons["nees_in_band"],
        "anees_pose": float(np.mean(acc["pose"] / steps)),
        "anees_velocity": float(np.mean(acc["vel"] / steps)),
        "band_3": list(nees_band(runs, 3)),
        "bias_along": float(np.mean(acc["along"] / steps)),
        "bias_across": float(np.mean(acc["across"] / steps)),
        "nees_check": float(acc["worst"].max()),
        "digest": out["digest"],
    }


def table(results: list[dict[str, Any]]) -> str:
    """The results as a markdown table."""
    head = (
        "| mode | filter | pos RMSE (in) | heading RMSE (rad) | ANEES [95 % band] | "
        "steps in band | pose ANEES (3) | velocity ANEES (3) [band] | bias fwd / left (in) |"
    )
    lines = [head, "|" + " --- |" * 9]
    for r in results:
        lo, hi = r["anees_band"]
        b3 = r["band_3"]
        lines.append(
            f"| {r['mode']} | {r['row']} | {r['rmse_xy']:.3f} | {r['rmse_theta']:.4f} | "
            f"{r['anees']:.2f} [{lo:.2f}, {hi:.2f}] | {100 * r['nees_in_band']:.1f} % | "
            f"{r['anees_pose']:.2f} | {r['anees_velocity']:.2f} [{b3[0]:.2f}, {b3[1]:.2f}] | "
            f"{r['bias_along']:+.3f} / {r['bias_across']:+.3f} |"
        )
    return "\n".join(lines)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--robots", type=int, default=100, help="trials per row (one batch)")
    ap.add_argument("--seed", type=int, default=0, help="trial i runs on seed + i")
    vf, pf = q_factors(Timing())
    ap.add_argument("--velocity-factor", type=float, default=vf, help="on velocity_var")
    ap.add_argument("--position-factor", type=float, default=pf, help="on position_var_rate")
    ap.add_argument("--json", default=None)
    args = ap.parse_args()
    info = machine_info("gymnasium", "numpy")
    print_machine(info)
    t0 = time.perf_counter()
    steps = round(Timing().episode_time / Timing().control_period)
    results = []
    with progress_bar(total=len(MODES) * len(ROWS) * steps, desc="leads", unit="step") as bar:
        for mode in MODES:
            for row in ROWS:
                cfg = row_config(row, args.velocity_factor, args.position_factor)
                res = summarize(run_row(cfg, mode, args, bar))
                results.append({"mode": mode, "row": row, **res})
    for mode in MODES:
        digests = {r["digest"] for r in results if r["mode"] == mode}
        if len(digests) != 1:
            raise RuntimeError(f"{mode}: the rows' truth trajectories differ")
    worst = max(r["nees_check"] for r in results)
    last = args.seed + args.robots - 1
    print(f"\n{args.robots} runs per row (seeds {args.seed}..{last}), truth-driven; truth")
    print(f"identical across rows: yes. Q scaled: velocity_var x {args.velocity_factor:g},")
    print(f"position_var_rate x {args.position_factor:g}. The 6-state NEES recomputed from")
    print(f"the filter's covariance vs info['nees']: worst relative difference {worst:.1e}.")
    print(f"Elapsed {time.perf_counter() - t0:.1f} s.\n")
    print(table(results))
    if args.json:
        write_json(args.json, {"machine": info, "args": vars(args), "results": results})


if __name__ == "__main__":
    main()
