"""Observation regimes, per-episode randomization and the evaluate flags that set any
condition (issue 15, items 1, 2 and 4's ``ftc-gym evaluate`` flags)."""

from __future__ import annotations

import copy
import json
import re
from pathlib import Path as FsPath

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.envs.registration import EnvSpec
from gymnasium.vector import AutoresetMode

import ftc_gym  # noqa: F401  (registers FTCMecanum-v0)
from ftc_gym.cli import evaluation_overrides, main
from ftc_gym.config import EnvConfig, Randomization
from ftc_gym.core import NOISE_FIELDS, CoreSimulator, noise_fields
from ftc_gym.estimation.wrapper import LocalizationWrapper
from ftc_gym.observations import OBS_NAMES, RAW_OBS_NAMES
from ftc_gym.regimes import OBSERVATIONS, TASK_FEATURE_NAMES
from ftc_gym.vector import FTCMecanumVectorEnv


# -- the C core: a robot's own noise model and camera ----------------------------------
def _run_core(sim: CoreSimulator, steps: int, seed: int) -> list[np.ndarray]:
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(steps):
        sim.step(rng.uniform(-1, 1, (sim.n, 4)))
        for rows, fields in (
            (sim.robots, ("state", "wheels", "rng", "tick")),
            (sim.packets, sim.packets.dtype.names),
            (sim.tasks, sim.tasks.dtype.names),
        ):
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
    assert b.worlds[1].tolist() == (16.0, 170.0, 0.0, 0.0)
    assert b.worlds[0].tolist() == (1.0, 70.0, 0.0, 0.0)
    a.reset()
    b.reset()
    ra, rb = _run_core(a, 50, 5), _run_core(b, 50, 5)
    k = -(4 + len(a.packets.dtype.names) + len(a.tasks.dtype.names))  # the last state
    sa, sb = ra[k], rb[k]
    assert np.array_equal(sa[[0, 2]], sb[[0, 2]])
    assert not np.array_equal(sa[1], sb[1])
    # start_robot returns the robot to the world's model
    b.start_robot(1, np.zeros(6), 0.0, np.random.default_rng(0))
    assert b.robots["own_model"][1] == 0 and b.worlds[1].tolist() == (1.0, 70.0, 0.0, 0.0)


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
    with pytest.raises(
        ValueError,
        match=r"observation must be one of \('estimate', "
        r"'estimate_no_var', 'truth', 'raw', 'raw_features'\)",
    ):
        gym.make("FTCMecanum-v0", observation="estimate_novar")
    with pytest.raises(ValueError, match="observation must be one of"):
        FTCMecanumVectorEnv(2, observation="features")


@pytest.mark.parametrize("observation", REGIME_NAMES)
def test_observation_matches_its_space_and_names(observation: str) -> None:
    names = {
        "estimate": OBS_NAMES,
        "truth": OBS_NAMES,
        "raw": RAW_OBS_NAMES,
        "estimate_no_var": tuple(n for n in OBS_NAMES if not n.startswith("log_var")),
        "raw_features": RAW_OBS_NAMES + TASK_FEATURE_NAMES,
    }[observation]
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
    env = gym.make(
        "FTCMecanum-v0", observation=observation, noise_scale=1000.0, off_field_ends_episode=False
    )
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
    obs_list, infos = _rollout(gym.make("FTCMecanum-v0", observation="truth"), 6, _actions(STEPS))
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
@pytest.mark.parametrize("randomized", [False, True], ids=["fixed", "randomized"])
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
    """A deep copy continues as the original; the spec (with randomization as data)
    round-trips through JSON."""
    kw = {"observation": "raw_features", "randomization": {"noise_scale": [1.0, 8.0]}}
    env = gym.make("FTCMecanum-v0", **kw)
    env2 = gym.make(EnvSpec.from_json(env.spec.to_json()))
    assert env2.unwrapped.config == env.unwrapped.config
    o1, i1 = env.reset(seed=2)
    o2, i2 = env2.reset(seed=2)
    assert np.array_equal(o1, o2) and i1["randomization"] == i2["randomization"]
    for a in _actions(20):
        env.step(a)
        env2.step(a)
    dup = copy.deepcopy(env)
    for a in _actions(50, seed=3):
        o1, *_ = env.step(a)
        o2, *_ = env2.step(a)
        o3, *_ = dup.step(a)
        assert np.array_equal(o1, o2) and np.array_equal(o1, o3)


# -- per-episode randomization ---------------------------------------------------------
RANGES = {"noise_scale": (0.5, 16.0), "fov_deg": (50.0, 90.0)}


