"""ftc_gym.replay.run: the round trip (record, write, read, replay: the online filter's
estimates bit for bit), the packet's own time step, the geometry option, gaps and a
Python estimator through the same replay."""

from __future__ import annotations

import dataclasses

import gymnasium as gym
import numpy as np
import pytest

import ftc_gym  # noqa: F401 - registers the env
from ftc_gym import _ftc_core
from ftc_gym.config import FilterConfig, RobotGeometry
from ftc_gym.estimation.modes import MODES
from ftc_gym.estimation.paper_ekf import PaperEKF
from ftc_gym.replay.format import Log, LogMeta, read_log, write_log
from ftc_gym.replay.record import RecordLog
from ftc_gym.replay.run import gaps_of, packets_of, replay


def _episode(steps: int = 300, seed: int = 3, **make: object) -> tuple[Log, np.ndarray, dict]:
    """One recorded episode of random actions: its log, the online estimates, the last
    info."""
    env = RecordLog(gym.make("FTCMecanum-v0", **make))
    env.reset(seed=seed)
    rng = np.random.default_rng(seed)
    est, info = [], {}
    for _ in range(steps):
        _, _, term, trunc, info = env.step(rng.uniform(-0.6, 0.6, 4).astype(np.float32))
        est.append(info["estimate"].copy())
        if term or trunc:
            break
    env.close()
    return env.logs[0], np.array(est), info


def _wrapped(mean: np.ndarray) -> np.ndarray:
    """The estimates as ``info["estimate"]`` reports them: the heading wrapped by the C
    core's ftc_wrap (the filter keeps it continuous)."""
    out = mean.copy()
    out[:, 2] = [_ftc_core.wrap_angle(float(a)) for a in mean[:, 2]]
    return out


def _through_csv(log: Log, tmp_path, name: str = "ep.csv") -> Log:
    write_log(log, tmp_path / name)
    return read_log(tmp_path / name)


@pytest.mark.parametrize("mode", MODES)
def test_round_trip_every_mode_is_bit_identical(tmp_path, mode):
    log, online, _ = _episode(localization=mode)
    res = replay(_through_csv(log, tmp_path), localization=mode)
    assert res.mean.shape == online.shape
    np.testing.assert_array_equal(_wrapped(res.mean), online)


def test_round_trip_metrics_equal_the_online_info(tmp_path):
    log, online, info = _episode(steps=2000, timing={"episode_time": 3.0})
    res = replay(_through_csv(log, tmp_path))
    np.testing.assert_array_equal(_wrapped(res.mean), online)
    assert res.metrics == info["localization"]
    by_path = replay(tmp_path / "ep.csv")  # a path: read with its sidecar
    np.testing.assert_array_equal(by_path.mean, res.mean)


def test_round_trip_ukf_and_latent_camera(tmp_path):
    flt = FilterConfig(latency_compensation=True)
    cam = {"rate": 30.0, "latency": 0.06}
    log, online, info = _episode(camera=cam, filter_config=flt, estimator="ukf")
    back = _through_csv(log, tmp_path)
    assert np.any(back.camera_time[back.camera_valid == 1] < back.t[back.camera_valid == 1])
    res = replay(back, estimator="ukf", filter_config=flt)
    np.testing.assert_array_equal(_wrapped(res.mean), online)
    assert res.metrics["late_fixes"] > 0


def test_round_trip_apriltag_field_carries_the_fix_sds(tmp_path):
    log, online, _ = _episode(steps=600, path="decode", camera={"mount": (6.0, 0.0, 0.0)})
    back = _through_csv(log, tmp_path)
    assert np.all(back.camera_sd[back.camera_valid == 1] > 0.0)
    np.testing.assert_array_equal(_wrapped(replay(back).mean), online)
    dropped = dataclasses.replace(back, camera_sd=np.zeros_like(back.camera_sd))
    assert not np.array_equal(_wrapped(replay(dropped).mean), online)  # the sds matter


def test_geometry_given_replays_a_robot_of_other_dimensions(tmp_path):
    g = RobotGeometry(L=6.0, l=7.5, pods=(3.0, -2.5, 1.5))
    log, online, _ = _episode(geometry=g)
    bare = dataclasses.replace(_through_csv(log, tmp_path), meta=LogMeta(start=log.meta.start))
    np.testing.assert_array_equal(_wrapped(replay(bare, geometry=g).mean), online)
    assert not np.allclose(_wrapped(replay(bare).mean), online, atol=1e-3)


