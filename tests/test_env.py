"""The raw ``FTCMecanum-v0`` environment: Gymnasium contract, reproducibility, episode
ends, and the validation of actions, options and configuration."""

from __future__ import annotations

import copy
import math
import pickle
import subprocess
import sys
import warnings

import gymnasium
import gymnasium as gym
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import ftc_gym  # noqa: F401  (registers FTCMecanum-v0)
from ftc_gym import (
    Camera,
    EncoderNoise,
    EnvConfig,
    Field,
    FTCMecanumEnv,
    Image,
    Path,
    ProcessNoise,
    RobotGeometry,
    Timing,
    Waypoint,
)
from ftc_gym.agents.pure_pursuit import PurePursuit
from ftc_gym.config import FilterConfig, RewardWeights
from ftc_gym.env import ResetNeeded
from ftc_gym.observations import sensor_limits
from ftc_gym.state import wrap_angle
from ftc_gym.vector import FTCMecanumVectorEnv

INFO_KEYS = {
    "state",
    "wheel_speeds",
    "camera_visible",
    "camera_image",
    "time",
    "progress",
    "cross_track",
    "distance_to_goal",
    "reward_terms",
}
TERM_KEYS = {"progress", "cross_track", "time", "goal", "off_field"}
CENTRE = [60.0, 40.0, 0.0, 0.0, 0.0, 0.0]
SHORT_PATH = Path((Waypoint(0.0, 0.0), Waypoint(10.0, 0.0)), start=(0.0, 0.0, 0.0))


def make(**kw):
    return gym.make("FTCMecanum-v0", observation="raw", **kw)


def random_actions(n, seed=0, low=-1.0, high=1.0):
    return np.random.default_rng(seed).uniform(low, high, size=(n, 4)).astype(np.float32)


def gym_warnings(record):
    return [w for w in record if "gymnasium" in w.filename or "WARN" in str(w.message)]


# --- Gymnasium's and SB3's checkers ------------------------------------------------


def test_gymnasium_check_env_passes_without_warnings():
    # check_env warns, among others, about infinite Box bounds and a "human" render that
    # returns a frame; none of its warnings may appear
    from gymnasium.utils.env_checker import check_env

    env = make()
    with warnings.catch_warnings(record=True) as record:
        warnings.simplefilter("always")
        check_env(env.unwrapped)
    env.close()
    assert [str(w.message) for w in gym_warnings(record)] == []


def test_saturated_readings_stay_inside_the_space():
    # Absurd sensor noise (std 1000 in/s, 1000 in, 1000 rad): the readings saturate at
    # the space's bounds instead of leaving it.
    env = make(encoder_noise=EncoderNoise(0.0, 1e6), camera=Camera(slope=0.0, floor=1e6))
    space = env.observation_space
    lo, hi = (np.float32(b[:5]) for b in sensor_limits(env.unwrapped.config))
    obs, _ = env.reset(seed=0)  # the default start sees the bottom image
    clipped = 0
    for _ in range(50):
        assert space.contains(obs), obs
        assert obs[6] == 1.0
        clipped += int(np.sum((obs[:5] == lo) | (obs[:5] == hi)))
        obs, *_ = env.step(np.zeros(4, dtype=np.float32))
    assert clipped > 50
    assert np.all(np.isfinite(space.low)) and np.all(np.isfinite(space.high))


def test_sb3_check_env():
    pytest.importorskip("stable_baselines3")
    from stable_baselines3.common.env_checker import check_env

    env = make()
    with warnings.catch_warnings(record=True) as record:
        warnings.simplefilter("always")
        check_env(env, warn=True)
    env.close()
    assert [str(w.message) for w in record] == []


@pytest.mark.parametrize("kw", [{"observation": "raw"}, {}], ids=["raw", "default"])
def test_full_episode_truncates_at_1500_without_warnings(kw):
    env = gym.make("FTCMecanum-v0", **kw)
    a = np.zeros(4, dtype=np.float32)
    with warnings.catch_warnings(record=True) as record:
        warnings.simplefilter("always")
        env.reset(seed=0)
        steps = 0
        while True:
            _, _, term, trunc, info = env.step(a)
            steps += 1
            assert term is False
            if trunc:
                break
            assert steps < 1500
    assert [str(w.message) for w in record] == []
    assert steps == 1500
    assert trunc is True
    assert info["time"] == pytest.approx(15.0, abs=1e-9)
    with pytest.raises(RuntimeError):
        env.step(a)
    env.close()


def test_custom_episode_time_truncates_there():
    env = make(timing=Timing(episode_time=0.5))
    env.reset(seed=0)
    for k in range(1, 51):
        _, _, term, trunc, info = env.step(np.zeros(4, dtype=np.float32))
        assert trunc is (k == 50) and term is False
    assert info["time"] == pytest.approx(0.5, abs=1e-12)


