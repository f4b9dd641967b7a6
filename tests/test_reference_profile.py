"""The reference-code profile: each option changes what it claims; the compiled filter
with every reference option equals the plain-numpy transcription of the reference filter
(soft skips with R = 1e25 and friends) on recorded packets; and the whole profile equals
the transcription of the reference loop (:mod:`ftc_gym.experiments.reference_loop`)."""

from __future__ import annotations

import dataclasses
import math

import gymnasium
import numpy as np
import pytest

import ftc_gym  # noqa: F401  (registers FTCMecanum-v0)
from ftc_gym.agents.pure_pursuit import PurePursuit, PurePursuitConfig
from ftc_gym.config import Camera, EnvConfig, FilterConfig, RobotGeometry
from ftc_gym.core import PACKET_DTYPE
from ftc_gym.env import FTCMecanumEnv
from ftc_gym.estimation.paper_ekf import PaperEKF
from ftc_gym.estimation.wrapper import LocalizationWrapper
from ftc_gym.experiments.profiles import Profile, reference_periods
from ftc_gym.experiments.reference_loop import ReferenceWorld, reference_filter_step
from ftc_gym.experiments.runner import _RawRecorder
from ftc_gym.kinematics import wheel_matrix
from ftc_gym.paths import Path, Waypoint
from ftc_gym.vector import FTCMecanumVectorEnv

REF = Profile.reference_code()


# -- the camera ------------------------------------------------------------------------
def test_reference_camera_reads_every_step_noise_from_origin_unwrapped_heading() -> None:
    # facing away from both images (x = 60, y = 40 looking along +x): nothing in view
    start = np.array([100.0, 40.0, 2 * math.pi + 0.2, 0.0, 0.0, 0.0])
    quiet = FTCMecanumEnv(camera=Camera(report="always"), noise_scale=0)
    obs, info = quiet.reset(seed=0, options={"state": start})
    assert not info["camera_visible"] and obs[6] == 1.0  # a reading without an image
    np.testing.assert_allclose(obs[3:6], start[:3], rtol=1e-6)  # heading NOT wrapped
    real = FTCMecanumEnv(noise_scale=0)
    obs, info = real.reset(seed=0, options={"state": start})
    assert obs[6] == 0.0 and np.all(obs[3:6] == 0.0)  # the default camera: nothing
    # its noise: variance 0.001 d^2 + 0.001 with d the distance to (0, 0)
    env = FTCMecanumEnv(camera=Camera(report="always"))
    dev = []
    for s in range(600):
        obs, _ = env.reset(seed=s, options={"state": start})
        dev.append(obs[3] - start[0])
    d2 = start[0] ** 2 + start[1] ** 2
    var = np.var(dev)
    want = 0.001 * d2 + 0.001  # 11.6 in^2
    assert abs(var / want - 1.0) < 4.0 * math.sqrt(2.0 / 600), (var, want)  # ~4 sigma


def test_camera_report_validated() -> None:
    with pytest.raises(ValueError, match="Camera.report"):
        Camera(report="sometimes")
    with pytest.raises(ValueError, match="camera_gating"):
        FilterConfig(camera_gating="truth")
    with pytest.raises(ValueError, match="jacobian_at"):
        FilterConfig(jacobian_at="next")
    with pytest.raises(ValueError, match="wrap_innovation"):
        FilterConfig(wrap_innovation=0)
    with pytest.raises(ValueError, match=r"FilterConfig.period must be in \(0, 1e\+06\] s"):
        FilterConfig(period=0.0)
    with pytest.raises(ValueError, match="initial_variance"):
        FilterConfig(initial_variance=(0.0, 0.0, -1e-9, 0.0, 0.0, 0.0))
    FilterConfig(initial_variance=(0.0,) * 6)  # P0 = 0 is accepted
    with pytest.raises(ValueError, match="Profile.no_walls"):
        Profile(no_walls=1)  # type: ignore[arg-type]


# -- camera gating ------------------------------------------------------------------------
def _gated(gating: str, truth_theta: float, est_theta: float) -> bool:
    """One step from rest at (60, 40): is a camera fix fused? The estimate's heading is
    set apart from the truth's (a filter whose prediction is off)."""
    env = LocalizationWrapper(
        FTCMecanumEnv(camera=Camera(report="always"), noise_scale=0),
        filter_config=FilterConfig(camera_gating=gating),
    )
    env.reset(seed=0, options={"state": np.array([60.0, 40.0, truth_theta, 0, 0, 0])})
    env.estimator.mean[0, 2] = est_theta  # the test puts the prediction off
    _, _, _, _, info = env.step(np.zeros(4, dtype=np.float32))
    return bool(info["camera_fused"]), bool(info["camera_visible"])


