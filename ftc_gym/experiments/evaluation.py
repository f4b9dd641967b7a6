"""``ftc-gym evaluate``: policies (learned or pure pursuit) on the same held-out seeds.

Every policy runs episodes ``seed .. seed + episodes - 1`` of ``FTCMecanum-v0`` through
the one evaluation path (:func:`ftc_gym.experiments.runner.run_episode`), by default on
what it was trained on: its observation and its training env's settings (path, field,
timing, camera, policy period, ...; ``training.json``), without the training curriculum
(episodes start at the path's start) and the reward weights (the metrics do not depend
on them). ``env_kwargs`` override those settings for every policy. Pure pursuit runs on
the default env (the accuracy path, 15 s) unless overridden. Writes ``evaluation.json``
(policy name -> metrics and the env settings used), ``evaluation.md`` (a table) and
``evaluation.png`` (trajectories).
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
from ftc_gym.agents.rl import merge_settings, settings_as_data
from ftc_gym.experiments.figures import draw_field
from ftc_gym.experiments.runner import EpisodeLog, run_episode
from ftc_gym.output import check_folder

__all__ = ["load_policy", "evaluate", "POLICY_NAMES", "TRACE_COLOURS"]

POLICY_NAMES = ("shipped", "shipped-truth", "robust", "pure-pursuit")
#: Trajectory colours of ``evaluation.png``, in policy order: none is the wall images'
#: green (:func:`~ftc_gym.experiments.figures.draw_field`) or the path's and walls' greys.
TRACE_COLOURS = (
    "tab:blue",
    "tab:orange",
    "tab:purple",
    "tab:red",
    "tab:brown",
    "tab:pink",
    "tab:cyan",
    "tab:olive",
    "black",
)


def load_policy(name: str, trust_pickle: bool = False) -> tuple[Any, dict[str, Any]]:
    """``(policy, gymnasium.make keywords)`` for a policy name, a folder saved by
    ``ftc-gym train`` (the project's format) or, with ``trust_pickle`` (it runs code from
    the file), an SB3 ``.zip``. The keywords are what the policy was trained on
    (:attr:`~ftc_gym.agents.rl.LearnedPolicy.make_kwargs`: its observation and training
    env settings); pure pursuit's are the default env's."""
    if name == "pure-pursuit":
        return PurePursuit("accuracy"), {"observation": "estimate"}
    from ftc_gym.agents.rl import SHIPPED_DIR, LearnedPolicy

    folder = {
        "shipped": SHIPPED_DIR,
        "shipped-truth": SHIPPED_DIR.with_name("shipped_truth"),
        "robust": SHIPPED_DIR.with_name("shipped_robust"),
    }
    path = folder.get(name, FsPath(name))
    if name in folder and not path.is_dir():
        raise FileNotFoundError(f"policy {name!r}: {path} is missing from this installation")
    kinds = f"one of {POLICY_NAMES} or a folder/zip saved by `ftc-gym train`"
    if not path.exists():
        raise FileNotFoundError(f"policy {name!r}: there is no folder or file {path} ({kinds})")
    if not (path.is_dir() or path.suffix == ".zip"):
        raise ValueError(f"policy {name!r}: {path} is a file but not an SB3 .zip (policy: {kinds})")
    pol = LearnedPolicy.load(path, trust_pickle=trust_pickle)
    return pol, pol.make_kwargs


def _policy_env(name: str, pol: Any, kw: dict[str, Any]) -> tuple[Any, gym.Env]:
    """The env a policy runs on, checked to give the observations its network takes;
    pure pursuit is set up for the env's path and geometry."""
    try:
        env = gym.make("FTCMecanum-v0", **kw)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"policy {name!r}: cannot make FTCMecanum-v0 with {kw}: {exc}") from exc
    if isinstance(pol, PurePursuit):
        return PurePursuit.for_env(env), env
    want = getattr(getattr(pol.model, "observation_space", None), "shape", None)
    got = env.observation_space.shape
    if want is not None and tuple(want) != tuple(got):
        env.close()
        raise ValueError(
            f"policy {name!r}: its network takes observations of shape {tuple(want)}, but "
            f"the {kw.get('observation')!r} observation its training.json names has shape "
            f"{tuple(got)}"
        )
    return pol, env


def summarize_episodes(rows: list[dict[str, Any]], env_kwargs: dict[str, Any]) -> dict[str, Any]:
    """One policy's ``evaluation.json`` entry from its episodes' rows
    (:func:`ftc_gym.experiments.runner.run_episode`) and the ``gymnasium.make`` keywords
    they ran with (see :func:`evaluate` for the metrics)."""
    ok = [r for r in rows if r["success"]]

    def localization(key: str) -> float | None:
        # None (JSON null) where no estimator ran (the raw regime): nothing to score
        return float(np.mean([r[key] for r in rows])) if all(key in r for r in rows) else None

    return {
        "success_rate": float(np.mean([r["success"] for r in rows])),
        "mean_time_s": float(np.mean([r["time_s"] for r in rows])),
        # None (JSON null) when no episode finished: strict JSON has no NaN
        "mean_time_to_finish_s": float(np.mean([r["time_s"] for r in ok])) if ok else None,
        "mean_cross_track": float(np.mean([r["mean_cross_track"] for r in rows])),
        "rmse_xy": localization("rmse_xy"),
        "paper_xy": localization("paper_xy"),
        "episodes": float(len(rows)),
        "observation": env_kwargs.get("observation", "estimate"),
        "env_kwargs": env_kwargs,
    }


