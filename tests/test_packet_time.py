"""Each packet's own time step, in every filter: the C filters (``ftc_step_params``) and
their numpy statements and peers (``models.step_substep``) agree on packets of an uneven
loop, and the time steps change the result."""

from __future__ import annotations

import importlib.util
from collections.abc import Iterator

import numpy as np
import pytest
from conftest import driving_actions, simulator

from ftc_gym import _ftc_core
from ftc_gym.config import EnvConfig, FilterConfig
from ftc_gym.core import PACKET_DTYPE
from ftc_gym.estimation import models
from ftc_gym.estimation.builtin import CoreEstimator
from ftc_gym.estimation.modes import MODES
from ftc_gym.estimation.paper_ekf import PaperEKF
from ftc_gym.estimation.peers import FilterpyEKF, FilterpyUKF
from ftc_gym.estimation.pf import ParticleFilter
from ftc_gym.estimation.ukf import UnscentedFilter

RTOL = 1e-9


def uneven(config: EnvConfig, n: int, steps: int, seed: int = 4) -> Iterator[np.ndarray]:
    """The start states, then each step's packets of n robots driving about, their times
    those of a loop of 4-30 ms (the simulator's 10 ms truth, logged unevenly)."""
    sim = simulator(config, n, seed)
    rng = np.random.default_rng(seed)
    yield sim.robots["state"].copy()
    t = 0.0
    for k in range(steps):
        sim.step(driving_actions(k, n))
        t += float(rng.uniform(0.004, 0.03))
        p = sim.packets.copy()
        p["time"] = t
        p["camera_time"] = np.where(p["camera_valid"] == 1, t, 0.0)
        yield p


def close(name: str, got: np.ndarray, want: np.ndarray) -> None:
    scale = max(1.0, float(np.abs(want).max(initial=0.0)))
    np.testing.assert_allclose(got, want, rtol=RTOL, atol=RTOL * scale, err_msg=name)


def test_step_substep_and_the_scaled_q() -> None:
    assert models.step_substep(0.01, 1, 0.0, 0.01) == 0.01
    assert models.step_substep(0.01, 1, 0.03, 0.04) == 0.01  # ulps from the period
    assert models.step_substep(0.001, 10, 0.0, 0.025) == pytest.approx(0.0025)
    assert models.step_substep(0.01, 1, 0.0, 0.025, packet_time=False) == 0.01
    assert models.step_substep(0.01, 1, 0.5, 0.5) == 0.01  # not after the last: the period
    q = np.zeros((6, 6))
    models.process_covariance(0.01, 0.002, 0.45, q)
    q2 = np.zeros((6, 6))
    models.process_covariance(0.025, 0.002, 0.45, q2)
    np.testing.assert_allclose(models.scaled_process_covariance(q, 2.5), q2, rtol=1e-15)
    assert models.scaled_process_covariance(q, 1.0) is q


@pytest.mark.parametrize("mode", MODES)
def test_filterpy_ekf_equals_the_c_ekf_on_an_uneven_loop(mode: str) -> None:
    config, n = EnvConfig(), 3
    run = uneven(config, n, 200)
    start = next(run)
    c = PaperEKF(config, n, mode, FilterConfig(), readings_float32=False)
    fixed = PaperEKF(config, n, mode, FilterConfig(period=0.01), readings_float32=False)
    f = FilterpyEKF(config, n, localization=mode)
    cov0 = np.tile(np.eye(6) * 1e-4, (n, 1, 1))
    for e in (c, fixed, f):
        e.reset(np.arange(n), start, cov0)
    for packets in run:
        for e in (c, fixed, f):
            e.step(packets)
        close("mean", f.mean, c.mean)
        close("cov", f.covariance, c.covariance)
    if mode != "odometry":  # odometry's velocity comes from the encoders alone
        assert not np.allclose(fixed.covariance, c.covariance, rtol=1e-3)
    assert not np.allclose(fixed.mean[:, :2], c.mean[:, :2], atol=1e-3)


