"""``ftc-gym replay`` and ``ftc-gym record``: their folders of results, written whole.

:func:`replay_to_folder` writes ``estimates.csv`` (t, the state, the covariance's
diagonal), ``metrics.json`` (with truth: ``info["localization"]``'s metrics), ``replay.json``
(what was replayed: rows, duration, gaps, the estimator, unused columns),
``replay.png`` and, with ``wpilog``, ``replay.wpilog`` for AdvantageScope.
:func:`record_to_folder` writes ``episode_<k>.csv`` with its sidecar (and
``episode_<k>.wpilog``). Both stage their files beside ``out`` and move them in when
all are written (:mod:`ftc_gym.output`): an error leaves nothing half written.
"""

from __future__ import annotations

import json
import os
import time
from pathlib import Path as FsPath
from typing import Any

import numpy as np

from ftc_gym.output import check_out_folder, staged_folder
from ftc_gym.replay.format import Log, write_log
from ftc_gym.replay.run import ReplayResult, replay

__all__ = ["replay_to_folder", "record_to_folder", "REPLAY_FILES", "write_estimates"]

#: The entries ``replay_to_folder`` writes (a previous run's are replaced).
REPLAY_FILES = ("estimates.csv", "metrics.json", "replay.json", "replay.png", "replay.wpilog")


def write_estimates(res: ReplayResult, path: FsPath) -> None:
    """``estimates.csv``: the columns of :meth:`ReplayResult.estimates`, 17 digits."""
    cols = res.estimates()
    data = np.column_stack(list(cols.values()))
    with path.open("w", newline="") as f:
        f.write(",".join(cols) + "\n")
        np.savetxt(f, data, fmt="%.17g", delimiter=",")


def _summary(res: ReplayResult, source: str, elapsed: float) -> dict[str, Any]:
    log = res.log
    return {
        "log": source,
        "estimator": res.estimator,
        "rows": len(log),
        "duration_s": float(log.t[-1]),
        "camera_fixes": int(np.sum(log.camera_valid)),
        "wheel_speeds": log.wheels is not None,
        "truth": log.truth is not None,
        "gaps": res.gaps,
        "unused_columns": sorted(log.extra),
        "source": log.meta.source,
        "sidecar": log.meta.to_json(),
        "elapsed_s": elapsed,
    }


def replay_to_folder(
    log: Log,
    out: str | os.PathLike[str],
    *,
    source: str = "",
    wpilog: bool = False,
    figure: bool = True,
    **options: Any,
) -> tuple[ReplayResult, FsPath]:
    """Replay ``log`` (:func:`~ftc_gym.replay.run.replay` with ``options``) and write the
    results into the folder ``out``; returns the result and the folder."""
    folder = check_out_folder(out, REPLAY_FILES)
    t0 = time.perf_counter()
    res = replay(log, **options)
    elapsed = time.perf_counter() - t0
    with staged_folder(folder, REPLAY_FILES) as stage:
        write_estimates(res, stage / "estimates.csv")
        if res.metrics is not None:
            (stage / "metrics.json").write_text(json.dumps(res.metrics, indent=2) + "\n")
        summary = _summary(res, source, elapsed)
        (stage / "replay.json").write_text(json.dumps(summary, indent=2) + "\n")
        if figure:
            from ftc_gym.replay.figure import fig_replay

            fig_replay(res, stage / "replay.png")
        if wpilog:
            diag = np.diagonal(res.covariance, axis1=1, axis2=2)
            meta = {"estimator": res.estimator, "log": source}
            _wpilog(stage / "replay.wpilog", res.log, res.mean, diag, meta)
    return res, folder


def _wpilog(
    path: FsPath, log: Log, mean: np.ndarray, variances: np.ndarray, meta: dict[str, str]
) -> None:
    """``log``'s truth, camera fixes and reference with an estimate (``mean``, the
    covariance's diagonal ``variances``) as a WPILib data log."""
    from ftc_gym.replay.wpilog import write_wpilog

    write_wpilog(
        path,
        log.t,
        mean,
        variances,
        truth=log.truth,
        camera=log.camera,
        camera_valid=log.camera_valid.astype(bool),
        reference=log.reference,
        metadata=meta,
    )


def record_to_folder(
    out: str | os.PathLike[str],
    episodes: int,
    seed: int,
    env_kwargs: dict[str, Any],
    *,
    localization: str = "model+odometry+camera",
    estimator: str = "ekf",
    wpilog: bool = False,
    progress: bool = True,
) -> list[FsPath]:
    """Record ``episodes`` episodes of the pure-pursuit baseline on the estimate
    (seeds ``seed``, ``seed + 1``, ...) of ``gymnasium.make("FTCMecanum-v0",
    **env_kwargs)`` into ``out`` (``episode_<k>.csv`` and sidecars, and with ``wpilog``
    each episode's online estimate as ``episode_<k>.wpilog``)."""
    from ftc_gym.progress import progress_bar

    names = [f"episode_{k:03d}{ext}" for k in range(episodes) for ext in (".csv", ".json")]
    if wpilog:
        names += [f"episode_{k:03d}.wpilog" for k in range(episodes)]
    folder = check_out_folder(out, names)
    written: list[FsPath] = []
    with staged_folder(folder, names) as stage:
        for k in progress_bar(range(episodes), desc="record", unit="episode", disable=not progress):
            log, online = _record_episode(env_kwargs, seed + k, localization, estimator)
            path = stage / f"episode_{k:03d}.csv"
            write_log(log, path)
            if wpilog:
                meta = {"estimator": estimator, "source": log.meta.source}
                _wpilog(stage / f"episode_{k:03d}.wpilog", log, *online, meta)
            written.append(folder / path.name)
    return written


def _record_episode(
    env_kwargs: dict[str, Any], seed: int, localization: str, estimator: str
) -> tuple[Log, tuple[np.ndarray, np.ndarray]]:
    """One episode of the pure-pursuit baseline, its log and its online estimates."""
    from ftc_gym.agents.pure_pursuit import PurePursuit
    from ftc_gym.experiments.runner import make_env
    from ftc_gym.replay.record import RecordLog

    source = f"ftc-gym record, seed {seed}, env {env_kwargs!r}, {localization}, {estimator}"
    env = RecordLog(make_env(localization, env_kwargs, estimator=estimator), source=source)
    pp = PurePursuit.for_env(env)
    obs, _ = env.reset(seed=seed)
    mean, var = [], []  # the online filter's estimates and covariance diagonals
    while True:
        action, _ = pp.predict(obs)
        obs, _, terminated, truncated, info = env.step(action)
        mean.append(info["estimate"])
        var.append(info["covariance_diag"])
        if terminated or truncated:
            break
    env.close()
    return env.logs[0], (np.array(mean), np.array(var))