def test_make_with_module_prefix_in_a_fresh_process():
    code = "\n".join(
        [
            "import sys",
            "import gymnasium as gym",
            "assert 'ftc_gym' not in sys.modules",
            "env = gym.make('ftc_gym:FTCMecanum-v0', observation='raw')",
            "obs, info = env.reset(seed=0)",
            "obs, r, term, trunc, info = env.step(env.action_space.sample())",
            "from ftc_gym import FTCMecanumEnv",
            "assert isinstance(env.unwrapped, FTCMecanumEnv)",
            "assert obs.shape == (7,) and obs.dtype.name == 'float32'",
            "assert 'torch' not in sys.modules and 'stable_baselines3' not in sys.modules",
            "print('ok')",
        ]
    )
    res = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, timeout=300, check=False
    )
    assert res.returncode == 0, res.stderr
    assert res.stdout.strip() == "ok"


# --- reproducibility ---------------------------------------------------------------


def trace(env, seed, actions, options=None):
    obs, info = env.reset(seed=seed, options=options)
    out = [(obs, 0.0, info["state"])]
    for a in actions:
        obs, r, term, trunc, info = env.step(a)
        assert not (term or trunc)
        out.append((obs, r, info["state"]))
    return out


def assert_same(t1, t2):
    assert len(t1) == len(t2)
    for (o1, r1, s1), (o2, r2, s2) in zip(t1, t2, strict=True):
        np.testing.assert_array_equal(o1, o2)
        assert r1 == r2
        np.testing.assert_array_equal(s1, s2)


def test_same_seed_same_actions_identical_over_a_long_run():
    actions = random_actions(600, seed=1)
    opts = {"state": CENTRE}
    t1 = trace(make(), 7, actions, opts)
    t2 = trace(make(), 7, actions, opts)
    assert_same(t1, t2)
    t3 = trace(make(), 8, actions, opts)
    assert not np.array_equal(t1[1][2], t3[1][2])
    assert not np.array_equal(t1[-1][0], t3[-1][0])


def test_reset_with_the_same_seed_reproduces_in_one_env():
    env = make()
    actions = random_actions(300, seed=2)
    t1 = trace(env, 5, actions, {"state": CENTRE})
    t_other = trace(env, 6, actions, {"state": CENTRE})  # an episode in between
    t2 = trace(env, 5, actions, {"state": CENTRE})
    assert_same(t1, t2)
    assert not np.array_equal(t1[-1][2], t_other[-1][2])


def test_reset_without_seed_continues_the_rng():
    env = make()
    actions = random_actions(20, seed=3)
    t1 = trace(env, 5, actions, {"state": CENTRE})
    t2 = trace(env, None, actions, {"state": CENTRE})
    assert not np.array_equal(t1[-1][2], t2[-1][2])


# --- the contract of reset / step ----------------------------------------------------


def check_obs(env, obs):
    assert isinstance(obs, np.ndarray)
    assert obs.dtype == np.float32 and obs.shape == (7,)
    assert env.observation_space.contains(obs), obs


@pytest.mark.parametrize(
    "state",
    [
        None,  # the default start
        CENTRE,
        [100.0, -10.0, math.pi, 0.0, 0.0, 0.0],  # sees the bottom image with theta ~ +-pi
        [60.0, 80.0, math.pi / 2 + 4 * math.pi, 0.0, 0.0, 0.0],  # unwrapped heading
    ],
)
def test_observations_are_float32_inside_the_space(state):
    env = make()
    obs, info = env.reset(seed=0, options={"state": state})
    check_obs(env, obs)
    seen = int(obs[6] == 1.0)
    for a in random_actions(300, seed=5, low=-0.2, high=0.2):
        obs, _, term, trunc, info = env.step(a)
        check_obs(env, obs)
        seen += int(obs[6] == 1.0)
        assert not (term or trunc)
    if state is not None and state[0] == 100.0:
        assert seen > 100  # the +-pi wrap of the camera heading was exercised


def test_return_types():
    env = make()
    obs, info = env.reset(seed=0)
    assert isinstance(info, dict)
    for a in random_actions(30, seed=6):
        obs, r, term, trunc, info = env.step(a)
        assert type(r) is float
        assert type(term) is bool and type(trunc) is bool
        assert type(info["camera_visible"]) is bool
        assert type(info["camera_image"]) is int
        assert isinstance(info["time"], float)
        assert info["state"].shape == (6,) and info["wheel_speeds"].shape == (4,)


def test_returned_arrays_are_fresh():
    env = make(noise_scale=0.0)
    uw = env.unwrapped
    obs0, info0 = env.reset(seed=0)
    a = np.full(4, 0.5, dtype=np.float32)
    obs1, _, _, _, info1 = env.step(a)
    assert not np.shares_memory(obs0, obs1)
    keep1 = obs1.copy()
    state = uw.state
    for arr in (obs0, obs1, info1["state"], info1["wheel_speeds"]):
        arr[:] = 999.0
    np.testing.assert_array_equal(uw.state, state)  # the env's state is untouched
    obs2, _, _, _, info2 = env.step(a)
    assert not np.shares_memory(obs1, obs2)
    # noise-free forward motion: the next readings are the true ones, not the scribbles
    np.testing.assert_array_equal(obs2[:3], keep1[:3])
    assert np.all(obs2 != 999.0)
    np.testing.assert_array_equal(info2["wheel_speeds"], [15.0] * 4)
    assert info2["state"][0] > keep1[3]  # moved on from the previous camera x reading
    # the action array is not kept or modified either
    np.testing.assert_array_equal(a, [0.5] * 4)
    # the accessor returns copies too
    uw.state[:] = -1.0
    assert uw.state[0] != -1.0