def test_predicted_gating_follows_the_prediction_not_the_truth() -> None:
    up = math.pi / 2  # the images are at y = 100 (top) and y = -20 (bottom)
    # truth and prediction both see the top image: fused either way
    assert _gated("true", up, up) == (True, True)
    assert _gated("predicted", up, up) == (True, True)
    # prediction far off (facing +x: no image in its view) while the truth sees one
    assert _gated("true", up, 0.0) == (True, True)
    assert _gated("predicted", up, 0.0) == (False, True)
    # the reverse: the prediction sees an image, the truth does not -> a "ghost" fix
    assert _gated("true", 0.0, up) == (False, False)
    assert _gated("predicted", 0.0, up) == (True, False)


# -- heading innovation, Jacobian, P0, period ---------------------------------------------
def _one_filter_step(
    flt: FilterConfig, est: np.ndarray, cam_theta: float, mode: str = "model+odometry+camera"
) -> PaperEKF:
    """A filter step on a crafted packet: rest, camera fix (60, 40, cam_theta) of image 0
    (which one sets R only), from the estimate ``est`` with P0 from ``flt``."""
    ekf = PaperEKF(EnvConfig(camera=Camera(report="always"), noise_scale=0), 1, mode, flt)
    ekf.reset(np.array([0]), est[None], ekf.initial_covariance(1))
    pk = np.zeros(1, dtype=PACKET_DTYPE)
    pk["camera"] = (60.0, 40.0, cam_theta)
    pk["camera_valid"] = 1
    pk["image"] = 0
    ekf.step(pk)
    return ekf


def test_heading_innovation_wrapped_or_not() -> None:
    est = np.array([60.0, 40.0, -math.pi + 0.05, 0.0, 0.0, 0.0])
    cam = math.pi - 0.05  # 0.1 rad clockwise of the estimate, across the +-pi seam
    p0 = (1.0, 1.0, 100.0, 1.0, 1.0, 1.0)  # an uncertain heading: the fix dominates
    wrapped = _one_filter_step(FilterConfig(initial_variance=p0), est, cam).mean[0, 2]
    raw = _one_filter_step(FilterConfig(initial_variance=p0, wrap_innovation=False), est, cam).mean[
        0, 2
    ]
    assert -math.pi + 0.05 - 0.1 <= wrapped < -math.pi + 0.05  # a small step clockwise
    assert raw > 0.0  # subtracting as they are: +6.18 rad of innovation pulls it round


def test_jacobian_at_predicted_heading_enters_the_covariance() -> None:
    # model mode (no update): P1 = A P0 A^T + Q exactly, A at the old or predicted heading
    th, w, vx, vy, dt = 0.3, 2.0, 10.0, -4.0, 0.01
    est = np.array([60.0, 40.0, th, vx, vy, w])
    p0 = (1.0, 2.0, 0.5, 3.0, 1.5, 0.7)
    for at, heading in (("previous", th), ("predicted", th + dt * w)):
        flt = FilterConfig(initial_variance=p0, jacobian_at=at)
        ekf = _one_filter_step(flt, est, 0.0, mode="model")
        c, s = math.cos(heading), math.sin(heading)
        A = np.eye(6)
        A[3:, 3:] = 0.0
        A[0, 2] = dt * (-vx * s - vy * c)
        A[1, 2] = dt * (vx * c - vy * s)
        A[0, 3], A[0, 4], A[1, 3], A[1, 4] = dt * c, -dt * s, dt * s, dt * c
        A[2, 5] = dt
        Q = np.diag([0.002 * dt] * 3 + [0.45] * 3)
        np.testing.assert_allclose(
            ekf.covariance[0], A @ np.diag(p0) @ A.T + Q, rtol=1e-12, atol=1e-15
        )


def test_zero_initial_covariance() -> None:
    env = LocalizationWrapper(FTCMecanumEnv(), filter_config=REF.filter_config())
    env.reset(seed=0)
    assert np.all(env.covariance == 0.0)
    _, _, _, _, info = env.step(np.zeros(4, dtype=np.float32))
    assert np.all(np.isfinite(info["covariance_diag"])) and info["covariance_diag"].min() > 0


