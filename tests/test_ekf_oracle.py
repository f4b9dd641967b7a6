"""The C filter against the readable one: the paper's EKF written with the numpy oracle.

:class:`OracleFilter` is the paper's filter for one robot, written with the generic EKF
of :mod:`ftc_gym.estimation.ekf` and the model of :mod:`ftc_gym.estimation.models` (f, A,
h, H, Q, R of eq. 25-27, 31-33), in the full 6 states, as :mod:`ftc_gym.estimation.modes`
states each localization mode. The C :class:`PaperEKF` runs the same equations in two
3-state blocks with its own sums. Both filter the same packets of robots of the C
simulator driving about (with readings dropped now and then); mean, covariance,
innovation, NIS and the counts must agree after every step, to rounding.

The options beyond the paper are stated here too: ``prediction="substep"`` (the
prediction in the truth's 1 ms steps, Q of eq. 26 of one sub-step added at each) and the
camera's chi-square ``gate`` (the NIS of the fix alone against the predicted pose, over
``chi2_quantile(gate, 3)``: not fused). The gated configs see outliers: camera fixes
shifted by up to 6 in and 0.3 rad every third step.
"""

from __future__ import annotations

from collections.abc import Iterator

import numpy as np
import pytest
from conftest import driving_actions, drop_readings, simulator

from ftc_gym.config import Camera, EnvConfig, FilterConfig
from ftc_gym.estimation import models
from ftc_gym.estimation.consistency import chi2_quantile
from ftc_gym.estimation.ekf import ExtendedKalmanFilter, ekf_update
from ftc_gym.estimation.modes import MODES
from ftc_gym.estimation.paper_ekf import PaperEKF
from ftc_gym.kinematics import encoder_matrix, wheel_matrix

RTOL = 1e-9  # the two filters' sums differ in order and in the blocks: rounding only

CONFIGS = {
    "paper": lambda: (EnvConfig(), FilterConfig()),
    # the reference code's options: a camera reading every step, gated on the predicted
    # pose, raw heading innovation, A at the predicted heading, its own period
    "reference": lambda: (
        EnvConfig(camera=Camera(report="always")),
        FilterConfig(
            camera_gating="predicted",
            wrap_innovation=False,
            jacobian_at="predicted",
            period=0.0117,
        ),
    ),
    "substep": lambda: (EnvConfig(), FilterConfig(prediction="substep")),
    "gated": lambda: (EnvConfig(), FilterConfig(gate=0.99)),
    "substep_gated": lambda: (EnvConfig(), FilterConfig(prediction="substep", gate=0.99)),
}


