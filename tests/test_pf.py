"""The particle filter (``ftc_gym/_core/pf.c``): tied to its numpy statement
(:mod:`ftc_gym.estimation.pf`) draw for draw, converging to the Kalman filter on a
linear-Gaussian case, seeded, gated, and run through the single and the vector env."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from conftest import driving_actions, drop_readings, simulator

import ftc_gym  # noqa: F401  (registers FTCMecanum-v0)
from ftc_gym import _ftc_core
from ftc_gym.config import Camera, EnvConfig, FilterConfig
from ftc_gym.core import EKF_DTYPE, PACKET_DTYPE, PARTICLE_DTYPE, PF_STATE_DTYPE
from ftc_gym.estimation.builtin import CoreEstimator
from ftc_gym.estimation.modes import MODES
from ftc_gym.estimation.pf import ParticleFilter, psd_cholesky

RTOL = 1e-9  # numpy's sums and its exp/sin/cos differ from C's in the last bits only

#: The camera gate's filter params by hand: chi-square 99 % for 1-3 rows.
GATE = {"gate": 1, "gate_threshold": [0.0, 6.635, 9.210, 11.345]}

#: (world, filter, filter params set by hand) the two statements are compared on: small
#: clouds that resample often, with roughening; the sub-stepped prediction with a gate;
#: the reference code's options (a camera reading gated on the predicted pose, raw
#: heading residual)
CONFIGS = {
    "paper": lambda: (
        EnvConfig(),
        FilterConfig(particles=24, resample_threshold=0.9, roughening=0.2),
        {},
    ),
    "substep": lambda: (
        EnvConfig(),
        FilterConfig(particles=8, prediction="substep", resample_threshold=0.99),
        GATE,
    ),
    "reference": lambda: (
        EnvConfig(camera=Camera(report="always")),
        FilterConfig(
            particles=16, camera_gating="predicted", wrap_innovation=False, resample_threshold=1.0
        ),
        {},
    ),
}


def seeded(config: EnvConfig, n: int, mode: str, flt: FilterConfig, base: int) -> CoreEstimator:
    """A C particle filter for n robots, robot i's stream seeded from default_rng(base + i)."""
    est = CoreEstimator(config, n, mode, flt, kind="pf")
    est.seed(np.arange(n), [np.random.default_rng(base + i) for i in range(n)])
    return est


def bind(est: CoreEstimator, packets: np.ndarray, **params: object) -> tuple:
    """The C filter of est's arrays reading packets, with its filter params changed by
    hand (params), and those params."""
    fp = est.model.filter_params.copy()
    for name, value in params.items():
        fp[name] = value
    return _ftc_core.Filter(fp, est.model.images, packets, est.ekf, est.particles, est.pf), fp


def close(name: str, got: np.ndarray, want: np.ndarray) -> None:
    scale = max(1.0, float(np.abs(want).max(initial=0.0)))
    np.testing.assert_allclose(got, want, rtol=RTOL, atol=RTOL * scale, err_msg=name)


@pytest.mark.parametrize("mode", MODES)
@pytest.mark.parametrize("cfg", sorted(CONFIGS))
def test_c_filter_equals_the_numpy_statement(cfg: str, mode: str) -> None:
    config, flt, params = CONFIGS[cfg]()
    n, m = 3, flt.particles
    sim = simulator(config, n, len(cfg) + 7 * len(mode))
    est = seeded(config, n, mode, flt, 100)
    c_filter, fp = bind(est, sim.packets, **params)
    ref = [ParticleFilter(fp, est.model.images, est.pf["rng"][i]) for i in range(n)]
    cov0 = est.initial_covariance(n)
    c_filter.reset(np.arange(n), sim.robots["state"].copy(), cov0)
    for i, pf in enumerate(ref):
        pf.reset(sim.robots["state"][i], cov0[i])
    rows: set[int] = set()
    staged = 0  # steps of a robot with more than one resampling: progressive correction
    for k in range(40 if cfg == "substep" else 60):
        sim.step(driving_actions(k, n))
        drop_readings(sim.packets, k)
        before = est.pf["resamples"].copy()
        c_filter.step()
        staged += int((est.pf["resamples"] - before > 1).sum())
        for i, pf in enumerate(ref):
            pf.step(sim.packets[i])
            e = est.ekf[i]
            assert np.isfinite(e["mean"]).all() and np.isfinite(e["cov"]).all()
            close("particles", est.particles["x"][i * m : (i + 1) * m], pf.x)
            close("logw", est.particles["logw"][i * m : (i + 1) * m], pf.logw)
            close("mean", e["mean"], pf.mean)
            close("cov", e["cov"], pf.cov)
            close("nis", e["nis"], pf.nis)
            close("ess", est.pf["ess"][i], pf.ess)
            # the same draws in the same order: the streams end in the same state
            assert (est.pf["rng"][i] == pf.words).all()
            for name in ("rows", "fused", "rejected", "gated"):
                assert e[name] == getattr(pf, name), (k, i, name)
            assert est.pf["resamples"][i] == pf.resamples
            rows.add(int(e["rows"]))
    uses_camera = mode == "model+odometry+camera"
    # the run exercised what it compares: resampling (it follows the camera's weights)
    assert (est.pf["resamples"].sum() > 0) == uses_camera
    # fixes fused in stages, each resampled and moved ("paper": a floor of 0.9 of the
    # particles leaves room for a stage; 0.99 of 8 and all of 16 do not)
    assert (staged > 0) == (uses_camera and cfg == "paper"), staged
    assert (max(rows) > 3) == uses_camera
    assert (rows == {0}) == (mode in ("model", "odometry"))


