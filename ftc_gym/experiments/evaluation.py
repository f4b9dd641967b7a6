"""``ftc-gym evaluate``: policies (learned or pure pursuit) on the same held-out seeds.

Every policy runs episodes ``seed .. seed + episodes - 1`` of ``FTCMecanum-v0`` on the
observation it was trained on, through the one evaluation path
(:func:`ftc_gym.experiments.runner.run_episode`). Writes ``evaluation.json`` (policy
name -> metrics), ``evaluation.md`` (a table) and ``evaluation.png`` (trajectories).
"""

from __future__ import annotations

import json
from pathlib import Path as FsPath
from typing import Any

import gymnasium as gym
import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from ftc_gym.agents.pure_pursuit import PurePursuit
from ftc_gym.config import EnvConfig
from ftc_gym.experiments.figures import draw_field
from ftc_gym.experiments.runner import EpisodeLog, run_episode

__all__ = ["load_policy", "evaluate", "POLICY_NAMES"]

POLICY_NAMES = ("shipped", "shipped-truth", "pure-pursuit")


def load_policy(name: str, trust_pickle: bool = False) -> tuple[Any, dict[str, Any]]:
    """``(policy, gymnasium.make keywords)`` for a policy name, a folder saved by
    ``ftc-gym train`` (the project's format) or, with ``trust_pickle`` (it runs code from
    the file), an SB3 ``.zip``; the keywords give the observation and policy period it
    was trained with."""
    if name == "pure-pursuit":
        return PurePursuit("accuracy"), {"observation": "estimate"}
    from ftc_gym.agents.rl import SHIPPED_DIR, LearnedPolicy

    folder = {"shipped": SHIPPED_DIR, "shipped-truth": SHIPPED_DIR.with_name("shipped_truth")}
    path = folder.get(name, FsPath(name))
    if not (path.is_dir() or (path.is_file() and path.suffix == ".zip")):
        raise ValueError(
            f"policy must be one of {POLICY_NAMES} or a folder/zip saved by `ftc-gym train`, "
            f"got {name!r}"
        )
    pol = LearnedPolicy.load(path, trust_pickle=trust_pickle)
    return pol, pol.make_kwargs


def evaluate(
    policies: list[str], episodes: int = 100, seed: int = 100_000, out: str | FsPath = "eval",
    progress: bool = True, trust_pickle: bool = False,
) -> dict[str, dict[str, float]]:  # fmt: skip
    """Evaluate each policy on the same seeds; returns ``evaluation.json``'s mapping.

    Metrics: ``success_rate`` (reached the path's end), ``mean_time_s`` (mean episode
    duration; failures count their full 15 s), ``mean_time_to_finish_s`` (successes
    only, None if none), ``mean_cross_track`` (in, true position), ``rmse_xy`` (in, the
    localization's true RMSE), ``paper_xy``.
    """
    if isinstance(episodes, bool) or not isinstance(episodes, int) or episodes < 1:
        raise ValueError(f"episodes must be an int >= 1, got {episodes!r}")
    outdir = FsPath(out)
    outdir.mkdir(parents=True, exist_ok=True)
    results: dict[str, dict[str, float]] = {}
    logs: dict[str, dict[str, np.ndarray]] = {}
    for name in policies:
        pol, make_kwargs = load_policy(name, trust_pickle)
        obs_mode = make_kwargs["observation"]
        env = gym.make("FTCMecanum-v0", **make_kwargs)
        rows = []
        it = range(episodes)
        if progress:
            from tqdm import tqdm

            it = tqdm(it, desc=name, unit="ep")
        for k in it:
            log = EpisodeLog() if k == 0 else None
            rows.append(run_episode(env, pol, seed + k, log))
            if log is not None:
                logs[name] = log.arrays()
        env.close()
        ok = [r for r in rows if r["success"]]
        results[name] = {
            "success_rate": float(np.mean([r["success"] for r in rows])),
            "mean_time_s": float(np.mean([r["time_s"] for r in rows])),
            # None (JSON null) when no episode finished: strict JSON has no NaN
            "mean_time_to_finish_s": float(np.mean([r["time_s"] for r in ok])) if ok else None,
            "mean_cross_track": float(np.mean([r["mean_cross_track"] for r in rows])),
            "rmse_xy": float(np.mean([r["rmse_xy"] for r in rows])),
            "paper_xy": float(np.mean([r["paper_xy"] for r in rows])),
            "episodes": float(episodes),
            "observation": obs_mode,  # type: ignore[dict-item]
        }
    (outdir / "evaluation.json").write_text(json.dumps(results, indent=2, allow_nan=False))
    (outdir / "evaluation.md").write_text(table(results, seed, episodes))
    _plot(outdir / "evaluation.png", logs)
    return results


def table(results: dict[str, dict[str, Any]], seed: int, episodes: int) -> str:
    """A markdown table of :func:`evaluate`'s results."""
    lines = [
        f"Seeds {seed}..{seed + episodes - 1} ({episodes} episodes per policy).", "",
        "| policy | observation | success | mean time (s) | time to finish (s) | "
        "mean cross-track (in) | (x, y) RMSE (in) |",
        "| --- | --- | --- | --- | --- | --- | --- |",
    ]  # fmt: skip
    for name, r in results.items():
        lines.append(
            f"| {name} | {r['observation']} | {100 * r['success_rate']:.0f} % | "
            f"{r['mean_time_s']:.2f} | {_fmt(r['mean_time_to_finish_s'])} | "
            f"{r['mean_cross_track']:.2f} | {r['rmse_xy']:.2f} |"
        )
    return "\n".join(lines) + "\n"


def _fmt(v: float | None) -> str:
    return "—" if v is None else f"{v:.2f}"


def _plot(path: FsPath, logs: dict[str, dict[str, np.ndarray]]) -> None:
    cfg = EnvConfig()
    fig = Figure(figsize=(6.5, 5.5))
    FigureCanvasAgg(fig)
    ax = fig.add_subplot(1, 1, 1)
    draw_field(ax, cfg.field, cfg.path)
    for name, lg in logs.items():
        ax.plot(lg["state"][:, 0], lg["state"][:, 1], lw=1.2, label=f"{name} (true)")
    ax.legend(fontsize=7, loc="upper left")
    ax.set_title("Trajectories on the first evaluation seed")
    fig.savefig(path, dpi=110, bbox_inches="tight")
