"""The peer estimators (ftc_gym.estimation.peers): filterpy's EKF and UKF and WPILib's
MecanumDrivePoseEstimator behind the Estimator seam, on the paper's models."""

from __future__ import annotations

import functools
import importlib.util
import sys
from typing import Any

import gymnasium as gym
import numpy as np
import pytest
from conftest import driving_actions, simulator

import ftc_gym  # noqa: F401 - registers FTCMecanum-v0
from ftc_gym.agents.pure_pursuit import PurePursuit
from ftc_gym.config import EnvConfig, FilterConfig
from ftc_gym.core import PACKET_DTYPE
from ftc_gym.estimation.modes import MODES
from ftc_gym.estimation.paper_ekf import PaperEKF
from ftc_gym.estimation.peers import (
    PEERS,
    PEERS_INSTALL_HINT,
    WPILIB_WHEEL,
    FilterpyEKF,
    FilterpyUKF,
    WPILibMecanum,
)
from ftc_gym.kinematics import wheel_matrix

RTOL = 1e-9  # the same equations in another order of sums: rounding only
#: robotpy-wpimath is the peers extra only (the dev extra has filterpy)
needs_wpimath = pytest.mark.skipif(
    importlib.util.find_spec("wpimath") is None, reason=f"needs wpimath: {PEERS_INSTALL_HINT}"
)


def _drive(estimators: list, steps: int, n: int = 8, seed: int = 5, config: Any = None):
    """Yield after each step of ``n`` robots driving about (readings dropped now and
    then), each estimator stepped on the same packets."""
    sim = simulator(EnvConfig() if config is None else config, n, seed)
    cov0 = np.tile(np.eye(6) * 1e-4, (n, 1, 1))
    for e in estimators:
        e.reset(np.arange(n), sim.robots["state"].copy(), cov0)
    for k in range(steps):
        sim.step(driving_actions(k, n))
        p = sim.packets
        if k % 13 == 5:  # dropped readings: an encoder, a partial camera fix
            p["encoders"][k % n, k % 3] = np.nan
            p["camera"][(k + 1) % n, k % 3] = np.nan
            p["camera_valid"][(k + 1) % n] = 1
            p["image"][(k + 1) % n] = 0
        for e in estimators:
            e.step(p)
        yield sim


@pytest.mark.parametrize("mode", MODES)
def test_filterpy_ekf_equals_the_c_ekf(mode: str) -> None:
    config = EnvConfig()
    c = PaperEKF(config, 8, mode, FilterConfig(), readings_float32=False)
    f = FilterpyEKF(config, 8, localization=mode)
    fused = 0
    for _ in _drive([c, f], 300):
        scale = max(1.0, float(np.abs(c.mean).max()))
        np.testing.assert_allclose(f.mean, c.mean, rtol=RTOL, atol=RTOL * scale)
        cs = max(1.0, float(np.abs(c.covariance).max()))
        np.testing.assert_allclose(f.covariance, c.covariance, rtol=RTOL, atol=RTOL * cs)
        np.testing.assert_allclose(f.nis, c.nis, rtol=1e-7, atol=1e-9)
        for name in ("rows", "fused", "rejected"):
            np.testing.assert_array_equal(getattr(f, name), c.ekf[name], err_msg=name)
        fused += int(f.fused.sum())
    assert (fused > 50) == (mode == "model+odometry+camera")  # the camera was exercised


def test_filterpy_ekf_equals_the_c_ekf_on_tags_with_a_mounted_camera() -> None:
    """A tag fix's own sds as R's camera rows and the camera's mount, as the C EKF."""
    config = EnvConfig(field="into_the_deep", camera={"mount": (6.0, 2.0, 0.1), "fov_deg": 120})
    mode = "model+odometry+camera"
    c = PaperEKF(config, 8, mode, FilterConfig(), readings_float32=False)
    f = FilterpyEKF(config, 8, localization=mode)
    fused = 0
    for _ in _drive([c, f], 300, config=config):
        scale = max(1.0, float(np.abs(c.mean).max()))
        np.testing.assert_allclose(f.mean, c.mean, rtol=1e-7, atol=1e-7 * scale)
        fused += int(f.fused.sum())
    assert fused > 50


def test_filterpy_ekf_is_told_apart_from_a_different_model() -> None:
    """The comparison above sees a Q entry off by 1e-6 within 100 steps."""
    config = EnvConfig()
    c = PaperEKF(config, 8, filter_config=FilterConfig(), readings_float32=False)
    f = FilterpyEKF(config, 8, filter_config=FilterConfig(velocity_var=0.45 * (1 + 1e-6)))
    worst = 0.0
    for _ in _drive([c, f], 100):
        worst = max(worst, float(np.abs(f.covariance - c.covariance).max()))
    assert worst > 1e-9


def _episode(estimator, mode: str = "model+odometry+camera", seed: int = 3, **kw) -> tuple:
    """One pure-pursuit episode driving on the truth: the last info and the position
    errors (in) of every step."""
    env = gym.make(
        "FTCMecanum-v0", estimator=estimator, localization=mode, observation="truth", **kw
    )
    obs, info = env.reset(seed=seed)
    pp = PurePursuit.for_env(env)
    errors = []
    while True:
        obs, _, term, trunc, info = env.step(pp.predict(obs)[0])
        errors.append(np.hypot(*info["error"][:2]))
        if term or trunc:
            break
    env.close()
    return info, np.array(errors)


