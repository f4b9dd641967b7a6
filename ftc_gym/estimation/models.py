"""The paper's robot model for the filters: f, A (eq. 25, 27), h, H (eq. 31, 33), Q (eq.
26), R (eq. 32), over the state of eq. 19 and the measurement of eq. 21; and that
measurement read from a packet (:func:`camera_image`, :func:`measurement`).

f and h are the very functions the truth uses (:func:`ftc_gym.dynamics.transition`,
:func:`ftc_gym.sensors.measurement_function`), here without noise. Each model function
fills the array it is given. With :mod:`ftc_gym.estimation.ekf` they are the readable
statement of the filter the C core (``ftc_gym/_core/ekf.c``) runs
(``tests/test_ekf_oracle.py`` checks that the two agree); the numpy UKF
(:mod:`~ftc_gym.estimation.ukf`) and the peers (:mod:`~ftc_gym.estimation.peers`) read
their packets with :func:`measurement` as ``filter_model.h``'s ``assemble_measurement``
does. Units: inches, radians, seconds.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from ftc_gym.config import FilterConfig
from ftc_gym.dynamics import body_velocity_of, transition
from ftc_gym.sensors import camera_select, measurement_function
from ftc_gym.state import ITH, IVX, IVY, IW, IX, IY

__all__ = [
    "predict_state",
    "state_jacobian",
    "state_jacobian_at",
    "filter_jacobian",
    "measure",
    "camera_image",
    "measurement",
    "measurement_jacobian",
    "process_covariance",
    "PERIOD_TOL",
    "step_substep",
    "scaled_process_covariance",
    "camera_distance",
    "measurement_covariance",
    "filter_measurement_covariance",
    "odometry_velocity",
]


def predict_state(
    x: np.ndarray, wheels: np.ndarray, m: np.ndarray, dt: float, bv: np.ndarray
) -> None:
    """In place, ``x <- f(x, u)`` of eq. 25 (eq. 15): ``u`` the applied wheel speeds (rad/s),
    ``m`` the wheel matrix (eq. 23), ``dt`` the filter period (s); ``bv`` (3) receives the
    body velocity ``m u`` (eq. 24)."""
    body_velocity_of(m, wheels, bv)
    transition(x, bv, dt)


def state_jacobian(x: np.ndarray, dt: float, A: np.ndarray) -> None:
    """``A = df/dx`` of eq. 27 at ``x`` (the state before the prediction, as eq. 17 says)."""
    state_jacobian_at(x, x[ITH], dt, A)


def state_jacobian_at(x: np.ndarray, theta: float, dt: float, A: np.ndarray) -> None:
    """Eq. 27's ``A`` with the velocities of ``x`` and the heading ``theta`` (rad).

    ``theta = x[2]`` is eq. 17's Jacobian (:func:`state_jacobian`); the reference code
    evaluates it at the predicted heading ``x[2] + dt x[5]``.
    """
    A[:, :] = 0.0
    c = math.cos(theta)
    s = math.sin(theta)
    vx = x[IVX]
    vy = x[IVY]
    A[IX, IX] = 1.0
    A[IY, IY] = 1.0
    A[ITH, ITH] = 1.0
    A[IX, ITH] = dt * (-vx * s - vy * c)
    A[IY, ITH] = dt * (vx * c - vy * s)
    A[IX, IVX] = dt * c
    A[IX, IVY] = -dt * s
    A[IY, IVX] = dt * s
    A[IY, IVY] = dt * c
    A[ITH, IW] = dt
    # rows 3-5 are zero: the velocity prediction depends on u only (eq. 24)


def filter_jacobian(x: np.ndarray, dt: float, jacobian_at: str, A: np.ndarray) -> None:
    """Eq. 27's ``A`` where ``FilterConfig.jacobian_at`` puts it: at ``x``, the previous
    estimate (``"previous"``, eq. 17), or at the predicted heading ``x[2] + dt x[5]``
    (``"predicted"``, the reference code's); ``dt`` the filter period (s)."""
    theta = x[ITH] + dt * x[IW] if jacobian_at == "predicted" else x[ITH]
    state_jacobian_at(x, theta, dt, A)


def measure(x: np.ndarray, e: np.ndarray, out: np.ndarray) -> None:
    """``out = h(x)`` of eq. 31 (eq. 16): the pose (eq. 28), and the encoder readings
    ``e v`` of the velocity (``e``: the encoder matrix of eq. 30)."""
    measurement_function(x, e, out)


def camera_image(
    packet: np.void,
    fuses_camera: bool,
    camera_gating: str,
    x: np.ndarray,
    images: np.ndarray,
    half_fov: float,
) -> int:
    """The image whose camera fix a filter fuses (-1: none), as ``filter_model.h``'s
    ``assemble_measurement`` picks it: none unless the mode fuses the camera
    (``fuses_camera``) and the packet carries a fix (``camera_valid``); then the image the
    camera saw (``camera_gating="true"``), or the one in view of the predicted pose ``x``
    (``"predicted"``, the reference code's: ``images`` (K, 4) in, ``half_fov`` rad)."""
    if not fuses_camera or not packet["camera_valid"]:
        return -1
    if camera_gating == "predicted":
        return camera_select(x[0], x[1], x[2], images, half_fov)[0]
    return int(packet["image"])


def measurement(
    packet: np.void, image: int, float32: bool = False
) -> tuple[np.ndarray, np.ndarray, int, int]:
    """``z`` of eq. 21 from ``packet`` (camera x, y, theta, then E_L, E_R, E_a; with
    ``float32``, rounded to float32 first, as the envs' raw observation carries them),
    its row mask, the fused image and the count of non-finite readings looked at.

    The mask holds the finite encoder rows, and the camera rows when ``image`` (from
    :func:`camera_image`; -1: none) is an image and all three of the fix are finite;
    a fix with a non-finite entry is not fused (image -1).
    """
    z = np.concatenate([packet["camera"], packet["encoders"]]).astype(np.float64)
    if float32:
        z = z.astype(np.float32).astype(np.float64)
    mask = np.zeros(6, dtype=np.bool_)
    mask[3:] = np.isfinite(z[3:])
    rejected = int((~mask[3:]).sum())
    if image >= 0:
        finite = np.isfinite(z[:3])
        rejected += int((~finite).sum())
        image = image if finite.all() else -1
        mask[:3] = image >= 0
    return z, mask, image, rejected


def measurement_jacobian(e: np.ndarray, H: np.ndarray) -> None:
    """``H = dh/dx`` of eq. 33 (eq. 18): identity on the pose rows, the encoder matrix
    ``e`` (eq. 30) on the velocity."""
    H[:, :] = 0.0
    H[0, IX] = 1.0
    H[1, IY] = 1.0
    H[2, ITH] = 1.0
    for i in range(3):
        for j in range(3):
            H[3 + i, 3 + j] = e[i, j]


def process_covariance(dt: float, pos_rate: float, vel_var: float, Q: np.ndarray) -> None:
    """``Q = diag(pos_rate dt, pos_rate dt, pos_rate dt, vel_var, vel_var, vel_var)`` (eq. 26)."""
    Q[:, :] = 0.0
    for i in range(3):
        Q[i, i] = pos_rate * dt
        Q[3 + i, 3 + i] = vel_var


#: A packet's time step within this of the filter period (s) is the period (core.c's
#: FTC_PERIOD_TOL): a simulated recording's steps differ from it by ulps.
PERIOD_TOL = 1e-9


def step_substep(
    dt: float, substeps: int, last: float, now: float, packet_time: bool = True
) -> float:
    """The prediction sub-step (s) of a filter step from the packet at ``last`` to the one
    at ``now`` (s since the reset; core.c's ``ftc_step_params``): ``dt``, the fixed
    sub-step, without ``packet_time``, for a time not after ``last`` and for a step
    within :data:`PERIOD_TOL` of the period ``substeps x dt``; else ``(now - last) /
    substeps``."""
    step = now - last
    if not packet_time or not step > 0.0 or abs(step - dt * substeps) <= PERIOD_TOL:
        return dt
    return step / substeps


def scaled_process_covariance(Q: np.ndarray, r: float) -> np.ndarray:
    """``Q`` (of one sub-step) for a sub-step ``r`` times as long: the pose rows and
    columns scaled by sqrt(r) each (eq. 26: the pose's variance grows with time, the
    velocity's is per step), as core.c's ``ftc_step_params`` does; ``Q`` itself at
    ``r == 1``."""
    if r == 1.0:
        return Q
    q = np.where(np.arange(6) < 3, math.sqrt(r), 1.0)
    return Q * (q[:, None] * q[None, :])


def landmark_array(fld: Any) -> np.ndarray:
    """What the camera localizes on as ``(K, 4)`` rows x1, y1, x2, y2 (in), in the camera's
    order (``info["camera_image"]`` indexes them): the field's wall images, or on a field
    with AprilTags each tag with a field pose as the point (x, y, x, y) of its centre."""
    tags = fld.landmark_tags
    if not tags:
        return fld.images_array
    return np.array([[t.position[0], t.position[1]] * 2 for t in tags], dtype=np.float64)


def camera_position(x: np.ndarray, mount: Any = (0.0, 0.0, 0.0)) -> tuple[float, float]:
    """The camera's position (in) on the robot at pose ``x``, mounted at ``mount``
    (forward, left in, yaw rad; ``Camera.mount``): the robot's own without a mount."""
    if not any(mount):
        return float(x[0]), float(x[1])
    c, s = math.cos(x[2]), math.sin(x[2])
    return x[0] + c * mount[0] - s * mount[1], x[1] + s * mount[0] + c * mount[1]


def camera_distance(
    x: np.ndarray, images: np.ndarray, image: int, mount: Any = (0.0, 0.0, 0.0)
) -> float:
    """``d`` of eq. 32: the distance (in) of the camera of pose ``x`` (at ``mount``) to the
    centre of ``image`` (a row of ``images``, (K, 4): x1, y1, x2, y2 in); 0 without one
    (``image`` -1)."""
    if image < 0:
        return 0.0
    x1, y1, x2, y2 = images[image]
    cx, cy = camera_position(x, mount)
    return math.hypot(cx - 0.5 * (x1 + x2), cy - 0.5 * (y1 + y2))


def measurement_covariance(
    z: np.ndarray,
    d: float,
    enc_slope: float,
    enc_floor: float,
    cam_slope: float,
    cam_floor: float,
    R: np.ndarray,
) -> None:
    """``R`` of eq. 32: camera rows ``cam_slope d^2 + cam_floor`` (``d``: distance to the
    image centre, in), encoder rows ``enc_slope E_i^2 + enc_floor`` from the readings."""
    R[:, :] = 0.0
    dv = cam_slope * d * d + cam_floor
    for i in range(3):
        R[i, i] = dv
        R[3 + i, 3 + i] = enc_slope * z[3 + i] * z[3 + i] + enc_floor


def filter_measurement_covariance(
    z: np.ndarray,
    x: np.ndarray,
    image: int,
    images: np.ndarray,
    flt: FilterConfig,
    sd: Any = None,
    mount: Any = (0.0, 0.0, 0.0),
) -> np.ndarray:
    """R (6 x 6) with ``flt``'s slopes and floors: the camera rows the fix's own reported
    sds squared when it has them (``sd``: the packet's ``camera_sd``, > 0 for an AprilTag
    fix), else eq. 32 with ``d`` the distance (in) of the camera of pose ``x`` (at
    ``mount``) to the centre of ``image`` (:func:`camera_distance`; 0 without one); the
    encoder rows from the readings ``z[3:]``."""
    d = camera_distance(x, images, image, mount)
    R = np.zeros((6, 6))
    measurement_covariance(
        z, d, flt.encoder_slope, flt.encoder_floor, flt.camera_slope, flt.camera_floor, R
    )
    if sd is not None and sd[0] > 0.0:
        for i in range(3):
            R[i, i] = sd[i] * sd[i]
    return R


def odometry_velocity(
    z: np.ndarray, e_inv: np.ndarray, r_enc: np.ndarray, x: np.ndarray, P: np.ndarray
) -> None:
    """Mode odometry (:mod:`~ftc_gym.estimation.modes`), in place: the limit of an
    uninformative velocity prediction, ``v = E^-1 z_enc``, ``P_vv = E^-1 R_enc E^-T``
    (``e_inv``: the inverse of eq. 30's encoder matrix; ``r_enc``: R's encoder block of
    eq. 32), no pose/velocity cross-covariance."""
    x[3:] = e_inv @ z[3:]
    P[3:, 3:] = e_inv @ r_enc @ e_inv.T
    P[:3, 3:] = 0.0
    P[3:, :3] = 0.0
