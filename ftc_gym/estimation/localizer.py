"""The paper's EKF for N robots, one 10 ms step at a time, as one compiled kernel.

:func:`localize_step` composes the generic EKF (:mod:`.ekf`) with the paper's model
(:mod:`.models`) in the localization mode of :mod:`.modes`, scores the estimate against
the truth (:mod:`.metrics`) and writes the policy's observation (:data:`OBS_NAMES`).
Both the single-env wrapper (N = 1) and a batched env call it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numba as nb
import numpy as np

from ftc_gym._numba_cache import variant
from ftc_gym._views import mat, stack, vec
from ftc_gym.config import EnvConfig, FilterConfig
from ftc_gym.estimation.ekf import (
    cholesky_solve_inplace,
    ekf_predict,
    ekf_update,
    workspace_size,
)
from ftc_gym.estimation.metrics import ACC_DIM, accumulate
from ftc_gym.estimation.models import (
    measure,
    measurement_covariance,
    measurement_jacobian,
    predict_state,
    process_covariance,
    state_jacobian,
    state_jacobian_at,
)
from ftc_gym.estimation.modes import MODEL, MODEL_ODOMETRY_CAMERA, ODOMETRY, mode_id
from ftc_gym.kinematics import encoder_matrix, wheel_matrix
from ftc_gym.paths import point_at_arclength, project_on_path
from ftc_gym.sensors import camera_select
from ftc_gym.state import wrap_angle

__all__ = [
    "FilterModel",
    "localize_step",
    "localize_step_parallel",
    "localize_reset",
    "OBS_NAMES",
    "OBS_DIM",
    "FW_DIM",
    "observation_bounds",
]

#: Layout of the policy observation (estimate, or truth for the oracle).
OBS_NAMES = (
    "x", "y", "theta", "xdot", "ydot", "thetadot",
    "log_var_x", "log_var_y", "log_var_theta", "log_var_xdot", "log_var_ydot",
    "log_var_thetadot", "lookahead_x_body", "lookahead_y_body", "progress_fraction",
    "distance_to_goal",
)  # fmt: skip
OBS_DIM = len(OBS_NAMES)

# Layout of one robot's filter work row.
F_X = 0  # 6: estimate
F_P = 6  # 36: covariance, row-major
F_Y = 42  # 6: last innovation (compacted to the rows used)
F_S = 48  # 36: its covariance (compacted)
F_NIS = 84
F_NEES = 85
F_ERR = 86  # 6: estimate - truth, heading wrapped
F_FUSED = 92  # 1 if a camera fix was fused this step
F_ROWS = 93  # measurement rows used by the update
F_PROG = 94  # arc length of the observed pose's projection on the path
F_REJECT = 95  # non-finite readings dropped this step
F_ACC = 96  # ACC_DIM: metric accumulators
# A contiguous summary for info, so the wrapper makes one copy a step:
# [estimate (6), P diagonal (6), error (6), nees, nis, camera fused, rejected readings]
F_OUT = F_ACC + ACC_DIM
OUT_DIM = 22
F_BAD = F_OUT + OUT_DIM  # 1 when this step's estimate became non-finite
FW_DIM = F_BAD + 1
# The filter step's scratch is on the kernel's stack (:func:`ftc_gym._views.stack`), so
# the hot path allocates nothing and the scratch stays in L1: matrices A, R, S and a
# Cholesky factor, vectors z, h(x), y, error and the NEES solve, the generic EKF's
# workspace (3-state updates), then 12 row flags (row mask, angle rows).
EKF_WORK = workspace_size(3, 3)
S_A, S_R, S_S, S_L = 0, 36, 72, 108
S_Z, S_ZP, S_Y, S_ERR, S_SOL = 144, 150, 156, 162, 168
S_WORK = 174
S_FLAGS = S_WORK + EKF_WORK
SCRATCH_DIM = S_FLAGS + 12

# Packed filter model: header, scalars, matrices, images, path.
(H_K, H_N, H_MODE, H_TRUTH_OBS, H_DT, H_QPOS, H_QVEL, H_ESLOPE, H_EFLOOR, H_CSLOPE, H_CFLOOR,
 H_LOOK, H_WINDOW, H_LEN, H_GATE_PRED, H_WRAP_INNOV, H_JAC_PRED,
 H_HALF_FOV) = range(18)  # fmt: skip
H_DIM = 18
O_M = H_DIM
O_E = O_M + 12
O_EINV = O_E + 9
O_P0 = O_EINV + 9
O_QM = O_P0 + 6  # 36: Q of eq. 26 with the filter's dt (constant)
O_HM = O_QM + 36  # 36: H of eq. 33 (constant)
O_OBS_LO = O_HM + 36  # OBS_DIM: the observation's bounds (it saturates there)
O_OBS_HI = O_OBS_LO + OBS_DIM
O_IMAGES = O_OBS_HI + OBS_DIM


def observation_bounds(env: EnvConfig) -> tuple[np.ndarray, np.ndarray]:
    """Low and high bounds of the policy observation (:data:`OBS_NAMES`); it saturates
    there, like the raw sensors (:func:`ftc_gym.simulator.sensor_limits`).

    Position: one field size beyond the walls (in); heading: [-pi, pi]; body velocity:
    ten times the fastest the drivetrain can go (in/s, rad/s); log-variances: [-710, 710]
    (the variances are floored at 1e-300); the look-ahead point and the distance to the
    end: three field diagonals (in); progress: [0, 1].
    """
    f = env.field
    g = env.geometry
    sx, sy = f.xmax - f.xmin, f.ymax - f.ymin
    v = 10.0 * g.r * g.max_wheel_speed
    far = 3.0 * math.hypot(sx, sy)
    hi = np.array([f.xmax + sx, f.ymax + sy, math.pi, v, v, v / (g.L + g.l), *([710.0] * 6),
                   far, far, 1.0, far])  # fmt: skip
    lo = np.array([f.xmin - sx, f.ymin - sy, -math.pi, -v, -v, -v / (g.L + g.l),
                   *([-710.0] * 6), -far, -far, 0.0, 0.0])  # fmt: skip
    return lo, hi


@dataclass(frozen=True)
class FilterModel:
    """The filter's constants, packed for :func:`localize_step`."""

    mode: str
    truth_observation: bool
    packed: np.ndarray

    @classmethod
    def from_config(
        cls, env: EnvConfig, flt: FilterConfig, mode: str, truth_observation: bool = False
    ) -> FilterModel:
        """Pack the world geometry (``env``), the filter's noise model (``flt``) and the mode."""
        e = encoder_matrix(env.geometry)
        q = np.zeros((6, 6))
        dt = flt.period_for(env.timing.control_period)
        process_covariance(dt, flt.position_var_rate, flt.velocity_var, q)
        h = np.zeros((6, 6))
        measurement_jacobian(np.ascontiguousarray(e), h)
        header = np.zeros(H_DIM)
        header[H_K] = env.field.images_array.shape[0]
        header[H_N] = env.path.points.shape[0]
        header[H_MODE] = mode_id(mode)
        header[H_TRUTH_OBS] = 1.0 if truth_observation else 0.0
        header[H_DT] = dt
        header[H_QPOS] = flt.position_var_rate
        header[H_QVEL] = flt.velocity_var
        header[H_ESLOPE] = flt.encoder_slope
        header[H_EFLOOR] = flt.encoder_floor
        header[H_CSLOPE] = flt.camera_slope
        header[H_CFLOOR] = flt.camera_floor
        header[H_LOOK] = flt.lookahead
        header[H_WINDOW] = env.progress_window
        header[H_LEN] = env.path.length
        header[H_GATE_PRED] = 1.0 if flt.camera_gating == "predicted" else 0.0
        header[H_WRAP_INNOV] = 1.0 if flt.wrap_innovation else 0.0
        header[H_JAC_PRED] = 1.0 if flt.jacobian_at == "predicted" else 0.0
        header[H_HALF_FOV] = env.camera.half_fov
        packed = np.concatenate([
            header, wheel_matrix(env.geometry).ravel(), e.ravel(), np.linalg.inv(e).ravel(),
            np.asarray(flt.initial_variance), q.ravel(), h.ravel(),
            *observation_bounds(env), env.field.images_array.ravel(),
            env.path.points.ravel(), env.path.cumulative_length,
        ])  # fmt: skip
        packed.setflags(write=False)
        return cls(mode, truth_observation, packed)