def test_info_keys_and_reward_is_sum_of_terms():
    env = make()
    _, info = env.reset(seed=0)
    assert set(info) == INFO_KEYS
    assert info["time"] == 0.0 and info["camera_image"] in (-1, 0, 1)
    for a in random_actions(100, seed=7, low=0.0, high=1.0):
        _, r, term, _, info = env.step(a)
        assert set(info) == INFO_KEYS
        terms = info["reward_terms"]
        assert set(terms) == TERM_KEYS
        assert r == pytest.approx(sum(terms.values()), abs=1e-12)
        assert terms["time"] == pytest.approx(-0.01)
        assert terms["goal"] == 0.0 and terms["off_field"] == 0.0
        assert terms["cross_track"] == pytest.approx(-0.01 * abs(info["cross_track"]))
        assert not term


def test_reward_terms_values_along_a_straight_path():
    env = make(noise_scale=0.0, path=SHORT_PATH)
    _, info = env.reset(seed=0, options={"state": [0.0, 2.0, 0.0, 0, 0, 0]})
    assert info["progress"] == 0.0
    prev = 0.0
    for _ in range(5):
        _, r, _, _, info = env.step(np.full(4, 0.5, dtype=np.float32))
        s = info["state"]
        assert info["progress"] == pytest.approx(s[0], abs=1e-12)
        assert info["cross_track"] == pytest.approx(2.0, abs=1e-12)  # left of travel: +
        assert info["distance_to_goal"] == pytest.approx(math.hypot(10.0 - s[0], 2.0))
        terms = info["reward_terms"]
        assert terms["progress"] == pytest.approx(0.1 * (info["progress"] - prev), abs=1e-12)
        assert terms["cross_track"] == pytest.approx(-0.01 * 2.0)
        assert r == pytest.approx(0.1 * (info["progress"] - prev) - 0.02 - 0.01, abs=1e-12)
        prev = info["progress"]


# --- episode ends --------------------------------------------------------------------


@pytest.mark.parametrize(
    "start",
    [
        [128.0, 40.0, 0.0],  # towards x = 130
        [-8.0, 40.0, math.pi],  # towards x = -10
        [60.0, 98.0, math.pi / 2],  # towards y = 100
        [60.0, -18.0, -math.pi / 2],  # towards y = -20
    ],
)
def test_leaving_the_field_terminates(start):
    # full speed forward (30 in/s) from 2 in inside: after k steps the robot has moved
    # (10 k - 1) * 0.03 in, so it is 0.07 in outside at step 7 and still inside at step 6
    env = make(noise_scale=0.0)
    env.reset(seed=0, options={"state": [*start, 0.0, 0.0, 0.0]})
    ones = np.ones(4, dtype=np.float32)
    for k in range(1, 8):
        _, r, term, trunc, info = env.step(ones)
        assert trunc is False
        assert term is (k == 7), k
    terms = info["reward_terms"]
    assert terms["off_field"] == pytest.approx(-10.0) and terms["goal"] == 0.0
    assert r == pytest.approx(sum(terms.values()))
    assert not env.unwrapped.config.field.contains(*info["state"][:2])
    with pytest.raises(RuntimeError):
        env.step(ones)


def test_reaching_the_end_of_the_path_terminates():
    # 10 in path along +x, goal tolerance 3 in: x = (10 k - 1) * 0.03 reaches 7 at k = 24
    env = make(noise_scale=0.0, path=SHORT_PATH)
    _, info = env.reset(seed=0)
    np.testing.assert_array_equal(info["state"], 0.0)
    ones = np.ones(4, dtype=np.float32)
    for k in range(1, 25):
        _, r, term, trunc, info = env.step(ones)
        assert trunc is False
        assert term is (k == 24), (k, info["state"][0])
    assert info["distance_to_goal"] == pytest.approx(10.0 - info["state"][0])
    assert info["distance_to_goal"] <= 3.0
    terms = info["reward_terms"]
    assert terms["goal"] == pytest.approx(10.0) and terms["off_field"] == 0.0
    assert r == pytest.approx(sum(terms.values())) and r > 9.0
    with pytest.raises(RuntimeError):
        env.step(ones)
    # a reset starts a new episode
    env.reset(seed=0)
    env.step(ones)


def test_goal_counts_only_on_the_last_segment():
    # The cycle path starts where it ends (the warehouse): standing there is not the goal.
    env = make(noise_scale=0.0, field="freight_frenzy", path="cycle")
    env.reset(seed=0)
    for _ in range(5):
        _, _, term, _, info = env.step(np.zeros(4, dtype=np.float32))
        assert info["distance_to_goal"] == pytest.approx(0.0, abs=1e-12)
        assert term is False and info["reward_terms"]["goal"] == 0.0


