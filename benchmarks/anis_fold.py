"""Why the camera mode's ANIS lies just below its band: the wrapped camera heading.

The paper's camera noise (eq. 32) has variance ``slope * d^2 + floor`` on each pose
component, ``d`` (in) the distance to the image's centre; with the default slope 0.001
the heading's standard deviation is about 1.4 rad at the fixes of the accuracy path, and
the camera reports its heading wrapped to (-pi, pi], so the tails of that normal fold
back and the heading innovations are smaller than R says. Reducing the slope in the
world and in the filter alike removes the fold and should bring the ANIS into its band.

Runs ``--robots`` robots (seeds 0 ...) for one 15 s episode, the controller on the truth,
mode ``model+odometry+camera``, the ``"consistent"`` filter (``prediction="substep"``),
once per ``--slopes`` value; prints ANIS with its 95 % band
(:func:`ftc_gym.estimation.consistency.nis_band`), ANEES, and the fraction of a normal's
variance that wrapping keeps at the fixes' mean heading standard deviation.

Run: ``python benchmarks/anis_fold.py [--robots 100] [--slopes 0.001 0.0001]``.
"""

from __future__ import annotations

import argparse

import numpy as np

from ftc_gym.agents.pure_pursuit import PurePursuit
from ftc_gym.estimation.consistency import nis_band
from ftc_gym.vector import FTCMecanumVectorEnv


def wrapped_variance_kept(sigma: float, draws: int = 1_000_000) -> float:
    """E[wrap(x)^2] / sigma^2 for x ~ N(0, sigma^2) (Monte Carlo, seed 0)."""
    x = np.random.default_rng(0).normal(0.0, sigma, draws)
    return float(np.mean(((x + np.pi) % (2 * np.pi) - np.pi) ** 2) / sigma**2)


def run(robots: int, slope: float) -> dict[str, float]:
    """One batched episode with the camera slope ``slope`` in the world and the filter."""
    venv = FTCMecanumVectorEnv(
        robots,
        observation="truth",
        camera={"slope": slope},
        filter_config={"prediction": "substep", "camera_slope": slope},
        goal_ends_episode=False,
        off_field_ends_episode=False,
    )
    pp = PurePursuit(venv.config.path, None, venv.config.geometry, n_envs=robots)
    obs, _ = venv.reset(seed=list(range(robots)))
    start, state, sds = np.ones(robots, dtype=bool), None, []
    while True:
        action, state = pp.predict(obs, state=state, episode_start=start)
        start[:] = False
        obs, _, terminated, truncated, info = venv.step(action)
        fused = info["camera_fused"]
        # the heading row's innovation variance S at each fused fix (the rows are
        # compacted, the camera's x, y, heading first)
        sds.extend(np.sqrt(venv.estimator.ekf["innovation_cov"][fused, 2, 2]).tolist())
        if terminated.any() or truncated.any():
            break
    loc = info["localization"]
    venv.close()
    updates = loc["nis_updates"].sum()
    anis = float((loc["mean_nis"] * loc["nis_updates"]).sum() / updates)
    lo, hi = nis_band(float(loc["nis_rows"].sum()), int(updates))
    sigma = float(np.mean(sds)) if sds else 0.0
    return {
        "anis": anis,
        "lo": lo,
        "hi": hi,
        "anees": float(loc["mean_nees"].mean()),
        "sigma": sigma,
    }


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--robots", type=int, default=100, help="robots, one episode each (100)")
    p.add_argument("--slopes", type=float, nargs="+", default=[0.001, 0.0001])
    a = p.parse_args()
    print(
        "| camera slope | ANIS | 95 % band | inside | ANEES | heading S^(1/2) at fixes (rad) "
        "| variance kept by the wrap |"
    )
    print("|---|---|---|---|---|---|---|")
    for slope in a.slopes:
        r = run(a.robots, slope)
        inside = "yes" if r["lo"] <= r["anis"] <= r["hi"] else "no"
        kept = wrapped_variance_kept(r["sigma"]) if r["sigma"] > 0 else float("nan")
        print(
            f"| {slope:g} | {r['anis']:.3f} | [{r['lo']:.3f}, {r['hi']:.3f}] | {inside} "
            f"| {r['anees']:.2f} | {r['sigma']:.2f} | {kept:.3f} |"
        )


if __name__ == "__main__":
    main()
