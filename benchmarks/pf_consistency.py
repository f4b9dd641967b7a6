"""The particle filter's consistency and accuracy against the paper's EKF, same runs.

The accuracy path (the default profile: pure pursuit driving on the TRUTH, so both
filters see the same packets), mode model+odometry+camera, ``--trials`` runs (trial i on
seed ``--seed + i``) of the EKF and of the PF (``--particles``, default 512), both with
the filter preset ``--config`` (default ``paper``; ``consistent``: sub-stepped). Prints:

- per seed, the PF's mean NEES (6 states) with the EKF's, the worst ``--show`` seeds;
- the largest per-seed mean NEES and how many seeds exceed ``--limit`` (default 100);
- ANEES of each filter with its two-sided 95 % band (ftc_gym.estimation.consistency);
- the true position RMSE (in) of each and the ratio PF / EKF (of the means over runs).

Run: ``python benchmarks/pf_consistency.py [--trials 100] [--particles 512]``.
"""

from __future__ import annotations

import argparse
import dataclasses
import time
from typing import Any

import numpy as np
from tqdm import tqdm

from ftc_gym.agents.pure_pursuit import PurePursuit
from ftc_gym.config import Timing, filter_config_of
from ftc_gym.estimation.consistency import consistency
from ftc_gym.experiments.profiles import Profile
from ftc_gym.experiments.runner import run_episodes
from ftc_gym.vector import FTCMecanumVectorEnv

MODE = "model+odometry+camera"


class _Bar:
    """The vector env, a tqdm bar ticking per step."""

    def __init__(self, venv: Any, bar: Any) -> None:
        self.venv, self.bar, self.num_envs = venv, bar, venv.num_envs

    def reset(self, **kw: Any) -> Any:
        return self.venv.reset(**kw)

    def step(self, action: Any) -> Any:
        self.bar.update(1)
        return self.venv.step(action)


def run(name: str, trials: int, seed: int, particles: int, config: str) -> list[dict[str, Any]]:
    """Each trial's ``info["localization"]`` row for estimator ``name`` ("ekf", "pf") with
    the filter preset ``config`` ("paper", "consistent") and that many particles."""
    profile, timing = Profile(), Timing()
    base = dataclasses.replace(filter_config_of(config), particles=particles)
    venv = FTCMecanumVectorEnv(
        trials,
        localization=MODE,
        observation="truth",
        filter_config=profile.filter_config(base=base),
        estimator=None if name == "ekf" else name,
        **dict(profile.env_kwargs(timing)),
    )
    pp = PurePursuit(venv.config.path, profile.controller(), venv.config.geometry, n_envs=trials)
    steps = round(timing.episode_time / timing.control_period)
    with tqdm(total=steps, desc=name, unit="step", leave=False) as bar:
        rows = run_episodes(_Bar(venv, bar), pp, [seed + i for i in range(trials)])
    venv.close()
    return rows


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--trials", type=int, default=100)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--particles", type=int, default=512)
    ap.add_argument("--config", default="paper", help="the filters' preset (paper, consistent)")
    ap.add_argument("--limit", type=float, default=100.0, help="a seed's mean NEES bound")
    ap.add_argument("--show", type=int, default=10, help="worst seeds listed")
    args = ap.parse_args()
    t0 = time.perf_counter()
    rows = {k: run(k, args.trials, args.seed, args.particles, args.config) for k in ("ekf", "pf")}
    nees = {k: np.array([r["mean_nees"] for r in v]) for k, v in rows.items()}
    rmse = {k: np.array([r["rmse_xy"] for r in v]) for k, v in rows.items()}
    last = args.seed + args.trials - 1
    print(f"{args.trials} trials, seeds {args.seed}..{last}, {MODE}, truth-driven, filter preset")
    print(f"{args.config!r}; PF {args.particles} particles ({time.perf_counter() - t0:.0f} s)")
    print(f"\nper-seed mean NEES, the {args.show} worst PF seeds:")
    print("  seed      PF NEES     EKF NEES   PF rmse  EKF rmse")
    for i in np.argsort(-nees["pf"])[: args.show]:
        print(
            f"  {args.seed + i:4d} {nees['pf'][i]:12.2f} {nees['ekf'][i]:12.2f}"
            f" {rmse['pf'][i]:9.3f} {rmse['ekf'][i]:9.3f}"
        )
    over = int((nees["pf"] > args.limit).sum())
    print(f"\nPF max per-seed mean NEES: {nees['pf'].max():.2f} (seeds > {args.limit:g}: {over})")
    print(f"EKF max per-seed mean NEES: {nees['ekf'].max():.2f}")
    for k in ("ekf", "pf"):
        c = consistency(nees[k])
        inside = "in" if c.nees_inside else "OUT"
        lo, hi = c.nees_band
        print(f"{k.upper():3s} ANEES {c.anees:10.3f}  band [{lo:.2f}, {hi:.2f}] {inside}", end="")
        print(f"  median seed {np.median(nees[k]):.2f}")
    for k in ("ekf", "pf"):
        sem = rmse[k].std(ddof=1) / np.sqrt(rmse[k].size)
        print(f"{k.upper():3s} rmse_xy {rmse[k].mean():.4f} +- {sem:.4f} in")
    ratio = rmse["pf"].mean() / rmse["ekf"].mean()
    print(f"RMSE ratio PF / EKF: {ratio:.4f} (target <= 1.10)")


if __name__ == "__main__":
    main()
