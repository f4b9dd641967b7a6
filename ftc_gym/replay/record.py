"""Recording: simulated episodes written in the log format, truth included.

:class:`RecordLog` wraps any ``FTCMecanum-v0`` env (raw or with its estimator) and
keeps each episode's packets (``env.unwrapped.packet``) and true states; an episode
ends at termination, truncation, the next reset or :meth:`RecordLog.close`. Its logs
replay (:func:`~ftc_gym.replay.run.replay`) with the same estimator and config to the
online filter's estimates bit for bit: the packets are the ones the online filter read,
written to 17 significant digits.
"""

from __future__ import annotations

import os
from collections.abc import Callable
from pathlib import Path as FsPath
from typing import Any

import gymnasium as gym
import numpy as np

from ftc_gym.replay.format import Log, LogMeta, write_log

__all__ = ["RecordLog", "log_of_episode", "meta_of_env"]


def meta_of_env(env: gym.Env, source: str = "") -> LogMeta:
    """The sidecar of ``env``'s world: its geometry, camera, field, control period,
    truth step and true start state (at the last reset)."""
    raw = env.unwrapped
    c = raw.config
    return LogMeta(
        geometry=c.geometry,
        camera=c.camera,
        field=c.field,
        period=c.timing.control_period,
        dt=c.timing.dt,
        start=tuple(float(v) for v in raw.state),
        source=source,
    )


def log_of_episode(packets: np.ndarray, truth: np.ndarray, meta: LogMeta) -> Log:
    """A log of one episode's packets (``(T,)`` PACKET_DTYPE) and true states (T, 6)."""
    valid = packets["camera_valid"].astype(np.int64)
    return Log(
        t=packets["time"].astype(np.float64),
        encoders=packets["encoders"].astype(np.float64),
        camera_valid=valid,
        camera=np.where(valid[:, None] == 1, packets["camera"], 0.0),
        camera_image=np.where(valid == 1, packets["image"], -1).astype(np.int64),
        camera_time=np.where(valid == 1, packets["camera_time"], 0.0),
        camera_sd=np.where(valid[:, None] == 1, packets["camera_sd"], 0.0),
        wheels=packets["wheels"].astype(np.float64),
        truth=np.asarray(truth, dtype=np.float64),
        meta=meta,
    )


class RecordLog(gym.Wrapper):
    """Keep each episode of ``env`` as a :class:`~ftc_gym.replay.format.Log`.

    ``on_episode(log)`` is called with each finished episode's log (default: append to
    :attr:`logs`); ``out`` (a folder) writes each as ``episode_<k>.csv`` with its
    sidecar instead. ``source`` goes in each sidecar (what made the episode).
    """

    def __init__(
        self,
        env: gym.Env,
        out: str | os.PathLike[str] | None = None,
        on_episode: Callable[[Log], None] | None = None,
        source: str = "",
    ) -> None:
        super().__init__(env)
        self.logs: list[Log] = []
        self.out = None if out is None else FsPath(out)
        self.source = source
        self.episodes = 0
        self._on_episode = on_episode
        self._packets: list[np.ndarray] = []
        self._truth: list[np.ndarray] = []
        self._meta: LogMeta | None = None

    def reset(self, **kwargs: Any) -> tuple[Any, dict[str, Any]]:
        self._finish()
        obs, info = self.env.reset(**kwargs)
        self._meta = meta_of_env(self.env, self.source)
        return obs, info

    def step(self, action: Any) -> tuple[Any, Any, bool, bool, dict[str, Any]]:
        obs, reward, terminated, truncated, info = self.env.step(action)
        raw = self.env.unwrapped
        self._packets.append(raw.packet)
        self._truth.append(np.array(raw.state, dtype=np.float64))
        if terminated or truncated:
            self._finish()
        return obs, reward, terminated, truncated, info

    def close(self) -> None:
        self._finish()
        super().close()

    def _finish(self) -> None:
        if not self._packets or self._meta is None:
            self._packets, self._truth = [], []
            return
        log = log_of_episode(np.stack(self._packets), np.stack(self._truth), self._meta)
        self._packets, self._truth = [], []
        if self.out is not None:
            write_log(log, self.out / f"episode_{self.episodes:03d}.csv")
        if self._on_episode is not None:
            self._on_episode(log)
        if self.out is None and self._on_episode is None:
            self.logs.append(log)
        self.episodes += 1
