"""Observation regimes, per-episode randomization and the evaluate flags that set any
condition (issue 15, items 1, 2 and 4's ``ftc-gym evaluate`` flags)."""

from __future__ import annotations

import copy

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.envs.registration import EnvSpec

import ftc_gym  # noqa: F401  (registers FTCMecanum-v0)
from ftc_gym.config import EnvConfig
from ftc_gym.core import NOISE_FIELDS, CoreSimulator, noise_fields
from ftc_gym.estimation.wrapper import LocalizationWrapper
from ftc_gym.regimes import OBSERVATIONS, TASK_FEATURE_NAMES
from ftc_gym.simulator import RAW_OBS_NAMES
from ftc_gym.task import OBS_NAMES
from ftc_gym.vector import FTCMecanumVectorEnv


# -- the C core: a robot's own noise model and camera ----------------------------------
def _run_core(sim: CoreSimulator, steps: int, seed: int) -> list[np.ndarray]:
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(steps):
        sim.step(rng.uniform(-1, 1, (sim.n, 4)))
        for rows, fields in ((sim.robots, ("state", "wheels", "rng", "tick")),
                             (sim.packets, sim.packets.dtype.names),
                             (sim.tasks, sim.tasks.dtype.names)):  # fmt: skip
            out += [rows[f].copy() for f in fields]
    return out


def _started(config: EnvConfig, n: int, seed: int) -> CoreSimulator:
    sim = CoreSimulator(config, n)
    rng = np.random.default_rng(seed)
    for i in range(n):
        state = np.zeros(6)
        state[:3] = (10.0 * i, 5.0, 0.3 * i)
        sim.start_robot(i, state, 0.0, rng)
    return sim


def test_own_model_with_the_worlds_values_is_bit_identical() -> None:
    """A robot given the world's own noise model and camera (``own_model`` 1) steps
    exactly as one that reads the world's params (``own_model`` 0), bit for bit."""
    cfg = EnvConfig(noise_scale=2.0)
    a, b = _started(cfg, 4, 1), _started(cfg, 4, 1)
    for i in (1, 3):
        b.set_world(i, 2.0, cfg.camera.fov_deg)
    assert b.robots["own_model"].tolist() == [0, 1, 0, 1]
    for name in NOISE_FIELDS:  # packed the same way as the params
        assert np.array_equal(b.robots[name], np.full(4, a.model.params[name]))
    a.reset()
    b.reset()
    for x, y in zip(_run_core(a, 200, 2), _run_core(b, 200, 2), strict=True):
        assert x.tobytes() == y.tobytes()


def test_own_model_changes_only_that_robot() -> None:
    """A robot with its own (noisier, wider-eyed) world differs; the others do not."""
    cfg = EnvConfig()
    a, b = _started(cfg, 3, 4), _started(cfg, 3, 4)
    b.set_world(1, 16.0, 170.0)
    assert b.robots["half_fov"][1] == noise_fields(cfg, 16.0, 170.0)["half_fov"]
    assert b.worlds[1].tolist() == (16.0, 170.0)
    assert b.worlds[0].tolist() == (1.0, 70.0)
    a.reset()
    b.reset()
    ra, rb = _run_core(a, 50, 5), _run_core(b, 50, 5)
    k = -(4 + len(a.packets.dtype.names) + len(a.tasks.dtype.names))  # the last state
    sa, sb = ra[k], rb[k]
    assert np.array_equal(sa[[0, 2]], sb[[0, 2]])
    assert not np.array_equal(sa[1], sb[1])
    # start_robot returns the robot to the world's model
    b.start_robot(1, np.zeros(6), 0.0, np.random.default_rng(0))
    assert b.robots["own_model"][1] == 0 and b.worlds[1].tolist() == (1.0, 70.0)


# -- observation regimes -------------------------------------------------------------
REGIME_NAMES = ("estimate", "estimate_no_var", "truth", "raw", "raw_features")
#: the log-variance columns of the estimate observation (OBS_NAMES)
VAR_COLUMNS = list(range(6, 12))
#: the task features' columns of the estimate observation
TASK_COLUMNS = [12, 13, 14, 15]
STEPS = 300


