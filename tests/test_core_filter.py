"""The C core's estimation, scoring and feature layers against the numba filter.

The phase-1 C simulator drives N robots; each control step both the numba
:func:`ftc_gym.estimation.localizer.localize_step` and the C :class:`CoreLocalizer` are
fed the same packets (wheel speeds, encoder readings, camera fix and image index) and the
same true states. Mean, covariance, innovation and its covariance, NIS, NEES, errors,
accumulators, flags, the observation (and its progress tracker) and the end-of-episode
:func:`ftc_gym.estimation.metrics.summarize_batch` metrics must agree bit for bit (raw
float64 bits, no tolerance).
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from _digest import Digest, sampled
from test_core import DTYPES, assert_bits_equal, driving_actions

from ftc_gym.config import Camera, EnvConfig, FilterConfig, make_config
from ftc_gym.core import (
    EKF_DTYPE,
    FEATURE_PARAMS_DTYPE,
    FEATURES_DTYPE,
    FILTER_PARAMS_DTYPE,
    SCORE_DTYPE,
    CoreFilterModel,
    CoreSimulator,
    score_accumulators,
)
from ftc_gym.estimation.base import NonFiniteEstimate
from ftc_gym.estimation.localization import Localization
from ftc_gym.estimation.localizer import (
    F_ACC,
    F_BAD,
    F_ERR,
    F_FUSED,
    F_NEES,
    F_NIS,
    F_P,
    F_PROG,
    F_REJECT,
    F_ROWS,
    F_S,
    F_X,
    F_Y,
    FW_DIM,
    O_EINV,
    O_HM,
    O_OBS_HI,
    O_OBS_LO,
    O_QM,
    OBS_DIM,
    FilterModel,
    localize_reset,
    localize_step,
    observation_bounds,
)
from ftc_gym.estimation.metrics import ACC_DIM, summarize_batch
from ftc_gym.estimation.modes import MODES
from ftc_gym.estimation.paper_ekf import PaperEKF
from ftc_gym.kinematics import encoder_matrix, wheel_matrix
from ftc_gym.state import STATE_DIM, S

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
    "reference": lambda: FilterConfig(camera_gating="predicted", wrap_innovation=False,
                                      jacobian_at="predicted", initial_variance=(0.0,) * 6,
                                      period=0.0117),  # fmt: skip
}


EKF_FIELDS = ("mean", "cov", "innovation", "innovation_cov", "nis", "rows", "fused", "rejected",
              "bad")  # fmt: skip


class FilterPair:
    """N robots of the C simulator, filtered by numba and by the C core side by side."""

    def __init__(self, cfg: str, mode: str, truth_obs: bool, n: int, seed: int,
                 float32: bool = True) -> None:  # fmt: skip
        self.config = ENVS[cfg]()
        flt = FILTERS[cfg]()
        self.n = n
        self.float32 = float32
        self.sim = CoreSimulator(self.config, n)
        self.fm = FilterModel.from_config(self.config, flt, mode, truth_obs).packed
        self.model = CoreFilterModel.from_config(self.config, flt, mode, truth_obs, float32)
        est = PaperEKF(self.config, n, mode, flt, readings_float32=float32)
        self.loc = Localization(self.sim, flt, mode, truth_obs, est)
        self.fw = np.zeros((n, FW_DIM))
        self.obs = np.zeros((n, OBS_DIM))
        self.rng = np.random.default_rng(seed)
        self.start(np.ones(n, dtype=np.bool_))

    def start(self, select: np.ndarray) -> None:
        """Random starts where ``select`` (a quarter at the path's start, a quarter at its
        end, the rest anywhere, moving), sensed, both filters reset at the true state."""
        c, rng = self.config, self.rng
        f, path = c.field, c.path
        for i in np.flatnonzero(select):
            state = np.zeros(STATE_DIM)
            if i % 4 == 0:
                state[[S.X, S.Y, S.THETA]] = path.start
                progress = 0.0
            elif i % 4 == 1:
                state[[S.X, S.Y]] = path.end
                state[S.THETA] = rng.uniform(-math.pi, math.pi)
                progress = path.length
            else:
                state[S.X] = rng.uniform(f.xmin, f.xmax)
                state[S.Y] = rng.uniform(f.ymin, f.ymax)
                state[S.THETA] = rng.uniform(-math.pi, math.pi)
                state[[S.XDOT, S.YDOT, S.THETADOT]] = rng.normal(0, 5, 3)
                progress = rng.uniform(0, path.length)
            self.sim.start_robot(int(i), state, progress, rng)
            localize_reset(self.fw, int(i), state.copy(), self.fm, self.obs, progress)
        self.sim.reset(select)
        self.loc.reset(select)

    def filter_step(self) -> tuple[int, int]:
        """Both filters on the current packets; their returned first bad robots."""
        p = self.sim.packets
        raw = np.concatenate([p["encoders"], p["camera"], p["camera_valid"][:, None]], axis=1)
        raw = raw.astype(np.float32 if self.float32 else np.float64)
        bad = localize_step(self.fw, np.ascontiguousarray(p["wheels"]).reshape(-1),
                            raw.reshape(-1), np.ascontiguousarray(p["image"]),
                            np.ascontiguousarray(self.sim.robots["state"]).reshape(-1),
                            self.fm, self.obs, 1)  # fmt: skip
        try:
            self.loc.step()
        except NonFiniteEstimate as e:
            return bad, e.robot
        return bad, -1

    def record(self, digest: Digest, sample: bool) -> None:
        """The C outputs that are compared with numba, into ``digest``."""
        e, s, ft = self.loc.ekf, self.loc.score, self.loc.features
        for name in EKF_FIELDS:
            digest.add(name, e[name], sample)
        digest.add("error", s["error"], sample)
        digest.add("nees", s["nees"], sample)
        digest.add("accumulators", score_accumulators(s), sample)
        digest.add("obs progress", ft["progress"], sample)
        digest.add("observation", ft["obs"], sample)

    def compare(self, what: str, rows: np.ndarray | None = None) -> None:
        """Every output bit for bit (``rows``: only these robots)."""
        sel = np.ones(self.n, dtype=np.bool_) if rows is None else rows
        fw, e, s, ft = self.fw[sel], self.loc.ekf[sel], self.loc.score[sel], self.loc.features
        assert_bits_equal(e["mean"], fw[:, F_X : F_X + 6], f"{what}: mean")
        assert_bits_equal(e["cov"].reshape(-1, 36), fw[:, F_P : F_P + 36], f"{what}: cov")
        assert_bits_equal(e["innovation"], fw[:, F_Y : F_Y + 6], f"{what}: innovation")
        assert_bits_equal(e["innovation_cov"].reshape(-1, 36), fw[:, F_S : F_S + 36],
                          f"{what}: innovation cov")  # fmt: skip
        assert_bits_equal(e["nis"], fw[:, F_NIS], f"{what}: nis")
        for name, col in (("rows", F_ROWS), ("fused", F_FUSED), ("rejected", F_REJECT),
                          ("bad", F_BAD)):  # fmt: skip
            assert_bits_equal(e[name], fw[:, col], f"{what}: {name}")
        assert_bits_equal(s["error"], fw[:, F_ERR : F_ERR + 6], f"{what}: error")
        assert_bits_equal(s["nees"], fw[:, F_NEES], f"{what}: nees")
        assert_bits_equal(score_accumulators(s), fw[:, F_ACC : F_ACC + ACC_DIM],
                          f"{what}: accumulators")  # fmt: skip
        assert_bits_equal(ft["progress"][sel], fw[:, F_PROG], f"{what}: obs progress")
        assert_bits_equal(ft["obs"][sel], self.obs[sel], f"{what}: observation")

    def summaries(self) -> tuple[dict, dict]:
        """summarize_batch of the C scores and of the numba accumulators."""
        s = self.loc.score
        c = summarize_batch(score_accumulators(s), s["error"])
        ref = summarize_batch(self.fw[:, F_ACC : F_ACC + ACC_DIM], self.fw[:, F_ERR : F_ERR + 6])
        return c, ref


# --- layout and packing ---------------------------------------------------------------


def test_filter_dtypes_are_the_compiled_layout() -> None:
    """The new structs are in the layout test of test_core (DTYPES) with these dtypes."""
    for name, dt in (("ftc_filter_params", FILTER_PARAMS_DTYPE), ("ftc_ekf", EKF_DTYPE),
                     ("ftc_score", SCORE_DTYPE), ("ftc_feature_params", FEATURE_PARAMS_DTYPE),
                     ("ftc_features", FEATURES_DTYPE)):  # fmt: skip
        assert DTYPES[name] == dt


@pytest.mark.parametrize("cfg", sorted(ENVS))
def test_filter_params_match_the_packed_model(cfg: str, request: pytest.FixtureRequest) -> None:
    env, flt = ENVS[cfg](), FILTERS[cfg]()
    fm = FilterModel.from_config(env, flt, "model+odometry+camera").packed
    m = CoreFilterModel.from_config(env, flt, "model+odometry+camera")
    p, t = m.filter_params, m.feature_params
    check_filter_params_against_config(m, env, flt)
    digest = Digest()
    digest.add("filter_params", p)  # the packed structs, byte for byte
    digest.add("feature_params", t)
    digest.check(request)
    assert_bits_equal(p["process_cov"].ravel(), fm[O_QM : O_QM + 36], "Q")
    assert_bits_equal(p["measurement_jacobian"].ravel(), fm[O_HM : O_HM + 36], "H")
    assert_bits_equal(p["encoder_inverse"].ravel(), fm[O_EINV : O_EINV + 9], "E^-1")
    assert_bits_equal(t["obs_lo"], fm[O_OBS_LO : O_OBS_LO + OBS_DIM], "obs lo")
    assert_bits_equal(t["obs_hi"], fm[O_OBS_HI : O_OBS_HI + OBS_DIM], "obs hi")
    assert p["mode"] == 3 and p["gate_predicted"] == (flt.camera_gating == "predicted")


def check_filter_params_against_config(m: CoreFilterModel, env: EnvConfig,
                                       flt: FilterConfig) -> None:  # fmt: skip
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
    from ftc_gym import _ftc_core

    pair = FilterPair("accuracy", "model", False, 2, 0)
    m, sim, loc = pair.model, pair.sim, pair.loc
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
def test_filter_bit_identical_to_localize_step(cfg: str, mode: str, observation: str,
                                               workload: str,
                                               request: pytest.FixtureRequest) -> None:  # fmt: skip
    n, steps = 64, 300
    pair = FilterPair(cfg, mode, observation == "truth", n, seed=len(cfg) + len(mode))
    digest = Digest()
    pair.compare("reset")
    pair.record(digest, True)
    act_rng = np.random.default_rng(7)
    fused = rejected = 0
    for k in range(steps):
        a = act_rng.uniform(-1.3, 1.3, (n, 4)) if workload == "random" else driving_actions(k, n)
        pair.sim.step(a)
        if k % 37 == 5:  # a dropped reading: both filters must skip the same rows
            p = pair.sim.packets
            p["encoders"][k % n, k % 3] = np.nan
            p["camera"][(k + 1) % n, k % 3] = np.nan
            p["camera_valid"][(k + 1) % n] = 1
            p["image"][(k + 1) % n] = 0
        bad, bad_c = pair.filter_step()
        assert bad == bad_c == -1, f"step {k}"
        pair.compare(f"step {k}")
        pair.record(digest, sampled(k, steps))
        fused += int(pair.loc.ekf["fused"].sum())
        rejected += int(pair.loc.ekf["rejected"].sum())
        if k == steps // 2:  # re-start a third of the robots, as autoreset does
            sel = np.arange(n) % 3 == 0
            pair.start(sel)
            pair.compare(f"restart at step {k}")
            pair.record(digest, True)
    c, ref = pair.summaries()
    for key in sorted(c):
        digest.add(f"summary {key}", c[key])
    assert c.keys() == ref.keys()
    for key in ref:
        if ref[key].dtype.kind == "f":
            assert_bits_equal(c[key], ref[key], f"summary {key}")
        else:
            assert np.array_equal(c[key], ref[key]), key
    # the run exercised what it compares
    assert (fused > 100) == (mode == "model+odometry+camera")
    assert rejected > 0
    assert np.all(np.isfinite(pair.loc.score["nees"]))
    digest.check(request)


@pytest.mark.parametrize("cfg", ["accuracy", "reference"])
def test_filter_bit_identical_with_float64_readings(
    cfg: str, request: pytest.FixtureRequest
) -> None:
    """The packet's float64 readings as they are (``readings_float32=False``)."""
    n, steps = 32, 200
    pair = FilterPair(cfg, "model+odometry+camera", False, n, seed=3, float32=False)
    act_rng = np.random.default_rng(8)
    digest = Digest()
    for k in range(steps):
        pair.sim.step(act_rng.uniform(-1.3, 1.3, (n, 4)))
        assert pair.filter_step() == (-1, -1)
        pair.compare(f"step {k}")
        pair.record(digest, sampled(k, steps))
    digest.check(request)


def test_non_finite_estimate_is_reported_alike(request: pytest.FixtureRequest) -> None:
    """An infinite wheel speed in a packet makes the estimate non-finite: both filters name
    the same first robot, leave the same row behind and skip its score and features."""
    n = 8
    pair = FilterPair("accuracy", "model+odometry+camera", False, n, seed=4)
    for k in range(5):
        pair.sim.step(driving_actions(k, n))
        assert pair.filter_step() == (-1, -1)
    pair.sim.step(driving_actions(5, n))
    pair.sim.packets["wheels"][[3, 6], 1] = np.inf
    assert pair.filter_step() == (3, 3)
    pair.compare("bad step")
    digest = Digest()
    pair.record(digest, True)
    assert pair.loc.ekf["bad"].tolist() == [0, 0, 0, 1, 0, 0, 1, 0]
    sel = np.zeros(n, dtype=np.bool_)
    sel[[3, 6]] = True
    pair.start(sel)
    pair.sim.step(driving_actions(6, n))
    assert pair.filter_step() == (-1, -1)
    pair.compare("after the restart")
    pair.record(digest, True)
    digest.check(request)
