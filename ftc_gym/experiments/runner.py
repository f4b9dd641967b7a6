"""Run episodes of a policy on ``FTCMecanum-v0`` and Monte Carlo trials over seeds.

One evaluation path for every policy with SB3's ``predict`` (pure pursuit or learned).
Trials are independent (trial ``i`` uses seed ``seed + i``), so the results do not depend
on the number of worker processes.
"""

from __future__ import annotations

import math
import multiprocessing as mp
from collections.abc import Callable, Iterable, Sequence
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, field
from typing import Any

import gymnasium as gym
import numpy as np

import ftc_gym  # noqa: F401  (registers FTCMecanum-v0)
from agents.pure_pursuit import PurePursuit, PurePursuitConfig

__all__ = ["Trial", "EpisodeLog", "run_episode", "run_trial", "run_trials", "mean_sem"]


@dataclass
class EpisodeLog:
    """Per-step arrays of one recorded episode (truth, estimate, raw packets, time)."""

    time: list[float] = field(default_factory=list)
    state: list[np.ndarray] = field(default_factory=list)
    estimate: list[np.ndarray] = field(default_factory=list)
    raw: list[np.ndarray] = field(default_factory=list)
    camera_fused: list[bool] = field(default_factory=list)
    cross_track: list[float] = field(default_factory=list)
    progress: list[float] = field(default_factory=list)

    def arrays(self) -> dict[str, np.ndarray]:
        """The log as numpy arrays."""
        return {k: np.asarray(v) for k, v in self.__dict__.items()}


class _RawRecorder(gym.Wrapper):
    """Keeps the last raw sensor packet (sits between the raw env and the EKF wrapper)."""

    def __init__(self, env: gym.Env) -> None:
        super().__init__(env)
        self.last_raw: np.ndarray | None = None

    def reset(self, **kwargs: Any) -> tuple[np.ndarray, dict[str, Any]]:
        obs, info = self.env.reset(**kwargs)
        self.last_raw = obs
        return obs, info

    def step(self, action: Any) -> tuple[np.ndarray, Any, bool, bool, dict[str, Any]]:
        out = self.env.step(action)
        self.last_raw = out[0]
        return out


@dataclass(frozen=True)
class Trial:
    """One Monte Carlo trial: a localization mode, a seed and the env's keyword overrides."""

    mode: str
    seed: int
    env_kwargs: tuple[tuple[str, Any], ...] = ()
    wrap_heading: bool = True
    label: str = ""
    record: bool = False


def make_env(mode: str, env_kwargs: dict[str, Any], record_raw: bool = False) -> gym.Env:
    """The wrapped env in a localization mode (optionally recording the raw packets)."""
    from ftc_gym.env import FTCMecanumEnv
    from ftc_gym.estimation.wrapper import LocalizationWrapper

    base: gym.Env = FTCMecanumEnv(**env_kwargs)
    if record_raw:
        base = _RawRecorder(base)
    return LocalizationWrapper(base, localization=mode)


def run_episode(
    env: gym.Env, policy: Any, seed: int, log: EpisodeLog | None = None,
    raw_source: _RawRecorder | None = None,
) -> dict[str, Any]:  # fmt: skip
    """Run one episode of ``policy`` (SB3 ``predict``) from ``reset(seed=seed)``.

    Returns the end-of-episode ``info["localization"]`` metrics plus ``success`` (reached
    the path's end), ``time_s``, ``mean_cross_track`` (in, |error| of the true position).
    """
    obs, info = env.reset(seed=seed)
    start = np.ones(1, dtype=bool)
    ct_sum = 0.0
    n = 0
    while True:
        action, _ = policy.predict(obs, episode_start=start)
        start[0] = False
        obs, _, terminated, truncated, info = env.step(action)
        ct_sum += abs(info["cross_track"])
        n += 1
        if log is not None:
            log.time.append(info["time"])
            log.state.append(info["state"])
            log.estimate.append(info["estimate"])
            log.camera_fused.append(info["camera_fused"])
            log.cross_track.append(info["cross_track"])
            log.progress.append(info["progress"])
            if raw_source is not None and raw_source.last_raw is not None:
                log.raw.append(np.asarray(raw_source.last_raw, dtype=np.float64))
        if terminated or truncated:
            break
    out = dict(info["localization"])
    out["success"] = bool(info["reward_terms"].get("goal", 0.0) > 0.0)
    out["time_s"] = float(info["time"])
    out["mean_cross_track"] = ct_sum / max(n, 1)
    return out


def run_trial(trial: Trial) -> dict[str, Any]:
    """Run one :class:`Trial` with the pure-pursuit baseline; a flat result row."""
    kwargs = dict(trial.env_kwargs)
    env = make_env(trial.mode, kwargs, record_raw=trial.record)
    pp = PurePursuit.for_env(env, PurePursuitConfig(wrap_heading=trial.wrap_heading))
    log = EpisodeLog() if trial.record else None
    raw = env.env if trial.record else None
    res = run_episode(env, pp, trial.seed, log, raw)  # type: ignore[arg-type]
    env.close()
    row: dict[str, Any] = {"label": trial.label or trial.mode, "mode": trial.mode,
                           "seed": trial.seed, **res}  # fmt: skip
    if log is not None:
        row["log"] = log.arrays()
    return row


def run_trials(
    trials: Sequence[Trial],
    workers: int = 1,
    progress: Callable[[Iterable[Any], int], Iterable[Any]] | None = None,
) -> list[dict[str, Any]]:
    """Run trials (in order of the input) on ``workers`` processes.

    Each trial is independent and seeded, so the rows are identical for any ``workers``.
    ``progress(iterable, total)`` wraps the result stream (e.g. a tqdm bar).
    """
    if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
        raise ValueError(f"workers must be an int >= 1, got {workers!r}")
    wrap = progress or (lambda it, total: it)
    if workers == 1 or len(trials) < 2:
        return list(wrap(map(run_trial, trials), len(trials)))
    ctx = mp.get_context("fork") if "fork" in mp.get_all_start_methods() else None
    if ctx is not None:
        _warm_up(trials[0])  # compile the kernels once here; forked workers inherit them
    chunk = max(1, len(trials) // (workers * 8))
    with ProcessPoolExecutor(max_workers=workers, mp_context=ctx) as pool:
        return list(wrap(pool.map(run_trial, trials, chunksize=chunk), len(trials)))


def _warm_up(trial: Trial) -> None:
    """One step of the trial's env and controller, so numba compiles (or loads) them."""
    env = make_env(trial.mode, dict(trial.env_kwargs))
    pp = PurePursuit.for_env(env)
    obs, _ = env.reset(seed=0)
    env.step(pp.predict(obs)[0])
    env.close()


def mean_sem(values: Sequence[float]) -> dict[str, float]:
    """``{"mean", "sem"}`` of the values (sem: sample std / sqrt(n); 0 for one value)."""
    v = np.asarray(values, dtype=np.float64)
    if v.size == 0:
        raise ValueError("mean_sem needs at least one value")
    sem = float(v.std(ddof=1) / math.sqrt(v.size)) if v.size > 1 else 0.0
    return {"mean": float(v.mean()), "sem": sem}