@nb.njit(cache=True, inline="always")
def _unpack(fm: np.ndarray):  # noqa: ANN202 - numba tuple
    k = int(fm[H_K])
    n = int(fm[H_N])
    if fm.shape[0] < O_IMAGES + 4 * k + 3 * n:
        raise ValueError("packed filter model too short")
    m = mat(fm, O_M, 3, 4, 4)
    e = mat(fm, O_E, 3, 3, 3)
    einv = mat(fm, O_EINV, 3, 3, 3)
    o = O_IMAGES
    images = mat(fm, o, k, 4, 4)
    o += 4 * k
    pts = mat(fm, o, n, 2, 2)
    o += 2 * n
    cum = fm[o : o + n]
    return m, e, einv, images, pts, cum


@nb.njit(cache=True, inline="always")
def _observe(fw: np.ndarray, src: np.ndarray, fm: np.ndarray, pts: np.ndarray,
             cum: np.ndarray, obs: np.ndarray) -> None:  # fmt: skip
    """The policy observation from the pose/velocity ``src`` and the filter's P."""
    th = wrap_angle(src[2])
    obs[0] = src[0]
    obs[1] = src[1]
    obs[2] = th
    for j in range(3, 6):
        obs[j] = src[j]
    for j in range(6):
        obs[6 + j] = math.log(max(fw[F_P + 7 * j], 1e-300))
    w = fm[H_WINDOW]
    s_new, ct, seg = project_on_path(pts, cum, src[0], src[1], fw[F_PROG], w, w)
    fw[F_PROG] = s_new
    lx, ly = point_at_arclength(pts, cum, s_new + fm[H_LOOK])
    dx = lx - src[0]
    dy = ly - src[1]
    c = math.cos(th)
    s = math.sin(th)
    obs[12] = c * dx + s * dy
    obs[13] = -s * dx + c * dy
    obs[14] = s_new / fm[H_LEN]
    n = pts.shape[0]
    obs[15] = math.hypot(pts[n - 1, 0] - src[0], pts[n - 1, 1] - src[1])
    for j in range(OBS_DIM):  # saturate at observation_bounds (never NaN here)
        obs[j] = min(max(obs[j], fm[O_OBS_LO + j]), fm[O_OBS_HI + j])