def _actions(steps: int, n: int | None = None, seed: int = 0) -> np.ndarray:
    """Wheel commands that drive curves (float32), ``(steps, 4)`` or ``(steps, n, 4)``."""
    rng = np.random.default_rng(seed)
    shape = (steps, 4) if n is None else (steps, n, 4)
    base = 0.5 + 0.3 * np.sin(0.02 * np.arange(steps))[:, None]
    base = base if n is None else base[:, None]
    return (base + rng.uniform(-0.3, 0.3, shape)).astype(np.float32)


def _rollout(env: gym.Env, seed: int, actions: np.ndarray) -> tuple[list, list]:
    obs, info = env.reset(seed=seed)
    out, infos = [obs], [info]
    for a in actions:
        obs, _, term, trunc, info = env.step(a)
        out.append(obs)
        infos.append(info)
        assert not (term or trunc)
    return out, infos


def test_regimes_are_the_make_options() -> None:
    assert OBSERVATIONS == REGIME_NAMES
    with pytest.raises(ValueError, match=r"observation must be one of \('estimate', "
                                         r"'estimate_no_var', 'truth', 'raw', 'raw_features'\)"):
        gym.make("FTCMecanum-v0", observation="estimate_novar")
    with pytest.raises(ValueError, match="observation must be one of"):
        FTCMecanumVectorEnv(2, observation="features")


@pytest.mark.parametrize("observation", REGIME_NAMES)
def test_observation_matches_its_space_and_names(observation: str) -> None:
    names = {"estimate": OBS_NAMES, "truth": OBS_NAMES, "raw": RAW_OBS_NAMES,
             "estimate_no_var": tuple(n for n in OBS_NAMES if not n.startswith("log_var")),
             "raw_features": RAW_OBS_NAMES + TASK_FEATURE_NAMES}[observation]  # fmt: skip
    env = gym.make("FTCMecanum-v0", observation=observation, off_field_ends_episode=False)
    space = env.observation_space
    assert space.dtype == np.float32 and space.shape == (len(names),)
    assert np.isfinite(space.low).all() and np.isfinite(space.high).all()
    assert env.get_wrapper_attr("obs_names") == names
    venv = FTCMecanumVectorEnv(2, observation=observation)
    assert venv.obs_names == names
    assert venv.single_observation_space == space
    obs_list, _ = _rollout(env, 3, _actions(STEPS))
    for obs in obs_list:
        assert obs.dtype == np.float32 and space.contains(obs), obs
    # a world where everything saturates: still inside the space
    env = gym.make("FTCMecanum-v0", observation=observation, noise_scale=1000.0,
                   off_field_ends_episode=False)  # fmt: skip
    env.reset(seed=0)
    for a in _actions(200, seed=1) * 3:
        obs, *_ = env.step(a)
        assert env.observation_space.contains(obs), obs


def test_raw_regime_is_the_packet_and_carries_no_estimate() -> None:
    env = gym.make("FTCMecanum-v0", observation="raw", off_field_ends_episode=False)
    layer = env
    while layer is not env.unwrapped:  # no estimator anywhere in the stack
        assert not isinstance(layer, LocalizationWrapper)
        layer = layer.env
    obs, info = env.reset(seed=4)
    assert "estimate" not in info
    for a in _actions(STEPS):
        pk = env.unwrapped.packet
        want = np.concatenate([pk["encoders"], pk["camera"], [pk["camera_valid"]]])
        assert np.array_equal(obs, want.astype(np.float32))
        obs, _, _, _, info = env.step(a)
        assert "estimate" not in info and "localization" not in info


def test_estimate_no_var_is_the_estimate_without_the_variances() -> None:
    acts = _actions(STEPS)
    full, _ = _rollout(gym.make("FTCMecanum-v0", observation="estimate"), 5, acts)
    novar, _ = _rollout(gym.make("FTCMecanum-v0", observation="estimate_no_var"), 5, acts)
    keep = [j for j in range(16) if j not in VAR_COLUMNS]
    for f, n in zip(full, novar, strict=True):
        assert np.array_equal(n, f[keep])


