"""The unscented Kalman filter (``ukf.c``, ``CoreEstimator(kind="ukf")``).

The C filter against its numpy statement (:mod:`ftc_gym.estimation.ukf`) in every mode and
both predictions, and against filterpy's ``UnscentedKalmanFilter``, on the same packets of
robots of the C simulator; equal to the Kalman filter (the EKF) on a linear case; the
heading's circular mean; the camera gate; the exactly zero pose/velocity cross block; and
the filter through the single and the vector env.
"""

from __future__ import annotations

import math
from collections.abc import Iterator

import gymnasium as gym
import numpy as np
import pytest
from conftest import driving_actions, simulator
from filterpy.kalman import MerweScaledSigmaPoints, UnscentedKalmanFilter

import ftc_gym  # noqa: F401 - registers the env ids
from ftc_gym import _ftc_core
from ftc_gym.agents.pure_pursuit import PurePursuit
from ftc_gym.config import Camera, EnvConfig, FilterConfig
from ftc_gym.core import EKF_DTYPE, PACKET_DTYPE, CoreFilterModel
from ftc_gym.estimation import models
from ftc_gym.estimation.base import NonFiniteEstimate
from ftc_gym.estimation.builtin import CoreEstimator
from ftc_gym.estimation.modes import MODES
from ftc_gym.estimation.ukf import (
    UnscentedFilter,
    circular_offset,
    sigma_weights,
    unscented_moments,
)
from ftc_gym.experiments.runner import run_episode, run_episodes
from ftc_gym.state import wrap_angle, wrap_angle_array

CAMERA = "model+odometry+camera"
CHI2_99 = [0.0, 6.635, 9.210, 11.345]  # chi-square 0.99 quantiles, 1..3 degrees of freedom
CORRUPTED = 1  # robot of the batch whose readings are dropped now and then


def simulate(config: EnvConfig, n: int, steps: int, seed: int = 5) -> Iterator[np.ndarray]:
    """The start states (first), then each step's packets of ``n`` robots driving about
    (:func:`simulator`, :func:`driving_actions`); robot CORRUPTED's readings partly
    dropped (NaN) every 11th step, a partial camera fix included."""
    sim = simulator(config, n, seed)
    yield sim.robots["state"].copy()
    for k in range(steps):
        sim.step(driving_actions(k, n))
        p = sim.packets
        if k % 11 == 4:
            row = p[CORRUPTED : CORRUPTED + 1]
            row["encoders"][0, k % 3] = np.nan
            row["camera"][0, (k + 1) % 3] = np.nan
            row["camera_valid"], row["image"] = 1, 0
        yield p


def close(name: str, got: np.ndarray, want: np.ndarray, rtol: float) -> None:
    """``got`` equals ``want`` to ``rtol`` of ``want``'s largest entry (at least 1)."""
    scale = max(1.0, float(np.abs(want).max(initial=0.0)))
    np.testing.assert_allclose(got, want, rtol=rtol, atol=rtol * scale, err_msg=name)


def compare_with_numpy(
    config: EnvConfig, flt: FilterConfig, mode: str, steps: int, rtol: float = 1e-9
) -> int:
    """Run the C UKF and the numpy one on the same packets (3 robots: at the path's start,
    partly dropped readings, turning on the spot); assert they agree after every step.
    Returns the camera fixes fused."""
    n = 4
    robots = [0, CORRUPTED, 3]
    run = simulate(config, n, steps)
    start = next(run)
    c = CoreEstimator(config, n, mode, flt, kind="ukf")
    cov0 = c.initial_covariance(n)
    c.reset(np.arange(n), start, cov0)
    ref = {i: UnscentedFilter(config, flt, mode) for i in robots}
    for i, u in ref.items():
        u.reset(start[i], cov0[i])
    fused = 0
    for k, packets in enumerate(run):
        c.step(packets)
        for i, u in ref.items():
            counts = u.step(packets[i])
            e = c.ekf[i]
            where = f"step {k} robot {i}"
            assert {key: int(e[key]) for key in counts} == counts, where
            close(f"mean, {where}", e["mean"], u.x, rtol)
            close(f"cov, {where}", e["cov"], u.P, rtol)
            r = int(e["rows"])
            if mode not in ("model", "odometry"):
                close(f"innovation, {where}", e["innovation"][:r], u.y, rtol)
                close(f"innovation_cov, {where}", e["innovation_cov"][:r, :r], u.S, rtol)
                close(f"nis, {where}", e["nis"], u.nis, rtol)
            fused += counts["fused"]
    return fused


