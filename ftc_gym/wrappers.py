"""Gymnasium wrappers for ``FTCMecanum-v0`` beyond the EKF (:mod:`ftc_gym.estimation.wrapper`)."""

from __future__ import annotations

from typing import Any, SupportsFloat

import gymnasium as gym
import numpy as np

__all__ = ["PolicyPeriod"]


class PolicyPeriod(gym.Wrapper, gym.utils.RecordConstructorArgs):
    """Hold each action for ``repeat`` control steps: a longer policy period while the
    simulation and the EKF keep running every control step (10 ms) underneath.

    The reward is the sum over the held steps and ``info["reward_terms"]`` the sum of the
    terms; observation, flags and the rest of ``info`` are the last step's (the episode
    may end inside the period: the remaining steps are not taken).
    """

    def __init__(self, env: gym.Env, repeat: int) -> None:
        if isinstance(repeat, bool) or not isinstance(repeat, (int, np.integer)) or repeat < 1:
            raise ValueError(f"repeat must be an int >= 1 (control steps), got {repeat!r}")
        gym.utils.RecordConstructorArgs.__init__(self, repeat=int(repeat))
        gym.Wrapper.__init__(self, env)
        self.repeat = int(repeat)

    def step(self, action: Any) -> tuple[Any, SupportsFloat, bool, bool, dict[str, Any]]:
        """Apply ``action`` for up to ``repeat`` control steps."""
        total = 0.0
        terms: dict[str, float] = {}
        for _ in range(self.repeat):
            obs, reward, terminated, truncated, info = self.env.step(action)
            total += float(reward)
            for k, v in info.get("reward_terms", {}).items():
                terms[k] = terms.get(k, 0.0) + float(v)
            if terminated or truncated:
                break
        info["reward_terms"] = terms
        return obs, total, terminated, truncated, info
