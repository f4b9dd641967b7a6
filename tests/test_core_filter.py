"""The C core's estimation, scoring and feature layers, bit for bit as the numba filter.

The C simulator drives N robots; each control step the C :class:`Localization` (the
:class:`PaperEKF` estimator and the C scoring and features) filters their packets (wheel
speeds, encoder readings, camera fix and image index) against their true states. Mean,
covariance, innovation and its covariance, NIS, NEES, errors, accumulators, flags, the
observation (and its progress tracker) and the end-of-episode
:func:`ftc_gym.estimation.metrics.summarize_batch` metrics must be bit-identical to what
the numba filter that preceded the C one computed on the same packets.
The numba kernels are gone: their results are SHA-256 digests in
``tests/golden/core.json``, recorded while every bit-for-bit comparison with them held
(``tests/_digest.py``), and each test case checks the digest of the same C arrays, raw
bytes, no tolerance.
"""

from __future__ import annotations

import numpy as np
import pytest
from _digest import (
    ADDED_METRICS,
    RECORDED_ACCUMULATORS,
    Digest,
    random_start,
    recorded_fields,
    sampled,
)
from conftest import assert_bits_equal, driving_actions
from test_core import DTYPES

from ftc_gym import _ftc_core
from ftc_gym.config import Camera, EnvConfig, FilterConfig, make_config
from ftc_gym.core import (
    EKF_DTYPE,
    FEATURE_PARAMS_DTYPE,
    FEATURES_DTYPE,
    FILTER_PARAMS_DTYPE,
    PACKET_DTYPE,
    SCORE_DTYPE,
    CoreFilterModel,
    CoreSimulator,
    score_accumulators,
)
from ftc_gym.estimation.base import NonFiniteEstimate
from ftc_gym.estimation.localization import Localization
from ftc_gym.estimation.metrics import summarize_batch
from ftc_gym.estimation.modes import MODES
from ftc_gym.estimation.paper_ekf import PaperEKF
from ftc_gym.kinematics import encoder_matrix, wheel_matrix
from ftc_gym.observations import observation_bounds

ENVS = {
    "accuracy": lambda: EnvConfig(),
    "freight_frenzy_cycle": lambda: make_config(field="freight_frenzy", path="cycle"),
    # the reference code's options: a camera reading every step, gated on the predicted
    # pose, raw heading innovation, A at the predicted heading, P0 = 0, its own period
    "reference": lambda: EnvConfig(camera=Camera(report="always")),
}
FILTERS = {
    "accuracy": lambda: FilterConfig(),
    "freight_frenzy_cycle": lambda: FilterConfig(),
    "reference": lambda: FilterConfig(
        camera_gating="predicted",
        wrap_innovation=False,
        jacobian_at="predicted",
        initial_variance=(0.0,) * 6,
        period=0.0117,
    ),
}


EKF_FIELDS = (
    "mean",
    "cov",
    "innovation",
    "innovation_cov",
    "nis",
    "rows",
    "fused",
    "rejected",
    "bad",
)


