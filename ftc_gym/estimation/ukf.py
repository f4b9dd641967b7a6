"""The unscented Kalman filter with the paper's model, in plain numpy, for one robot.

The readable statement of the filter the C core runs (``ftc_gym/_core/ukf.c``,
``CoreEstimator(kind="ukf")``): ``tests/test_ukf.py`` runs both on the same packets and
checks that they agree, and checks this one against filterpy's ``UnscentedKalmanFilter``.

The filter is the additive-noise UKF with scaled sigma points (Wan & van der Merwe 2000,
"The unscented Kalman filter for nonlinear estimation", sec. 3; van der Merwe 2004, PhD
thesis, ch. 3) over the state of eq. 19, with the EKF's f (eq. 25), h (eq. 31), Q (eq.
26) and R (eq. 32) from :mod:`ftc_gym.estimation.models`, and the EKF's localization
modes (:mod:`ftc_gym.estimation.modes`). With ``n = 6`` states and
``lambda = alpha^2 (n + kappa) - n``::

    sigma points  X_0 = x,  X_(1+k) = x + l_k,  X_(1+n+k) = x - l_k
                  (l_k: column k of the lower Cholesky factor of (n + lambda) P)
    weights       Wm_0 = lambda / (n + lambda),  Wc_0 = Wm_0 + 1 - alpha^2 + beta,
                  W_i = 1 / (2 (n + lambda))  (i >= 1)
    moments       mean = Y_0 + sum_i W_i D_i  (D_i = Y_i - Y_0; the heading circular)
                  cov  = sum_i Wc_i (Y_i - mean)(Y_i - mean)^T  (heading differences wrapped)
    predict       x, P <- the moments of f(X_i), plus Q; once per prediction sub-step
    update        zbar, Pzz <- the moments of h(X_i) (X_i drawn from the predicted x, P)
                  Pxz = sum_i W_i (X_i - x)(Z_i - zbar)^T,  S = Pzz + R,  K = Pxz S^-1
                  x <- x + K y,  P <- P - K S K^T  (y = z - zbar, the heading wrapped)

Units: inches, radians, seconds.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from ftc_gym.config import EnvConfig, FilterConfig
from ftc_gym.estimation import models
from ftc_gym.kinematics import encoder_matrix, wheel_matrix
from ftc_gym.state import ITH, wrap_angle, wrap_angle_array

__all__ = [
    "SigmaWeights",
    "sigma_weights",
    "sigma_factor",
    "sigma_points",
    "centred",
    "circular_offset",
    "unscented_moments",
    "UnscentedFilter",
]

N = 6  # states (eq. 19)


class SigmaWeights(NamedTuple):
    """The scaled sigma points' spread ``n + lambda`` and weights ``wm``, ``wc``
    (``(2n + 1,)`` each)."""

    spread: float
    wm: np.ndarray
    wc: np.ndarray


def sigma_weights(n: int, alpha: float, beta: float, kappa: float) -> SigmaWeights:
    """Van der Merwe's scaled weights: ``lambda = alpha^2 (n + kappa) - n``,
    ``Wm_0 = lambda / (n + lambda)``, ``Wc_0 = Wm_0 + 1 - alpha^2 + beta``, the others
    ``1 / (2 (n + lambda))``."""
    lam = alpha * alpha * (n + kappa) - n
    wm = np.full(2 * n + 1, 0.5 / (n + lam))
    wc = wm.copy()
    wm[0] = lam / (n + lam)
    wc[0] = wm[0] + (1.0 - alpha * alpha + beta)
    return SigmaWeights(n + lam, wm, wc)


def sigma_factor(M: np.ndarray) -> np.ndarray:
    """The lower factor ``L`` of ``M`` (``L L^T = M``), column by column. A zero pivot over
    a zero column (a state without variance, as with ``P = 0``) gives a zero column.
    Raises ``numpy.linalg.LinAlgError`` when ``M`` is not positive semi-definite so."""
    n = M.shape[0]
    L = np.zeros_like(M)
    for j in range(n):
        d = M[j, j] - L[j, :j] @ L[j, :j]
        if not d >= 0.0:
            raise np.linalg.LinAlgError(f"P is not positive semi-definite: {M.tolist()}")
        L[j, j] = math.sqrt(d)
        col = M[j + 1 :, j] - L[j + 1 :, :j] @ L[j, :j]
        if L[j, j] > 0.0:
            L[j + 1 :, j] = col / L[j, j]
        elif col.any():
            raise np.linalg.LinAlgError(f"P is not positive semi-definite: {M.tolist()}")
    return L


def sigma_points(x: np.ndarray, P: np.ndarray, w: SigmaWeights) -> tuple[np.ndarray, np.ndarray]:
    """The ``2n + 1`` sigma points of ``(x, P)`` (rows) and the factor ``L`` of
    ``(n + lambda) P`` whose columns spread them."""
    L = sigma_factor(w.spread * P)
    return np.vstack([x, x + L.T, x - L.T]), L


def centred(x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``x`` with its position at the origin, and that position (in) as a shift to add
    back to the moments.

    The filter draws its sigma points there: f of eq. 25 and h of eq. 31 move with a
    translation of the field frame (their position and camera rows by it, the rest not at
    all), and drawn around a position of ~100 in, points ~1e-5 in apart (``alpha =
    1e-3``) would carry its rounding (~1e-14 in) into their differences, which the weights
    ``W_i`` (~1e5) raise to ~1e-8 in per step.
    """
    shift = np.zeros(N)
    shift[:2] = x[:2]
    return x - shift, shift


