"""``gymnasium.make("FTCMecanum-v0", ...)`` (``ftc_gym/registration.py``): the episode
length set by ``max_episode_steps`` or by the timing, and specs that round-trip through
JSON."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.envs.registration import EnvSpec

from ftc_gym import Camera, EnvConfig, Path, RewardWeights, Timing
from ftc_gym.config import FilterConfig

ENV_ID = "FTCMecanum-v0"


def run_to_end(env: gym.Env, seed: int = 0, limit: int = 10_000) -> tuple[int, bool, dict]:
    """Zero actions until the episode ends: (steps, truncated, last info)."""
    env.reset(seed=seed)
    for k in range(1, limit + 1):
        _, _, terminated, truncated, info = env.step(np.zeros(4, dtype=np.float32))
        if terminated or truncated:
            return k, bool(truncated), info
    raise AssertionError("episode did not end")


def _round_trip(env: gym.Env) -> gym.Env:
    spec = EnvSpec.from_json(env.spec.to_json())
    return gym.make(spec)


@pytest.mark.parametrize("steps", [200, 3000])
def test_make_max_episode_steps_sets_the_episode_length(steps: int) -> None:
    env = gym.make(ENV_ID, max_episode_steps=steps)
    assert env.spec is not None and env.spec.max_episode_steps == steps
    assert env.unwrapped.config.timing.max_control_steps == steps
    k, truncated, info = run_to_end(env)
    assert k == steps and truncated
    assert info["episode_end"] == "time_limit" and "localization" in info
    assert info["localization"]["steps"] == steps


def test_max_episode_steps_counts_policy_steps_with_a_policy_period() -> None:
    env = gym.make(ENV_ID, policy_period=0.05, max_episode_steps=40)
    k, truncated, info = run_to_end(env)
    assert (k, truncated) == (40, True) and info["time"] == pytest.approx(2.0)
    assert "localization" in info


def test_max_episode_steps_disagreeing_with_an_explicit_timing_raises() -> None:
    with pytest.raises(ValueError, match="max_episode_steps=200.*episode_time=30"):
        gym.make(ENV_ID, max_episode_steps=200, timing=Timing(episode_time=30.0))
    # agreeing is fine
    env = gym.make(ENV_ID, max_episode_steps=200, timing={"episode_time": 2.0})
    assert env.unwrapped.config.timing.episode_time == 2.0


@pytest.mark.parametrize("bad", [0, -5, 2.5, True])
def test_bad_max_episode_steps_raises(bad: object) -> None:
    from ftc_gym.registration import episode_settings

    with pytest.raises(ValueError, match="max_episode_steps"):
        episode_settings(EnvConfig(), None, bad)  # type: ignore[arg-type]


def test_without_max_episode_steps_the_timing_rules() -> None:
    env = gym.make(ENV_ID, timing={"episode_time": 3.0})
    assert run_to_end(env)[:2] == (300, True)


@pytest.mark.parametrize(
    "kwargs",
    [
        {"camera": Camera(fov_deg=90), "reward": RewardWeights(goal=5.0)},
        {"camera": {"fov_deg": 90}, "noise_scale": 0.5},
        {"config": EnvConfig(field="freight_frenzy", noise_scale=0.0)},
        {"path": Path(((0.0, 0.0), (40.0, 0.0), (40.0, 30.0)), name="L")},
        {"path": [(0.0, 0.0), (30.0, 20.0, 1.0)]},
        {"filter_config": FilterConfig(lookahead=8.0), "localization": "model+odometry"},
        {"policy_period": 0.03, "observation": "truth"},
    ],
    ids=["dataclasses", "dicts", "config", "path", "list-path", "filter", "period"],
)
def test_spec_round_trips_through_json(kwargs: dict) -> None:
    env = gym.make(ENV_ID, **kwargs)
    env2 = _round_trip(env)
    assert env2.unwrapped.config == env.unwrapped.config
    o1, _ = env.reset(seed=3)
    o2, _ = env2.reset(seed=3)
    a = np.full(4, 0.4, dtype=np.float32)
    for _ in range(5):
        o1, r1, *_ = env.step(a)
        o2, r2, *_ = env2.step(a)
    assert np.array_equal(o1, o2) and r1 == r2