@pytest.mark.parametrize("prediction", ["paper", "substep"])
@pytest.mark.parametrize("mode", MODES)
def test_c_ukf_equals_its_numpy_statement(mode: str, prediction: str) -> None:
    steps = 300 if prediction == "paper" else 150  # substep: 10 sub-steps of 1 ms each
    fused = compare_with_numpy(EnvConfig(), FilterConfig(prediction=prediction), mode, steps)
    assert (fused > 50) == (mode == CAMERA)


def test_c_ukf_equals_its_numpy_statement_with_the_reference_options() -> None:
    # a camera reading every step, fused when an image is in view of the predicted pose,
    # the heading innovation not wrapped, the reference code's own period
    config = EnvConfig(camera=Camera(report="always"))
    flt = FilterConfig(camera_gating="predicted", wrap_innovation=False, period=0.0117)
    assert compare_with_numpy(config, flt, CAMERA, 200) > 50


@pytest.mark.parametrize("field", ["decode", "into_the_deep"])
def test_c_ukf_equals_its_numpy_statement_on_tags_with_a_mounted_camera(field: str) -> None:
    """Tag fixes carry their own sds (the camera rows of R) and the camera sits 6 in
    forward, 2 in left, turned 0.1 rad: the numpy statement takes both as the C one does.
    (A tag fix's heading sd, 0.02 rad against inches of position, leaves S ill-conditioned:
    the two solves then agree to 1e-7, not 1e-9.)"""
    config = EnvConfig(field=field, camera=Camera(mount=(6.0, 2.0, 0.1), fov_deg=120.0))
    assert compare_with_numpy(config, FilterConfig(), CAMERA, 300, rtol=1e-7) > 20


def test_c_ukf_equals_its_numpy_statement_from_a_zero_covariance() -> None:
    # P = 0 (the reference code's start): every sigma point is the mean at the first step
    flt = FilterConfig(initial_variance=(0.0,) * 6, ukf_alpha=0.5, ukf_kappa=1.0)
    assert compare_with_numpy(EnvConfig(), flt, CAMERA, 100) > 10


# --- against filterpy ----------------------------------------------------------------


def heading_mean(sigmas: np.ndarray, wm: np.ndarray, row: int) -> float:
    """The weighted circular mean of column ``row`` (rad), continuous with the central
    point's: ``theta_0 + atan2(sum W sin(theta_i - theta_0), sum W cos(theta_i - theta_0))``."""
    d = sigmas[:, row] - sigmas[0, row]
    return sigmas[0, row] + math.atan2(wm @ np.sin(d), wm @ np.cos(d))


def filterpy_ukf(u: UnscentedFilter) -> UnscentedKalmanFilter:
    """filterpy's UKF with ``u``'s f (one sub-step), Q, sigma points and start; the
    heading's mean circular and its residual wrapped."""
    flt = u.flt
    points = MerweScaledSigmaPoints(6, flt.ukf_alpha, flt.ukf_beta, flt.ukf_kappa)

    def residual_x(a: np.ndarray, b: np.ndarray) -> np.ndarray:
        d = np.subtract(a, b)
        d[2] = wrap_angle(d[2])
        return d

    def x_mean(sigmas: np.ndarray, wm: np.ndarray) -> np.ndarray:
        x = wm @ sigmas
        x[2] = heading_mean(sigmas, wm, 2)
        return x

    f = UnscentedKalmanFilter(
        6, 6, u.dt, hx=u.hx, fx=None, points=points, x_mean_fn=x_mean, residual_x=residual_x
    )
    f.x, f.P, f.Q = u.x.copy(), u.P.copy(), u.Q
    return f


