"""What the robust policy learned to do differently: speed, heading and the camera.

Runs the shipped policy on the estimate (``shipped``), the robust one (``robust``: the
same training, with the world's noise scale drawn log-uniformly in [0.5, 16] per
episode) and the oracle (``shipped-truth``) on the same held-out seeds at a noise scale,
logs every step, and draws ``docs/robust_policy.png``:

(a) the true paths on the first seed, (b) speed along the path, (c) the share of steps
with an image in the camera's view along the path, (d) the estimate's position error
along the path (each binned by progress, mean over the episodes); it prints a table of
the same per policy.

Run: ``.venv/bin/python examples/robust_policy.py [--noise-scale 8] [--episodes 30]
[--out docs/robust_policy.png]``
"""

from __future__ import annotations

import argparse
from pathlib import Path as FsPath

import gymnasium as gym
import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

import ftc_gym  # noqa: F401  (registers FTCMecanum-v0)
from ftc_gym.experiments.evaluation import load_policy
from ftc_gym.experiments.figures import draw_field
from ftc_gym.experiments.runner import EpisodeLog, run_episode

POLICIES = ("shipped", "robust", "shipped-truth")
COLOURS = {"shipped": "tab:blue", "robust": "tab:red", "shipped-truth": "tab:orange"}
BINS = np.linspace(0.0, 1.0, 21)  # progress bins (fraction of the path)


def binned(progress: np.ndarray, values: np.ndarray) -> np.ndarray:
    """Mean of ``values`` per progress bin (NaN where no step fell)."""
    k = np.clip(np.digitize(progress, BINS) - 1, 0, len(BINS) - 2)
    out = np.full(len(BINS) - 1, np.nan)
    for b in range(len(out)):
        m = k == b
        if m.any():
            out[b] = values[m].mean()
    return out


def run(name: str, noise: float, episodes: int, seed: int) -> dict[str, object]:
    """Every step of ``episodes`` episodes of policy ``name`` at noise scale ``noise``."""
    pol, kw = load_policy(name)
    env = gym.make("FTCMecanum-v0", **{**kw, "noise_scale": noise})
    logs, rows = [], []
    for k in range(episodes):
        log = EpisodeLog()
        rows.append(run_episode(env, pol, seed + k, log))
        logs.append(log.arrays())
    env.close()
    prog = np.concatenate([lg["progress"] for lg in logs])
    prog = prog / env.unwrapped.config.path.length
    speed = np.concatenate([np.hypot(lg["state"][:, 3], lg["state"][:, 4]) for lg in logs])
    seen = np.concatenate([lg["camera_visible"] for lg in logs]).astype(float)
    err = np.concatenate([np.hypot(*(lg["estimate"][:, :2] - lg["state"][:, :2]).T) for lg in logs])
    return {
        "name": name,
        "logs": logs,
        "rows": rows,
        "speed": binned(prog, speed),
        "seen": binned(prog, seen),
        "error": binned(prog, err),
        "summary": {
            "success %": 100 * np.mean([r["success"] for r in rows]),
            "mean time (s)": np.mean([r["time_s"] for r in rows]),
            "mean speed (in/s)": speed.mean(),
            "image in view (% of steps)": 100 * seen.mean(),
            "camera fixes / episode": np.mean([r["camera_fixes"] for r in rows]),
            "position error (in)": err.mean(),
            "cross-track (in)": np.mean([r["mean_cross_track"] for r in rows]),
        },
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--noise-scale", type=float, default=8.0)
    ap.add_argument("--episodes", type=int, default=30)
    ap.add_argument("--seed", type=int, default=100_000)
    ap.add_argument("--out", default="docs/robust_policy.png")
    a = ap.parse_args()
    res = [run(n, a.noise_scale, a.episodes, a.seed) for n in POLICIES]
    keys = list(res[0]["summary"])
    print(f"noise scale {a.noise_scale:g}, seeds {a.seed}..{a.seed + a.episodes - 1}\n")
    print("| policy | " + " | ".join(keys) + " |")
    print("| --- " * (len(keys) + 1) + "|")
    for r in res:
        print(f"| {r['name']} | " + " | ".join(f"{r['summary'][k]:.2f}" for k in keys) + " |")

    fig = Figure(figsize=(13, 9), layout="constrained")
    FigureCanvasAgg(fig)
    axes = fig.subplots(2, 2)
    cfg = gym.make("FTCMecanum-v0").unwrapped.config
    draw_field(axes[0, 0], cfg.field, cfg.path)
    mid = 0.5 * (BINS[1:] + BINS[:-1])
    for r in res:
        c = COLOURS[r["name"]]
        s = r["logs"][0]["state"]
        axes[0, 0].plot(s[:, 0], s[:, 1], color=c, lw=1.2, label=f"{r['name']} (true)")
        axes[0, 1].plot(mid, r["speed"], color=c, marker="o", ms=3, label=r["name"])
        axes[1, 0].plot(mid, 100 * r["seen"], color=c, marker="o", ms=3, label=r["name"])
        axes[1, 1].plot(mid, r["error"], color=c, marker="o", ms=3, label=r["name"])
    axes[0, 0].set_aspect("equal")
    axes[0, 0].set_title(f"(a) true paths, seed {a.seed}, noise scale {a.noise_scale:g}")
    axes[0, 0].legend(fontsize=7, loc="upper left")
    for ax, title, ylabel in (
        (axes[0, 1], "(b) speed along the path", "speed (in/s)"),
        (axes[1, 0], "(c) an image in the camera's view", "steps with an image in view (%)"),
        (axes[1, 1], "(d) the estimate's position error", "|estimate - truth| (in)"),
    ):
        ax.set_title(title)
        ax.set_xlabel("progress along the path (fraction)")
        ax.set_ylabel(ylabel)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    fig.suptitle(
        f"What the robust policy does differently: noise scale {a.noise_scale:g}, "
        f"{a.episodes} held-out episodes per policy (mean per progress bin)"
    )
    out = FsPath(a.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=110)
    print(f"\nwrote {out}")


if __name__ == "__main__":
    main()