def test_step_before_reset_raises():
    env = FTCMecanumEnv()
    with pytest.raises(RuntimeError, match="reset"):
        env.step(np.zeros(4, dtype=np.float32))
    wrapped = make()
    with pytest.raises(Exception, match="reset"):  # gymnasium's ResetNeeded or ours
        wrapped.step(np.zeros(4, dtype=np.float32))


# --- bad inputs --------------------------------------------------------------------

NAN = float("nan")
INF = float("inf")
BAD_ACTIONS = {
    "nan list": [NAN, 0.0, 0.0, 0.0],
    "nan float32": np.array([0.0, 0.0, NAN, 0.0], dtype=np.float32),
    "inf": [0.0, INF, 0.0, 0.0],
    "-inf float64": np.array([0.0, 0.0, 0.0, -INF]),
    "shape (3,)": np.zeros(3, dtype=np.float32),
    "shape (3,) list": [0.0, 0.0, 0.0],
    "shape (2, 4)": np.zeros((2, 4), dtype=np.float32),
    "shape (2, 4) float64": np.zeros((2, 4)),
    "scalar": 0.5,
    "string": "abcd",
    "strings": ["a", "b", "c", "d"],
    "None": None,
    "dict": {"m1": 1.0},
}


@pytest.mark.parametrize("bad", list(BAD_ACTIONS.values()), ids=list(BAD_ACTIONS))
def test_bad_action_raises_and_changes_nothing(bad):
    g1, g2 = random_actions(2, seed=8)
    env = make()
    env.reset(seed=3)
    env.step(g1)
    uw = env.unwrapped
    state, t = uw.state, uw.sim_time
    with pytest.raises(ValueError, match="action"):
        env.step(bad)
    np.testing.assert_array_equal(uw.state, state)
    assert uw.sim_time == t
    obs, r, term, trunc, info = env.step(g2)

    ref = make()
    ref.reset(seed=3)
    ref.step(g1)
    obs_r, r_r, term_r, trunc_r, info_r = ref.step(g2)
    np.testing.assert_array_equal(obs, obs_r)
    assert (r, term, trunc) == (r_r, term_r, trunc_r)
    np.testing.assert_array_equal(info["state"], info_r["state"])
    assert info["time"] == info_r["time"] and info["progress"] == info_r["progress"]


@pytest.mark.parametrize(
    ("build", "name"),
    [
        (lambda: ProcessNoise(velocity_var=-1), "ProcessNoise.velocity_var"),
        (lambda: ProcessNoise(position_var_rate=INF), "ProcessNoise.position_var_rate"),
        (lambda: EncoderNoise(slope=NAN), "EncoderNoise.slope"),
        (lambda: EncoderNoise(floor=-0.1), "EncoderNoise.floor"),
        (lambda: Timing(control_period=0.0105), "Timing.control_period"),
        (lambda: Timing(episode_time=15.005), "Timing.episode_time"),
        (lambda: Timing(dt=0.0), "Timing.dt"),
        (lambda: Camera(fov_deg=0), "Camera.fov_deg"),
        (lambda: Camera(fov_deg=180), "Camera.fov_deg"),
        (lambda: Camera(fov_deg=200), "Camera.fov_deg"),
        (lambda: Camera(slope=-1), "Camera.slope"),
        (lambda: Camera(enabled="yes"), "Camera.enabled"),
        (lambda: RobotGeometry(r=0), "RobotGeometry.r"),
        (lambda: RobotGeometry(L=-1), "RobotGeometry.L"),
        (lambda: RobotGeometry(max_wheel_speed=NAN), "RobotGeometry.max_wheel_speed"),
        (lambda: EnvConfig(noise_scale=-1), "noise_scale"),
        (lambda: EnvConfig(geometry="big"), "geometry"),
        (lambda: make(noise_scale=-1), "noise_scale"),
        (lambda: make(noise_scale=NAN), "noise_scale"),
        (lambda: make(goal_tolerance=0.0), "goal_tolerance"),
        (lambda: gym.make("FTCMecanum-v0", observation="bogus"), "observation"),
        (lambda: Path((Waypoint(0, 0),)), "waypoints"),
        (lambda: Path((Waypoint(0, 0), Waypoint(1, 1), Waypoint(1, 1))), "waypoints"),
        (lambda: Path((Waypoint(0, 0), Waypoint(1, 1)), start=(0, 0)), "Path.start"),
        (lambda: Waypoint(NAN, 0.0), "Waypoint.x"),
        (lambda: Image((1.0, 2.0), (1.0, 2.0)), "Image"),
        (lambda: Field(0.0, 0.0, 0.0, 10.0), "xmax"),
        (lambda: Field(5.0, 1.0, 0.0, 10.0), "xmax"),
        (lambda: Field(0.0, 10.0, 3.0, 3.0), "ymax"),
    ],
)
def test_bad_config_raises_value_error_naming_the_parameter(build, name):
    with pytest.raises(ValueError) as exc:
        build()
    assert name in str(exc.value)