class OracleFilter:
    """The paper's EKF for one robot in the localization ``mode``, from its packets."""

    def __init__(
        self, config: EnvConfig, flt: FilterConfig, mode: str, float32: bool = True
    ) -> None:
        self.flt = flt
        self.mode = mode
        self.float32 = float32
        period = flt.period_for(config.timing.control_period)  # s
        # "substep": the truth's own steps within the period
        self.substeps = round(period / config.timing.dt) if flt.prediction == "substep" else 1
        self.substeps = max(1, self.substeps)
        self.dt = period / self.substeps  # s, one sub-step
        # the largest NIS of a camera fix (3 rows) that the gate lets through
        self.gate_threshold = None if flt.gate is None else chi2_quantile(flt.gate, 3)
        self.wheel_matrix = np.ascontiguousarray(wheel_matrix(config.geometry))  # eq. 23
        self.encoder_matrix = np.ascontiguousarray(encoder_matrix(config.geometry))  # eq. 30
        self.images = config.field.images_array  # (K, 4): x1, y1, x2, y2 (in)
        self.half_fov = config.camera.half_fov  # rad
        self.Q = np.zeros((6, 6))
        models.process_covariance(self.dt, flt.position_var_rate, flt.velocity_var, self.Q)
        self.H = np.zeros((6, 6))
        models.measurement_jacobian(self.encoder_matrix, self.H)
        self.ekf = ExtendedKalmanFilter(6, 6, angle_rows=[2] if flt.wrap_innovation else [])
        self.ekf.Q = self.Q

    def reset(self, mean: np.ndarray, cov: np.ndarray) -> None:
        self.ekf.x = np.array(mean, dtype=np.float64)
        self.ekf.P = np.array(cov, dtype=np.float64)

    def fx(self, x: np.ndarray, wheels: np.ndarray) -> np.ndarray:
        """f(x, u) of eq. 25."""
        out = x.copy()
        models.predict_state(out, wheels, self.wheel_matrix, self.dt, np.empty(3))
        return out

    def jacobian(self, x: np.ndarray, _wheels: np.ndarray) -> np.ndarray:
        """A of eq. 27 at x (eq. 17), or at the predicted heading (the reference code's)."""
        A = np.empty((6, 6))
        models.filter_jacobian(x, self.dt, self.flt.jacobian_at, A)
        return A

    def hx(self, x: np.ndarray) -> np.ndarray:
        """h(x) of eq. 31."""
        out = np.empty(6)
        models.measure(x, self.encoder_matrix, out)
        return out

    def step(self, packet: np.void) -> dict:
        """Predict with the packet's wheel speeds (in ``substeps`` sub-steps), gate the
        camera fix, update with the readings as the mode says; returns the step's
        ``rows``, ``fused``, ``rejected`` and ``gated`` counts."""
        ekf = self.ekf
        wheels = np.array(packet["wheels"], dtype=np.float64)
        for _ in range(self.substeps):  # each: A at the state before it, f, A P A^T + Q
            ekf.predict(self.fx, self.jacobian, wheels)
        fuses_camera = self.mode == "model+odometry+camera"
        image = models.camera_image(
            packet, fuses_camera, self.flt.camera_gating, ekf.x, self.images, self.half_fov
        )
        z, mask, image, rejected = models.measurement(packet, image, self.float32)
        gated = image >= 0 and not self.passes_gate(z, image)
        if gated:  # the fix is not fused
            image = -1
            mask[:3] = False
        if self.mode == "odometry":
            if mask[3:].all():
                self.odometry_velocity(z)
        elif self.mode != "model" and mask.any():
            ekf.R = self.measurement_covariance(z, image)
            ekf.update(z, self.measurement_jacobian, self.hx, mask=mask)
        rows = int(mask.sum()) if self.mode not in ("model", "odometry") else 0
        fused = int(image >= 0 and rows > 3)
        return {"rows": rows, "fused": fused, "rejected": rejected, "gated": int(gated)}

    def passes_gate(self, z: np.ndarray, image: int) -> bool:
        """Whether the camera fix z[:3] of ``image`` passes the gate: the NIS of an update
        with the fix alone (H the identity on the pose, R's camera rows of eq. 32) at most
        the chi-square quantile of 3 rows. Always without a gate; never when S is not
        positive definite."""
        if self.gate_threshold is None:
            return True
        R = self.measurement_covariance(z, image)[:3, :3]
        x, P = self.ekf.x[:3], self.ekf.P[:3, :3]
        angle = np.array([False, False, self.flt.wrap_innovation])
        try:
            nis = ekf_update(x, P, z[:3], x, np.eye(3), R, angle=angle).nis
        except np.linalg.LinAlgError:
            return False
        return nis <= self.gate_threshold

    def measurement_jacobian(self, _x: np.ndarray) -> np.ndarray:
        """H of eq. 33 (constant)."""
        return self.H

    def measurement_covariance(self, z: np.ndarray, image: int) -> np.ndarray:
        """R of eq. 32: the camera rows with d the predicted pose's distance to the
        image's centre (in), the encoder rows from the readings."""
        return models.filter_measurement_covariance(z, self.ekf.x, image, self.images, self.flt)

    def odometry_velocity(self, z: np.ndarray) -> None:
        """Mode odometry: the limit of an uninformative velocity prediction (Q's velocity
        variance -> infinity), v = E^-1 z_enc, P_vv = E^-1 R_enc E^-T, no cross-covariance."""
        e_inv = np.linalg.inv(self.encoder_matrix)
        r_enc = self.measurement_covariance(z, -1)[3:, 3:]
        models.odometry_velocity(z, e_inv, r_enc, self.ekf.x, self.ekf.P)


def drive(
    cfg: str,
    mode: str,
    steps: int,
    float32: bool = True,
    oracle_flt: FilterConfig | None = None,
    oracle: type[OracleFilter] = OracleFilter,
) -> Iterator[tuple[np.ndarray, list]]:
    """Yield, after each step, the C filter's ``ekf`` array and the ``oracle`` filters
    (on ``oracle_flt``, default the C filter's) with their step's counts: 12 robots
    driving about, readings dropped now and then."""
    config, flt = CONFIGS[cfg]()
    n = 12
    sim = simulator(config, n, len(cfg) + 7 * len(mode))
    c_filter = PaperEKF(config, n, mode, flt, readings_float32=float32)
    cov0 = c_filter.initial_covariance(n)
    c_filter.reset(np.arange(n), sim.robots["state"], cov0)
    oracles = [oracle(config, oracle_flt or flt, mode, float32) for _ in range(n)]
    for i, o in enumerate(oracles):
        o.reset(sim.robots["state"][i], cov0[i])
    for k in range(steps):
        sim.step(driving_actions(k, n))
        p = sim.packets
        drop_readings(p, k)  # one or two encoders, a partial camera fix
        if flt.gate is not None and k % 3 == 1:  # outliers, of all sizes, for the gate
            p["camera"][:, 0] += 1.5 * (k % 9) - 6.0  # in
            p["camera"][:, 2] += 0.1 * (k % 7) - 0.3  # rad
        c_filter.step(p)
        yield c_filter.ekf, [(o, o.step(p[i])) for i, o in enumerate(oracles)]