@nb.njit(cache=True, inline="always")
def _summary(fw: np.ndarray) -> None:
    """Copy this step's estimate, P diagonal, error, NEES, NIS and flags to ``F_OUT``."""
    for j in range(6):
        fw[F_OUT + j] = fw[F_X + j]
        fw[F_OUT + 6 + j] = fw[F_P + 7 * j]
        fw[F_OUT + 12 + j] = fw[F_ERR + j]
    fw[F_OUT + 18] = fw[F_NEES]
    fw[F_OUT + 19] = fw[F_NIS]
    fw[F_OUT + 20] = fw[F_FUSED]
    fw[F_OUT + 21] = fw[F_REJECT]


@nb.njit(cache=True)
def localize_reset(fwork: np.ndarray, i: int, x0: np.ndarray, fm: np.ndarray,
                   out_obs: np.ndarray, s0: float = 0.0) -> None:  # fmt: skip
    """Start robot ``i``'s filter at ``x0`` (the true start state) with P0 of the config;
    clear its accumulators and write its first observation. ``s0``: the start's arc
    length along the path (in), where the observation's progress tracker begins."""
    m, e, einv, images, pts, cum = _unpack(fm)
    fw = fwork[i]
    fw[:] = 0.0
    for j in range(6):
        fw[F_X + j] = x0[j]
        fw[F_P + 7 * j] = fm[O_P0 + j]
    fw[F_PROG] = s0
    _summary(fw)
    _observe(fw, x0, fm, pts, cum, out_obs[i])