class FilterRun:
    """N robots of the C simulator, filtered by the C core (as the numba comparison ran)."""

    def __init__(
        self, cfg: str, mode: str, truth_obs: bool, n: int, seed: int, float32: bool = True
    ) -> None:
        self.config = ENVS[cfg]()
        flt = FILTERS[cfg]()
        self.n = n
        self.sim = CoreSimulator(self.config, n)
        self.model = CoreFilterModel.from_config(self.config, flt, mode, truth_obs, float32)
        est = PaperEKF(self.config, n, mode, flt, readings_float32=float32)
        self.loc = Localization(self.sim, flt, mode, truth_obs, est)
        self.rng = np.random.default_rng(seed)
        self.start(np.ones(n, dtype=np.bool_))

    def start(self, select: np.ndarray) -> None:
        """Random starts where ``select`` (a quarter at the path's start, a quarter at its
        end, the rest anywhere, moving), sensed, the filter reset at the true state."""
        for i in np.flatnonzero(select):
            state, progress = random_start(int(i), self.config, self.rng)
            self.sim.start_robot(int(i), state, progress, self.rng)
        self.sim.reset(select)
        self.loc.reset(select)

    def filter_step(self) -> int:
        """The filter on the current packets; the first bad robot it reports (or -1)."""
        try:
            self.loc.step()
        except NonFiniteEstimate as e:
            return e.robot
        return -1

    def record(self, digest: Digest, sample: bool) -> None:
        """The C outputs, into ``digest``."""
        e, s, ft = self.loc.ekf, self.loc.score, self.loc.features
        for name in EKF_FIELDS:
            digest.add(name, e[name], sample)
        digest.add("error", s["error"], sample)
        digest.add("nees", s["nees"], sample)
        digest.add("accumulators", score_accumulators(s)[:, :RECORDED_ACCUMULATORS], sample)
        digest.add("obs progress", ft["progress"], sample)
        digest.add("observation", ft["obs"], sample)

    def summaries(self) -> dict:
        """summarize_batch of the C scores."""
        s = self.loc.score
        return summarize_batch(score_accumulators(s), s["error"])


# --- layout and packing ---------------------------------------------------------------


def test_filter_dtypes_are_the_compiled_layout() -> None:
    """The new structs are in the layout test of test_core (DTYPES) with these dtypes."""
    for name, dt in (
        ("ftc_filter_params", FILTER_PARAMS_DTYPE),
        ("ftc_ekf", EKF_DTYPE),
        ("ftc_score", SCORE_DTYPE),
        ("ftc_feature_params", FEATURE_PARAMS_DTYPE),
        ("ftc_features", FEATURES_DTYPE),
    ):
        assert DTYPES[name] == dt


@pytest.mark.parametrize("cfg", sorted(ENVS))
def test_filter_params_match_the_packed_model(cfg: str, request: pytest.FixtureRequest) -> None:
    env, flt = ENVS[cfg](), FILTERS[cfg]()
    m = CoreFilterModel.from_config(env, flt, "model+odometry+camera")
    p, t = m.filter_params, m.feature_params
    check_filter_params_against_config(m, env, flt)
    digest = Digest()
    digest.add("filter_params", p)  # the packed structs, byte for byte
    digest.add("feature_params", t)
    digest.check(request)
    assert p["mode"] == 3 and p["gate_predicted"] == (flt.camera_gating == "predicted")


def check_filter_params_against_config(
    m: CoreFilterModel, env: EnvConfig, flt: FilterConfig
) -> None:
    """The packed values that are the configs' numbers, or eq. 26 / 33 of them."""
    p, t = m.filter_params, m.feature_params
    dt = flt.period_for(env.timing.control_period)
    assert p["dt"] == dt
    q = np.diag([flt.position_var_rate * dt] * 3 + [flt.velocity_var] * 3)  # eq. 26
    assert_bits_equal(p["process_cov"], q, "Q")
    e = encoder_matrix(env.geometry)  # eq. 30
    h = np.zeros((6, 6))
    h[:3, :3] = np.eye(3)
    h[3:, 3:] = e  # eq. 33
    assert_bits_equal(p["measurement_jacobian"], h, "H")
    assert_bits_equal(p["encoder_matrix"], e, "E")
    assert_bits_equal(p["encoder_inverse"], np.linalg.inv(e), "E^-1")
    assert_bits_equal(p["wheel_matrix"], wheel_matrix(env.geometry), "wheel matrix")
    assert_bits_equal(p["initial_variance"], flt.initial_variance, "P0")
    for name in ("encoder_slope", "encoder_floor", "camera_slope", "camera_floor"):
        assert p[name] == getattr(flt, name), name
    assert p["half_fov"] == env.camera.half_fov
    assert p["wrap_innovation"] == flt.wrap_innovation
    assert p["jacobian_predicted"] == (flt.jacobian_at == "predicted")
    lo, hi = observation_bounds(env)
    assert_bits_equal(t["obs_lo"], lo, "obs lo")
    assert_bits_equal(t["obs_hi"], hi, "obs hi")
    assert t["lookahead"] == flt.lookahead and t["path_length"] == env.path.length
    assert t["progress_window"] == env.progress_window