def test_valid_config_edge_cases_are_accepted():
    assert Camera(fov_deg=179.9).fov_deg == 179.9
    assert Timing(control_period=0.02, episode_time=1.0).substeps == 20
    assert Timing(episode_time=15.01).max_control_steps == 1501
    EnvConfig(noise_scale=0.0)
    RobotGeometry(D=0.0)


def test_unknown_keyword_raises_type_error_listing_names():
    with pytest.raises(TypeError) as exc:
        make(noise_scal=0.0)
    msg = str(exc.value)
    assert "noise_scal" in msg
    for accepted in ("noise_scale", "camera", "timing", "process_noise", "field", "path"):
        assert accepted in msg


@pytest.mark.parametrize(
    ("kw", "presets"),
    [
        ({"field": "mars"}, ("accuracy", "freight_frenzy")),
        ({"path": "nope"}, ("accuracy", "cycle")),
    ],
)
def test_unknown_preset_lists_presets(kw, presets):
    with pytest.raises(ValueError) as exc:
        make(**kw)
    msg = str(exc.value)
    assert next(iter(kw)) in msg
    for p in presets:
        assert p in msg


@pytest.mark.parametrize(
    "state",
    [
        [NAN, 0.0, 0.0, 0.0, 0.0, 0.0],
        [0.0, 0.0, 0.0, 0.0, INF, 0.0],
        [0.0, 0.0, 0.0, 0.0, 0.0],
        [[0.0] * 6],
    ],
)
def test_reset_with_bad_state_raises(state):
    env = make()
    with pytest.raises(ValueError, match="state"):
        env.reset(seed=0, options={"state": state})


def test_reset_state_option_is_used():
    env = make(noise_scale=0.0)
    _, info = env.reset(seed=0, options={"state": [1.0, 2.0, 0.5, 3.0, -1.0, 0.2]})
    np.testing.assert_array_equal(info["state"], [1.0, 2.0, 0.5, 3.0, -1.0, 0.2])
    _, info = env.reset(seed=0)  # without the option: the path's start, at rest
    np.testing.assert_array_equal(info["state"], 0.0)
    env2 = make(noise_scale=0.0, field="freight_frenzy", path="cycle")
    _, info = env2.reset(seed=0)
    np.testing.assert_allclose(info["state"], [6.875, 130.0, math.pi / 2, 0, 0, 0])


# --- byte order and numpy seeds ------------------------------------------------------


def _single_env_paths():
    """Every single-env step path: the raw env's one call, the wrapper's one call (the
    raw env beneath), the wrapper's general path (a wrapper between)."""
    from ftc_gym.estimation.wrapper import LocalizationWrapper

    raw = FTCMecanumEnv()
    between = LocalizationWrapper(gym.Wrapper(FTCMecanumEnv()))
    return {"raw": raw, "wrapper": LocalizationWrapper(FTCMecanumEnv()), "between": between}


@pytest.mark.parametrize("path", ["raw", "wrapper", "between"])
@pytest.mark.parametrize("dtype", [">f8", ">f4"])
def test_big_endian_actions_are_read_by_value(path, dtype):
    """A non-native byte order is converted, not read as native floats: the wheels turn
    at 15 rad/s for 0.5 (not 8.5e-318), on every path; a big-endian NaN is refused."""
    env, ref = _single_env_paths()[path], _single_env_paths()[path]
    env.reset(seed=5)
    ref.reset(seed=5)
    a = np.array([0.5, -0.25, 0.125, 1.0])
    out = env.step(a.astype(dtype))
    want = ref.step(a.astype(dtype[1:]))
    np.testing.assert_array_equal(out[4]["wheel_speeds"], [15.0, -7.5, 3.75, 30.0])
    np.testing.assert_array_equal(out[0], want[0])
    np.testing.assert_array_equal(out[4]["state"], want[4]["state"])
    state = env.unwrapped.state
    with pytest.raises(ValueError, match="finite"):
        env.step(np.array([0.0, NAN, 0.0, 0.0]).astype(dtype))
    np.testing.assert_array_equal(env.unwrapped.state, state)


def test_numpy_integer_seeds_are_accepted_and_bad_seeds_refused():
    env, ref = FTCMecanumEnv(), FTCMecanumEnv()
    for seed in (np.int64(5), np.uint8(5), np.int32(5)):
        obs, info = env.reset(seed=seed)
        obs_r, info_r = ref.reset(seed=5)
        np.testing.assert_array_equal(obs, obs_r)
        a = random_actions(1, seed=4)[0]
        np.testing.assert_array_equal(env.step(a)[0], ref.step(a)[0])
    for bad in (True, np.bool_(True), 5.0, np.float64(5.0), -1, np.int64(-3), "5"):
        with pytest.raises(ValueError, match="seed must be None or an int >= 0"):
            env.reset(seed=bad)


ENV_ID = "FTCMecanum-v0"


def test_success_is_judged_by_the_env_whatever_the_reward_weights() -> None:
    from ftc_gym.agents.pure_pursuit import PurePursuit
    from ftc_gym.experiments.runner import run_episode

    env = gym.make(ENV_ID, reward={"goal": 0.0}, noise_scale=0.0)
    row = run_episode(env, PurePursuit.for_env(env), seed=0)
    assert row["success"] and np.isnan(row["goal_time_s"])