def test_randomization_is_off_by_default_and_draws_nothing() -> None:
    """Off (the default), nothing is drawn and info has no "randomization"; on, the
    start state and the noise streams are drawn first, exactly as off (so a seed keeps
    its start and its noise; the goldens hold the default bit for bit)."""
    assert not EnvConfig().randomization.enabled
    env = gym.make("FTCMecanum-v0")
    _, info = env.reset(seed=3)
    assert "randomization" not in info
    assert "randomization" not in env.step(np.zeros(4, dtype=np.float32))[-1]
    off = gym.make("FTCMecanum-v0", randomization=Randomization(), random_start=True)
    on = gym.make("FTCMecanum-v0", randomization=RANGES, random_start=True)
    for seed in (0, 1, 2):
        _, i_off = off.reset(seed=seed)
        _, i_on = on.reset(seed=seed)
        r_off, r_on = off.unwrapped.sim.robots[0], on.unwrapped.sim.robots[0]
        assert np.array_equal(i_off["state"], i_on["state"])
        assert np.array_equal(r_off["rng"], r_on["rng"])
        assert r_off["own_model"] == 0 and r_on["own_model"] == 1


def test_randomization_draws_per_sub_env_within_its_ranges_reproducibly() -> None:
    n = 16
    kw = {"randomization": RANGES, "timing": {"episode_time": 0.05}}  # 5-step episodes
    venv = FTCMecanumVectorEnv(n, **kw)
    _, info = venv.reset(seed=21)
    first = {k: v.copy() for k, v in info["randomization"].items()}
    assert info["_randomization"].all()
    for name, (lo, hi) in RANGES.items():
        v = first[name]
        assert ((lo <= v) & (v <= hi)).all(), (name, v)
        assert len(np.unique(v)) == n  # every sub-env draws its own
    # the noise scale is log-uniform: about as many draws below 2.83 (the geometric
    # middle of 0.5..16) as above; uniform would put 85 % above
    big = FTCMecanumVectorEnv(400, randomization=RANGES)
    _, binfo = big.reset(seed=0)
    assert 0.35 < np.mean(binfo["randomization"]["noise_scale"] < np.sqrt(8.0)) < 0.65
    # reproducible under a seed
    venv2 = FTCMecanumVectorEnv(n, **kw)
    _, info2 = venv2.reset(seed=21)
    for k in first:
        assert np.array_equal(info2["randomization"][k], first[k])
    # sub-env i equals the single env seeded 21 + i
    for i in (0, 7, 15):
        _, si = gym.make("FTCMecanum-v0", **kw).reset(seed=21 + i)
        assert si["randomization"] == {k: first[k][i] for k in first}
    # per episode: the autoreset episodes draw anew, from the same generators
    a = np.full((n, 4), 0.3, dtype=np.float32)
    seen = [first["noise_scale"]]
    for _ in range(12):
        _, _, term, trunc, info = venv.step(a)
        _, _, _, _, info2 = venv2.step(a)
        for k in first:
            assert np.array_equal(info["randomization"][k], info2["randomization"][k])
        seen.append(info["randomization"]["noise_scale"].copy())
    changed = [not np.array_equal(x, y) for x, y in zip(seen[:-1], seen[1:], strict=True)]
    assert sum(changed) == 2  # the two autoresets (steps 6 and 12), nothing in between
    for v in seen:
        assert ((0.5 <= v) & (v <= 16.0)).all()


def test_same_step_autoreset_reports_each_episodes_world() -> None:
    venv = FTCMecanumVectorEnv(
        4,
        randomization=RANGES,
        autoreset_mode=AutoresetMode.SAME_STEP,
        timing={"episode_time": 0.03},
    )
    _, info = venv.reset(seed=1)
    before = info["randomization"]["fov_deg"].copy()
    a = np.zeros((4, 4), dtype=np.float32)
    venv.step(a)
    venv.step(a)
    _, _, term, trunc, info = venv.step(a)
    assert (term | trunc).all()
    assert np.array_equal(info["final_info"]["randomization"]["fov_deg"], before)
    after = info["randomization"]["fov_deg"]
    assert not np.any(after == before)
    assert np.array_equal(after, venv._sim.worlds["fov_deg"])