def filterpy_step(f: UnscentedKalmanFilter, u: UnscentedFilter, packet: np.void) -> None:
    """One step of filterpy's UKF on ``packet``: ``u``'s sub-steps, then the update with
    the rows ``u`` reads (h, R and z restricted to them)."""
    wheels = np.array(packet["wheels"], dtype=np.float64)
    for _ in range(u.substeps):
        f.predict(fx=lambda x, _dt: u.fx(x, wheels))
    u.x = f.x  # the predicted pose: R's distance d, the predicted camera gating
    z, mask, image, _ = u.measurement(packet)
    if not mask.any():
        return
    angle = int(mask[:3].sum()) - 1 if mask[2] else None  # the heading's compacted row

    def z_mean(sigmas: np.ndarray, wm: np.ndarray) -> np.ndarray:
        m = wm @ sigmas
        if angle is not None:
            m[angle] = heading_mean(sigmas, wm, angle)
        return m

    def residual_z(a: np.ndarray, b: np.ndarray) -> np.ndarray:
        d = np.subtract(a, b)
        if angle is not None:
            d[angle] = wrap_angle(d[angle])
        return d

    f.z_mean, f.residual_z = z_mean, residual_z
    R = u.measurement_covariance(z, image)[np.ix_(mask, mask)]
    f.update(z[mask], R=R, hx=lambda x: u.hx(x)[mask])


@pytest.mark.parametrize("prediction", ["paper", "substep"])
def test_c_ukf_matches_filterpy(prediction: str) -> None:
    config, flt = EnvConfig(), FilterConfig(prediction=prediction)
    n, robots = 4, [0, 2, 3]
    run = simulate(config, n, 300 if prediction == "paper" else 100, seed=9)
    start = next(run)
    c = CoreEstimator(config, n, CAMERA, flt, kind="ukf")
    cov0 = c.initial_covariance(n)
    c.reset(np.arange(n), start, cov0)
    ours = {i: UnscentedFilter(config, flt, CAMERA) for i in robots}
    theirs = {}
    for i in robots:
        ours[i].reset(start[i], cov0[i])
        theirs[i] = filterpy_ukf(ours[i])
    fixes = 0
    for k, packets in enumerate(run):
        c.step(packets)
        for i in robots:
            filterpy_step(theirs[i], ours[i], packets[i])
            close(f"mean, step {k} robot {i}", c.ekf["mean"][i], theirs[i].x, 1e-6)
            close(f"cov, step {k} robot {i}", c.ekf["cov"][i], theirs[i].P, 1e-6)
            fixes += int(c.ekf["fused"][i])
    assert fixes > 20


# --- the Kalman filter on a linear case -----------------------------------------------


def c_filter(fp: np.ndarray, images: np.ndarray, n: int) -> tuple:
    """A C filter of ``n`` robots on the constants ``fp``: the binding, its packets and its
    ``ekf`` array."""
    packets = np.zeros(n, dtype=PACKET_DTYPE)
    ekf = np.zeros(n, dtype=EKF_DTYPE)
    return _ftc_core.Filter(fp, images, packets, ekf), packets, ekf