def test_truth_regime_observes_the_true_state() -> None:
    obs_list, infos = _rollout(gym.make("FTCMecanum-v0", observation="truth"), 6,
                               _actions(STEPS))  # fmt: skip
    for obs, info in zip(obs_list, infos, strict=True):
        assert np.array_equal(obs[:6], info["state"].astype(np.float32))


def test_raw_features_are_the_readings_and_an_odometry_filters_features() -> None:
    """The readings, then the task features of the paper's EKF in model+odometry mode
    (camera-free), whatever ``localization`` says; that estimate is in info only."""
    acts = _actions(STEPS)
    env = gym.make("FTCMecanum-v0", observation="raw_features")
    assert env.get_wrapper_attr("localization") == "model+odometry"
    rf, rf_info = _rollout(env, 7, acts)
    raw, _ = _rollout(gym.make("FTCMecanum-v0", observation="raw"), 7, acts)
    odo, odo_info = _rollout(gym.make("FTCMecanum-v0", localization="model+odometry"), 7, acts)
    cam, _ = _rollout(gym.make("FTCMecanum-v0"), 7, acts)
    for a, r, o, i, j in zip(rf, raw, odo, rf_info, odo_info, strict=True):
        assert np.array_equal(a[:7], r)
        assert np.array_equal(a[7:], o[TASK_COLUMNS])
        assert np.array_equal(i["estimate"], j["estimate"])
    assert any(not np.array_equal(a[7:], c[TASK_COLUMNS]) for a, c in zip(rf, cam, strict=True))
    # the camera is in the readings: some steps have a fix
    assert any(a[6] == 1.0 for a in rf)


@pytest.mark.parametrize("observation", REGIME_NAMES)
@pytest.mark.parametrize("randomized", [False], ids=["fixed"])
def test_single_equals_vector_per_sub_env(observation: str, randomized: bool) -> None:
    """Sub-env i seeded s + i sees exactly what the single env seeded s + i sees."""
    n, seed = 3, 11
    kw = {"observation": observation, "off_field_ends_episode": False}
    if randomized:
        kw["randomization"] = {"noise_scale": (0.5, 16.0), "fov_deg": (50.0, 90.0)}
    acts = _actions(STEPS, n)
    venv = FTCMecanumVectorEnv(n, **kw)
    vobs, vinfo = venv.reset(seed=seed)
    singles = [gym.make("FTCMecanum-v0", **kw) for _ in range(n)]
    sobs = [e.reset(seed=seed + i) for i, e in enumerate(singles)]
    for i in range(n):
        assert np.array_equal(vobs[i], sobs[i][0])
        if randomized:
            for k, v in sobs[i][1]["randomization"].items():
                assert vinfo["randomization"][k][i] == v
    for a in acts:
        vobs, *_ = venv.step(a)
        for i, e in enumerate(singles):
            assert np.array_equal(vobs[i], e.step(a[i])[0])


def test_raw_features_copies_and_round_trips() -> None:
    """A deep copy continues as the original; the spec round-trips through JSON."""
    kw = {"observation": "raw_features", "camera": {"fov_deg": 80.0}}
    env = gym.make("FTCMecanum-v0", **kw)
    env2 = gym.make(EnvSpec.from_json(env.spec.to_json()))
    assert env2.unwrapped.config == env.unwrapped.config
    o1, i1 = env.reset(seed=2)
    o2, i2 = env2.reset(seed=2)
    assert np.array_equal(o1, o2)
    for a in _actions(20):
        env.step(a)
        env2.step(a)
    dup = copy.deepcopy(env)
    for a in _actions(50, seed=3):
        o1, *_ = env.step(a)
        o2, *_ = env2.step(a)
        o3, *_ = dup.step(a)
        assert np.array_equal(o1, o2) and np.array_equal(o1, o3)