A = np.array([0.5, 0.3, 0.4, 0.6], dtype=np.float32)


_configs = st.fixed_dictionaries(
    {
        "noise_scale": st.sampled_from([0.0, 1.0, 16.0, 1e3]),
        "geometry": st.builds(
            RobotGeometry,
            max_wheel_speed=st.sampled_from([1.0, 30.0, 1e4]),
            r=st.sampled_from([0.5, 1.0, 1e3]),
        ),
        "camera": st.builds(
            Camera,
            fov_deg=st.sampled_from([1.0, 70.0, 179.0]),
            slope=st.sampled_from([0.0, 0.001, 1e3]),
            floor=st.sampled_from([0.0, 1e6]),
        ),
        "reward": st.builds(RewardWeights, goal=st.sampled_from([0.0, 1e6])),
    }
)


_state = st.lists(st.floats(-1e6, 1e6), min_size=6, max_size=6).map(
    lambda s: [s[0], s[1], s[2] * 1e12, s[3] / 100, s[4] / 100, s[5] / 1000]
)


_actions = st.lists(
    st.lists(st.floats(-1e6, 1e6, allow_nan=False), min_size=4, max_size=4), min_size=1, max_size=12
)


@pytest.mark.parametrize("observation", ["estimate", "raw"])
@pytest.mark.parametrize("how", ["deepcopy", "pickle"])
def test_copied_single_env_continues_as_the_original(observation: str, how: str) -> None:
    env = gymnasium.make("FTCMecanum-v0", observation=observation)
    env.reset(seed=4)
    for _ in range(20):
        env.step(A)
    cp = copy.deepcopy(env) if how == "deepcopy" else pickle.loads(pickle.dumps(env))
    for k in range(30):
        a = env.step(A * (1 + 0.01 * k))
        b = cp.step(A * (1 + 0.01 * k))
        np.testing.assert_array_equal(a[0], b[0])
        assert a[1] == b[1]
        np.testing.assert_array_equal(a[4]["state"], b[4]["state"])
    # the copy really moves (its views are bound to its own arrays) and resets
    s0 = cp.unwrapped.state
    cp.step(np.ones(4, dtype=np.float32))
    assert not np.array_equal(cp.unwrapped.state, s0)
    o1, _ = cp.reset(seed=9)
    o2, _ = env.reset(seed=9)
    np.testing.assert_array_equal(o1, o2)
    np.testing.assert_array_equal(cp.step(A)[0], env.step(A)[0])


def test_failed_single_reset_keeps_the_generator_and_state() -> None:
    env = gymnasium.make("FTCMecanum-v0")
    env.reset(seed=1)
    env.step(A)
    before = env.unwrapped.np_random.bit_generator.state
    s = env.unwrapped.state
    for opts in ({"state": [1, 2, 3]}, {"progress": -5.0}, {"bogus": 1}, {"state": [True] * 6}):
        with pytest.raises(ValueError):
            env.reset(seed=123, options=opts)
        assert env.unwrapped.np_random.bit_generator.state == before
        np.testing.assert_array_equal(env.unwrapped.state, s)
    with pytest.raises(ValueError, match="seed"):
        env.reset(seed=-1)
    assert env.unwrapped.np_random.bit_generator.state == before


def test_reset_info_has_true_task_values_and_step_keys() -> None:
    env = gymnasium.make("FTCMecanum-v0")
    obs, info = env.reset(seed=0)
    _, _, _, _, step_info = env.step(np.zeros(4, dtype=np.float32))
    assert info["reward_terms"].keys() == step_info["reward_terms"].keys()
    assert all(v == 0.0 for v in info["reward_terms"].values())
    end = env.unwrapped.config.path.points[-1]
    assert math.isclose(info["distance_to_goal"], math.hypot(*end), rel_tol=1e-12)
    assert math.isclose(info["distance_to_goal"], float(obs[15]), rel_tol=1e-6)
    assert info["distance_to_goal"] > 59.0
    # off the path at the start: the cross-track error is the distance to it
    obs, info = env.reset(seed=0, options={"state": [3.0, 10.0, 0, 0, 0, 0]})
    assert math.isclose(abs(info["cross_track"]), 3.0, rel_tol=1e-12)
    v = FTCMecanumVectorEnv(3)
    _, vinfo = v.reset(seed=0)
    np.testing.assert_allclose(vinfo["distance_to_goal"], math.hypot(*end), rtol=1e-12)
    assert set(vinfo["reward_terms"]) == set(step_info["reward_terms"])
    assert all(np.all(x == 0.0) for x in vinfo["reward_terms"].values())


def test_huge_start_heading_gives_observations_inside_the_space() -> None:
    for obs_mode in ("estimate", "truth", "raw"):
        env = gymnasium.make("FTCMecanum-v0", observation=obs_mode)
        obs, info = env.reset(seed=0, options={"state": [0, 0, 1e20, 0, 0, 0]})
        assert env.observation_space.contains(obs)
        assert -math.pi < info["state"][2] <= math.pi
        for _ in range(5):
            obs, *_ = env.step(A)
            assert env.observation_space.contains(obs)


