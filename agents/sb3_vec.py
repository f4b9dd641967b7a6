"""A Stable-Baselines3 ``VecEnv`` over the native :class:`ftc_gym.vector.FTCMecanumVectorEnv`.

SB3's API resets a finished sub-env within the same step and returns the terminal
observation in ``infos[i]["terminal_observation"]``; the native env does exactly that
with ``autoreset_mode=SAME_STEP``, so this adapter only reshapes the batched info into
SB3's list of dicts. It imports stable-baselines3, so ``import ftc_gym`` never does.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium.vector import AutoresetMode
from stable_baselines3.common.vec_env.base_vec_env import VecEnv, VecEnvIndices, VecEnvStepReturn

from ftc_gym.vector import FTCMecanumVectorEnv

__all__ = ["FTCSB3VecEnv"]


class FTCSB3VecEnv(VecEnv):
    """SB3 ``VecEnv`` of ``num_envs`` robots stepped by the native vector env.

    Keyword arguments go to :class:`~ftc_gym.vector.FTCMecanumVectorEnv` (``config``,
    ``observation``, ``localization``, ``threads``, EnvConfig overrides). Infos carry
    ``terminal_observation``, ``TimeLimit.truncated``, ``is_success`` and the episode's
    ``localization`` metrics on the step that ends an episode, and are empty otherwise.
    """

    def __init__(self, num_envs: int, **kwargs: Any) -> None:
        if "autoreset_mode" in kwargs:
            raise ValueError("FTCSB3VecEnv always uses autoreset_mode=SAME_STEP (SB3's API)")
        self.venv = FTCMecanumVectorEnv(num_envs, autoreset_mode=AutoresetMode.SAME_STEP, **kwargs)
        super().__init__(
            num_envs, self.venv.single_observation_space, self.venv.single_action_space
        )
        self._actions: np.ndarray | None = None
        self.render_mode = None

    def reset(self) -> np.ndarray:
        """Reset every sub-env (with the seeds given to :meth:`seed`, if any)."""
        seeds = self._seeds if any(s is not None for s in self._seeds) else None
        obs, _ = self.venv.reset(seed=seeds)
        self._reset_seeds()
        self._reset_options()
        self.reset_infos = [{} for _ in range(self.num_envs)]
        return obs

    def step_async(self, actions: np.ndarray) -> None:
        """Store the actions for :meth:`step_wait`."""
        self._actions = np.asarray(actions)

    def step_wait(self) -> VecEnvStepReturn:
        """Step all sub-envs; finished ones are reset within the step (SB3 semantics)."""
        assert self._actions is not None, "step_async first"
        obs, rewards, terminated, truncated, info = self.venv.step(self._actions)
        dones = terminated | truncated
        infos: list[dict[str, Any]] = [{} for _ in range(self.num_envs)]
        if dones.any():
            final_obs = info["final_obs"]
            fin = info["final_info"]
            loc = fin.get("localization")
            for i in np.flatnonzero(dones):
                d = infos[i]
                d["terminal_observation"] = final_obs[i]
                d["TimeLimit.truncated"] = bool(truncated[i] and not terminated[i])
                d["is_success"] = bool(fin["is_success"][i])
                d["episode_end"] = str(fin["episode_end"][i])
                if loc is not None:
                    d["localization"] = {k: v[i].item() for k, v in loc.items()}
        return obs, rewards.astype(np.float32), dones, infos

    def close(self) -> None:
        """Nothing to release."""

    def get_images(self) -> Sequence[np.ndarray | None]:
        """The native env does not render."""
        return [None] * self.num_envs

    def get_attr(self, attr_name: str, indices: VecEnvIndices = None) -> list[Any]:
        """The native env's attribute, once per requested sub-env."""
        return [getattr(self.venv, attr_name)] * len(self._get_indices(indices))

    def set_attr(self, attr_name: str, value: Any, indices: VecEnvIndices = None) -> None:
        """Not supported: the sub-envs share one configuration."""
        raise AttributeError("FTCSB3VecEnv sub-envs share one configuration; rebuild instead")

    def env_method(
        self,
        method_name: str,
        *method_args: Any,
        indices: VecEnvIndices = None,
        **method_kwargs: Any,
    ) -> list[Any]:
        """Call a method of the native env once (shared by all sub-envs)."""
        out = getattr(self.venv, method_name)(*method_args, **method_kwargs)
        return [out] * len(self._get_indices(indices))

    def env_is_wrapped(
        self, wrapper_class: type[gym.Wrapper], indices: VecEnvIndices = None
    ) -> list[bool]:
        """No gymnasium wrappers sit inside the native env."""
        return [False] * len(self._get_indices(indices))