@pytest.mark.parametrize("prediction", ["paper", "substep"])
def test_ukf_equals_the_kalman_filter_on_a_linear_case(prediction: str) -> None:
    """No heading uncertainty (no Q on the heading and its rate, none at the start): every
    sigma point has the same heading, so f of eq. 25 is linear over them (and h of eq. 31
    is linear): the UKF is the Kalman filter, here the EKF, up to rounding; with the
    sub-steps too (Q once per sub-step, carried through the later ones)."""
    config = EnvConfig()
    model = CoreFilterModel.from_config(config, FilterConfig(prediction=prediction), CAMERA)
    fps = {}
    for kind in ("ekf", "ukf"):
        fp = model.filter_params.copy()
        fp["kind"] = 0 if kind == "ekf" else 1
        fp["process_cov"][2, 2] = fp["process_cov"][5, 5] = 0.0
        fps[kind] = fp
    n = 8
    run = simulate(config, n, 300)
    start = next(run)
    cov0 = np.zeros((n, 6, 6))
    cov0[:, [0, 1, 3, 4], [0, 1, 3, 4]] = 1e-2
    filters = {k: c_filter(fp, model.images, n) for k, fp in fps.items()}
    for f, _, _ in filters.values():
        f.reset(np.arange(n), start, cov0)
    fused = 0
    for packets in run:
        for f, pk, _ in filters.values():
            pk[...] = packets
            f.step()
        e, u = filters["ekf"][2], filters["ukf"][2]
        for name in ("mean", "cov", "innovation", "innovation_cov", "nis"):
            close(name, u[name], e[name], 1e-9)
        for name in ("rows", "fused", "rejected"):
            np.testing.assert_array_equal(u[name], e[name], err_msg=name)
        assert (u["cov"][:, 2, :] == 0).all()  # the heading stays certain
        fused += int(u["fused"].sum())
    assert fused > 100 and np.abs(u["mean"][:, 3]).max() > 5.0  # fixes fused, moving


def test_ukf_is_not_the_ekf_where_f_is_nonlinear() -> None:
    # what the linear case checks is not a tautology: with an uncertain heading the
    # sigma points see f's curvature (E[cos theta] < cos E[theta]) and the EKF does not
    config = EnvConfig()
    run = simulate(config, 4, 200)
    start = next(run)
    est = {k: CoreEstimator(config, 4, "model", kind=k) for k in ("ekf", "ukf")}
    for e in est.values():
        e.reset(np.arange(4), start, e.initial_covariance(4))
    for packets in run:
        for e in est.values():
            e.step(packets)
    assert np.abs(est["ukf"].mean - est["ekf"].mean)[:, :2].max() > 1e-3


# --- the heading's circular mean --------------------------------------------------------


def test_circular_mean_across_pi() -> None:
    # positive weights (alpha 1, kappa 1: W_0 = 1/7), angles straddling +-pi, as wrapped
    w = sigma_weights(6, 1.0, 0.0, 1.0)
    rng = np.random.default_rng(2)
    theta = wrap_angle_array(math.pi - 0.05 + rng.normal(0.0, 0.4, 13))
    Y = np.column_stack([rng.normal(size=13), theta])
    mean, _, dev = unscented_moments(Y, w, angle=1)
    want = math.atan2(w.wm @ np.sin(theta), w.wm @ np.cos(theta))
    assert wrap_angle(mean[1] - want) == pytest.approx(0.0, abs=1e-14)
    assert abs(mean[1] - theta[0]) < math.pi  # continuous with the central point
    assert np.abs(dev[:, 1]).max() < math.pi  # every difference wrapped
    arithmetic = w.wm @ theta
    assert abs(wrap_angle(arithmetic - want)) > 0.5  # the plain mean would be far off


def test_circular_offset_with_a_negative_central_weight() -> None:
    # the default alpha: W_0 = -1e6, the points ~1e-3 rad apart for a variance ~0.5 rad^2:
    # atan2 of the weighted sums
    w = sigma_weights(6, 1e-3, 2.0, 0.0)
    d = 1e-3 * np.array([1.7, -1.2, 0.0, 0.4, 0.3, 0.0, -1.6, 1.2, 0.0, -0.4, -0.2, 0.0])
    want = math.atan2(w.wm[1:] @ np.sin(d), w.wm[0] + w.wm[1:] @ np.cos(d))
    assert abs(want) > 1e-3
    assert circular_offset(d, w) == pytest.approx(want, rel=1e-8)
    # a spread past a variance of 2 rad^2: the resultant's cosine part is negative, the
    # offset the weighted arithmetic mean of the differences
    assert circular_offset(3.0 * d, w) == pytest.approx(w.wm[1] * (3.0 * d).sum(), rel=1e-12)


