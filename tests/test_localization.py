"""The EKF localization wrapper (ftc_gym.estimation.wrapper) in front of FTCMecanumEnv."""

from __future__ import annotations

import math
import warnings

import gymnasium
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env
from scipy.stats import chi2

import ftc_gym  # noqa: F401 - registers FTCMecanum-v0
from ftc_gym.agents.pure_pursuit import PurePursuit
from ftc_gym.config import Camera, EncoderNoise, FilterConfig, Timing
from ftc_gym.env import FTCMecanumEnv
from ftc_gym.estimation.modes import MODES
from ftc_gym.estimation.wrapper import LocalizationWrapper
from ftc_gym.kinematics import encoder_matrix, wheel_matrix
from ftc_gym.paths import get_path
from ftc_gym.state import wrap_angle

TWO_PI = 2.0 * math.pi


def wrap(a):
    """Wrap to [-pi, pi) -- written here, independent of ftc_gym.state.wrap_angle."""
    return (np.asarray(a, dtype=np.float64) + math.pi) % TWO_PI - math.pi


class RecordRaw(gymnasium.Wrapper):
    """Keeps the raw sensor packet the filter is about to read."""

    def __init__(self, env):
        super().__init__(env)
        self.raw = None

    def reset(self, **kwargs):
        obs, info = self.env.reset(**kwargs)
        self.raw = obs.copy()
        return obs, info

    def step(self, action):
        obs, r, te, tr, info = self.env.step(action)
        self.raw = obs.copy()
        return obs, r, te, tr, info


def run_episode(env, seed, policy="pure_pursuit", options=None, max_steps=None):
    """Run one episode; returns the per-step (obs, info) lists and the last info."""
    pp = PurePursuit.for_env(env)
    obs, info = env.reset(seed=seed, options=options)
    observations, infos = [], []
    while True:
        action, _ = pp.predict(obs)
        obs, _, terminated, truncated, info = env.step(action)
        observations.append(obs)
        infos.append(info)
        if terminated or truncated or (max_steps and len(infos) >= max_steps):
            return observations, infos


def episode_metrics(mode, seed, **kwargs):
    env = LocalizationWrapper(FTCMecanumEnv(**kwargs), mode)
    _, infos = run_episode(env, seed)
    return infos[-1]["localization"]


# -- the Gymnasium contract ---------------------------------------------------------------


def test_check_env_on_the_wrapper():
    env = LocalizationWrapper(FTCMecanumEnv())
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(env, skip_render_check=True)  # rendering: the raw env's tests
    # Expected: check_env notes that it was given a wrapper (a Gymnasium note on any
    # wrapper). Nothing else may be reported: the Box has finite bounds.
    allowed = ("is different from the unwrapped version",)
    other = [str(w.message) for w in caught if not any(a in str(w.message) for a in allowed)]
    assert not other, other
    assert any(allowed[0] in str(w.message) for w in caught)


def test_observations_inside_the_space_every_step():
    env = gymnasium.make("FTCMecanum-v0")
    space = env.observation_space
    assert space.shape == (16,) and space.dtype == np.float32
    pp = PurePursuit.for_env(env)
    obs, info = env.reset(seed=1)
    assert obs.dtype == np.float32 and space.contains(obs)
    assert "localization" not in info
    steps = 0
    while True:
        action, _ = pp.predict(obs)
        obs, reward, terminated, truncated, info = env.step(action)
        steps += 1
        assert obs.dtype == np.float32 and obs.shape == (16,)
        assert space.contains(obs), (steps, obs)
        assert type(reward) is float
        assert type(terminated) is bool and type(truncated) is bool
        if terminated or truncated:
            break
    assert steps > 100


# -- a missing camera is a step without camera rows ----------------------------------------