# --- the linear-Gaussian case: the PF converges to the Kalman filter -------------------


def linear_case(steps: int, seed: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Filter params (kind EKF), camera images and packets of a linear-Gaussian problem:
    heading 0 and no rotation (Q's heading and yaw-rate variances 0, wheel speeds with
    no yaw), R's camera rows constant (camera slope 0). Then f is linear in the state and
    the paper's EKF is the exact Kalman filter."""
    config, flt = EnvConfig(), FilterConfig(camera_floor=0.01)
    est = CoreEstimator(config, 1, "model+odometry+camera", flt, kind="ekf")
    fp = est.model.filter_params.copy()
    fp["process_cov"][2, 2] = fp["process_cov"][5, 5] = 0.0
    fp["camera_slope"] = 0.0
    rng = np.random.default_rng(seed)
    packets = np.zeros(steps, dtype=PACKET_DTYPE)
    x = np.array([10.0, 20.0, 0.0, 0.0, 0.0, 0.0])
    e = fp["encoder_matrix"]
    for k in range(steps):
        p, q = 4.0 + 2.0 * np.sin(0.05 * k), 3.0 * np.cos(0.03 * k)
        u = np.array([p, q, q, p])  # M u has no yaw rate
        x[:2] += fp["dt"] * x[3:5] + rng.normal(0.0, np.sqrt(fp["process_cov"][0, 0]), 2)
        x[3:] = fp["wheel_matrix"] @ u
        x[3:5] += rng.normal(0.0, np.sqrt(fp["process_cov"][3, 3]), 2)
        pk = packets[k]
        pk["wheels"] = u
        pk["encoders"] = e @ x[3:] + rng.normal(0.0, 0.05, 3)
        if k % 4 == 0:
            pk["camera"] = x[:3] + rng.normal(0.0, 0.1, 3)
            pk["camera_valid"], pk["image"] = 1, 0
        else:
            pk["image"] = -1
    return fp, est.model.images, packets


def run_filter(
    fp: np.ndarray,
    images: np.ndarray,
    packets: np.ndarray,
    m: int,
    seed: int,
    cov0: np.ndarray | None = None,
):
    """The means (steps, 6) and covariances (steps, 6, 6) of the C filter fp (kind and
    particles m set here) on packets, from cov0 (default: small, zero heading variance)."""
    fp = fp.copy()
    if m:
        fp["kind"], fp["particles"] = 2, m  # enum ftc_estimator_kind: FTC_EST_PF
    ekf = np.zeros(1, dtype=EKF_DTYPE)
    pts = np.zeros(m, dtype=PARTICLE_DTYPE) if m else None
    pf = np.zeros(1, dtype=PF_STATE_DTYPE) if m else None
    if m:
        pf["rng"][0] = np.random.default_rng(seed).integers(0, 2**63, 4, dtype=np.uint64)
    buf = np.zeros(1, dtype=PACKET_DTYPE)
    flt = _ftc_core.Filter(fp, images, buf, ekf, pts, pf)
    cov0 = np.diag([1e-2, 1e-2, 0.0, 1e-2, 1e-2, 0.0]) if cov0 is None else cov0
    cov0 = cov0[None]
    flt.reset(np.zeros(1, dtype=np.int64), np.array([[10.0, 20.0, 0.0, 0.0, 0.0, 0.0]]), cov0)
    means, covs = [], []
    for k in range(packets.shape[0]):
        buf[0] = packets[k]
        flt.step()
        means.append(ekf["mean"][0].copy())
        covs.append(ekf["cov"][0].copy())
    return np.array(means), np.array(covs)


def test_the_pf_converges_to_the_kalman_filter() -> None:
    idx = [0, 1, 3, 4]  # x, y, xdot, ydot: the heading and yaw rate stay exactly 0
    mean_err, cov_err = {}, {}
    for m in (64, 256, 1024, 4096):
        me, ce = [], []
        for seed in range(3):
            fp, images, packets = linear_case(80, seed)
            kf_mean, kf_cov = run_filter(fp, images, packets, 0, seed)
            pf_mean, pf_cov = run_filter(fp, images, packets, m, 1000 + seed)
            assert np.abs(pf_mean[:, [2, 5]]).max() < 1e-12  # no rotation (M u: rounding)
            sd = np.sqrt(kf_cov[:, idx, idx])
            me.append(np.sqrt(np.mean(((pf_mean[:, idx] - kf_mean[:, idx]) / sd) ** 2)))
            ratio = pf_cov[:, idx, idx] / kf_cov[:, idx, idx]
            ce.append(np.sqrt(np.mean((ratio - 1.0) ** 2)))
        mean_err[m], cov_err[m] = float(np.mean(me)), float(np.mean(ce))
    # Monte Carlo error ~ 1 / sqrt(particles): 8x less at 64x the particles
    assert mean_err[4096] < 0.35 * mean_err[64], mean_err
    assert mean_err[4096] < 0.05, mean_err  # in units of the KF's standard deviation
    assert mean_err[1024] < mean_err[64], mean_err
    assert cov_err[4096] < 0.5 * cov_err[64], cov_err
    assert cov_err[4096] < 0.1, cov_err


def test_a_fix_far_more_precise_than_the_cloud_does_not_collapse_it() -> None:
    # a start 2 in off in x and y (sd), a fix of sd 0.1 in: fused at once, one particle in
    # a few hundred carries all the weight (the cloud collapses onto it, its covariance
    # near 0, the NEES huge); progressive correction and the regularised move keep the
    # Kalman filter's posterior (exact here: the linear-Gaussian case)
    cov0 = np.diag([4.0, 4.0, 0.0, 1e-2, 1e-2, 0.0])
    for seed in range(3):
        fp, images, packets = linear_case(8, seed)  # a fix at step 0, 4
        kf_mean, kf_cov = run_filter(fp, images, packets, 0, seed, cov0)
        pf_mean, pf_cov = run_filter(fp, images, packets, 512, 2000 + seed, cov0)
        for k in (0, 4):
            ratio = np.diag(pf_cov[k])[:2] / np.diag(kf_cov[k])[:2]
            assert np.all((ratio > 0.6) & (ratio < 1.5)), (seed, k, ratio)
            err = (pf_mean[k, :2] - kf_mean[k, :2]) / np.sqrt(np.diag(kf_cov[k])[:2])
            assert np.all(np.abs(err) < 0.5), (seed, k, err)


# --- seeding --------------------------------------------------------------------------


def run_seeded(base: int, steps: int = 80) -> tuple[np.ndarray, np.ndarray]:
    config, flt = EnvConfig(), FilterConfig(particles=64)
    sim = simulator(config, 2, 3)
    est = seeded(config, 2, "model+odometry+camera", flt, base)
    est.reset(np.arange(2), sim.robots["state"], est.initial_covariance(2))
    for k in range(steps):
        sim.step(driving_actions(k, 2))
        est.step(sim.packets)
    return est.mean.copy(), est.particles["x"].copy()


def test_same_seed_words_same_run_different_words_different_run() -> None:
    a, pa = run_seeded(5)
    b, pb = run_seeded(5)
    c, pc = run_seeded(6)
    assert np.array_equal(a, b) and np.array_equal(pa, pb)
    assert not np.array_equal(pa, pc)
    assert np.all(a != c)  # every component of both robots' estimates


def test_reset_with_zero_singular_and_invalid_covariance() -> None:
    config, flt = EnvConfig(), FilterConfig(particles=32)
    est = seeded(config, 3, "model+odometry+camera", flt, 1)
    mean0 = np.tile([30.0, 40.0, 0.5, 1.0, 0.0, 0.1], (3, 1))
    cov0 = np.zeros((3, 6, 6))  # robot 0: zero
    cov0[1] = 0.1  # robot 1: rank one, every component the same draw
    cov0[2] = np.eye(6)
    cov0[2, 0, 1] = cov0[2, 1, 0] = 2.0  # robot 2: not positive semidefinite
    with pytest.raises(ValueError, match="cov0 of robot 2 is not positive semidefinite"):
        est.reset(np.arange(3), mean0, cov0)
    x = est.particles["x"].reshape(3, 32, 6)
    assert np.all(x[0] == mean0[0]) and np.all(est.covariance[0] == 0.0)
    d = x[1] - mean0[1]
    assert np.ptp(d[:, 0]) > 0.1 and np.allclose(d, d[:, :1], rtol=0, atol=1e-12)
    assert list(est.ekf["bad"]) == [0, 0, 1]
    with pytest.raises(ValueError, match="positive semidefinite"):
        ParticleFilter(est.model.filter_params, est.model.images, est.pf["rng"][2]).reset(
            mean0[2], cov0[2]
        )
    assert psd_cholesky(cov0[1]) is not None and psd_cholesky(cov0[2]) is None


# --- the camera gate ------------------------------------------------------------------


def gated_run(gate: bool) -> tuple[list[tuple[int, int, int]], float]:
    """8 robots, a camera fix moved 40 in every 25th step; returns (step, robot, gated)
    of every fix and the largest position error after an outlier."""
    config, flt = EnvConfig(), FilterConfig(particles=128)
    sim = simulator(config, 8, 11)
    est = seeded(config, 8, "model+odometry+camera", flt, 50)
    flt_c, _ = bind(est, sim.packets, **(GATE if gate else {}))
    flt_c.reset(np.arange(8), sim.robots["state"].copy(), est.initial_covariance(8))
    fixes, worst = [], 0.0
    for k in range(300):
        sim.step(driving_actions(k, 8))
        p = sim.packets
        outlier = k % 25 == 10
        if outlier:
            p["camera"][:, 0] += 40.0
        flt_c.step()
        for i in np.flatnonzero(p["camera_valid"] & (p["image"] >= 0)):
            fixes.append((int(outlier), int(i), int(est.ekf["gated"][i])))
            assert est.ekf["fused"][i] == 1 - est.ekf["gated"][i]
        if outlier:
            err = np.hypot(*(est.mean[:, :2] - sim.robots["state"][:, :2]).T)
            worst = max(worst, float(err[p["camera_valid"] == 1].max(initial=0.0)))
    return fixes, worst


def test_the_gate_rejects_an_injected_outlier_and_keeps_the_rest() -> None:
    fixes, gated_worst = gated_run(True)
    outliers = [g for o, _, g in fixes if o]
    good = [g for o, _, g in fixes if not o]
    assert len(outliers) >= 5 and len(good) > 100
    assert all(outliers)  # every outlier gated
    assert np.mean(good) < 0.05  # the rest fused (about 1 % fails a 99 % gate)
    fixes, worst = gated_run(False)
    assert not any(g for _, _, g in fixes)
    # without the gate the outliers pull the estimate away (R of eq. 32 is a few in^2
    # there, so one fix 40 in off moves it by inches)
    assert worst > 2.0 and worst > 3.0 * gated_worst, (worst, gated_worst)


# --- through the envs -----------------------------------------------------------------


@pytest.mark.parametrize("mode", MODES)
def test_the_pf_runs_an_episode_in_the_single_env(mode: str) -> None:
    config = EnvConfig()
    est = CoreEstimator(config, 1, mode, FilterConfig(particles=64), kind="pf")
    env = gym.make("FTCMecanum-v0", estimator=est, localization=mode, observation="truth")
    # the envs do not seed the PF's stream yet: seed it before the reset
    est.seed(np.arange(1), [np.random.default_rng(9)])
    words = est.pf["rng"].copy()
    obs, info = env.reset(seed=9)
    assert not np.array_equal(est.pf["rng"], words)  # the reset drew the particles
    steps, done = 0, False
    while not done:
        a = np.array([0.6, 0.4, 0.6, 0.4]) if steps % 200 < 150 else np.array([-0.3, 0.3] * 2)
        obs, _, term, trunc, info = env.step(a)
        done = term or trunc
        steps += 1
        assert np.isfinite(info["estimate"]).all()
    loc = info["localization"]
    assert loc["steps"] == steps and np.isfinite(loc["rmse_xy"])
    assert loc["rmse_xy"] < (60.0 if mode in ("model", "odometry") else 10.0)
    env.close()


def test_the_pf_runs_in_the_vector_env_through_a_factory() -> None:
    def factory(config: EnvConfig, n: int) -> CoreEstimator:
        return CoreEstimator(config, n, filter_config=FilterConfig(particles=32), kind="pf")

    venv = gym.make_vec(
        "FTCMecanum-v0", num_envs=3, vectorization_mode="vector_entry_point", estimator=factory
    )
    est = venv.unwrapped.estimator
    assert isinstance(est, CoreEstimator) and est.kind == "pf"
    est.seed(np.arange(3), [np.random.default_rng(20 + i) for i in range(3)])
    venv.reset(seed=4)
    actions = np.tile([0.5, 0.5, 0.5, 0.5], (3, 1))
    for _ in range(300):
        _, _, _, _, info = venv.step(actions)
        assert np.isfinite(info["estimate"]).all()
    err = np.hypot(*(info["estimate"][:, :2] - info["state"][:, :2]).T)
    assert np.all(err < 10.0), err
    assert len({tuple(w) for w in est.pf["rng"].tolist()}) == 3
    venv.close()