def test_a_huge_heading_variance_keeps_the_mean() -> None:
    """With the default alpha (W_0 < 0) and a heading variance past 2 rad^2 the weighted
    resultant points away from the central point: atan2 would turn the mean by pi; the
    filter takes the weighted arithmetic mean there (a symmetric spread: the prior)."""
    config = EnvConfig()
    flt = FilterConfig(initial_variance=(1e-4, 1e-4, 3.0, 1e-4, 1e-4, 1e-4))
    c = CoreEstimator(config, 1, "model", flt, kind="ukf")
    c.reset(np.arange(1), np.array([[10.0, 20.0, 0.7, 0.0, 0.0, 0.0]]), c.initial_covariance(1))
    packets = np.zeros(1, dtype=PACKET_DTYPE)  # at rest
    c.step(packets)
    assert c.mean[0, 2] == pytest.approx(0.7, abs=1e-9)
    u = UnscentedFilter(config, flt, "model")
    u.reset([10.0, 20.0, 0.7, 0.0, 0.0, 0.0], c.initial_covariance(1)[0])
    u.step(packets[0])
    close("mean", c.mean[0], u.x, 1e-9)


# --- structure, gate, bad input ---------------------------------------------------------


@pytest.mark.parametrize("mode", MODES)
def test_the_pose_velocity_cross_block_is_exactly_zero(mode: str) -> None:
    config = EnvConfig()
    run = simulate(config, 8, 100)
    start = next(run)
    c = CoreEstimator(config, 8, mode, kind="ukf")
    c.reset(np.arange(8), start, c.initial_covariance(8))
    for packets in run:
        c.step(packets)
        assert (c.covariance[:, :3, 3:] == 0).all() and (c.covariance[:, 3:, :3] == 0).all()
        np.testing.assert_array_equal(c.covariance, np.swapaxes(c.covariance, 1, 2))
    assert np.abs(c.covariance[:, 0, 2]).max() > 1e-6  # the pose block's are not


def gated_filter(config: EnvConfig, n: int) -> tuple:
    """A C UKF of ``n`` robots in the camera mode with the camera gate at the 0.99
    quantile (FilterConfig(gate=0.99)'s thresholds, written here)."""
    model = CoreFilterModel.from_config(config, FilterConfig(), CAMERA, estimator="ukf")
    fp = model.filter_params.copy()
    fp["gate"] = 1
    fp["gate_threshold"] = CHI2_99
    return c_filter(fp, model.images, n)


def test_chi2_quantiles_of_the_gate() -> None:
    from scipy.stats import chi2

    np.testing.assert_allclose(CHI2_99[1:], chi2.ppf(0.99, [1, 2, 3]), atol=1e-3)


def test_gate_rejects_an_injected_outlier_and_keeps_the_rest() -> None:
    config = EnvConfig()
    n = 8
    run = simulate(config, n, 300)
    start = next(run)
    (f, pk, ekf), (g, gpk, gekf) = gated_filter(config, n), gated_filter(config, n)
    cov0 = np.zeros((n, 6, 6))
    cov0[:, range(6), range(6)] = 1e-4
    ref = UnscentedFilter(config, FilterConfig(), CAMERA, gate_threshold=CHI2_99[3])
    ref.reset(start[2], cov0[2])
    for h in (f, g):
        h.reset(np.arange(n), start, cov0)
    injected = kept = gated = 0
    for k, packets in enumerate(run):
        pk[...] = gpk[...] = packets
        outlier = k % 7 == 3 and packets["image"][2] >= 0 and packets["camera_valid"][2]
        if outlier:  # a fix 30 in off, and the same step without the fix
            pk["camera"][2, 0] += 30.0
            gpk["camera_valid"][2] = 0
        f.step()
        g.step()
        counts = ref.step(pk[2])
        assert counts["gated"] == ekf["gated"][2] and counts["fused"] == ekf["fused"][2]
        if outlier:
            injected += 1
            assert ekf["gated"][2] == 1 and ekf["fused"][2] == 0
            np.testing.assert_array_equal(ekf["mean"], gekf["mean"])  # as if not there
            np.testing.assert_array_equal(ekf["cov"], gekf["cov"])
        else:
            kept += int(ekf["fused"].sum())
            gated += int(ekf["gated"].sum())
    assert injected > 5 and kept > 200 and gated <= 0.05 * kept