def test_filterpy_ukf_tracks_the_truth_with_a_positive_definite_covariance() -> None:
    ukf = FilterpyUKF(EnvConfig(), 1)
    info, errors = _episode(lambda config, n, filter_config: ukf)
    assert errors.max() < 6.0  # in
    assert info["localization"]["rmse_xy"] < 2.5
    assert info["localization"]["camera_fixes"] > 100
    np.linalg.cholesky(ukf.covariance[0])  # positive definite
    assert np.isfinite(ukf.covariance).all()


def test_filterpy_ukf_wraps_the_camera_heading_across_pi() -> None:
    """Heading pi - 1e-3, a camera fix reading -pi + 1e-3 (2e-3 rad away on the circle):
    the update moves the heading by at most 2e-3 (an unwrapped residual of -2 pi would
    throw it about), the covariance stays positive definite."""
    ukf = FilterpyUKF(EnvConfig(), 1)
    mean0 = np.array([[60.0, 40.0, np.pi - 1e-3, 0.0, 0.0, 0.0]])
    ukf.reset(np.arange(1), mean0, np.eye(6)[None] * 0.05)
    packets = np.zeros(1, dtype=PACKET_DTYPE)  # standing still, encoders reading 0
    packets["camera"] = [[60.0, 40.0, -np.pi + 1e-3]]
    packets["camera_valid"] = 1
    packets["image"] = 0
    for _ in range(5):
        ukf.step(packets)
        assert 0.0 <= ukf.mean[0, 2] - mean0[0, 2] <= 2e-3
    assert ukf.fused[0] == 1 and ukf.rows[0] == 6
    np.linalg.cholesky(ukf.covariance[0])


@needs_wpimath
def test_wpilib_kinematics_order_and_signs_match_eq_23() -> None:
    est = WPILibMecanum(EnvConfig(), 1)
    from wpimath.kinematics import MecanumDriveWheelSpeeds

    m = wheel_matrix(EnvConfig().geometry)
    for j in range(4):
        w = [0.0] * 4
        w[WPILIB_WHEEL[j]] = 1.0  # 1 m/s at paper wheel j
        c = est.kinematics.toChassisSpeeds(MecanumDriveWheelSpeeds(*w))
        # eq. 23 per unit rim speed (r = 1), the turn rate's length unit in m
        want = m[:, j] / EnvConfig().geometry.r
        np.testing.assert_allclose(
            [c.vx, c.vy, c.omega * 0.0254], want, rtol=1e-12, atol=1e-15, err_msg=str(j)
        )


@needs_wpimath
def test_wpilib_through_the_env_vision_cuts_the_error() -> None:
    """Over four seeds, the camera fixes hold the position error of the last 2 s to a
    third of the odometry's (WPILib's fixed gain lets the camera's noisy heading, eq. 32,
    shake the heading on the way, so one episode's RMSE need not be lower). Fed in wrong
    units (in as m), with the wheels in the wrong order or without the fixes, this fails."""
    odometry = functools.partial(WPILibMecanum, localization="model+odometry")
    late_cam, late_odo = [], []
    for seed in range(4):
        cam, e_cam = _episode(WPILibMecanum, seed=seed)
        odo, e_odo = _episode(odometry, mode="model+odometry", seed=seed)
        assert cam["localization"]["camera_fixes"] > 100
        assert odo["localization"]["camera_fixes"] == 0
        late_cam.append(e_cam[-200:].mean())
        late_odo.append(e_odo[-200:].mean())
    assert max(late_cam) < 6.5  # in
    assert sum(late_cam) < 0.5 * sum(late_odo)


@needs_wpimath
def test_wpilib_rejects_a_mode_without_encoders() -> None:
    with pytest.raises(ValueError, match=r"localization must be one of .*model\+odometry"):
        WPILibMecanum(EnvConfig(), 1, localization="model")


@pytest.mark.parametrize(
    ("name", "module"),
    [("filterpy-ekf", "filterpy"), ("filterpy-ukf", "filterpy"), ("wpilib-mecanum", "wpimath")],
)
def test_a_missing_package_names_the_extra(monkeypatch, name: str, module: str) -> None:
    for mod in [m for m in sys.modules if m == module or m.startswith(module + ".")]:
        monkeypatch.setitem(sys.modules, mod, None)
    monkeypatch.setitem(sys.modules, module, None)
    with pytest.raises(
        ImportError, match=f"needs {module}.*" + PEERS_INSTALL_HINT.replace("[", r"\[")
    ):
        PEERS[name](EnvConfig(), 1)


def test_peers_names() -> None:
    assert set(PEERS) == {"filterpy-ukf", "filterpy-ekf", "wpilib-mecanum"}


@pytest.mark.parametrize("option", [{"prediction": "substep"}, {"gate": 0.99}])
def test_peers_refuse_options_they_do_not_run(option: dict) -> None:
    """A peer given an option of the built-in filters only says so instead of running
    the paper's filter as if it had applied it."""
    for name in PEERS:
        with pytest.raises(ValueError, match="peer estimators run the paper's one-step"):
            PEERS[name](EnvConfig(), 1, filter_config=FilterConfig(**option))