def test_filterpy_ukf_follows_the_packets_time_too() -> None:
    config, n = EnvConfig(), 2
    run = uneven(config, n, 150)
    start = next(run)
    c = CoreEstimator(config, n, "model+odometry", FilterConfig(), kind="ukf")
    f = FilterpyUKF(config, n, localization="model+odometry")
    cov0 = np.tile(np.eye(6) * 1e-4, (n, 1, 1))
    for e in (c, f):
        e.reset(np.arange(n), start, cov0)
    for packets in run:
        c.step(packets)
        f.step(packets)
    # filterpy's UKF (alpha 1) and ours (alpha 1e-3) differ a little: the same time steps
    np.testing.assert_allclose(f.mean[:, :3], c.mean[:, :3], atol=0.05)


@pytest.mark.parametrize("prediction", ["paper", "substep"])
@pytest.mark.parametrize("mode", MODES)
def test_numpy_ukf_equals_the_c_ukf_on_an_uneven_loop(mode: str, prediction: str) -> None:
    config, n = EnvConfig(), 2
    flt = FilterConfig(prediction=prediction)
    run = uneven(config, n, 120 if prediction == "paper" else 60)
    start = next(run)
    c = CoreEstimator(config, n, mode, flt, kind="ukf")
    cov0 = c.initial_covariance(n)
    c.reset(np.arange(n), start, cov0)
    ref = [UnscentedFilter(config, flt, mode) for _ in range(n)]
    for i, u in enumerate(ref):
        u.reset(start[i], cov0[i])
    for packets in run:
        c.step(packets)
        for i, u in enumerate(ref):
            u.step(packets[i])
            close(f"mean {i}", c.ekf[i]["mean"], u.x)
            close(f"cov {i}", c.ekf[i]["cov"], u.P)


@pytest.mark.parametrize("mode", ["model", "model+odometry+camera"])
def test_numpy_pf_equals_the_c_pf_on_an_uneven_loop(mode: str) -> None:
    config, n = EnvConfig(), 2
    flt = FilterConfig(particles=16, resample_threshold=0.9)
    est = CoreEstimator(config, n, mode, flt, kind="pf")
    est.seed(np.arange(n), [np.random.default_rng(50 + i) for i in range(n)])
    run = uneven(config, n, 60)
    start = next(run)
    packets = np.zeros(n, dtype=PACKET_DTYPE)
    fp = est.model.filter_params
    flt_c = _ftc_core.Filter(fp, est.model.images, packets, est.ekf, est.particles, est.pf)
    ref = [ParticleFilter(fp, est.model.images, est.pf["rng"][i]) for i in range(n)]
    cov0 = est.initial_covariance(n)
    flt_c.reset(np.arange(n), start, cov0)
    for i, pf in enumerate(ref):
        pf.reset(start[i], cov0[i])
    m = flt.particles
    for p in run:
        packets[:] = p
        flt_c.step()
        for i, pf in enumerate(ref):
            pf.step(packets[i])
            close(f"particles {i}", est.particles["x"][i * m : (i + 1) * m], pf.x)
            close(f"mean {i}", est.ekf[i]["mean"], pf.mean)


@pytest.mark.skipif(importlib.util.find_spec("wpimath") is None, reason="needs wpimath")
def test_wpilib_integrates_each_packets_time_step() -> None:
    from ftc_gym.estimation.peers import WPILibMecanum
    from ftc_gym.replay.format import Log, LogMeta
    from ftc_gym.replay.run import replay

    rng = np.random.default_rng(2)
    t = np.cumsum(rng.uniform(0.008, 0.025, 300))
    v = 20.0
    cols = {"t": t, "enc_l": np.full(t.shape, v), "enc_r": np.full(t.shape, v)}
    cols["enc_a"] = np.zeros(t.shape)
    for k in range(1, 5):
        cols[f"u{k}"] = np.full(t.shape, v)
    log = Log.from_columns(cols, LogMeta(start=(0.0, 0.0, 0.0, v, 0.0, 0.0)))
    res = replay(log, estimator=WPILibMecanum, localization="model+odometry")
    assert res.mean[-1, 0] == pytest.approx(v * t[-1], rel=1e-3)