def test_a_covariance_that_is_not_positive_semi_definite_is_bad() -> None:
    config = EnvConfig()
    c = CoreEstimator(config, 2, CAMERA, kind="ukf")
    cov0 = c.initial_covariance(2)
    cov0[1, 0, 1] = cov0[1, 1, 0] = 1.0  # |correlation| > 1
    c.reset(np.arange(2), np.zeros((2, 6)), cov0)
    with pytest.raises(NonFiniteEstimate, match="UKF estimate of robot 1"):
        c.step(np.zeros(2, dtype=PACKET_DTYPE))
    assert c.ekf["bad"].tolist() == [0, 1]


# --- through the envs -------------------------------------------------------------------


def test_ukf_through_the_single_and_the_vector_env() -> None:
    """The UKF as the estimator of both envs, the controller on the truth (the same path
    for both filters): its position RMSE is close to the EKF's; sub-env i equals the
    single env of the same seed."""
    seeds = [0, 1, 2]
    rmse = {}
    for kind in ("ekf", "ukf"):
        env = gym.make(
            "FTCMecanum-v0", observation="truth", estimator=CoreEstimator(EnvConfig(), 1, kind=kind)
        )
        pp = PurePursuit.for_env(env)
        rmse[kind] = np.array([run_episode(env, pp, seed=s)["rmse_xy"] for s in seeds])
    venv = gym.make_vec(
        "FTCMecanum-v0",
        num_envs=len(seeds),
        vectorization_mode="vector_entry_point",
        observation="truth",
        estimator=lambda config, n: CoreEstimator(config, n, kind="ukf"),
    )
    rows = run_episodes(venv, PurePursuit.for_env(venv), seeds)
    np.testing.assert_array_equal([r["rmse_xy"] for r in rows], rmse["ukf"])
    assert 0.9 < rmse["ukf"].mean() / rmse["ekf"].mean() < 1.05
    assert not np.array_equal(rmse["ukf"], rmse["ekf"])  # the UKF ran, not the EKF


def test_the_measurement_drops_a_partial_fix_and_picks_the_predicted_image() -> None:
    """models.measurement and camera_image, which the numpy UKF and the peers read with."""
    p = np.zeros(1, dtype=PACKET_DTYPE)[0]
    p["encoders"] = [1.0, np.nan, 2.0]
    p["camera"] = [10.0, np.nan, 0.1]
    p["camera_valid"], p["image"] = 1, 1
    z, mask, image, rejected = models.measurement(p, 1)
    assert (mask.tolist(), image, rejected) == ([False] * 3 + [True, False, True], -1, 2)
    p["camera"][1] = 1.0 + 2.0**-30  # not a float32
    z, mask, image, rejected = models.measurement(p, 1, float32=True)
    assert (mask.tolist(), image, rejected) == ([True] * 4 + [False, True], 1, 1)
    assert z[1] == 1.0 and z[3] == 1.0
    config = EnvConfig()
    facing_image_0 = np.array([60.0, 20.0, -math.pi / 2])  # image 0 lies at y = -20 in
    look = (facing_image_0, config.field.images_array, config.camera.half_fov)
    assert models.camera_image(p, True, "true", *look) == 1  # the one the camera saw
    assert models.camera_image(p, True, "predicted", *look) == 0  # in view of x
    assert models.camera_image(p, False, "predicted", *look) == -1  # mode without camera
    p["camera_valid"] = 0
    assert models.camera_image(p, True, "true", *look) == -1