def test_missing_camera_equals_no_camera_rows():
    cam = LocalizationWrapper(FTCMecanumEnv(), "model+odometry+camera")
    odo = LocalizationWrapper(FTCMecanumEnv(), "model+odometry")
    # at (0, 40) facing +x both images (x 55..65 at y = -20 and y = 100) are ~47 degrees
    # off the heading, outside the 35-degree half field of view, and stay so driving on
    start = {"state": [0.0, 40.0, 0.0, 0.0, 0.0, 0.0]}
    oc, ic = cam.reset(seed=4, options=start)
    oo, io = odo.reset(seed=4, options=start)
    np.testing.assert_array_equal(oc, oo)
    rng = np.random.default_rng(0)
    for t in range(150):
        action = np.array([0.3, 0.3, 0.3, 0.3]) + rng.uniform(-0.05, 0.05, 4)
        oc, _, _, _, ic = cam.step(action)
        oo, _, _, _, io = odo.step(action)
        assert ic["camera_image"] == -1 and io["camera_image"] == -1, t
        assert not ic["camera_fused"]
        np.testing.assert_array_equal(ic["state"], io["state"])
        np.testing.assert_array_equal(ic["estimate"], io["estimate"])
        np.testing.assert_array_equal(cam.covariance, odo.covariance)
        np.testing.assert_array_equal(oc, oo)
        assert ic["nis"] == io["nis"] and ic["nees"] == io["nees"]
    assert ic["state"][0] > 10.0  # the robot really drove
    # and the comparison can tell: from the path's start the camera sees the bottom image
    cam.reset(seed=4)
    odo.reset(seed=4)
    _, _, _, _, ic = cam.step(np.zeros(4))
    _, _, _, _, io = odo.step(np.zeros(4))
    assert ic["camera_image"] >= 0 and ic["camera_fused"]
    assert not np.array_equal(ic["estimate"], io["estimate"])


# -- statistical consistency --------------------------------------------------------------

RUNS = 200
INSTANTS = (500, 1000, 2000, 2999)  # step indices (1 ms steps) of a 3 s episode


def _consistent_kwargs() -> dict:
    """Filter model == truth: the truth step is the control period (no 1 ms substeps the
    filter would not see) and R does not depend on the readings (slopes 0 in the world
    and in the filter: the filter's R from the noisy reading would otherwise differ
    from the world's R from the true value)."""
    return dict(
        timing=Timing(dt=0.001, control_period=0.001, episode_time=3.0),
        encoder_noise=EncoderNoise(slope=0.0),
        camera=Camera(slope=0.0),
    )


@pytest.mark.parametrize("mode", ["model+odometry+camera", "model+odometry"])
def test_nees_is_chi_square_when_the_model_matches_the_truth(mode):
    """RUNS robots at once on the vector env (batched pure pursuit)."""
    from ftc_gym.vector import FTCMecanumVectorEnv

    venv = FTCMecanumVectorEnv(
        RUNS,
        localization=mode,
        filter_config=FilterConfig(encoder_slope=0.0, camera_slope=0.0),
        **_consistent_kwargs(),
    )
    pp = PurePursuit(venv.config.path, n_envs=RUNS)
    obs, _ = venv.reset(seed=[1000 + r for r in range(RUNS)])
    nees = np.empty((RUNS, len(INSTANTS)))
    fused = 0
    start = np.ones(RUNS, dtype=bool)
    for k in range(3000):
        action, _ = pp.predict(obs, episode_start=start)
        start[:] = False
        obs, _, term, trunc, info = venv.step(action)
        assert not (term | trunc).any() or k == 2999
        fused += int(info["camera_fused"].sum())
        if k in INSTANTS:
            nees[:, INSTANTS.index(k)] = info["nees"]
    # The NEES of one run is strongly correlated in time, so the N x M values of a run
    # cannot be treated as independent (the band for their mean would be far too
    # tight). Across runs they are independent: at a fixed instant, the sum over the
    # RUNS runs of a consistent filter's NEES is chi-square with 6 * RUNS dof. Each
    # instant's mean must lie in the two-sided 99.9 % interval (200 runs: [5.2, 6.9]).
    lo, hi = chi2.ppf([0.0005, 0.9995], 6 * RUNS) / RUNS
    means = nees.mean(axis=0)
    print(
        f"\n{mode}: mean NEES at steps {INSTANTS} over {RUNS} runs = {np.round(means, 3)}"
        f" (band [{lo:.2f}, {hi:.2f}])"
    )
    assert np.all((lo < means) & (means < hi)), (means, lo, hi)
    if mode == "model+odometry+camera":
        assert fused > RUNS * 1000  # the camera really took part
    else:
        assert fused == 0