def test_a_randomized_camera_is_the_configured_camera_it_drew() -> None:
    """The camera's latency and outlier rate, drawn from ranges of one value, give the
    camera configured with them, bit for bit (the draws come after everything else)."""
    acts = _actions(400)
    cam = {"rate": 30.0, "latency": 0.047, "outlier_rate": 0.2}
    fixed = gym.make("FTCMecanum-v0", camera=cam)
    rz = {"latency": (0.047, 0.047), "outlier_rate": (0.2, 0.2)}
    rand = gym.make("FTCMecanum-v0", camera={"rate": 30.0}, randomization=rz)
    a, ai = _rollout(fixed, 5, acts)
    b, bi = _rollout(rand, 5, acts)
    assert bi[0]["randomization"]["latency"] == pytest.approx(0.047, abs=1e-15)
    assert bi[0]["randomization"]["outlier_rate"] == 0.2
    for x, y, p, q in zip(a, b, ai, bi, strict=True):
        assert np.array_equal(x, y) and np.array_equal(p["state"], q["state"])


def test_randomized_latency_draws_whole_truth_steps_within_its_range() -> None:
    env = gym.make(
        "FTCMecanum-v0",
        camera={"rate": 30.0},
        randomization={"latency": (0.02, 0.1), "outlier_rate": (0.0, 0.1)},
    )
    seen = []
    for seed in range(40):
        _, info = env.reset(seed=seed)
        r = info["randomization"]
        ticks = env.unwrapped.sim.robots["camera_latency"][0]
        assert 20 <= ticks <= 100 and r["latency"] == pytest.approx(ticks * 0.001, abs=1e-12)
        assert 0.0 <= r["outlier_rate"] <= 0.1
        assert env.unwrapped.sim.robots["camera_outlier"][0] == r["outlier_rate"]
        seen.append(ticks)
    assert len(set(seen)) > 20
    with pytest.raises(ValueError, match=r"Randomization\.latency\[1\] must be at most 0\.31 s"):
        gym.make("FTCMecanum-v0", randomization={"latency": (0.0, 0.5)})
    with pytest.raises(ValueError, match=r"Randomization\.outlier_rate"):
        gym.make("FTCMecanum-v0", randomization={"outlier_rate": (0.0, 1.5)})


def test_a_randomized_world_is_the_configured_world_it_drew() -> None:
    """Ranges of one value give exactly the world configured with that value, bit for
    bit, through the per-robot model (the draws come after everything else)."""
    acts = _actions(STEPS)
    fixed = gym.make("FTCMecanum-v0", noise_scale=4.0, camera={"fov_deg": 100.0})
    rand = gym.make(
        "FTCMecanum-v0", randomization={"noise_scale": (4.0, 4.0), "fov_deg": (100.0, 100.0)}
    )
    a, ai = _rollout(fixed, 9, acts)
    b, bi = _rollout(rand, 9, acts)
    assert bi[0]["randomization"] == {
        "noise_scale": 4.0,
        "fov_deg": 100.0,
        "latency": 0.0,
        "outlier_rate": 0.0,
    }
    for x, y, p, q in zip(a, b, ai, bi, strict=True):
        assert np.array_equal(x, y) and np.array_equal(p["state"], q["state"])
    # and it is not the default world
    c, _ = _rollout(gym.make("FTCMecanum-v0"), 9, acts)
    assert not np.array_equal(a[-1], c[-1])


def test_randomization_changes_the_sensors_not_the_filter() -> None:
    """A noisier world gives noisier readings; the filter keeps the paper's model."""
    errs = {}
    for scale in (0.5, 16.0):
        env = gym.make(
            "FTCMecanum-v0", observation="raw", randomization={"noise_scale": (scale, scale)}
        )
        env.reset(seed=0)
        e = []
        for act in _actions(200):
            obs, *_ = env.step(act)
            s = env.unwrapped.state
            true = env.unwrapped.model.params["encoder_matrix"] @ s[3:]
            e.append(obs[:3] - true)
        errs[scale] = float(np.std(e))
    assert errs[16.0] > 4.0 * errs[0.5]  # std ratio sqrt(32) = 5.7
    # the draw is a factor on EnvConfig.noise_scale: on a noise-free world, none
    quiet = gym.make(
        "FTCMecanum-v0",
        observation="raw",
        noise_scale=0.0,
        randomization={"noise_scale": (16.0, 16.0)},
    )
    _, info = quiet.reset(seed=0)
    assert info["randomization"]["noise_scale"] == 0.0
    r = quiet.unwrapped.sim.robots[0]
    assert r["own_model"] == 1 and all(r[k] == 0.0 for k in NOISE_FIELDS if k != "half_fov")
    rand = gym.make("FTCMecanum-v0", randomization=RANGES)
    plain = gym.make("FTCMecanum-v0")
    fp_r = rand.get_wrapper_attr("estimator").model.filter_params
    fp_p = plain.get_wrapper_attr("estimator").model.filter_params
    assert fp_r.tobytes() == fp_p.tobytes()


