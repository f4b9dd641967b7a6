"""Episodes of the single or the vector env driven by pure pursuit on the true pose, so
that every run of a seed sees the same robot path whatever its estimator does."""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np

from ftc_gym.agents.pure_pursuit import PurePursuit

#: The per-step ``info`` entries :func:`episode` records by default.
RECORDED = ("estimate", "covariance_diag", "camera_gated", "camera_fused")


def episode(
    env: gym.Env | gym.vector.VectorEnv, seed: int = 1, keys: tuple[str, ...] = RECORDED
) -> dict[str, Any]:
    """One episode of ``env`` from ``seed``, pure pursuit on the true pose: the ``info``
    entries ``keys`` of every step, stacked (``(steps, ...)``; a vector env's with a
    sub-env axis), and the last step's ``localization``. A vector env's episode ends at
    the first step any sub-env ends."""
    _, info = env.reset(seed=seed)
    pursuit = PurePursuit.for_env(env)
    rec: dict[str, list] = {k: [] for k in keys}
    vector = hasattr(env, "num_envs")
    while True:
        act = pursuit.act(np.asarray(info["state"]).reshape(-1, 6)[:, :3])
        _, _, term, trunc, info = env.step(act if vector else act[0])
        for k in keys:
            rec[k].append(np.copy(info[k]))
        if np.any(term) or np.any(trunc):
            break
    out: dict[str, Any] = {k: np.array(v) for k, v in rec.items()}
    out["localization"] = info["localization"]
    return out