def test_default_configuration_nees():
    """The default world (1 ms truth, 10 ms filter, reading-dependent R) is not matched
    by the filter's model: its NEES is above the consistent 6. Seeds 0-4, deterministic:
    measured 10.80 (per seed 9.3-12.5); the band is that +-10 %."""
    values = [episode_metrics("model+odometry+camera", seed)["mean_nees"] for seed in range(5)]
    mean_nees = float(np.mean(values))
    print(f"\ndefault config, 5 seeds: mean_nees = {mean_nees:.3f} ({np.round(values, 3)})")
    assert 0.9 * MEASURED_DEFAULT_NEES < mean_nees < 1.1 * MEASURED_DEFAULT_NEES
    assert mean_nees > 7.0  # clearly above a consistent filter's 6


MEASURED_DEFAULT_NEES = 10.80


# -- metrics ------------------------------------------------------------------------------


@pytest.mark.parametrize("episode_time", [15.0, 1.0])  # terminated at the goal / truncated
def test_episode_metrics_equal_an_offline_recomputation(episode_time):
    env = gymnasium.make("FTCMecanum-v0", timing=Timing(episode_time=episode_time))
    pp = PurePursuit.for_env(env)
    obs, info = env.reset(seed=21)
    assert "localization" not in info
    est, tru, fused, nees, nis = [], [], [], [], []
    while True:
        action, _ = pp.predict(obs)
        obs, _, terminated, truncated, info = env.step(action)
        est.append(info["estimate"])
        tru.append(info["state"])
        fused.append(info["camera_fused"])
        nees.append(info["nees"])
        nis.append(info["nis"])
        if terminated or truncated:
            break
        assert "localization" not in info
    assert terminated if episode_time == 15.0 else truncated
    m = info["localization"]
    e = np.array(est) - np.array(tru)
    e[:, 2] = wrap(e[:, 2])
    dist = np.sqrt(e[:, 0] ** 2 + e[:, 1] ** 2)
    expected = {
        "rmse_x": math.sqrt(np.mean(e[:, 0] ** 2)),
        "rmse_y": math.sqrt(np.mean(e[:, 1] ** 2)),
        "rmse_xy": math.sqrt(np.mean(e[:, 0] ** 2 + e[:, 1] ** 2)),
        "rmse_theta": math.sqrt(np.mean(e[:, 2] ** 2)),
        "rmse_xdot": math.sqrt(np.mean(e[:, 3] ** 2)),
        "rmse_ydot": math.sqrt(np.mean(e[:, 4] ** 2)),
        "rmse_thetadot": math.sqrt(np.mean(e[:, 5] ** 2)),
        "paper_xy": math.sqrt(np.mean(dist)),
        "final_position_error": float(dist[-1]),
        "mean_nees": float(np.mean(nees)),
        "mean_nis": float(np.mean(nis)),  # every step updates (the encoders)
    }
    for k, v in expected.items():
        assert math.isclose(m[k], v, rel_tol=1e-9, abs_tol=1e-12), (k, m[k], v)
    assert m["camera_fixes"] == sum(fused) > 0
    assert m["steps"] == len(est)
    # the paper's "(x, y) RMSE" is not an RMSE: the two differ
    assert m["paper_xy"] != pytest.approx(m["rmse_xy"], rel=1e-3)
    for k, v in m.items():
        assert type(v) in (float, int), (k, type(v))
    assert type(m["camera_fixes"]) is int and type(m["steps"]) is int


def test_reset_clears_the_filter_and_the_accumulators():
    used = gymnasium.make("FTCMecanum-v0")
    run_episode(used, seed=5, max_steps=300)  # part way, then start over
    fresh = gymnasium.make("FTCMecanum-v0")
    # different start options first, to make sure nothing of them survives either
    run_episode(used, seed=99, options={"state": [20.0, 30.0, 1.0, 3.0, 0.0, 0.5]}, max_steps=50)
    o_used, i_used = run_episode(used, seed=5)
    o_fresh, i_fresh = run_episode(fresh, seed=5)
    assert len(o_used) == len(o_fresh) > 100
    for a, b in zip(o_used, o_fresh, strict=True):
        np.testing.assert_array_equal(a, b)
    for a, b in zip(i_used, i_fresh, strict=True):
        np.testing.assert_equal(a, b)
    assert i_used[-1]["localization"] == i_fresh[-1]["localization"]
    # a reset observation is the same too
    ou, iu = used.reset(seed=8)
    of, if_ = fresh.reset(seed=8)
    np.testing.assert_array_equal(ou, of)
    np.testing.assert_equal(iu, if_)


