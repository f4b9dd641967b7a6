"""The raw ``FTCMecanum-v0`` environment: Gymnasium contract, reproducibility, episode
ends, and the validation of actions, options and configuration."""

from __future__ import annotations

import math
import subprocess
import sys
import warnings

import gymnasium as gym
import numpy as np
import pytest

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
from ftc_gym.observations import sensor_limits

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