def test_binding_names_the_bad_parameter() -> None:

    run = FilterRun("accuracy", "model", False, 2, 0)
    m, sim, loc = run.model, run.sim, run.loc
    bad_fp = m.filter_params.copy()
    bad_fp["mode"] = 7
    with pytest.raises(ValueError, match="filter_params.mode"):
        _ftc_core.Filter(bad_fp, m.images, sim.packets, loc.ekf)
    with pytest.raises(TypeError, match="ekf must have the dtype"):
        _ftc_core.Filter(m.filter_params, m.images, sim.packets, np.zeros(2, dtype=SCORE_DTYPE))
    with pytest.raises(ValueError, match="ekf must have shape"):
        _ftc_core.Filter(m.filter_params, m.images, sim.packets, np.zeros(3, dtype=EKF_DTYPE))
    args = [m.feature_params, m.path, loc.ekf, sim.robots, loc.score, loc.features]
    with pytest.raises(ValueError, match="score must have shape"):
        _ftc_core.Assessor(*args[:4], np.zeros(3, dtype=SCORE_DTYPE), args[5])
    with pytest.raises(ValueError, match="cov0 must have shape"):
        loc.estimator._filter.reset(np.arange(2), np.zeros((2, 6)), np.zeros((2, 6)))
    with pytest.raises(ValueError, match=r"rows must lie in \[0, 2\)"):
        loc.estimator._filter.reset(np.array([2]), np.zeros((1, 6)), np.zeros((1, 6, 6)))
    with pytest.raises(TypeError, match="rows must be a 1-D numpy int64"):
        loc._assess.reset(np.ones(2, np.bool_), np.zeros(2))


# --- THE test: batches of robots, every mode and option, bit for bit --------------------


@pytest.mark.parametrize("workload", ["random", "driving"])
@pytest.mark.parametrize("observation", ["estimate", "truth"])
@pytest.mark.parametrize("mode", MODES)
@pytest.mark.parametrize("cfg", sorted(ENVS))
def test_filter_bit_identical_to_localize_step(
    cfg: str, mode: str, observation: str, workload: str, request: pytest.FixtureRequest
) -> None:
    n, steps = 64, 300
    run = FilterRun(cfg, mode, observation == "truth", n, seed=len(cfg) + len(mode))
    digest = Digest()
    run.record(digest, True)
    act_rng = np.random.default_rng(7)
    fused = rejected = 0
    for k in range(steps):
        a = act_rng.uniform(-1.3, 1.3, (n, 4)) if workload == "random" else driving_actions(k, n)
        run.sim.step(a)
        if k % 37 == 5:  # a dropped reading: the filter must skip these rows
            p = run.sim.packets
            p["encoders"][k % n, k % 3] = np.nan
            p["camera"][(k + 1) % n, k % 3] = np.nan
            p["camera_valid"][(k + 1) % n] = 1
            p["image"][(k + 1) % n] = 0
        assert run.filter_step() == -1, f"step {k}"
        run.record(digest, sampled(k, steps))
        fused += int(run.loc.ekf["fused"].sum())
        rejected += int(run.loc.ekf["rejected"].sum())
        if k == steps // 2:  # re-start a third of the robots, as autoreset does
            sel = np.arange(n) % 3 == 0
            run.start(sel)
            run.record(digest, True)
    summary = run.summaries()
    for key in sorted(set(summary) - ADDED_METRICS):
        digest.add(f"summary {key}", summary[key])
    # the run exercised what it compares
    assert (fused > 100) == (mode == "model+odometry+camera")
    assert rejected > 0
    assert np.all(np.isfinite(run.loc.score["nees"]))
    digest.check(request)