def test_randomization_copies_and_the_renderer_draws_the_episodes_camera() -> None:
    env = gym.make("FTCMecanum-v0", randomization=RANGES, render_mode="rgb_array")
    env.reset(seed=5)
    for a in _actions(10):
        env.step(a)
    dup = copy.deepcopy(env)
    for a in _actions(30, seed=4):
        o1, *_, i1 = env.step(a)
        o2, *_, i2 = dup.step(a)
        assert np.array_equal(o1, o2) and i1["randomization"] == i2["randomization"]
    wide = gym.make(
        "FTCMecanum-v0", render_mode="rgb_array", randomization={"fov_deg": (170.0, 170.0)}
    )
    narrow = gym.make(
        "FTCMecanum-v0", render_mode="rgb_array", randomization={"fov_deg": (10.0, 10.0)}
    )
    wide.reset(seed=0)
    narrow.reset(seed=0)
    assert not np.array_equal(wide.render(), narrow.render())


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        (
            {"noise_scale": (2.0, 1.0)},
            r"Randomization.noise_scale must be .*low <= high.*low > high",
        ),
        (
            {"noise_scale": (0.0, 4.0)},
            r"Randomization.noise_scale\[0\] must be in \(0, 1000\] \(log-uniform\), got 0",
        ),
        ({"noise_scale": (0.0, 4.0), "log_uniform": False}, None),
        ({"noise_scale": (1.0, 2000.0)}, r"Randomization.noise_scale\[1\] must be in \(0, 1000\]"),
        ({"noise_scale": 4.0}, r"Randomization.noise_scale must be None or a pair"),
        ({"noise_scale": "0.5, 16"}, r"Randomization.noise_scale must be None or a pair"),
        ({"noise_scale": (1.0, float("nan"))}, r"Randomization.noise_scale\[1\] must be finite"),
        ({"fov_deg": (0.0, 90.0)}, r"Randomization.fov_deg\[0\] must be in \(0, 180\) degrees"),
        ({"fov_deg": (50.0, 180.0)}, r"Randomization.fov_deg\[1\] must be in \(0, 180\) degrees"),
        ({"fov_deg": (90.0, 50.0)}, r"Randomization.fov_deg must be .*\(low > high\)"),
        ({"log_uniform": "yes"}, r"Randomization.log_uniform must be a bool"),
    ],
)
def test_bad_ranges_raise_naming_the_parameter(kwargs: dict, match: str | None) -> None:
    if match is None:
        assert Randomization(**kwargs).noise_scale == (0.0, 4.0)
        return
    with pytest.raises(ValueError, match=match):
        Randomization(**kwargs)
    with pytest.raises(ValueError, match=match):  # as a make keyword, a plain dict
        gym.make("FTCMecanum-v0", randomization=kwargs)
    with pytest.raises(ValueError, match=match):
        FTCMecanumVectorEnv(2, randomization=kwargs)


def test_randomization_names_unknown_keys_and_caps_the_scale() -> None:
    with pytest.raises(
        ValueError,
        match=r"EnvConfig.randomization: unknown key\(s\) 'fov' "
        r"\(did you mean 'fov_deg'\?\)",
    ):
        gym.make("FTCMecanum-v0", randomization={"fov": (50, 90)})
    with pytest.raises(
        ValueError,
        match=r"EnvConfig.noise_scale x Randomization.noise_scale"
        r"\[1\] must be in \[0, 1000\], got 100.0 x 16.0",
    ):
        gym.make("FTCMecanum-v0", noise_scale=100.0, randomization=RANGES)
    with pytest.raises(ValueError, match="must be a Randomization or a dict"):
        gym.make("FTCMecanum-v0", randomization=(0.5, 16.0))


# -- ftc-gym evaluate --noise-scale X / --env KEY=VALUE ---------------------------------
def _evaluate(tmp_path: FsPath, name: str, *flags: str) -> dict:
    out = tmp_path / name
    rc = main(
        [
            "evaluate",
            "--policy",
            "pure-pursuit",
            "--episodes",
            "3",
            "--no-progress",
            "--out",
            str(out),
            *flags,
        ]
    )
    assert rc == 0
    return json.loads((out / "evaluation.json").read_text())["pure-pursuit"]


