"""Behaviour that had no test (issue 13, item 15): the training task's options, the
estimate observation's contents against an independent computation, the reproduction's
and the evaluation's options, summary.json against trials.csv, and non-default settings
reaching the simulation."""

from __future__ import annotations

import csv
import json
import math

import gymnasium
import numpy as np
import pytest

import ftc_gym  # noqa: F401  (registers FTCMecanum-v0)
from ftc_gym.config import Camera, FilterConfig, RewardWeights, RobotGeometry, Timing
from ftc_gym.env import FTCMecanumEnv
from ftc_gym.estimation.wrapper import LocalizationWrapper
from ftc_gym.paths import get_path
from ftc_gym.state import wrap_angle

A = np.array([0.6, 0.5, 0.55, 0.6], dtype=np.float32)


# -- the training task ---------------------------------------------------------------------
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


def test_hyperparams_env_kwargs_reach_the_training_env() -> None:
    pytest.importorskip("stable_baselines3")
    from ftc_gym.agents.rl import _env_kwargs, load_hyperparams

    kw = _env_kwargs(load_hyperparams("ppo")["env_kwargs"])
    env = gymnasium.make("FTCMecanum-v0", **kw)
    cfg = env.unwrapped.config
    assert cfg.random_start is True
    assert (cfg.reward.progress, cfg.reward.goal, cfg.reward.time) == (1.0, 100.0, 0.0)


# -- the estimate observation, computed independently --------------------------------------
def _independent_features(
    est: np.ndarray, s_prog: float, lookahead: float = 12.0
) -> tuple[float, float, float, float]:
    """Look-ahead point (body frame), progress fraction, distance to the end, from the
    path's polyline directly."""
    path = get_path("accuracy")
    pts, cum = path.points, path.cumulative_length
    s = min(s_prog + lookahead, cum[-1])
    i = min(int(np.searchsorted(cum, s, side="right")) - 1, len(pts) - 2)
    t = (s - cum[i]) / (cum[i + 1] - cum[i])
    lx, ly = pts[i] + t * (pts[i + 1] - pts[i])
    c, sn = math.cos(est[2]), math.sin(est[2])
    dx, dy = lx - est[0], ly - est[1]
    return (c * dx + sn * dy, -sn * dx + c * dy, s_prog / cum[-1], math.hypot(*(pts[-1] - est[:2])))


def test_estimate_observation_contents() -> None:
    env = gymnasium.make("FTCMecanum-v0")
    obs, info = env.reset(seed=5)
    for _ in range(200):
        obs, _, term, trunc, info = env.step(A * 0.5)
        est = info["estimate"]
        np.testing.assert_allclose(obs[:6], est, rtol=1e-6, atol=1e-5)  # float32
        assert obs[2] == pytest.approx(wrap_angle(env.get_wrapper_attr("estimate")[2]), abs=1e-6)
        np.testing.assert_allclose(obs[6:12], np.log(info["covariance_diag"]), rtol=1e-5, atol=1e-5)
        # the progress fraction gives back the tracker's arc length
        s_prog = float(obs[14]) * get_path("accuracy").length
        want = _independent_features(est, s_prog)
        np.testing.assert_allclose(obs[12:16], want, rtol=1e-4, atol=2e-4)
        if term or trunc:
            break


# -- the reproduction's and the evaluation's options ---------------------------------------
def test_reproduce_seed_and_profile_options_change_the_trials(tmp_path) -> None:  # noqa: ANN001
    from ftc_gym.experiments.profiles import Profile
    from ftc_gym.experiments.reproduce import reproduce

    kw = dict(trials=3, figures_on=False, progress=False, ablation=False)
    a = reproduce(out=tmp_path / "a", seed=0, **kw)["summary"]
    b = reproduce(out=tmp_path / "b", seed=10, **kw)["summary"]
    c = reproduce(out=tmp_path / "c", seed=0, wrap_heading=False, **kw)["summary"]
    d = reproduce(out=tmp_path / "d", seed=0, profile=Profile(wrap_heading=False), **kw)
    key = ("model+odometry", "rmse_xdot")
    assert a[key[0]][key[1]] != b[key[0]][key[1]]  # other seeds, other trials
    assert a[key[0]][key[1]] != c[key[0]][key[1]]  # the long turn changes the velocities
    assert c == d["summary"]  # the flag and the profile option are the same thing
    with open(tmp_path / "b" / "trials.csv", newline="") as fh:
        assert sorted({int(r["seed"]) for r in csv.DictReader(fh)}) == [10, 11, 12]


def test_summary_json_is_recomputed_from_trials_csv(tmp_path) -> None:  # noqa: ANN001
    from ftc_gym.experiments.reproduce import SUMMARY_METRICS, reproduce

    reproduce(out=tmp_path, trials=4, figures_on=False, progress=False, ablation=False)
    summary = json.loads((tmp_path / "summary.json").read_text())
    with open(tmp_path / "trials.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    for mode, metrics in summary.items():
        for k in SUMMARY_METRICS:
            v = np.array([float(r[k]) for r in rows if r["mode"] == mode])
            assert metrics[k]["mean"] == pytest.approx(v.mean(), rel=1e-12, abs=1e-12), k
            assert metrics[k]["sem"] == pytest.approx(
                v.std(ddof=1) / math.sqrt(len(v)), rel=1e-9, abs=1e-12
            ), k


def test_evaluate_seed_and_policy_path(tmp_path) -> None:  # noqa: ANN001
    pytest.importorskip("stable_baselines3")
    from ftc_gym.agents.rl import SHIPPED_DIR
    from ftc_gym.experiments.evaluation import evaluate

    a = evaluate(["pure-pursuit"], episodes=2, seed=5, out=tmp_path / "a", progress=False)
    b = evaluate(["pure-pursuit"], episodes=2, seed=6, out=tmp_path / "b", progress=False)
    assert a["pure-pursuit"]["mean_cross_track"] != b["pure-pursuit"]["mean_cross_track"]
    by_name = evaluate(["shipped"], episodes=2, seed=5, out=tmp_path / "c", progress=False)
    by_path = evaluate([str(SHIPPED_DIR)], episodes=2, seed=5, out=tmp_path / "d", progress=False)
    assert by_name["shipped"] == by_path[str(SHIPPED_DIR)]


# -- non-default settings reach the simulation ---------------------------------------------
def test_fov_reaches_the_camera() -> None:
    # facing +y from (60, 40): the top image (55..65, 100) spans +-4.8 degrees
    start = [60.0, 40.0, math.pi / 2 + math.radians(20), 0, 0, 0]
    narrow = FTCMecanumEnv(camera=Camera(fov_deg=30), noise_scale=0)
    wide = FTCMecanumEnv(camera=Camera(fov_deg=60), noise_scale=0)
    assert not narrow.reset(seed=0, options={"state": start})[1]["camera_visible"]
    assert wide.reset(seed=0, options={"state": start})[1]["camera_visible"]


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


def test_initial_variance_reaches_the_filter() -> None:
    iv = (1.0, 2.0, 0.5, 3.0, 4.0, 5.0)
    env = LocalizationWrapper(FTCMecanumEnv(), filter_config=FilterConfig(initial_variance=iv))
    env.reset(seed=0)
    np.testing.assert_array_equal(np.diag(env.covariance), iv)