def _localize_one(
    fw: np.ndarray, u: np.ndarray, r: np.ndarray, k_img: int, tr: np.ndarray,
    fm: np.ndarray, obs: np.ndarray,
) -> bool:  # fmt: skip
    """One filter step of one robot (see :func:`localize_step`); False if the estimate
    became non-finite. ``fw`` is the robot's filter row, ``u`` (4) its wheel speeds,
    ``r`` (7) its raw packet, ``tr`` (6) its truth. All views have literal sizes
    (:mod:`ftc_gym._views`): the loops over them unroll."""
    m, e, einv, images, pts, cum = _unpack(fm)
    mode = int(fm[H_MODE])
    dt = fm[H_DT]
    Q = mat(fm, O_QM, 6, 6, 6)
    sc = stack(SCRATCH_DIM)
    A = mat(sc, S_A, 6, 6, 6)
    R = mat(sc, S_R, 6, 6, 6)
    S_out = mat(sc, S_S, 6, 6, 6)
    z = vec(sc, S_Z, 6)
    zp = vec(sc, S_ZP, 6)
    y_out = vec(sc, S_Y, 6)
    err = vec(sc, S_ERR, 6)
    work = vec(sc, S_WORK, EKF_WORK)
    mask = vec(sc, S_FLAGS, 6)
    angle = vec(sc, S_FLAGS + 6, 6)
    wrap_innov = fm[H_WRAP_INNOV] > 0.0
    for j in range(6):
        angle[j] = j == 2 and wrap_innov
    x = vec(fw, F_X, 6)
    P = mat(fw, F_P, 6, 6, 6)
    # -- predict (eq. 15, 9, 17): A at the old state (or, as the reference code, at the
    # predicted heading)
    if fm[H_JAC_PRED] > 0.0:
        state_jacobian_at(x, x[2] + dt * x[5], dt, A)
    else:
        state_jacobian(x, dt, A)
    predict_state(x, u, m, dt, vec(sc, S_SOL, 3))  # sol's slots: free until the NEES
    ekf_predict(P, A, Q, work)
    # -- measurement z = [x_m, y_m, theta_m, E_L, E_R, E_a] (eq. 21)
    rejected = 0
    for j in range(3):
        z[j] = r[3 + j]
        z[3 + j] = r[j]
    for j in range(6):
        mask[j] = False
    for j in range(3, 6):
        if math.isfinite(z[j]):
            mask[j] = True
        else:
            rejected += 1
    k_use = k_img
    if fm[H_GATE_PRED] > 0.0 and mode == MODEL_ODOMETRY_CAMERA and r[6] > 0.5:
        # the reference code: fuse the reading when an image is in view of the PREDICTED
        # pose, whatever the true camera saw
        k_use, _ = camera_select(x[0], x[1], x[2], images, fm[H_HALF_FOV])
    cam_ok = mode == MODEL_ODOMETRY_CAMERA and r[6] > 0.5 and k_use >= 0
    if cam_ok:
        for j in range(3):
            if math.isfinite(z[j]):
                mask[j] = True
            else:
                rejected += 1
                cam_ok = False
        if not cam_ok:
            mask[0] = False
            mask[1] = False
            mask[2] = False
    rows = 0
    nis = 0.0
    if mode == ODOMETRY:
        if mask[3] and mask[4] and mask[5]:
            # the limit of an uninformative velocity prediction: v = E^-1 z_enc
            measurement_covariance(z, 0.0, fm[H_ESLOPE], fm[H_EFLOOR], 1.0, 1.0, R)
            for a in range(3):
                acc = 0.0
                for b in range(3):
                    acc += einv[a, b] * z[3 + b]
                x[3 + a] = acc
            for a in range(3):
                for b in range(3):
                    acc = 0.0
                    for q in range(3):
                        acc += einv[a, q] * R[3 + q, 3 + q] * einv[b, q]
                    P[3 + a, 3 + b] = acc
            for a in range(3):
                for b in range(3):
                    P[a, 3 + b] = 0.0
                    P[3 + b, a] = 0.0
    elif mode != MODEL:
        d = 0.0
        if cam_ok:
            cx = 0.5 * (images[k_use, 0] + images[k_use, 2])
            cy = 0.5 * (images[k_use, 1] + images[k_use, 3])
            d = math.hypot(x[0] - cx, x[1] - cy)
        measurement_covariance(z, d, fm[H_ESLOPE], fm[H_EFLOOR], fm[H_CSLOPE],
                               fm[H_CFLOOR], R)  # fmt: skip
        for j in range(6):
            if not mask[j]:
                z[j] = 0.0  # dropped rows: keep NaN out of all arithmetic
        measure(x, e, zp)
        # After eq. 27's prediction the pose/velocity cross-covariance is exactly zero
        # (A's velocity rows are zero, Q is diagonal) and H (eq. 33) is block diagonal,
        # so the 6-row update splits exactly into two 3-state updates of the same
        # generic EKF: camera rows on the pose, encoder rows on the velocity.
        kc, nis_c = ekf_update(vec(fw, F_X, 3), mat(fw, F_P, 3, 3, 6), vec(sc, S_Z, 3),
                               vec(sc, S_ZP, 3), mat(fm, O_HM, 3, 3, 6),
                               mat(sc, S_R, 3, 3, 6), vec(sc, S_FLAGS, 3),
                               vec(sc, S_FLAGS + 6, 3), vec(sc, S_Y, 3),
                               mat(sc, S_S, 3, 3, 6), work)  # fmt: skip
        ke, nis_e = ekf_update(vec(fw, F_X + 3, 3), mat(fw, F_P + 21, 3, 3, 6),
                               vec(sc, S_Z + 3, 3), vec(sc, S_ZP + 3, 3),
                               mat(fm, O_HM + 21, 3, 3, 6), mat(sc, S_R + 21, 3, 3, 6),
                               vec(sc, S_FLAGS + 3, 3), vec(sc, S_FLAGS + 9, 3),
                               vec(sc, S_Y + 3, 3), mat(sc, S_S + 21, 3, 3, 6),
                               work)  # fmt: skip
        if kc < 0 or ke < 0:
            return False
        rows = kc + ke
        nis = nis_c + nis_e
        for j in range(6):  # compacted: the used camera rows, then the encoder rows
            fw[F_Y + j] = 0.0
        for j in range(36):
            fw[F_S + j] = 0.0
        for a in range(kc):
            fw[F_Y + a] = y_out[a]
            for b in range(kc):
                fw[F_S + 6 * a + b] = S_out[a, b]
        for a in range(ke):
            fw[F_Y + kc + a] = y_out[3 + a]
            for b in range(ke):
                fw[F_S + 6 * (kc + a) + kc + b] = S_out[3 + a, 3 + b]
    for j in range(6):
        if not math.isfinite(x[j]):
            return False
    fw[F_NIS] = nis
    fw[F_ROWS] = rows
    fw[F_FUSED] = 1.0 if (cam_ok and rows > 3) else 0.0
    fw[F_REJECT] = rejected
    # -- score against the truth
    for j in range(6):
        err[j] = x[j] - tr[j]
    err[2] = wrap_angle(err[2])
    nees = np.nan
    # NEES = err^T P^-1 err. P is block diagonal here in every mode, by construction: the
    # prediction zeroes the pose/velocity cross-covariance (eq. 27: A's velocity rows are
    # zero; Q is diagonal), the updates are per block, odometry mode zeroes it. So two
    # 3x3 solves (half the time of one 6x6 solve, and the same numbers: the 6x6 one's
    # off-block terms are exact zeros). A test checks the invariant and the NEES.
    l1 = mat(sc, S_L, 3, 3, 3)
    l2 = mat(sc, S_L + 9, 3, 3, 3)
    s1 = mat(sc, S_SOL, 3, 1, 1)
    s2 = mat(sc, S_SOL + 3, 3, 1, 1)
    for a in range(3):
        s1[a, 0] = err[a]
        s2[a, 0] = err[3 + a]
        for b in range(3):
            l1[a, b] = P[a, b]
            l2[a, b] = P[3 + a, 3 + b]
    if cholesky_solve_inplace(l1, 3, s1) and cholesky_solve_inplace(l2, 3, s2):
        nees = 0.0
        for a in range(3):
            nees += err[a] * s1[a, 0]
        for a in range(3):
            nees += err[3 + a] * s2[a, 0]
    fw[F_NEES] = nees
    for j in range(6):
        fw[F_ERR + j] = err[j]
    accumulate(vec(fw, F_ACC, ACC_DIM), err, nees, fw[F_FUSED] > 0.0, rows, nis)
    _summary(fw)
    src = tr if fm[H_TRUTH_OBS] > 0.0 else x
    _observe(fw, src, fm, pts, cum, obs)
    return True