# -- observation modes and arguments ------------------------------------------------------


def test_truth_observation_is_the_true_state():
    env = gymnasium.make("FTCMecanum-v0", observation="truth")
    obs, info = env.reset(seed=2, options={"state": [60.0, 40.0, 3.0, 0.0, 0.0, 0.0]})
    np.testing.assert_allclose(obs[:6], [60.0, 40.0, 3.0, 0.0, 0.0, 0.0], atol=1e-6)
    crossed = False
    for _ in range(200):
        # spin (thetadot > 0) while creeping forward: the heading passes +pi
        obs, _, _, _, info = env.step(np.array([-0.4, 0.6, -0.4, 0.6]))
        s = env.unwrapped.state  # the continuous heading (info's is wrapped)
        expected = s.copy()
        expected[2] = wrap(s[2])
        np.testing.assert_allclose(obs[:6], expected.astype(np.float32), rtol=1e-6, atol=1e-5)
        np.testing.assert_allclose(obs[6:12], np.log(info["covariance_diag"]), rtol=1e-6)
        assert -math.pi <= obs[2] <= math.pi
        crossed |= s[2] > math.pi + 0.1
        assert not np.array_equal(obs[:6], info["estimate"].astype(np.float32))
    assert crossed


def test_raw_observation_is_the_raw_env():
    env = gymnasium.make("FTCMecanum-v0", observation="raw")
    assert isinstance(env.unwrapped, FTCMecanumEnv)
    e = env
    while e is not env.unwrapped:
        assert not isinstance(e, LocalizationWrapper)
        e = e.env
    assert env.observation_space.shape == (7,)
    obs, _ = env.reset(seed=0)
    assert obs.shape == (7,) and obs.dtype == np.float32
    obs, *_ = env.step(np.zeros(4))
    assert obs.shape == (7,)


def test_bad_localization_name_lists_the_modes():
    with pytest.raises(ValueError) as err:
        gymnasium.make("FTCMecanum-v0", localization="kalman")
    for name in MODES:
        assert repr(name) in str(err.value) or name in str(err.value)
    with pytest.raises(ValueError, match="model\\+odometry\\+camera"):
        LocalizationWrapper(FTCMecanumEnv(), localization="camera")


def test_bad_observation_name():
    with pytest.raises(ValueError, match="observation"):
        gymnasium.make("FTCMecanum-v0", observation="belief")
    with pytest.raises(ValueError, match="observation"):
        LocalizationWrapper(FTCMecanumEnv(), observation="raw")  # raw means: no wrapper


# -- the localization modes ---------------------------------------------------------------


def test_model_mode_velocity_is_the_commanded_body_velocity():
    env = gymnasium.make("FTCMecanum-v0", localization="model")
    m = wheel_matrix(env.unwrapped.config.geometry)
    rng = np.random.default_rng(3)
    env.reset(seed=3)
    for _ in range(200):
        _, _, terminated, truncated, info = env.step(rng.uniform(-1.2, 1.2, 4))
        np.testing.assert_allclose(
            info["estimate"][3:], m @ info["wheel_speeds"], rtol=1e-12, atol=1e-12
        )
        assert info["nis"] == 0.0 and not info["camera_fused"]
        if terminated or truncated:
            env.reset()


def test_odometry_mode_velocity_is_the_inverted_encoder_reading():
    rec = RecordRaw(FTCMecanumEnv())
    env = LocalizationWrapper(rec, "odometry")
    g = env.unwrapped.config.geometry
    fc = env.filter_config
    e = encoder_matrix(g)
    einv = np.linalg.inv(e)
    dt = env.unwrapped.config.timing.control_period
    pp = PurePursuit.for_env(env)
    obs, info = env.reset(seed=6)
    for _ in range(300):
        prev = info["estimate"]
        action, _ = pp.predict(obs)
        obs, _, terminated, truncated, info = env.step(action)
        enc = rec.raw[:3].astype(np.float64)
        x = info["estimate"]
        np.testing.assert_allclose(x[3:], np.linalg.solve(e, enc), rtol=1e-10, atol=1e-10)
        # its covariance is E^-1 R_enc E^-T, uncorrelated with the pose
        r_enc = np.diag(fc.encoder_slope * enc**2 + fc.encoder_floor)
        P = env.covariance
        np.testing.assert_allclose(P[3:, 3:], einv @ r_enc @ einv.T, rtol=1e-10, atol=1e-15)
        assert not P[:3, 3:].any() and not P[3:, :3].any()
        # the pose moves with the previous velocity estimate (eq. 25)
        c, s = math.cos(prev[2]), math.sin(prev[2])
        step = dt * np.array([c * prev[3] - s * prev[4], s * prev[3] + c * prev[4], prev[5]])
        np.testing.assert_allclose(x[:3], prev[:3] + step, rtol=1e-12, atol=1e-12)
        if terminated or truncated:
            break