def test_evaluate_noise_scale_and_env_flags_set_the_condition(tmp_path: FsPath) -> None:
    base = _evaluate(tmp_path, "base")
    noisy = _evaluate(tmp_path, "noisy", "--noise-scale", "4")
    assert "noise_scale" not in base["env_kwargs"]
    assert noisy["env_kwargs"]["noise_scale"] == 4.0
    assert noisy["rmse_xy"] > base["rmse_xy"]  # a 4x noisier world, the same seeds
    assert "noise_scale" in (tmp_path / "noisy" / "evaluation.md").read_text()
    # --env: repeatable, nested keys, and the same as --noise-scale for noise_scale
    same = _evaluate(tmp_path, "same", "--env", "noise_scale=4")
    assert same == noisy
    nested = _evaluate(
        tmp_path, "nested", "--env", "camera.fov_deg=20", "--env", "timing.episode_time=2"
    )
    assert nested["env_kwargs"]["camera"] == {"fov_deg": 20}
    assert nested["mean_time_s"] == pytest.approx(2.0)
    assert nested["rmse_xy"] != base["rmse_xy"]
    # on top of --env-kwargs, key by key
    both = _evaluate(
        tmp_path,
        "both",
        "--env-kwargs",
        "timing.episode_time=3",
        "camera.fov_deg=20",
        "--env",
        "camera.floor=0.01",
    )
    assert both["env_kwargs"]["camera"] == {"fov_deg": 20, "floor": 0.01}
    assert both["mean_time_s"] == pytest.approx(3.0)
    # evaluating under randomization is a condition too
    rz = _evaluate(tmp_path, "rz", "--env", "randomization.noise_scale=[2, 8]")
    assert rz["env_kwargs"]["randomization"] == {"noise_scale": [2, 8]}


@pytest.mark.parametrize(
    ("flags", "match"),
    [
        (["--env", "bogus=1"], r"unknown EnvConfig option\(s\) \['bogus'\]"),
        (
            ["--env", "camera.fovdeg=90"],
            r"EnvConfig.camera: unknown key\(s\) 'fovdeg' "
            r"\(did you mean 'fov_deg'\?\)",
        ),
        (["--env", "camera.fov_deg=400"], r"Camera.fov_deg must be in \(0, 180\) degrees"),
        (["--env", "noise_scale"], r"--env: 'noise_scale' must be KEY=VALUE"),
        (["--noise-scale", "-1"], r"EnvConfig.noise_scale must be in \[0, 1000\], got -1.0"),
        (
            ["--noise-scale", "4", "--env", "noise_scale=2"],
            r"--noise-scale 4 and --env noise_scale=2 both set the noise scale: give one",
        ),
        (
            ["--noise-scale", "4", "--env-kwargs", "noise_scale=2"],
            r"--noise-scale 4 and --env-kwargs noise_scale=2 both set",
        ),
        (
            ["--env", "randomization.fov_deg=[10, 200]"],
            r"Randomization.fov_deg\[1\] must be in \(0, 180\) degrees",
        ),
    ],
)
def test_evaluate_refuses_unknown_keys_and_bad_values(
    flags: list[str], match: str, tmp_path: FsPath, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "never"
    rc = main(
        [
            "evaluate",
            "--policy",
            "pure-pursuit",
            "--episodes",
            "1",
            "--no-progress",
            "--out",
            str(out),
            *flags,
        ]
    )
    assert rc == 2
    assert re.search(match, capsys.readouterr().err)
    assert not out.exists()  # refused before any episode ran


def test_evaluate_flags_reject_what_is_not_a_number(capsys: pytest.CaptureFixture[str]) -> None:
    for bad in ("nan", "four"):
        with pytest.raises(SystemExit):
            main(["evaluate", "--policy", "pure-pursuit", "--noise-scale", bad])
        assert "--noise-scale must be" in capsys.readouterr().err


def test_a_policys_training_randomization_is_not_its_evaluation_world() -> None:
    """Like the curriculum, the training's randomization is left out of evaluation (the
    flags set the condition), so a robust policy is evaluated at the noise asked for."""
    from ftc_gym.agents.rl import LearnedPolicy

    meta = {
        "observation": "estimate",
        "env_kwargs": {"random_start": True, "randomization": RANGES, "camera": {"fov_deg": 80.0}},
    }
    kw = LearnedPolicy(None, meta=meta).make_kwargs
    assert kw == {"observation": "estimate", "camera": {"fov_deg": 80.0}}
    assert evaluation_overrides(["camera.fov_deg=60"], 8.0) == {
        "camera": {"fov_deg": 60},
        "noise_scale": 8.0,
    }
