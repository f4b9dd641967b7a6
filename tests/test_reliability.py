"""Issue 13's reliability items, one test (or more) each: copies, atomic resets, reset
info, angle wrap, bounds on every accepted input, type errors, error messages, bounded
observations, ResetNeeded, wrapped headings in info; and a property-based test."""

from __future__ import annotations

import copy
import math
import pickle
import warnings

import gymnasium
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import ftc_gym  # noqa: F401  (registers FTCMecanum-v0)
from ftc_gym.agents.pure_pursuit import PurePursuit
from ftc_gym.config import (
    Camera,
    FilterConfig,
    RewardWeights,
    RobotGeometry,
    Timing,
)
from ftc_gym.env import ResetNeeded
from ftc_gym.state import wrap_angle
from ftc_gym.vector import FTCMecanumVectorEnv

A = np.array([0.5, 0.3, 0.4, 0.6], dtype=np.float32)


# -- 1. copies and pickles continue exactly -----------------------------------------------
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


@pytest.mark.parametrize("how", ["deepcopy", "pickle"])
def test_copied_vector_env_continues_as_the_original(how: str) -> None:
    v = FTCMecanumVectorEnv(4)
    v.reset(seed=0)
    for _ in range(5):
        v.step(np.tile(A, (4, 1)))
    c = copy.deepcopy(v) if how == "deepcopy" else pickle.loads(pickle.dumps(v))
    for _ in range(10):
        a, b = v.step(np.tile(A, (4, 1))), c.step(np.tile(A, (4, 1)))
        np.testing.assert_array_equal(a[0], b[0])
        np.testing.assert_array_equal(a[1], b[1])
    np.testing.assert_array_equal(v.reset(seed=3)[0], c.reset(seed=3)[0])


# -- 4. a reset that raises changes nothing -----------------------------------------------
def test_bad_seed_list_leaves_vector_env_unchanged() -> None:
    v = FTCMecanumVectorEnv(4)
    v.reset(seed=0)
    for _ in range(10):
        v.step(np.tile(A, (4, 1)))
    states, est = v.states, v.estimates
    for bad in ([5, 6, -1, 7], [5, 6, 1.5, 7], [5, 6, True, 7], [5, 6, 7], 3.2):
        with pytest.raises(ValueError, match="seed"):
            v.reset(seed=bad)
        np.testing.assert_array_equal(v.states, states)
        np.testing.assert_array_equal(v.estimates, est)
    with pytest.raises(ValueError, match="options\\['state'\\]"):
        v.reset(seed=1, options={"state": np.full((4, 6), np.nan)})
    np.testing.assert_array_equal(v.states, states)
    # and stepping goes on as if nothing happened
    ref = FTCMecanumVectorEnv(4)
    ref.reset(seed=0)
    for _ in range(10):
        ref.step(np.tile(A, (4, 1)))
    np.testing.assert_array_equal(v.step(np.tile(A, (4, 1)))[0], ref.step(np.tile(A, (4, 1)))[0])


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


# -- 5. reset info carries the true values and a step's keys ------------------------------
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


# -- 6. wrap_angle for every finite angle -------------------------------------------------


def test_huge_start_heading_gives_observations_inside_the_space() -> None:
    for obs_mode in ("estimate", "truth", "raw"):
        env = gymnasium.make("FTCMecanum-v0", observation=obs_mode)
        obs, info = env.reset(seed=0, options={"state": [0, 0, 1e20, 0, 0, 0]})
        assert env.observation_space.contains(obs)
        assert -math.pi < info["state"][2] <= math.pi
        for _ in range(5):
            obs, *_ = env.step(A)
            assert env.observation_space.contains(obs)


# -- 7. absurd finite inputs are rejected at construction ---------------------------------


# -- 8. wrong types raise ValueError, the state unchanged ---------------------------------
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


# -- 9. errors that name the problem ------------------------------------------------------


# -- 10. both checkers are silent on the EKF env ------------------------------------------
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


# -- 11. stepping after the end: Gymnasium's ResetNeeded, still a RuntimeError ------------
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


# -- 12. headings in info are wrapped, consistently ---------------------------------------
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


# -- property-based: every accepted input gives finite values inside the space ------------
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


# -- issue 10, item 8: is_success and the reason the episode ended ------------------------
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


# -- issue 10, item 14: smaller things ----------------------------------------------------
