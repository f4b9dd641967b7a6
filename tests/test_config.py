"""The configuration's bounds: ``Timing``'s truth step, periods and episode length."""

from __future__ import annotations

import dataclasses
import json
from typing import Any

import gymnasium
import gymnasium as gym
import numpy as np
import pytest

import ftc_gym  # noqa: F401  (registers FTCMecanum-v0)
from ftc_gym import make_config
from ftc_gym.agents.pure_pursuit import PurePursuit
from ftc_gym.config import (
    MAX_EPISODE_TICKS,
    Camera,
    EncoderNoise,
    EnvConfig,
    FilterConfig,
    ProcessNoise,
    RewardWeights,
    RobotGeometry,
    Timing,
)
from ftc_gym.field import Field
from ftc_gym.paths import Path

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


def test_config_as_json_data_builds_the_same_world() -> None:
    cfg = EnvConfig(field="freight_frenzy", camera=Camera(fov_deg=60), noise_scale=0.2)
    data = json.loads(json.dumps(dataclasses.asdict(cfg)))
    assert make_config(data) == cfg


def test_field_and_path_from_dicts_name_unknown_keys() -> None:
    with pytest.raises(ValueError, match=r"field: unknown key\(s\) 'xmn'.*'xmin'"):
        make_config(field={"xmn": 0, "xmax": 10, "ymin": 0, "ymax": 10})
    with pytest.raises(ValueError, match=r"Path.waypoints\[1\]: unknown key\(s\) 'head'"):
        make_config(path={"waypoints": [{"x": 0, "y": 0}, {"x": 5, "y": 0, "head": 1}]})


@pytest.mark.parametrize(
    ("make", "needle"),
    [
        (lambda: RobotGeometry(max_wheel_speed=1e300), "max_wheel_speed"),
        (lambda: Camera(slope=1e300), "Camera.slope"),
        (lambda: RewardWeights(goal=1e308), "RewardWeights.goal"),
        (lambda: FilterConfig(encoder_floor=1e-300), "encoder_floor"),
        (lambda: FilterConfig(camera_floor=1e-300, camera_slope=0.0), "camera_floor"),
        (lambda: FilterConfig(velocity_var=0.0), "FilterConfig.velocity_var"),
        (lambda: EncoderNoise(slope=1e10), "EncoderNoise.slope"),
        (lambda: ProcessNoise(velocity_var=1e300), "velocity_var"),
        (lambda: EnvConfig(noise_scale=1e300), "noise_scale"),
        (lambda: Timing(episode_time=1e300), "episode_time"),
        (lambda: Field(0, 1e300, 0, 10), "Field.xmax"),
    ],
)
def test_absurd_config_values_are_rejected_with_the_range(make, needle: str) -> None:  # noqa: ANN001
    with pytest.raises(ValueError, match=needle) as exc:
        make()
    assert "must be in" in str(exc.value)


@pytest.mark.parametrize(
    "state",
    [[3.5e38, 0, 0, 0, 0, 0], [0, 0, 0, 1e300, 0, 0], [0, -2e6, 0, 0, 0, 0], [0, 0, 0, 0, 0, 1e5]],
)
def test_absurd_start_states_are_rejected(state: list[float]) -> None:
    env = gymnasium.make("FTCMecanum-v0")
    with pytest.raises(ValueError, match=r"options\['state'\]\[\d\] must be in"):
        env.reset(seed=0, options={"state": state})


def test_boolean_start_state_is_rejected() -> None:
    env = gymnasium.make("FTCMecanum-v0")
    with pytest.raises(ValueError, match="real numbers"):
        env.reset(seed=0, options={"state": [True, False, True, False, True, False]})


@pytest.mark.parametrize(
    ("make", "needle"),
    [
        (lambda: FilterConfig(initial_variance=None), "FilterConfig.initial_variance"),
        (lambda: Field(0, 10, 0, 10, images=None), "Field.images"),
        (lambda: Field(0, 10, 0, 10, obstacles=None), "Field.obstacles"),
        (lambda: Path(None), "Path.waypoints"),
        (lambda: gymnasium.make("FTCMecanum-v0", policy_period=float("nan")), "policy_period"),
        (lambda: gymnasium.make("FTCMecanum-v0", policy_period=float("inf")), "policy_period"),
        (
            lambda: gymnasium.make("FTCMecanum-v0", observation="raw", localization="bogus"),
            "localization",
        ),
        (lambda: PurePursuit(n_envs=2.7), "n_envs"),
        (lambda: PurePursuit(n_envs=0), "n_envs"),
    ],
)
def test_errors_name_the_parameter(make, needle: str) -> None:  # noqa: ANN001
    with pytest.raises(ValueError, match=needle):
        make()


def test_nested_setting_at_top_level_gets_a_hint() -> None:
    with pytest.raises(TypeError, match=r"fov_deg is a field of Camera: pass camera=Camera"):
        gymnasium.make("FTCMecanum-v0", fov_deg=90)
    with pytest.raises(TypeError, match="did you mean 'noise_scale'"):
        gymnasium.make("FTCMecanum-v0", noise_scal=0.5)


# -- camera presets (config.CAMERA_PRESETS) ---------------------------------------------
@pytest.mark.parametrize(
    ("name", "fov", "rate"),
    [
        ("limelight3a", 54.5, 50.0),
        ("limelight3a_1280", 54.5, 20.0),
        ("c920", 78.0, 30.0),
        ("ov9281", 70.0, 120.0),
        ("paper", 70.0, None),
    ],
)
def test_camera_presets_carry_their_published_numbers(name: str, fov: float, rate: Any) -> None:
    env = gym.make("FTCMecanum-v0", camera=name)
    cam = env.unwrapped.config.camera
    assert (cam.fov_deg, cam.rate, cam.latency) == (fov, rate, 0.0)
    assert env.unwrapped.sim.model.params["camera_rate"] == (rate or 0.0)
    env.close()


def test_a_camera_preset_takes_overrides_and_survives_the_specs_json() -> None:
    from ftc_gym.config import camera_preset

    assert camera_preset("c920", latency=0.05) == Camera(fov_deg=78.0, rate=30.0, latency=0.05)
    env = gym.make("FTCMecanum-v0", camera={"preset": "limelight3a", "latency": 0.03})
    assert env.unwrapped.config.camera == Camera(fov_deg=54.5, rate=50.0, latency=0.03)
    again = gym.make(gym.envs.registration.EnvSpec.from_json(env.spec.to_json()))
    assert again.unwrapped.config.camera == env.unwrapped.config.camera
    with pytest.raises(ValueError, match=r"camera preset must be one of \['c920', "):
        gym.make("FTCMecanum-v0", camera="limelight")
    with pytest.raises(ValueError, match=r"Camera\.latency"):
        gym.make("FTCMecanum-v0", camera={"preset": "c920", "latency": -1.0})
