"""The entry point behind ``gymnasium.make("FTCMecanum-v0")``."""

from __future__ import annotations

import dataclasses
import sys
from typing import Any

import gymnasium as gym

from ftc_gym._validate import check_range, ticks_of
from ftc_gym.config import EnvConfig, FilterConfig, filter_config_of, make_config
from ftc_gym.env import FTCMecanumEnv
from ftc_gym.regimes import OBSERVATIONS, regime_of

__all__ = ["make_ftc_env", "OBSERVATIONS", "episode_settings"]


def episode_settings(
    config: EnvConfig, policy_period: float | None, max_episode_steps: int | None
) -> tuple[EnvConfig, int]:
    """``(config, repeat)``: the control steps each action is held for (``policy_period``
    in s, a whole multiple of the control period) and the config whose episode lasts
    ``max_episode_steps`` policy steps when that is given (``Timing.episode_time`` =
    steps x policy period). ``ValueError`` if an explicit ``timing`` disagrees with it."""
    period = config.timing.control_period
    repeat = 1
    if policy_period is not None:
        check_range("policy_period", policy_period, 0.0, 10.0, low_open=True, unit="s")
        repeat = ticks_of("policy_period", policy_period, period, step="control period")
    if max_episode_steps is None:
        return config, repeat
    if (
        isinstance(max_episode_steps, bool)
        or not isinstance(max_episode_steps, int)
        or not 1 <= max_episode_steps <= 10**8
    ):
        raise ValueError(f"max_episode_steps must be an int in [1, 1e8], got {max_episode_steps!r}")
    t = config.timing
    want = max_episode_steps * repeat * t.substeps
    if want == t.episode_ticks:
        return config, repeat
    if "timing" not in getattr(config, "_implied", ()):
        raise ValueError(
            f"max_episode_steps={max_episode_steps} ({want * t.dt:g} s of {repeat * period:g} s "
            f"steps) disagrees with Timing.episode_time={t.episode_time:g} s: give one of them"
        )
    timing = dataclasses.replace(t, episode_time=want * t.dt)
    out = dataclasses.replace(config, timing=timing)
    object.__setattr__(out, "_implied", getattr(config, "_implied", frozenset()) - {"timing"})
    return out, repeat


def _make_episode_steps() -> int | None:
    """The episode length ``gymnasium.make`` was asked for (its ``max_episode_steps``, or
    the spec's), when it is the caller: gymnasium applies it as an outer ``TimeLimit``
    after building the env, and the env's own time limit must agree with it."""
    frame = sys._getframe(2)
    for _ in range(4):
        if frame is None:
            return None
        if (
            frame.f_code.co_name == "make"
            and frame.f_globals.get("__name__") == "gymnasium.envs.registration"
        ):
            steps = frame.f_locals.get("max_episode_steps")
            if steps is None:
                steps = getattr(frame.f_locals.get("env_spec"), "max_episode_steps", None)
            return None if steps is None or steps == -1 else steps
        frame = frame.f_back
    return None


def make_ftc_env(
    observation: str = "estimate",
    localization: str = "model+odometry+camera",
    filter_config: FilterConfig | dict[str, Any] | None = None,
    policy_period: float | None = None,
    max_episode_steps: int | None = None,
    config: EnvConfig | dict[str, Any] | None = None,
    render_mode: str | None = None,
    estimator: Any = None,
    **overrides: Any,
) -> gym.Env:
    """Build ``FTCMecanum-v0``.

    ``observation``: one of the regimes of :mod:`ftc_gym.regimes` (what the policy sees).
    ``"estimate"`` (default): the EKF wrapper's observation in the given ``localization``
    mode; ``"estimate_no_var"``: the same without the log-variances; ``"truth"``: the
    estimate's layout from the true state (an oracle); ``"raw"``: the sensor packet's
    readings of :class:`~ftc_gym.env.FTCMecanumEnv` (no filter); ``"raw_features"``: the
    readings plus the task features of a camera-free EKF (``"model+odometry"``, whatever
    ``localization`` says) running alongside.
    ``policy_period`` (s): hold each action for this long (a whole multiple of the
    control period) while the EKF keeps running every control step
    (:class:`ftc_gym.wrappers.PolicyPeriod`). ``max_episode_steps``: the episode's length
    in (policy) steps; ``gymnasium.make(..., max_episode_steps=N)`` sets it too, so the
    env's own time limit (``Timing.episode_time``) and gymnasium's ``TimeLimit`` agree and
    the episode's summary is in the last step's info whichever ends it. ``config`` (an
    :class:`~ftc_gym.config.EnvConfig` or a dict of its fields), ``render_mode`` and
    EnvConfig fields as keywords go to :class:`~ftc_gym.env.FTCMecanumEnv`. ``estimator``:
    your own :class:`~ftc_gym.estimation.base.Estimator` (for one robot) or a factory
    ``(config, n[, filter_config=]) -> Estimator`` (given ``filter_config`` when it takes
    that keyword: :func:`~ftc_gym.estimation.base.check_estimator`) instead of the paper's
    EKF (docs/estimators.md); a spec holding one does not round-trip through JSON.
    """
    regime = regime_of(observation)
    from ftc_gym.estimation.modes import mode_id

    mode_id(localization)  # checked even where unused (observation="raw", "raw_features")
    fc = filter_config_of(filter_config)
    if max_episode_steps is None:
        max_episode_steps = _make_episode_steps()
    cfg, repeat = episode_settings(
        make_config(config, **overrides), policy_period, max_episode_steps
    )
    env: gym.Env = FTCMecanumEnv(cfg, render_mode=render_mode)
    if regime.estimator:
        from ftc_gym.estimation.wrapper import LocalizationWrapper

        env = LocalizationWrapper(env, localization, observation, fc, estimator)
    elif estimator is not None:
        raise ValueError(
            f"estimator needs an observation that runs one (one of "
            f"{tuple(n for n in OBSERVATIONS if n != 'raw')}); the raw "
            "observation runs no estimator"
        )
    if policy_period is not None:
        from ftc_gym.wrappers import PolicyPeriod

        env = PolicyPeriod(env, repeat)
    return env