@pytest.mark.parametrize(
    "action",
    [
        np.array([0.1, 0.2, 0.3, 0.4]) + 0j,
        ["0.1", "0.2", "0.3", "0.4"],
        np.array(["1"] * 4),
        [True, False, True, False],
    ],
)
def test_non_real_actions_are_rejected(action) -> None:  # noqa: ANN001
    env = gymnasium.make("FTCMecanum-v0")
    env.reset(seed=0)
    s = env.unwrapped.state
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no ComplexWarning: an error, not a cast
        with pytest.raises(ValueError, match="action must be real numbers"):
            env.step(action)
    np.testing.assert_array_equal(env.unwrapped.state, s)
    v = FTCMecanumVectorEnv(2)
    v.reset(seed=0)
    with pytest.raises(ValueError, match="actions"):
        v.step([action, action])


@pytest.mark.parametrize("observation", ["estimate", "truth", "raw"])
def test_check_env_silent(observation: str) -> None:
    """Gymnasium's and SB3's checkers report nothing (but Gymnasium's note that it was
    handed a wrapper, which it says of any wrapper)."""
    from gymnasium.utils.env_checker import check_env

    env = gymnasium.make("FTCMecanum-v0", observation=observation)
    inner = env.unwrapped if observation == "raw" else env.env.env  # below make's checkers
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        warnings.filterwarnings("ignore", message=".*is different from the unwrapped version")
        check_env(inner, skip_render_check=True)
        sb3 = pytest.importorskip("stable_baselines3.common.env_checker")
        sb3.check_env(inner, warn=True)
    box = env.observation_space
    assert np.all(np.isfinite(box.low)) and np.all(np.isfinite(box.high))


def test_step_after_end_raises_reset_needed() -> None:
    env = gymnasium.make("FTCMecanum-v0", timing=Timing(episode_time=0.02))
    with pytest.raises(gymnasium.error.ResetNeeded):
        env.unwrapped.step(A)
    env.reset(seed=0)
    env.step(A)
    *_, trunc, _ = env.step(A)
    assert trunc
    with pytest.raises(RuntimeError):  # old code catching RuntimeError keeps working
        env.unwrapped.step(A)
    assert issubclass(ResetNeeded, gymnasium.error.ResetNeeded)
    v = FTCMecanumVectorEnv(2)
    with pytest.raises(gymnasium.error.ResetNeeded):
        v.step(np.zeros((2, 4)))


def test_info_headings_wrapped_and_consistent() -> None:
    env = gymnasium.make(
        "FTCMecanum-v0",
        localization="model+odometry",
        off_field_ends_episode=False,
        timing=Timing(episode_time=40.0),
    )
    env.reset(seed=0)
    spin = np.array([-1.0, 1.0, -1.0, 1.0], dtype=np.float32)  # turn on the spot
    for _ in range(4000):
        _, _, _, _, info = env.step(spin)
    assert abs(env.unwrapped.state[2]) > 20 * math.pi  # the continuous heading ran on
    for k in ("state", "estimate"):
        assert -math.pi < info[k][2] <= math.pi, k
    assert info["error"][2] == pytest.approx(
        wrap_angle(info["estimate"][2] - info["state"][2]), abs=1e-9
    )


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    cfg=_configs,
    state=st.none() | _state,
    actions=_actions,
    obs_mode=st.sampled_from(["estimate", "truth", "raw"]),
    flt=st.sampled_from(
        [
            None,
            FilterConfig(
                encoder_floor=1e-12,
                camera_floor=1e-12,
                position_var_rate=1e-12,
                velocity_var=1e-12,
                encoder_slope=0.0,
                camera_slope=0.0,
            ),
            FilterConfig(initial_variance=(1e12,) * 6),
        ]
    ),
)
def test_accepted_inputs_give_finite_values_inside_the_space(
    cfg,
    state,
    actions,
    obs_mode,  # noqa: ANN001
    flt,
) -> None:
    kw = {} if obs_mode == "raw" else {"filter_config": flt}
    env = gymnasium.make("FTCMecanum-v0", observation=obs_mode, **cfg, **kw)
    obs, info = env.reset(seed=0, options=None if state is None else {"state": state})
    assert env.observation_space.contains(obs)
    for a in actions:
        obs, r, term, trunc, info = env.step(np.array(a, dtype=np.float32))
        assert env.observation_space.contains(obs), obs
        assert math.isfinite(r)
        if term or trunc:
            break
    if "localization" in info:
        assert all(math.isfinite(v) for v in info["localization"].values()), info["localization"]


@settings(max_examples=40, deadline=None)
@given(
    name=st.sampled_from(["max_wheel_speed", "L", "r"]),
    value=st.sampled_from([0.0, -1.0, 1e300, float("nan"), float("inf"), "x", None, True]),
)
def test_rejected_inputs_name_the_parameter(name: str, value: object) -> None:
    with pytest.raises((ValueError, TypeError), match=f"RobotGeometry.{name}"):
        RobotGeometry(**{name: value})