# (model+odometry beating either alone, and the camera's gain on the position RMSE, are
# tested on the reproduction's batched trials: tests/test_experiments.py)


# -- bad readings -------------------------------------------------------------------------


class CorruptReadings(gymnasium.Wrapper):
    """Replaces some readings of the raw env's sensor packet (what the estimator reads)
    with NaN / inf (camera ones only on valid fixes)."""

    def __init__(self, env):
        super().__init__(env)
        self.t = 0
        self.expected = 0
        self.camera_hits = 0

    def reset(self, **kwargs):
        self.t = 0
        return self.env.reset(**kwargs)

    def step(self, action):
        obs, r, te, tr, info = self.env.step(action)
        pk = self.env.unwrapped.sim.packets
        enc, cam = pk["encoders"][0], pk["camera"][0]
        self.t += 1
        t = self.t
        if t % 7 == 3:
            enc[0] = np.nan
        if t % 11 == 5:
            enc[1] = np.inf
            enc[2] = -np.inf
        if t % 13 == 0:
            enc[:] = np.nan  # all encoders at once
        if pk["camera_valid"][0] == 1 and t % 5 == 1:
            cam[0] = np.nan
            if t % 10 == 1:
                cam[2] = np.inf
            self.camera_hits += 1
        enc_bad = int((~np.isfinite(enc)).sum())
        cam_bad = int((~np.isfinite(cam)).sum()) if info["camera_image"] >= 0 else 0
        self.expected = enc_bad + cam_bad
        return obs, r, te, tr, info


def test_non_finite_readings_never_reach_the_observation():
    bad = CorruptReadings(FTCMecanumEnv())
    env = LocalizationWrapper(bad)
    pp = PurePursuit.for_env(env)
    obs, _ = env.reset(seed=13)
    rejected = 0
    for _ in range(600):
        action, _ = pp.predict(obs)
        obs, _, terminated, truncated, info = env.step(action)
        assert np.isfinite(obs).all()
        assert np.isfinite(info["estimate"]).all()
        assert np.isfinite(env.covariance).all()
        assert info["rejected_readings"] == bad.expected
        if bad.expected and info["camera_image"] >= 0 and bad.t % 5 == 1:
            assert not info["camera_fused"]  # a fix with a bad entry is dropped whole
        rejected += info["rejected_readings"]
        if terminated or truncated:
            break
    assert rejected > 100 and bad.camera_hits > 10
    assert np.isfinite(list(env.metrics().values())).all()


@pytest.mark.parametrize("mode", MODES)
def test_nees_is_err_pinv_err_and_p_stays_block_diagonal(mode):
    # The kernel computes the NEES as two 3x3 solves, which is exact only while P's
    # pose/velocity cross-covariance is zero: check the invariant and the value.
    env = LocalizationWrapper(FTCMecanumEnv(), mode)
    pp = PurePursuit.for_env(env)
    obs, _ = env.reset(seed=11)
    for _ in range(300):
        action, _ = pp.predict(obs)
        obs, _, terminated, truncated, info = env.step(action)
        P = env.covariance
        assert not P[:3, 3:].any() and not P[3:, :3].any()
        e = info["error"]
        expect = float(e @ np.linalg.solve(P, e))
        assert info["nees"] == pytest.approx(expect, rel=1e-9)
        if terminated or truncated:
            break


A = np.array([0.6, 0.5, 0.55, 0.6], dtype=np.float32)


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


def test_initial_variance_reaches_the_filter() -> None:
    iv = (1.0, 2.0, 0.5, 3.0, 4.0, 5.0)
    env = LocalizationWrapper(FTCMecanumEnv(), filter_config=FilterConfig(initial_variance=iv))
    env.reset(seed=0)
    np.testing.assert_array_equal(np.diag(env.covariance), iv)