@pytest.mark.parametrize("cfg", ["accuracy", "reference"])
def test_filter_bit_identical_with_float64_readings(
    cfg: str, request: pytest.FixtureRequest
) -> None:
    """The packet's float64 readings as they are (``readings_float32=False``)."""
    n, steps = 32, 200
    run = FilterRun(cfg, "model+odometry+camera", False, n, seed=3, float32=False)
    act_rng = np.random.default_rng(8)
    digest = Digest()
    for k in range(steps):
        run.sim.step(act_rng.uniform(-1.3, 1.3, (n, 4)))
        assert run.filter_step() == -1
        run.record(digest, sampled(k, steps))
    digest.check(request)


def test_non_finite_estimate_is_reported_alike(request: pytest.FixtureRequest) -> None:
    """An infinite wheel speed in a packet makes the estimate non-finite: the filter names
    the first such robot and leaves the rows behind (skipping their score and features)
    as the numba filter did."""
    n = 8
    run = FilterRun("accuracy", "model+odometry+camera", False, n, seed=4)
    for k in range(5):
        run.sim.step(driving_actions(k, n))
        assert run.filter_step() == -1
    run.sim.step(driving_actions(5, n))
    run.sim.packets["wheels"][[3, 6], 1] = np.inf
    assert run.filter_step() == 3
    digest = Digest()
    run.record(digest, True)
    assert run.loc.ekf["bad"].tolist() == [0, 0, 0, 1, 0, 0, 1, 0]
    sel = np.zeros(n, dtype=np.bool_)
    sel[[3, 6]] = True
    run.start(sel)
    run.sim.step(driving_actions(6, n))
    assert run.filter_step() == -1
    run.record(digest, True)
    digest.check(request)


def test_filter_updates_with_covariances_not_positive_definite(
    request: pytest.FixtureRequest,
) -> None:
    """Both blocks updated with all their rows (a camera fix and three encoders: the update
    that does the two blocks together), from random states and covariances of which a
    fifth are not positive definite in the pose block (the prediction replaces the
    velocity block's with Q): every field of every filter pinned over 5 steps (recorded
    from the build that updated the blocks one after the other), the failures flagged."""
    m = CoreFilterModel.from_config(EnvConfig(), FilterConfig(), "model+odometry+camera")
    n = 400
    rng = np.random.default_rng(5)
    ekf = np.zeros(n, dtype=EKF_DTYPE)
    pk = np.zeros(n, dtype=PACKET_DTYPE)
    ekf["mean"] = rng.normal(0, 20, (n, 6))
    a = rng.normal(0, 1, (n, 6, 6))
    cov = a @ a.transpose(0, 2, 1) * rng.exponential(1, (n, 1, 1))
    cov[:, :3, 3:] = 0.0  # block diagonal, as the filter keeps it
    cov[:, 3:, :3] = 0.0
    cam_bad = rng.random(n) < 0.2
    cov[cam_bad, 0, 0] = -10.0 * rng.random(int(cam_bad.sum()))
    ekf["cov"] = cov
    pk["wheels"] = rng.normal(0, 10, (n, 4))
    pk["camera_valid"] = 1
    pk["image"] = rng.integers(0, m.images.shape[0], n)
    flt = _ftc_core.Filter(m.filter_params, m.images, pk, ekf)
    digest = Digest()
    raised: list[int] = []  # the robot each NonFiniteEstimate names
    for k in range(5):
        pk["encoders"] = rng.normal(0, 20, (n, 3))
        pk["camera"] = rng.normal(0, 30, (n, 3))
        try:  # every robot is stepped even so
            flt.step()
        except NonFiniteEstimate as e:
            raised.append(e.robot)
        recorded = np.ascontiguousarray(recorded_fields(ekf))
        digest.add("ekf", recorded.view(np.uint8).reshape(n, -1), sample=False)
        digest.add("mean", ekf["mean"], sample=k == 4)
    bad = ekf["bad"] > 0
    assert bad[cam_bad].mean() > 0.5 and not bad[~cam_bad].any()
    assert raised and all(bad[r] for r in raised)
    digest.check(request)
