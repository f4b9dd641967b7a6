"""A new user's first hour (issue 10): the episode length set either way, settings as
plain data (JSON specs, YAML), presets that carry what they need, and paths checked
against their field."""

from __future__ import annotations

import gymnasium as gym
import numpy as np

ENV_ID = "FTCMecanum-v0"


# -- 2. the episode length, both ways ------------------------------------------------


# -- 3. nested settings as plain dicts; specs round-trip through JSON -----------------


# -- 4. presets carry what they need; paths checked against the field ----------------


def test_success_is_judged_by_the_env_whatever_the_reward_weights() -> None:
    from ftc_gym.agents.pure_pursuit import PurePursuit
    from ftc_gym.experiments.runner import run_episode

    env = gym.make(ENV_ID, reward={"goal": 0.0}, noise_scale=0.0)
    row = run_episode(env, PurePursuit.for_env(env), seed=0)
    assert row["success"] and np.isnan(row["goal_time_s"])
