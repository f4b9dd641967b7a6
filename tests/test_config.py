"""The configuration's bounds: ``Timing``'s truth step, periods and episode length."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import ftc_gym  # noqa: F401  (registers FTCMecanum-v0)
from ftc_gym.config import MAX_EPISODE_TICKS, Timing

DT_RANGE = r"Timing\.dt must be in \[0\.0001, 10\] s"


@pytest.mark.parametrize(
    "kwargs",
    [
        {"dt": 1e-15, "control_period": 1e-15, "episode_time": 1e6},  # was an OverflowError
        {"dt": 1e-10, "control_period": 1e-3},  # was accepted: 5 s of C per step
        {"dt": 9.9e-5, "control_period": 9.9e-5, "episode_time": 9.9e-3},
    ],
)
def test_timing_refuses_a_truth_step_below_its_floor(kwargs: dict) -> None:
    with pytest.raises(ValueError, match=DT_RANGE):
        Timing(**kwargs)


def test_timing_names_the_whole_multiple_it_needs() -> None:
    with pytest.raises(ValueError, match=r"Timing\.control_period must be a positive whole"):
        Timing(dt=0.001, control_period=0.0005)
    with pytest.raises(ValueError, match=r"Timing\.episode_time must be in \(0, 1e\+06\] s"):
        Timing(dt=1e-4, control_period=1e-4, episode_time=1.5e6)


def test_the_longest_finest_episode_fits_the_core() -> None:
    """At the bounds (0.1 ms truth steps, 1e6 s episodes) the env builds and steps."""
    t = Timing(dt=1e-4, control_period=1e-4, episode_time=1e6)
    assert t.episode_ticks == MAX_EPISODE_TICKS == 10**10
    assert t.substeps == 1 and t.max_control_steps == 10**10
    env = gym.make("FTCMecanum-v0", timing=t, observation="raw")
    env.reset(seed=0)
    _, _, terminated, truncated, info = env.step(np.zeros(4, np.float32))
    assert info["time"] == pytest.approx(1e-4) and not (terminated or truncated)


def test_the_largest_control_period_at_the_finest_step() -> None:
    t = Timing(dt=1e-4, control_period=10.0, episode_time=20.0)
    assert t.substeps == 100_000 and t.max_control_steps == 2


def test_default_timing_is_unchanged() -> None:
    t = Timing()
    assert (t.dt, t.control_period, t.episode_time) == (0.001, 0.01, 15.0)
    assert (t.substeps, t.episode_ticks, t.max_control_steps) == (10, 15_000, 1500)