def close(name: str, got: np.ndarray, want: np.ndarray) -> float:
    """Assert ``got`` equals ``want`` to RTOL relative to ``want``'s largest entry (at
    least 1); returns the difference in those units."""
    scale = max(1.0, float(np.abs(want).max(initial=0.0)))
    np.testing.assert_allclose(got, want, rtol=RTOL, atol=RTOL * scale, err_msg=name)
    return float(np.abs(got - want).max(initial=0.0)) / scale


def compare(ekf: np.ndarray, oracles: list) -> float:
    """Assert the C filter's outputs equal the oracles' (the innovation over the rows
    used, compacted: camera rows, then encoder rows); returns the largest difference of
    mean and covariance relative to their scale."""
    worst = 0.0
    for i, (o, counts) in enumerate(oracles):
        e = ekf[i]
        worst = max(worst, close("mean", e["mean"], o.ekf.x), close("cov", e["cov"], o.ekf.P))
        for name in ("rows", "fused", "rejected", "gated"):
            assert e[name] == counts[name], (i, name)
        k = counts["rows"]
        if k:  # the modes with an update
            close("innovation", e["innovation"][:k], o.ekf.y)
            close("innovation_cov", e["innovation_cov"][:k, :k], o.ekf.S)
            close("nis", e["nis"], o.ekf.nis)
    return worst


@pytest.mark.parametrize("mode", MODES)
@pytest.mark.parametrize("cfg", sorted(CONFIGS))
def test_c_filter_equals_the_oracle(cfg: str, mode: str) -> None:
    fused = gated = 0
    rows: set[int] = set()
    for ekf, oracles in drive(cfg, mode, 300):
        compare(ekf, oracles)
        fused += int(ekf["fused"].sum())
        gated += int(ekf["gated"].sum())
        rows.update(ekf["rows"].tolist())
    # the gate had fixes to reject (the outliers), and let most through
    camera = mode == "model+odometry+camera"
    assert (gated > 50) == (camera and CONFIGS[cfg]()[1].gate is not None)
    assert gated <= fused / 5
    # the run exercised what it compares: updates with 1, 2 and 3 encoder rows, and with
    # a camera fix besides
    assert (fused > 100) == (mode == "model+odometry+camera")
    if mode == "model+odometry+camera":
        assert rows >= {1, 2, 3, 4, 5, 6}
    elif mode == "model+odometry":
        assert rows == {1, 2, 3}
    else:
        assert rows == {0}


def test_c_filter_equals_the_oracle_with_float64_readings() -> None:
    for ekf, oracles in drive("paper", "model+odometry+camera", 200, float32=False):
        compare(ekf, oracles)


class SignFlippedA(OracleFilter):
    """The oracle with a sign of eq. 27 wrong: dx/dtheta."""

    def jacobian(self, x: np.ndarray, wheels: np.ndarray) -> np.ndarray:
        A = super().jacobian(x, wheels)
        A[0, 2] = -A[0, 2]
        return A


class SignFlippedH(OracleFilter):
    """The oracle with a sign of eq. 33 wrong: the left encoder's -W."""

    def measurement_jacobian(self, x: np.ndarray) -> np.ndarray:
        H = super().measurement_jacobian(x).copy()
        H[3, 5] = -H[3, 5]
        return H


@pytest.mark.parametrize(
    "change",
    [
        {"velocity_var": 0.45 * (1 + 1e-6)},  # one Q entry of eq. 26
        {"position_var_rate": 0.002 * (1 + 1e-6)},
        {"camera_slope": 0.001 * (1 + 1e-6)},  # R of eq. 32
        {"encoder_floor": 0.001 * (1 + 1e-6)},
        {"wrap_innovation": False},
        {"jacobian_at": "predicted"},  # A's heading
        SignFlippedA,
        SignFlippedH,
    ],
)
def test_the_comparison_catches_a_small_model_difference(change: dict | type) -> None:
    """An oracle with one constant of the model off by 1e-6, a sign wrong or an option
    flipped is told apart from the C filter within 100 steps: the test above is not
    vacuous."""
    kw = {"oracle": change} if isinstance(change, type) else {"oracle_flt": FilterConfig(**change)}
    with pytest.raises(AssertionError):
        for ekf, oracles in drive("paper", "model+odometry+camera", 100, **kw):
            compare(ekf, oracles)


@pytest.mark.parametrize(
    ("cfg", "change"),
    [
        ("substep", {"prediction": "paper"}),  # one step of 10 ms instead of ten of 1 ms
        ("gated", {"gate": None}),
        ("gated", {"gate": 0.9}),  # the threshold of another quantile
        ("substep_gated", {"prediction": "substep", "gate": 0.99, "wrap_innovation": False}),
        ("substep_gated", {"gate": 0.99}),
    ],
)
def test_the_comparison_catches_a_different_prediction_or_gate(cfg: str, change: dict) -> None:
    """An oracle with the sub-steps or the gate's threshold other than the C filter's is
    told apart within 100 steps: the sub-stepped and gated configs above are not
    vacuous."""
    with pytest.raises(AssertionError):
        for ekf, oracles in drive(
            cfg, "model+odometry+camera", 100, oracle_flt=FilterConfig(**change)
        ):
            compare(ekf, oracles)