def evaluate(
    policies: list[str],
    episodes: int = 100,
    seed: int = 100_000,
    out: str | FsPath = "eval",
    progress: bool = True,
    trust_pickle: bool = False,
    env_kwargs: dict[str, Any] | None = None,
) -> dict[str, dict[str, Any]]:
    """Evaluate each policy on the same seeds; returns ``evaluation.json``'s mapping.

    Each policy runs on ``gymnasium.make`` keywords :func:`load_policy` gives (what it was
    trained on) with ``env_kwargs`` on top (nested dicts merged key by key, e.g.
    ``{"timing": {"episode_time": 30.0}}``). Metrics: ``success_rate`` (reached the path's
    end), ``mean_time_s`` (mean episode duration; failures count their full time limit),
    ``mean_time_to_finish_s`` (successes only, None if none), ``mean_cross_track`` (in,
    true position), ``rmse_xy`` (in, the localization's true RMSE), ``paper_xy``; and
    ``env_kwargs``, the keywords the episodes ran with.
    """
    if isinstance(episodes, bool) or not isinstance(episodes, int) or episodes < 1:
        raise ValueError(f"episodes must be an int >= 1, got {episodes!r}")
    check_folder(out, "out")
    override = settings_as_data(dict(env_kwargs or {}), "env_kwargs")
    loaded: list[tuple[str, Any, dict[str, Any], gym.Env]] = []
    try:  # every policy and its settings are checked before any episode runs
        for name in policies:
            pol, make_kwargs = load_policy(name, trust_pickle)
            kw = merge_settings(make_kwargs, override)
            pol, env = _policy_env(name, pol, kw)
            loaded.append((name, pol, kw, env))
    except BaseException:
        for *_, env in loaded:
            env.close()
        raise
    outdir = FsPath(out)
    outdir.mkdir(parents=True, exist_ok=True)
    results: dict[str, dict[str, Any]] = {}
    logs: dict[str, dict[str, np.ndarray]] = {}
    configs: dict[str, Any] = {}
    for name, pol, kw, env in loaded:
        configs[name] = env.unwrapped.config
        rows = []
        it = range(episodes)
        if progress:
            from ftc_gym.progress import progress_bar

            it = progress_bar(it, desc=name, unit="ep")
        for k in it:
            log = EpisodeLog() if k == 0 else None
            rows.append(run_episode(env, pol, seed + k, log))
            if log is not None:
                logs[name] = log.arrays()
        env.close()
        results[name] = summarize_episodes(rows, kw)
    (outdir / "evaluation.json").write_text(json.dumps(results, indent=2, allow_nan=False))
    (outdir / "evaluation.md").write_text(table(results, seed, episodes))
    plot_trajectories(outdir / "evaluation.png", logs, configs)
    return results


def table(results: dict[str, dict[str, Any]], seed: int, episodes: int) -> str:
    """A markdown table of :func:`evaluate`'s results."""
    lines = [
        f"Seeds {seed}..{seed + episodes - 1} ({episodes} episodes per policy).",
        "",
        "| policy | observation | success | mean time (s) | time to finish (s) | "
        "mean cross-track (in) | (x, y) RMSE (in) |",
        "| --- | --- | --- | --- | --- | --- | --- |",
    ]
    for name, r in results.items():
        lines.append(
            f"| {name} | {r['observation']} | {100 * r['success_rate']:.0f} % | "
            f"{r['mean_time_s']:.2f} | {_fmt(r['mean_time_to_finish_s'])} | "
            f"{r['mean_cross_track']:.2f} | {_fmt(r['rmse_xy'])} |"
        )
    notes = [
        f"- {name}: `{json.dumps(_settings(r))}`" for name, r in results.items() if _settings(r)
    ]
    if notes:
        lines += ["", "Env settings (beyond the defaults of FTCMecanum-v0):", *notes]
    return "\n".join(lines) + "\n"


def _settings(r: dict[str, Any]) -> dict[str, Any]:
    return {k: v for k, v in (r.get("env_kwargs") or {}).items() if k != "observation"}


def _fmt(v: float | None) -> str:
    return "—" if v is None else f"{v:.2f}"


def plot_trajectories(
    path: FsPath, logs: dict[str, dict[str, np.ndarray]], configs: dict[str, Any]
) -> Figure:
    """``evaluation.png``: each policy's true trajectory on the first seed, one panel per
    field and path the policies ran on, each policy in its own colour
    (:data:`TRACE_COLOURS`, never the wall images' green)."""
    panels: list[tuple[Any, list[str]]] = []
    for name in logs:
        cfg = configs[name]
        for key, names in panels:
            if key.field == cfg.field and key.path == cfg.path:
                names.append(name)
                break
        else:
            panels.append((cfg, [name]))
    colour = {name: TRACE_COLOURS[i % len(TRACE_COLOURS)] for i, name in enumerate(logs)}
    fig = Figure(figsize=(6.5 * max(len(panels), 1), 5.5))
    FigureCanvasAgg(fig)
    for j, (cfg, names) in enumerate(panels):
        ax = fig.add_subplot(1, len(panels), j + 1)
        draw_field(ax, cfg.field, cfg.path)
        for name in names:
            lg = logs[name]
            ax.plot(
                lg["state"][:, 0],
                lg["state"][:, 1],
                lw=1.2,
                color=colour[name],
                label=f"{name} (true)",
            )
        ax.legend(fontsize=7, loc="upper left")
        ax.set_title(f"{cfg.path.name} path: trajectories on the first evaluation seed", fontsize=9)
    fig.savefig(path, dpi=110, bbox_inches="tight")
    return fig