def test_is_success_and_episode_end_single_and_vector() -> None:
    env = gymnasium.make("FTCMecanum-v0", observation="truth")
    pp = PurePursuit.for_env(env)
    obs, info = env.reset(seed=0)
    assert "is_success" not in info
    while True:
        obs, _, term, trunc, info = env.step(pp.predict(obs)[0])
        if term or trunc:
            break
        assert "is_success" not in info  # only on the step that ends the episode
    assert info["is_success"] is True and info["episode_end"] == "goal"
    short = gymnasium.make("FTCMecanum-v0", timing=Timing(episode_time=0.05))
    short.reset(seed=0)
    for _ in range(5):
        *_, info = short.step(A)
    assert info["is_success"] is False and info["episode_end"] == "time_limit"
    off = gymnasium.make("FTCMecanum-v0")
    off.reset(seed=0, options={"state": [129.9, 40.0, 0, 0, 0, 0]})
    _, _, term, _, info = off.step(np.ones(4, dtype=np.float32))
    assert term and info["is_success"] is False and info["episode_end"] == "off_field"
    v = FTCMecanumVectorEnv(2, timing=Timing(episode_time=0.05))
    v.reset(seed=0, options={"state": np.array([[129.9, 40, 0, 0, 0, 0], [60, 40, 0, 0, 0, 0]])})
    _, _, term, trunc, vi = v.step(np.ones((2, 4)))
    assert term.tolist() == [True, False]
    assert vi["_is_success"].tolist() == [True, False] and vi["episode_end"][0] == "off_field"
    for _ in range(4):
        _, _, term, trunc, vi = v.step(np.zeros((2, 4)))
    assert vi["episode_end"][1] == "time_limit" and not vi["is_success"][1]


def test_reward_weights_scale_the_named_terms() -> None:
    w = RewardWeights(progress=2.0, cross_track=0.5, time=0.25, goal=7.0, off_field=3.0)
    env = gymnasium.make("FTCMecanum-v0", reward=w)
    base = gymnasium.make("FTCMecanum-v0")
    env.reset(seed=1)
    base.reset(seed=1)
    for _ in range(20):
        _, r, _, _, info = env.step(A)
        _, r0, _, _, info0 = base.step(A)
        t, t0 = info["reward_terms"], info0["reward_terms"]
        assert t["progress"] == pytest.approx(t0["progress"] / 0.1 * 2.0, rel=1e-12, abs=1e-15)
        assert t["cross_track"] == pytest.approx(t0["cross_track"] / 0.01 * 0.5, rel=1e-12)
        assert t["time"] == -0.25
        assert r == pytest.approx(sum(t.values()), rel=1e-12)


def test_random_start_and_progress_option() -> None:
    env = gymnasium.make("FTCMecanum-v0", random_start=True, random_start_fraction=0.5)
    path = env.unwrapped.config.path
    starts = []
    for s in range(30):
        _, info = env.reset(seed=s)
        st = info["state"]
        assert 0.0 <= info["progress"] <= 0.5 * path.length + 1e-9
        np.testing.assert_allclose(st[:2], path.point_at(info["progress"]), atol=1e-9)
        assert np.all(st[3:] == 0.0)  # at rest
        starts.append(st[2])
    assert np.ptp(starts) > 3.0  # headings spread over the circle
    fixed = gymnasium.make("FTCMecanum-v0")
    _, info = fixed.reset(seed=0, options={"state": [50.0, 50.0, 0, 0, 0, 0], "progress": 60.0})
    assert info["progress"] == 60.0


def test_policy_period_holds_the_action() -> None:
    held = gymnasium.make("FTCMecanum-v0", policy_period=0.05)
    plain = gymnasium.make("FTCMecanum-v0")
    held.reset(seed=2)
    plain.reset(seed=2)
    obs, r, _, _, info = held.step(A)
    total = 0.0
    for _ in range(5):
        o2, r2, _, _, i2 = plain.step(A)
        total += r2
    np.testing.assert_array_equal(obs, o2)  # five control steps underneath
    assert r == pytest.approx(total, rel=1e-12)
    assert info["time"] == pytest.approx(0.05)


def test_geometry_and_control_period_reach_the_simulation() -> None:
    # full forward for one control step from rest: x = (substeps - 1) dt r maxw (the first
    # 1 ms moves with the old, zero velocity)
    for geom, timing in (
        (RobotGeometry(r=2.0), Timing()),
        (RobotGeometry(max_wheel_speed=10.0), Timing(control_period=0.02)),
        (RobotGeometry(), Timing(control_period=0.003)),
    ):
        env = FTCMecanumEnv(geometry=geom, timing=timing, noise_scale=0)
        env.reset(seed=0)
        env.step(np.ones(4, dtype=np.float32))
        n = timing.substeps
        assert env.state[0] == pytest.approx(
            (n - 1) * timing.dt * geom.r * geom.max_wheel_speed, rel=1e-12
        )
        assert env.sim_time == pytest.approx(timing.control_period)