# The per-robot step, inlined into the serial batch (faster), called from the parallel
# one (numba's prange needs a loop body with one exit).
_one_inline = nb.njit(cache=True, inline="always")(_localize_one)
_one_call = nb.njit(cache=True, _nrt=False)(_localize_one)


def _localize_batch(
    fwork: np.ndarray, wheels: np.ndarray, raw: np.ndarray, cam: np.ndarray,
    truth: np.ndarray, fm: np.ndarray, out_obs: np.ndarray, chunks: int = 1,
) -> int:  # fmt: skip
    """One filter step for N robots, in place. Returns -1, or the index of the first robot
    whose estimate became non-finite (its row then holds the bad values).

    ``wheels`` (4N,) applied wheel speeds (rad/s), ``raw`` (7N,) the raw sensor packets
    (:data:`ftc_gym.simulator.RAW_OBS_NAMES`), ``cam`` (N,) the reported image index or
    -1, ``truth`` (6N,) the true states (only for scoring and the oracle observation).
    Non-finite readings are dropped from the update (counted at ``F_REJECT``); they
    never reach the estimate or the observation. ``chunks``: the robots are split into
    this many contiguous chunks (the parallel variant runs the chunks on numba's
    threads; pass its thread count).
    """
    n = fwork.shape[0]
    if fwork.shape[1] < FW_DIM:
        raise ValueError("fwork rows are shorter than FW_DIM")
    # the views below do not check bounds: the sizes are checked here, once
    if (wheels.shape[0] < 4 * n or raw.shape[0] < 7 * n or cam.shape[0] < n
            or truth.shape[0] < 6 * n or out_obs.shape[0] < n
            or out_obs.shape[1] < OBS_DIM):  # fmt: skip
        raise ValueError("localize_step: input arrays shorter than N robots")
    nc = max(1, min(chunks, n))
    for c in nb.prange(nc):
        for i in range(c * n // nc, (c + 1) * n // nc):
            fw = fwork[i]
            ok = _one(fw, vec(wheels, 4 * i, 4), vec(raw, 7 * i, 7), int(cam[i]),
                      vec(truth, 6 * i, 6), fm, out_obs[i])  # fmt: skip
            fw[F_BAD] = 0.0 if ok else 1.0
    for i in range(n):
        if fwork[i, F_BAD] > 0.0:
            return i
    return -1


# Compiled without numba's reference counting (``_nrt=False``): the hot path allocates
# nothing, and the counting of its array views was most of its time (:mod:`ftc_gym._views`).
#: The filter step, single-threaded (the default everywhere).
_one = _one_inline  # the serial variant's per-robot step (replaced per variant below)
localize_step = nb.njit(cache=True, _nrt=False)(variant(_localize_batch, "localize_step"))
#: The same step with the robots spread over numba's threads (opt-in, batched envs).
localize_step_parallel = nb.njit(cache=True, parallel=True, _nrt=False)(
    variant(_localize_batch, "localize_step_parallel", _one=_one_call)
)