def _straight_log(t: np.ndarray, v: float = 28.3) -> Log:
    """Driving straight ahead at v in/s with exact encoders, rows at times t."""
    n = t.shape[0]
    zeros = np.zeros(n)
    cols = {
        "t": t,
        "enc_l": np.full(n, v),
        "enc_r": np.full(n, v),
        "enc_a": zeros,
        "u1": np.full(n, v),
        "u2": np.full(n, v),
        "u3": np.full(n, v),
        "u4": np.full(n, v),
    }  # r = 1 in: wheel speed v rad/s drives v in/s
    return Log.from_columns(cols, LogMeta(start=(0.0, 0.0, 0.0, v, 0.0, 0.0)))


def test_uneven_time_steps_are_integrated_as_they_are():
    rng = np.random.default_rng(0)
    t = np.cumsum(rng.uniform(0.008, 0.025, 400))
    t = t[t <= 5.16]
    log = _straight_log(t)
    x = replay(log, localization="odometry").mean[-1, 0]
    # (the filter reads its readings as float32, as the envs' observation carries them)
    assert x == pytest.approx(28.3 * t[-1], rel=1e-7)
    fixed = replay(log, filter_config=FilterConfig(period=0.01), localization="odometry")
    assert fixed.mean[-1, 0] == pytest.approx(28.3 * 0.01 * t.shape[0], rel=1e-7)  # as before
    assert t[-1] > 5.1 and 0.01 * t.shape[0] < 3.5


def test_q_scales_with_the_packets_time_step():
    """Model mode at rest: each step adds position_var_rate dt_k to the pose variance and
    moves the previous velocity variance in by dt_k^2 (eq. 17's A over dt_k)."""
    flt = FilterConfig()
    rng = np.random.default_rng(1)
    t = np.cumsum(rng.uniform(0.004, 0.03, 150))
    res = replay(_straight_log(t, v=0.0), filter_config=flt, localization="model")
    dt = np.diff(np.concatenate([[0.0], t]))
    v_prev = np.concatenate([[flt.initial_variance[3]], np.full(t.shape[0] - 1, flt.velocity_var)])
    grown = np.cumsum(flt.position_var_rate * dt + dt**2 * v_prev) + flt.initial_variance[0]
    np.testing.assert_allclose(res.covariance[:, 0, 0], grown, rtol=1e-12)
    np.testing.assert_array_equal(res.covariance[:, 3, 3], flt.velocity_var)  # per step


def test_without_wheel_speeds_the_prediction_holds_the_encoders_velocity():
    log = _straight_log(np.arange(1, 101) * 0.01)
    bare = dataclasses.replace(log, wheels=None)
    pk = packets_of(bare)
    np.testing.assert_allclose(pk["wheels"], 28.3, rtol=1e-12)
    res = replay(bare, localization="model")
    assert res.mean[-1, 0] == pytest.approx(28.3 * 1.0, rel=1e-9)


def test_gaps_are_reported():
    t = np.concatenate([np.arange(1, 51) * 0.01, 0.5 + np.arange(1, 51) * 0.01 + 0.2])
    gaps = gaps_of(t)
    assert [g["row"] for g in gaps] == [51]
    assert gaps[0]["dt"] == pytest.approx(0.21)
    assert replay(_straight_log(t)).gaps == gaps


class _Delegate:
    """A Python estimator (not a CoreEstimator) that runs the paper's EKF inside."""

    def __init__(self, config, n):
        self.num_robots = n
        self._ekf = PaperEKF(config, n)

    def reset(self, rows, mean0, cov0):
        self._ekf.reset(rows, mean0, cov0)

    def step(self, packets):
        self._ekf.step(np.array(packets))

    @property
    def mean(self):
        return self._ekf.mean

    @property
    def covariance(self):
        return self._ekf.covariance


def test_a_python_estimator_replays_row_by_row_to_the_same_estimates(tmp_path):
    log, online, _ = _episode(steps=120)
    res = replay(_through_csv(log, tmp_path), estimator=_Delegate)
    np.testing.assert_array_equal(_wrapped(res.mean), online)
    assert res.estimator == "_Delegate"


def test_a_diverging_estimate_names_the_row():
    log = _straight_log(np.arange(1, 11) * 0.01)
    bad = dataclasses.replace(log, wheels=np.full((10, 4), np.nan))
    with pytest.raises(Exception, match="row 1"):
        replay(bad)
