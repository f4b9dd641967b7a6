"""A new user's first hour (issue 10): the episode length set either way, settings as
plain data (JSON specs, YAML), presets that carry what they need, and paths checked
against their field."""

from __future__ import annotations

import dataclasses
import json

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.envs.registration import EnvSpec

from ftc_gym import Camera, EnvConfig, Path, RewardWeights, Timing, make_config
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


# -- 2. the episode length, both ways ------------------------------------------------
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


# -- 3. nested settings as plain dicts; specs round-trip through JSON -----------------
def test_nested_settings_accept_dicts_validated_the_same_way() -> None:
    cfg = make_config(camera={"fov_deg": 90}, reward={"goal": 5.0}, timing={"episode_time": 4})
    assert cfg.camera == Camera(fov_deg=90.0) and cfg.reward == RewardWeights(goal=5.0)
    assert cfg.timing == Timing(episode_time=4.0)
    with pytest.raises(ValueError, match="Camera.fov_deg"):
        make_config(camera={"fov_deg": 400})
    with pytest.raises(ValueError, match=r"EnvConfig.camera: unknown key\(s\) 'fov'.*'fov_deg'"):
        make_config(camera={"fov": 90})
    with pytest.raises(ValueError, match="must be a Camera or a dict"):
        make_config(camera=90)


def _round_trip(env: gym.Env) -> gym.Env:
    spec = EnvSpec.from_json(env.spec.to_json())
    return gym.make(spec)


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


def test_config_as_json_data_builds_the_same_world() -> None:
    cfg = EnvConfig(field="freight_frenzy", camera=Camera(fov_deg=60), noise_scale=0.2)
    data = json.loads(json.dumps(dataclasses.asdict(cfg)))
    assert make_config(data) == cfg


def test_field_and_path_from_dicts_name_unknown_keys() -> None:
    with pytest.raises(ValueError, match=r"field: unknown key\(s\) 'xmn'.*'xmin'"):
        make_config(field={"xmn": 0, "xmax": 10, "ymin": 0, "ymax": 10})
    with pytest.raises(ValueError, match=r"Path.waypoints\[1\]: unknown key\(s\) 'head'"):
        make_config(path={"waypoints": [{"x": 0, "y": 0}, {"x": 5, "y": 0, "head": 1}]})


# -- 4. presets carry what they need; paths checked against the field ----------------
def test_cycle_preset_implies_its_field_and_episode_time() -> None:
    cfg = make_config(path="cycle")
    assert cfg.field.name == "freight_frenzy" and cfg.timing.episode_time == 60.0
    assert make_config(field="freight_frenzy").path.name == "cycle5"
    assert make_config(field="freight_frenzy").timing.episode_time == 60.0
    # replacing the path of a default config keeps what the default left to presets
    assert make_config(EnvConfig(), path="cycle").field.name == "freight_frenzy"
    # the preset's episode time fills a partial timing dict; explicit values win
    assert make_config(path="cycle", timing={"control_period": 0.02}).timing.episode_time == 60
    assert make_config(path="cycle", timing=Timing()).timing.episode_time == 15.0
    env = gym.make(ENV_ID, path="cycle")
    env.reset(seed=0)
    _, _, terminated, truncated, info = env.step(np.zeros(4, dtype=np.float32))
    assert not (terminated or truncated) and info["reward_terms"]["off_field"] == 0.0


def test_path_outside_its_field_raises_naming_the_fix() -> None:
    with pytest.raises(
        ValueError,
        match=r"'cycle5' does not fit field 'accuracy'.*start.*"
        r"outside the walls.*'freight_frenzy'",
    ):
        make_config(path="cycle", field="accuracy")
    with pytest.raises(ValueError, match=r"'accuracy' does not fit field 'freight_frenzy'"):
        make_config(path="accuracy", field="freight_frenzy")


def test_path_through_an_obstacle_raises() -> None:
    into_hub = [(10.0, 60.0), (48.0, 60.0)]  # ends at the shipping hub's centre
    with pytest.raises(
        ValueError,
        match=r"waypoint 1 \(48, 60\) is inside the obstacle "
        r"'shipping hub'",
    ):
        make_config(field="freight_frenzy", path=into_hub)
    across_barrier = [(30.0, 80.0), (30.0, 110.0)]  # both ends clear, crosses the barrier
    with pytest.raises(
        ValueError,
        match=r"segment from waypoint 0 to 1, at \(30, 9[34]\).*"
        r"barrier \(horizontal\)",
    ):
        make_config(field="freight_frenzy", path=across_barrier)


def test_path_accepts_a_plain_list_of_waypoints() -> None:
    cfg = make_config(path=[(0, 0), (20, 0), (20, 20, np.pi / 2)])
    assert len(cfg.path.waypoints) == 3 and cfg.path.start == (0.0, 0.0, 0.0)
    assert cfg.path.waypoints[2].heading == pytest.approx(np.pi / 2)


def test_success_is_judged_by_the_env_whatever_the_reward_weights() -> None:
    from ftc_gym.agents.pure_pursuit import PurePursuit
    from ftc_gym.experiments.runner import run_episode

    env = gym.make(ENV_ID, reward={"goal": 0.0}, noise_scale=0.0)
    row = run_episode(env, PurePursuit.for_env(env), seed=0)
    assert row["success"] and np.isnan(row["goal_time_s"])


def test_every_data_folder_of_agents_is_installed() -> None:
    """A non-editable install must carry the zoo files and the shipped policies."""
    from pathlib import Path as FsPath

    tomllib = pytest.importorskip("tomllib")  # Python >= 3.11

    root = FsPath(__file__).resolve().parent.parent
    cfg = tomllib.loads((root / "pyproject.toml").read_text())["tool"]["setuptools"]
    for folder in ("shipped", "shipped_truth", "zoo"):
        pkg = f"ftc_gym.agents.{folder}"
        assert pkg in cfg["packages"], pkg
        files = {f.suffix for f in (root / "agents" / folder).iterdir() if f.is_file()}
        patterns = {pat.lstrip("*") for pat in cfg["package-data"][pkg]}
        assert files <= patterns, (pkg, files, patterns)