def circular_offset(d: np.ndarray, w: SigmaWeights) -> float:
    """The circular mean of an angle less the central point's angle ``theta_0``, from the
    wrapped differences ``d`` (rad, ``(2n,)``: points 1..2n): the angle of
    ``sum_i W_i e^(i d_i)`` (``d_0 = 0``).

    The weights sum to one, so the resultant's cosine part is ``1 - W sum (1 - cos d_i)``
    (``1 - cos d = sin^2 d / (1 + cos d)``, no cancellation). With a negative ``Wm_0``
    (the default ``alpha``) it is about ``1 - var / 2`` for a heading variance ``var``
    (rad^2), and past ``var = 2`` atan2 would turn the mean by about pi: there the offset
    is the weighted arithmetic mean of ``d``.
    """
    wi = w.wm[1]
    s, c = np.sin(d), np.cos(d)
    omc = np.where(c > 0.0, s * s / (1.0 + c), 1.0 - c)
    cos_part = 1.0 - wi * omc.sum()
    if w.wm[0] < 0.0 and not cos_part > 0.0:
        return float(wi * d.sum())
    return math.atan2(wi * s.sum(), cos_part)


def unscented_moments(
    Y: np.ndarray, w: SigmaWeights, angle: int | None = None
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The mean, covariance and deviations ``Y_i - mean`` of the sigma points' images ``Y``
    (``(2n + 1, m)``); column ``angle`` (rad) takes the circular mean
    (:func:`circular_offset`) and wrapped differences."""
    d = Y[1:] - Y[0]
    if angle is not None:
        d[:, angle] = wrap_angle_array(d[:, angle])
    off = w.wm[1] * d.sum(axis=0)
    if angle is not None:
        off[angle] = circular_offset(d[:, angle], w)
    dev = np.vstack([-off, d - off])
    if angle is not None:
        dev[:, angle] = wrap_angle_array(dev[:, angle])
    cov = (w.wc[:, None] * dev).T @ dev
    return Y[0] + off, 0.5 * (cov + cov.T), dev


class UnscentedFilter:
    """The UKF of one robot in the localization ``mode`` of the world ``config``, with the
    noise model and options of ``flt`` (``prediction``, ``gate``, ``camera_gating``,
    ``wrap_innovation``, ``ukf_alpha`` / ``ukf_beta`` / ``ukf_kappa``), from its packets.

    ``float32``: read the readings rounded to float32 first (as the envs' raw observation
    carries them). ``gate_threshold``: the camera gate's NIS limit for its 3 rows (default:
    the ``flt.gate`` quantile of chi-square with 3 degrees of freedom).

    After :meth:`step`: ``x``, ``P``; ``y`` and ``S`` over the rows used (camera rows
    first), ``nis`` (0 without an update).
    """

    def __init__(
        self,
        config: EnvConfig,
        flt: FilterConfig,
        mode: str,
        float32: bool = True,
        gate_threshold: float | None = None,
    ) -> None:
        self.flt, self.mode, self.float32 = flt, mode, float32
        period = flt.period_for(config.timing.control_period)  # s
        self.substeps = 1
        if flt.prediction == "substep":
            self.substeps = max(1, round(period / config.timing.dt))
        self.dt0 = period / self.substeps  # s per prediction sub-step (the fixed period's)
        self.dt = self.dt0  # this step's (the packet's own time step: models.step_substep)
        self.packet_time = flt.period is None
        self.M = np.ascontiguousarray(wheel_matrix(config.geometry))  # eq. 23
        self.E = np.ascontiguousarray(encoder_matrix(config.geometry))  # eq. 30
        self.images = models.landmark_array(config.field)  # (K, 4): x1, y1, x2, y2 (in)
        self.half_fov = config.camera.half_fov  # rad
        self.mount = config.camera.mount  # the camera on the robot: forward, left in, yaw
        self.sd = np.zeros(3)  # the step's fix's reported sds (packet camera_sd)
        self.Q0 = np.zeros((N, N))
        models.process_covariance(self.dt0, flt.position_var_rate, flt.velocity_var, self.Q0)
        self.Q = self.Q0
        self.w = sigma_weights(N, flt.ukf_alpha, flt.ukf_beta, flt.ukf_kappa)
        self.gate_threshold = gate_threshold
        if gate_threshold is None and flt.gate is not None:
            from ftc_gym.estimation.consistency import chi2_quantile

            self.gate_threshold = chi2_quantile(flt.gate, 3)
        self.reset(np.zeros(N), np.zeros((N, N)))

    def reset(self, mean: np.ndarray, cov: np.ndarray) -> None:
        """Start at ``mean`` (6) with covariance ``cov`` (6 x 6)."""
        self.x = np.array(mean, dtype=np.float64)
        self.P = np.array(cov, dtype=np.float64)
        self.y, self.S, self.nis = np.zeros(0), np.zeros((0, 0)), 0.0
        self.last_time = 0.0  # s: the last packet's time (0 at a reset)

    def fx(self, x: np.ndarray, wheels: np.ndarray) -> np.ndarray:
        """f(x, u) of eq. 25 over one prediction sub-step."""
        out = x.copy()
        models.predict_state(out, wheels, self.M, self.dt, np.empty(3))
        return out

    def hx(self, x: np.ndarray) -> np.ndarray:
        """h(x) of eq. 31."""
        out = np.empty(N)
        models.measure(x, self.E, out)
        return out

    def predict(self, wheels: np.ndarray) -> None:
        """The prediction, sub-step by sub-step: sigma points of ``(x, P)``, each moved by
        f, their moments plus Q of one sub-step (Q once per sub-step, carried through the
        later ones: on a linear f exactly the EKF's ``A P A^T + Q`` per sub-step)."""
        for _ in range(self.substeps):
            x, shift = centred(self.x)
            X, _L = sigma_points(x, self.P, self.w)
            Y = np.array([self.fx(s, wheels) for s in X])
            x, P, _dev = unscented_moments(Y, self.w, ITH)
            self.x, self.P = x + shift, P + self.Q

    def step(self, packet: np.void) -> dict[str, int]:
        """Predict with the packet's wheel speeds (rad/s), then update with its readings
        as the mode says; returns the step's ``rows``, ``fused``, ``rejected`` and
        ``gated`` counts. Raises ``numpy.linalg.LinAlgError`` when P or S is not positive
        (semi-)definite."""
        now = float(packet["time"])
        self.dt = models.step_substep(
            self.dt0, self.substeps, self.last_time, now, self.packet_time
        )
        self.Q = models.scaled_process_covariance(self.Q0, self.dt / self.dt0)
        self.last_time = now
        self.predict(np.array(packet["wheels"], dtype=np.float64))
        self.sd = np.array(packet["camera_sd"], dtype=np.float64)
        z, mask, image, rejected = self.measurement(packet)
        rows, gated = 0, 0
        if self.mode == "odometry":
            if mask[3:].all():
                self.odometry_velocity(z)
        elif self.mode != "model":
            rows, gated = self.update(z, mask, image)
            image = -1 if gated else image
        fused = int(image >= 0 and rows > 3)
        return {"rows": rows, "fused": fused, "rejected": rejected, "gated": gated}

    def measurement(self, packet: np.void) -> tuple[np.ndarray, np.ndarray, int, int]:
        """The measurement ``z`` of eq. 21 (camera x, y, theta, then E_L, E_R, E_a), its row
        mask (finite encoders; the camera's when the mode fuses it, it reported a fix, an
        image is in view and the fix is finite), the fused image (-1: none) and the count
        of non-finite readings looked at (:func:`~ftc_gym.estimation.models.measurement`)."""
        fuses_camera = self.mode == "model+odometry+camera"
        image = models.camera_image(
            packet, fuses_camera, self.flt.camera_gating, self.x, self.images, self.half_fov
        )
        return models.measurement(packet, image, self.float32)

    def update(self, z: np.ndarray, mask: np.ndarray, image: int) -> tuple[int, int]:
        """The update with the rows where ``mask`` (the camera's gated first with a
        ``gate_threshold``); returns the rows used and 1 when the gate dropped the fix."""
        x, shift = centred(self.x)
        X, L = sigma_points(x, self.P, self.w)
        zbar, Pzz, dz = unscented_moments(np.array([self.hx(s) for s in X]), self.w, ITH)
        zbar += shift  # h's camera rows move with the position, its encoder rows do not
        if not self.P[:3, 3:].any():
            # uncorrelated pose and velocity: so are the camera rows (the pose) and the
            # encoder rows (the velocity) of h; computed, Pzz's cross block is rounding
            Pzz[:3, 3:] = Pzz[3:, :3] = 0.0
        Pxz = self.w.wm[1] * L @ (dz[1 : N + 1] - dz[N + 1 :])  # X_i - x = +-l_k
        R = self.measurement_covariance(z, image)
        y = z - zbar
        if self.flt.wrap_innovation:
            y[ITH] = wrap_angle(y[ITH])
        mask = mask.copy()
        gated = 0
        if image >= 0 and self.gate_threshold is not None:
            if not self.gate_passes(y[:3], Pzz[:3, :3] + R[:3, :3]):
                mask[:3] = False
                gated = 1
        self.correct(y[mask], (Pzz + R)[np.ix_(mask, mask)], Pxz[:, mask])
        return int(mask.sum()), gated

    def correct(self, y: np.ndarray, S: np.ndarray, Pxz: np.ndarray) -> None:
        """``K = Pxz S^-1``, ``x += K y``, ``P -= K S K^T`` (symmetrised), over the rows
        used (none: nothing changes but ``y``, ``S``, ``nis``)."""
        self.y, self.S, self.nis = y, S, 0.0
        if y.size == 0:
            return
        np.linalg.cholesky(S)  # LinAlgError when S is not positive definite
        K = np.linalg.solve(S, Pxz.T).T
        self.x = self.x + K @ y
        P = self.P - K @ S @ K.T
        self.P = 0.5 * (P + P.T)
        self.nis = float(y @ np.linalg.solve(S, y))

    def gate_passes(self, y: np.ndarray, S: np.ndarray) -> bool:
        """The camera's chi-square gate: ``y^T S^-1 y <= gate_threshold`` (3 rows); a fix
        whose ``S`` is not positive definite fails."""
        try:
            np.linalg.cholesky(S)
        except np.linalg.LinAlgError:
            return False
        return float(y @ np.linalg.solve(S, y)) <= self.gate_threshold

    def measurement_covariance(self, z: np.ndarray, image: int) -> np.ndarray:
        """R: the camera rows the fix's reported sds squared (an AprilTag fix), else eq. 32
        with d the predicted camera's distance to the centre of ``image`` (in; 0 without
        one); the encoder rows from the readings."""
        return models.filter_measurement_covariance(
            z, self.x, image, self.images, self.flt, self.sd, self.mount
        )

    def odometry_velocity(self, z: np.ndarray) -> None:
        """Mode odometry (:mod:`ftc_gym.estimation.modes`): ``v = E^-1 z_enc``,
        ``P_vv = E^-1 R_enc E^-T``, no pose/velocity cross-covariance."""
        r_enc = self.measurement_covariance(z, -1)[3:, 3:]
        models.odometry_velocity(z, np.linalg.inv(self.E), r_enc, self.x, self.P)