@pytest.mark.parametrize("period", reference_periods())
def test_period_setup_whole_ms_truth_like_the_reference(period: float) -> None:
    timing, flt = REF.period_setup(period)
    ticks = int(period / 0.001)  # the reference's truncation, in float arithmetic
    assert timing.substeps == ticks
    assert timing.max_control_steps == int(15.0 / period)
    if abs(ticks * 0.001 - period) > 1e-12:
        assert flt == period
        ekf = PaperEKF(EnvConfig(timing=timing), 1, filter_config=REF.filter_config(flt))
        # the filter predicts over the nominal period
        assert ekf.model.filter_params["dt"] == period
    else:
        assert flt is None
    # the default profile rounds to whole truth steps and keeps filter = control period
    t2, f2 = Profile().period_setup(period)
    assert t2.substeps == round(period / 0.001) and f2 is None
    assert t2.episode_time >= 15.0 - 1e-9


def test_reference_periods_are_the_reference_sequence() -> None:
    want = [
        0.01,
        0.011,
        0.0127,
        0.01559,
        0.020503,
        0.0288551,
        0.04305367,
        0.067191239,
        0.1082251063,
        0.1779826807,
        0.2965705572,
        0.4981699473,
    ]
    np.testing.assert_allclose(reference_periods(), want, rtol=1e-9)
    assert reference_periods()[2] / 0.001 < 12.71  # 12.7 ms: int() gives 12 truth steps


# -- episodes of a fixed length -----------------------------------------------------------
def test_goal_does_not_end_the_episode_when_asked() -> None:
    for goal_ends in (True, False):
        env = gymnasium.make("FTCMecanum-v0", observation="truth", goal_ends_episode=goal_ends)
        pp = PurePursuit.for_env(env)
        obs, _ = env.reset(seed=0)
        goals, steps = 0, 0
        while True:
            obs, _, term, trunc, info = env.step(pp.predict(obs)[0])
            steps += 1
            goals += info["reward_terms"]["goal"] > 0.0
            if term or trunc:
                break
        assert goals == 1
        if goal_ends:
            assert term and steps < 1500
        else:
            assert trunc and not term and steps == 1500


def test_off_field_does_not_end_the_episode_when_asked() -> None:
    full = np.ones(4, dtype=np.float32)  # straight ahead along +x: out through x = 130
    for single in (True, False):
        kw = dict(localization="model", off_field_ends_episode=False)
        if single:
            env = gymnasium.make("FTCMecanum-v0", **kw)
            env.reset(seed=0)
            pen = []
            for _ in range(1500):
                _, _, term, trunc, info = env.step(full)
                pen.append(info["reward_terms"]["off_field"])
                assert not term
            assert trunc
        else:
            venv = FTCMecanumVectorEnv(3, **kw)
            venv.reset(seed=0)
            pen = []
            for _ in range(1500):
                _, _, term, trunc, info = venv.step(np.tile(full, (3, 1)))
                pen.append(info["reward_terms"]["off_field"][1])
                assert not term.any()
            assert trunc.all()
        assert sum(p < 0 for p in pen) == 1  # the penalty once, on leaving


# -- the controller's reference search ----------------------------------------------------
def test_reference_search_jumps_to_a_later_segment() -> None:
    # a hairpin: out along y = 0, back along y = 2; from (2, 0) the look-ahead circle
    # also crosses the way back, which the reference search takes (the last segment
    # first); ours stays on the current leg
    path = Path(
        (
            Waypoint(0.0, 0.0, 0.0),
            Waypoint(20.0, 0.0, 0.0),
            Waypoint(20.0, 2.0, 0.0),
            Waypoint(0.0, 2.0, 0.0),
        ),
        start=(0.0, 0.0, 0.0),
    )
    pose = np.array([[2.0, 0.0, 0.0]])
    body = wheel_matrix(RobotGeometry())
    ours = body @ PurePursuit(path).act(pose)[0]
    ref = body @ PurePursuit(path, PurePursuitConfig(reference_search=True)).act(pose)[0]
    assert ours[0] > 0.0  # forward, to (6, 0)
    assert ref[0] < 0.0 and ref[1] > 0.0  # back and left, to (2 - sqrt(12), 2)


