"""The entry point behind ``gymnasium.make("FTCMecanum-v0")``."""

from __future__ import annotations

from typing import Any

import gymnasium as gym

from ftc_gym.config import FilterConfig
from ftc_gym.env import FTCMecanumEnv

__all__ = ["make_ftc_env", "OBSERVATIONS"]

OBSERVATIONS = ("estimate", "truth", "raw")


def make_ftc_env(
    observation: str = "estimate",
    localization: str = "model+odometry+camera",
    filter_config: FilterConfig | None = None,
    policy_period: float | None = None,
    **kwargs: Any,
) -> gym.Env:
    """Build ``FTCMecanum-v0``.

    ``observation="estimate"`` (default): the EKF wrapper's observation in the given
    ``localization`` mode; ``"truth"``: the same layout from the true state (an oracle);
    ``"raw"``: the sensor packet of :class:`~ftc_gym.env.FTCMecanumEnv` (no filter).
    ``policy_period`` (s): hold each action for this long (a whole multiple of the
    control period) while the EKF keeps running every control step
    (:class:`ftc_gym.wrappers.PolicyPeriod`). Other keywords go to
    :class:`~ftc_gym.env.FTCMecanumEnv` (``config=``, ``render_mode=``, or
    :class:`~ftc_gym.config.EnvConfig` fields).
    """
    if observation not in OBSERVATIONS:
        raise ValueError(f"observation must be one of {OBSERVATIONS}, got {observation!r}")
    from ftc_gym.estimation.modes import mode_id

    mode_id(localization)  # checked even where unused (observation="raw")
    if policy_period is not None:
        from ftc_gym._validate import check_range

        check_range("policy_period", policy_period, 0.0, low_open=True, unit="s")
    env: gym.Env = FTCMecanumEnv(**kwargs)
    if observation != "raw":
        from ftc_gym.estimation.wrapper import LocalizationWrapper

        env = LocalizationWrapper(env, localization, observation, filter_config)
    if policy_period is not None:
        from ftc_gym._validate import ticks_of
        from ftc_gym.wrappers import PolicyPeriod

        period = env.unwrapped.config.timing.control_period
        repeat = ticks_of("policy_period", policy_period, period, step="control period")
        env = PolicyPeriod(env, repeat)
    return env