# -- the compiled filter against a numpy transcription of the reference filter ------------
@pytest.mark.parametrize("mode", ["model", "odometry", "model+odometry", "model+odometry+camera"])
def test_compiled_reference_filter_equals_numpy_transcription(mode: str) -> None:
    kw = dict(REF.env_kwargs())
    base = _RawRecorder(FTCMecanumEnv(**kw))
    env = LocalizationWrapper(base, localization=mode, filter_config=REF.filter_config())
    cfg = env.unwrapped.config
    world = ReferenceWorld(
        cfg.geometry, cfg.field.images_array, np.zeros((2, 3)), cfg.camera.half_fov
    )
    pp = PurePursuit.for_env(env, REF.controller())
    obs, info = env.reset(seed=3)
    x, P = info["estimate"].copy(), np.zeros((6, 6))
    worst = worst_hard = 0.0
    fused = 0
    for _ in range(1500):
        obs, _, term, trunc, info = env.step(pp.predict(obs)[0])
        raw = np.asarray(base.last_raw, dtype=np.float64)
        z = np.concatenate([raw[3:6], raw[0:3]])
        args = (info["wheel_speeds"], z, mode, 0.01, world)
        x_hard, _ = reference_filter_step(x, P, *args, soft=False)
        x, P = reference_filter_step(x, P, *args)
        scale = np.maximum(np.abs(x), 1.0)
        worst = max(worst, float(np.max(np.abs(info["estimate"] - x) / scale)))
        worst_hard = max(worst_hard, float(np.max(np.abs(x_hard - x) / scale)))
        fused += info["camera_fused"]
        x = info["estimate"].copy()  # follow the compiled filter (no drift of round-off)
        P = env.covariance
        if term or trunc:
            break
    # the compiled filter (hard skips, exact limits) equals the reference's soft ones to
    # 1e-9 relative per step; in model mode the reference's encoder R = 1e8 is softer: it
    # moves the velocity by P / R ~ 0.45 / 1e8 of the innovation (~20 in/s), ~1.1e-7
    tol = 2e-7 if mode == "model" else 1e-9
    assert worst < tol, worst
    assert worst_hard < 1e-12  # R = 1e25 is a skip to 1e-12 (the camera rows)
    if mode == "model+odometry+camera":
        assert fused > 100


def test_reference_profile_switches_everything() -> None:
    assert REF.is_reference_code and not Profile().is_reference_code
    assert set(REF.switched()) == {f.name for f in dataclasses.fields(Profile)} - {"full_episode"}
    f = REF.filter_config()
    assert (f.camera_gating, f.wrap_innovation, f.jacobian_at, f.initial_variance) == (
        "predicted",
        False,
        "predicted",
        (0.0,) * 6,
    )
    c = REF.controller()
    assert not c.wrap_heading and c.reference_search
    kw = dict(REF.env_kwargs())
    assert kw["camera"].report == "always" and kw["goal_ends_episode"] is False
    assert kw["off_field_ends_episode"] is False


# -- the whole profile against an independent transcription of the reference loop ---------
@pytest.mark.parametrize(
    ("mode", "period"),
    [
        ("model", 0.01),
        ("odometry", 0.01),
        ("model+odometry", 0.01),
        ("model+odometry+camera", 0.01),
        ("model+odometry+camera", reference_periods()[2]),
        ("model+odometry+camera", reference_periods()[9]),
    ],
)
def test_reference_profile_equals_the_reference_loop_noise_free(mode: str, period: float) -> None:
    """Without noise both are deterministic: the compiled env with every reference option
    and the plain-numpy transcription of the reference loop drive the same robot and
    estimate the same states, step for step (float32 rounding of the env's inputs and
    outputs mirrored)."""
    from ftc_gym.experiments.reference_loop import run_reference_trial

    timing, flt = REF.period_setup(period)
    port = run_reference_trial(
        0, mode, period, ReferenceWorld.accuracy(noise_scale=0.0), log=True, float32_io=True
    )
    env = LocalizationWrapper(
        FTCMecanumEnv(noise_scale=0, **dict(REF.env_kwargs(timing))),
        localization=mode,
        filter_config=REF.filter_config(flt),
    )
    pp = PurePursuit.for_env(env, REF.controller())
    obs, info = env.reset(seed=0)
    truth, est = [], []
    while True:
        obs, _, term, trunc, info = env.step(pp.predict(obs)[0])
        truth.append(info["state"])
        est.append(env.estimate)
        if term or trunc:
            break
    assert len(truth) == int(15.0 / period) == len(port["truth"])
    # measured: 1e-13 at 10 ms; at other periods 3e-8 (a float32 rounding of an action
    # can flip by one ulp on 1e-15 of difference, and the flip is then carried along)
    np.testing.assert_allclose(np.array(truth), port["truth"], rtol=0, atol=1e-6)
    np.testing.assert_allclose(np.array(est), port["estimate"], rtol=0, atol=1e-6)
    assert info["localization"]["camera_fixes"] == port["camera_fixes"]
    for k in ("paper_xy", "rmse_xy", "rmse_theta", "rmse_xdot", "rmse_ydot"):
        assert math.isclose(info["localization"][k], port[k], rel_tol=1e-7, abs_tol=1e-6), k
    if mode == "model+odometry+camera" and period == 0.01:
        assert port["camera_fixes"] > 300  # the camera really was fused (measured 490)
