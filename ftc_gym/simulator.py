"""One 10 ms control step of N robots: saturation, 1 ms truth, sensors, path tracking.

This is the single compiled kernel behind both ``FTCMecanumEnv`` (N = 1) and a batched
env: the physics (:mod:`ftc_gym.dynamics`), the sensors (:mod:`ftc_gym.sensors`) and the
path projection (:mod:`ftc_gym.paths`) are imported, never re-derived here.

For speed the kernel takes few arguments (each costs ~0.06 us to pass): the constants
in one packed float64 vector (:attr:`SimModel.packed`), the per-robot mutable values in
one ``(N, work_width(substeps))`` work array, the robots' noise generators in one
``(N, 12)`` uint64 array (:class:`ftc_gym.noise.NoiseStreams`). The kernel draws its own
normals (:mod:`ftc_gym.noise`) and is compiled without numba's reference counting (it
allocates nothing; see :mod:`ftc_gym._views`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numba as nb
import numpy as np

from ftc_gym._numba_cache import variant
from ftc_gym._views import mat, vec
from ftc_gym.config import EnvConfig
from ftc_gym.dynamics import body_velocity_of, truth_substeps
from ftc_gym.kinematics import encoder_matrix, wheel_matrix
from ftc_gym.noise import STATE_WORDS, STREAM_CAMERA, STREAM_ENCODER, STREAM_PROCESS, fill_normals
from ftc_gym.paths import project_on_path
from ftc_gym.sensors import camera_select, encoder_velocities, noisy_reading
from ftc_gym.state import ITH, IX, IY, wrap_angle

__all__ = [
    "SimModel",
    "control_step",
    "control_step_parallel",
    "sense",
    "task_at_reset",
    "RAW_OBS_DIM",
    "RAW_OBS_NAMES",
    "TASK_NAMES",
    "WORK_DIM",
    "work_width",
]

#: Layout of the raw sensor packet (the raw observation).
RAW_OBS_NAMES = ("E_L", "E_R", "E_a", "camera_x", "camera_y", "camera_theta", "camera_valid")
RAW_OBS_DIM = len(RAW_OBS_NAMES)
O_ENC, O_CAM, O_VALID = 0, 3, 6

#: Task quantities of a step.
TASK_NAMES = ("progress_delta", "cross_track", "reached_goal", "off_field", "distance_to_goal")
T_PROGRESS, T_CROSS, T_REACHED, T_OFF, T_GOALDIST = 0, 1, 2, 3, 4

# Layout of one robot's row of the work array.
W_STATE = 0  # 6: true state
W_WHEELS = 6  # 4: applied wheel speeds, rad/s
W_OBS = 10  # 7: raw sensor packet
W_TASK = 17  # 5: TASK_NAMES
W_PROGRESS = 22  # arc length along the path, in
W_CAM = 23  # detected image index, -1 for none
W_BV = 24  # 3: scratch, the commanded body velocity
#: Width of the part of a work row the envs read; the row continues with this step's
#: standard normals (:func:`noise_dim`), see :func:`work_width`.
WORK_DIM = 27
W_NOISE = WORK_DIM

# Layout of the scalar parameters inside the packed model.
(P_MAXW, P_DT, P_STD_POS, P_STD_VEL, P_ENC_SLOPE, P_ENC_FLOOR, P_CAM_SLOPE, P_CAM_FLOOR,
 P_HALF_FOV, P_CAM_ON, P_XMIN, P_XMAX, P_YMIN, P_YMAX, P_GOAL_TOL,
 P_WINDOW, P_ENC_LIM, P_CAM_XLO, P_CAM_XHI, P_CAM_YLO, P_CAM_YHI, P_CAM_ALWAYS,
 P_CAM_THLIM) = range(23)  # fmt: skip
N_PARAMS = 23
#: Bound of the reference camera's unwrapped heading reading (rad), see :func:`sensor_limits`.
UNWRAPPED_HEADING_LIMIT = 1000.0
# Packed model: [n_images, n_path_points, substeps, params(N_PARAMS), M(12), E(9),
#                images(4K), path points(2n), path cumulative length(n)]
M_PARAMS = 3
M_WHEEL = M_PARAMS + N_PARAMS
M_ENC = M_WHEEL + 12
M_IMAGES = M_ENC + 9


def sensor_limits(config: EnvConfig) -> tuple[np.ndarray, np.ndarray]:
    """Low and high bounds of the raw sensor packet (:data:`RAW_OBS_NAMES`).

    The sensors saturate there, like real ones: an encoder reads at most ten times the
    fastest dead-wheel speed the drivetrain can produce (in/s); the camera reports
    positions at most one field size beyond the walls. Noise pushing a reading past
    these bounds (a many-sigma event at the default noise) is clipped to them. The
    heading reading is wrapped to [-pi, pi], except from the reference code's camera
    (``Camera(report="always")``), whose unwrapped heading saturates at
    +-:data:`UNWRAPPED_HEADING_LIMIT` rad.
    """
    g = config.geometry
    v = g.r * g.max_wheel_speed
    enc = 10.0 * v * (1.0 + max(g.W, g.D) / (g.L + g.l))
    f = config.field
    sx = f.xmax - f.xmin
    sy = f.ymax - f.ymin
    th = UNWRAPPED_HEADING_LIMIT if config.camera.report == "always" else math.pi
    lo = np.array([-enc, -enc, -enc, f.xmin - sx, f.ymin - sy, -th, 0.0])
    hi = np.array([enc, enc, enc, f.xmax + sx, f.ymax + sy, th, 1.0])
    return lo, hi


@nb.njit(cache=True, inline="always")
def noise_dim(substeps: int) -> int:
    """Standard normals per robot per control step: process (6 per truth step), 3 + 3."""
    return 6 * substeps + 6


def work_width(substeps: int) -> int:
    """Columns of a work row: :data:`WORK_DIM`, then the step's normals (scratch)."""
    return WORK_DIM + noise_dim(substeps)


@dataclass(frozen=True)
class SimModel:
    """The constants of a world, as arrays, and packed for :func:`control_step`."""

    wheel_matrix: np.ndarray
    encoder_matrix: np.ndarray
    params: np.ndarray
    images: np.ndarray
    path_points: np.ndarray
    path_cumlen: np.ndarray
    substeps: int
    packed: np.ndarray

    @classmethod
    def from_config(cls, config: EnvConfig) -> SimModel:
        """Build from a config; the noise standard deviations include ``noise_scale``
        (which multiplies variances)."""
        c = config
        k = c.noise_scale
        dt = c.timing.dt
        p = np.zeros(N_PARAMS, dtype=np.float64)
        p[P_MAXW] = c.geometry.max_wheel_speed
        p[P_DT] = dt
        p[P_STD_POS] = math.sqrt(k * c.process_noise.position_var_rate * dt)
        p[P_STD_VEL] = math.sqrt(k * c.process_noise.velocity_var)
        p[P_ENC_SLOPE] = k * c.encoder_noise.slope
        p[P_ENC_FLOOR] = k * c.encoder_noise.floor
        p[P_CAM_SLOPE] = k * c.camera.slope
        p[P_CAM_FLOOR] = k * c.camera.floor
        p[P_HALF_FOV] = c.camera.half_fov
        p[P_CAM_ON] = 1.0 if c.camera.enabled else 0.0
        p[P_CAM_ALWAYS] = 1.0 if c.camera.report == "always" else 0.0
        p[P_XMIN], p[P_XMAX], p[P_YMIN], p[P_YMAX] = c.field.bounds
        p[P_GOAL_TOL] = c.goal_tolerance
        p[P_WINDOW] = c.progress_window
        lo, hi = sensor_limits(c)
        p[P_ENC_LIM] = hi[0]
        p[P_CAM_XLO], p[P_CAM_XHI] = lo[3], hi[3]
        p[P_CAM_YLO], p[P_CAM_YHI] = lo[4], hi[4]
        p[P_CAM_THLIM] = hi[5]
        m = wheel_matrix(c.geometry)
        e = encoder_matrix(c.geometry)
        images = c.field.images_array
        pts = c.path.points
        cum = c.path.cumulative_length
        header = [float(images.shape[0]), float(pts.shape[0]), float(c.timing.substeps)]
        packed = np.concatenate([header, p, m.ravel(), e.ravel(), images.ravel(),
                                 pts.ravel(), cum])  # fmt: skip
        for a in (p, packed):
            a.setflags(write=False)
        return cls(m, e, p, images, pts, cum, c.timing.substeps, packed)


@nb.njit(cache=True, inline="always")
def _unpack(model: np.ndarray):  # noqa: ANN202 - numba tuple
    k = int(model[0])
    n = int(model[1])
    if model.shape[0] < M_IMAGES + 4 * k + 3 * n:
        raise ValueError("packed model too short")
    p = model[M_PARAMS:M_WHEEL]
    m = mat(model, M_WHEEL, 3, 4, 4)
    e = mat(model, M_ENC, 3, 3, 3)
    o = M_IMAGES
    images = mat(model, o, k, 4, 4)
    o += 4 * k
    pts = mat(model, o, n, 2, 2)
    o += 2 * n
    cum = model[o : o + n]
    return p, m, e, images, pts, cum


@nb.njit(cache=True, inline="always")
def sense_one(
    s: np.ndarray, e: np.ndarray, p: np.ndarray, images: np.ndarray, noise: np.ndarray,
    o: int, obs: np.ndarray,
) -> int:  # fmt: skip
    """Fill the raw sensor packet ``obs`` (:data:`RAW_OBS_NAMES`) of one robot at state ``s``.

    The encoders read the true body velocity (eq. 30) with noise of eq. 32 from the
    standard normals ``noise[o:o+3]``; the camera looks from the TRUE pose and, if it
    detects an image, reports ``(x, y, wrapped theta)`` with noise of variance
    ``slope * d^2 + floor`` (``d``: distance to the image centre) from ``noise[o+3:o+6]``.
    An absent reading is zeros with ``camera_valid = 0``. The reference code's camera
    (``P_CAM_ALWAYS``) reads at every step: ``d`` is the distance to the field origin when
    no image is in view, the heading is not wrapped. Readings saturate at
    :func:`sensor_limits`. Returns the image index (in view of the true pose) or -1.
    """
    encoder_velocities(s, e, obs, O_ENC)
    lim = p[P_ENC_LIM]
    for j in range(3):
        r = noisy_reading(obs[O_ENC + j], p[P_ENC_SLOPE], p[P_ENC_FLOOR], noise[o + j])
        obs[O_ENC + j] = min(max(r, -lim), lim)
    k = -1
    d = 0.0
    if p[P_CAM_ON] > 0.0:
        k, d = camera_select(s[IX], s[IY], s[ITH], images, p[P_HALF_FOV])
    always = p[P_CAM_ON] > 0.0 and p[P_CAM_ALWAYS] > 0.0
    if k >= 0 or always:
        if k < 0:
            d = math.sqrt(s[IX] * s[IX] + s[IY] * s[IY])  # the reference: "image" at (0, 0)
        sd = math.sqrt(p[P_CAM_SLOPE] * d * d + p[P_CAM_FLOOR])
        obs[O_CAM] = min(max(s[IX] + sd * noise[o + 3], p[P_CAM_XLO]), p[P_CAM_XHI])
        obs[O_CAM + 1] = min(max(s[IY] + sd * noise[o + 4], p[P_CAM_YLO]), p[P_CAM_YHI])
        th = s[ITH] + sd * noise[o + 5]
        if always:
            obs[O_CAM + 2] = min(max(th, -p[P_CAM_THLIM]), p[P_CAM_THLIM])
        else:
            obs[O_CAM + 2] = wrap_angle(th)
        obs[O_VALID] = 1.0
    else:
        obs[O_CAM] = 0.0
        obs[O_CAM + 1] = 0.0
        obs[O_CAM + 2] = 0.0
        obs[O_VALID] = 0.0
    return k


@nb.njit(cache=True, _nrt=False)
def sense(work: np.ndarray, model: np.ndarray, rng: np.ndarray, select: np.ndarray) -> None:
    """Sensor packets of the robots where ``select`` without moving them (at reset); see
    :func:`sense_one`. Draws the encoder and camera normals from robot ``i``'s streams
    ``rng[i]`` (:class:`ftc_gym.noise.NoiseStreams`)."""
    p, m, e, images, pts, cum = _unpack(model)
    nsub = int(model[2])
    _check_shapes(work, rng, nsub)
    if select.shape[0] < work.shape[0]:
        raise ValueError("select must have N entries")
    o = 6 * nsub
    for i in range(work.shape[0]):
        if not select[i]:
            continue
        w = work[i]
        _sensor_normals(rng[i], w, W_NOISE + o)
        w[W_CAM] = sense_one(vec(w, W_STATE, 6), e, p, images, vec(w, W_NOISE, o + 6), o,
                             vec(w, W_OBS, 7))  # fmt: skip


def task_at_reset(work: np.ndarray, model: SimModel, select: np.ndarray | None = None) -> None:
    """The task quantities a step reports, at a reset: cross-track error (in) and distance
    to the path's end (in) of each robot where ``select`` (all by default), from its start
    pose and start arc length; progress gained, goal and off-field flags stay 0."""
    pts, cum = model.path_points, model.path_cumlen
    win = model.params[P_WINDOW]
    rows = range(work.shape[0]) if select is None else np.flatnonzero(select)
    for i in rows:
        w = work[i]
        x, y = w[W_STATE], w[W_STATE + 1]
        _, ct, _ = project_on_path(pts, cum, x, y, w[W_PROGRESS], win, win)
        w[W_TASK + T_CROSS] = ct
        w[W_TASK + T_GOALDIST] = math.hypot(pts[-1, 0] - x, pts[-1, 1] - y)


@nb.njit(cache=True, inline="always")
def _sensor_normals(st: np.ndarray, out: np.ndarray, oo: int) -> None:
    """The sensors' normals of a step into ``out[oo : oo + 6]``: 3 encoder, 3 camera."""
    fill_normals(st, 4 * STREAM_ENCODER, out, oo, 3)
    fill_normals(st, 4 * STREAM_CAMERA, out, oo + 3, 3)


@nb.njit(cache=True, inline="always")
def _check_shapes(work: np.ndarray, rng: np.ndarray, nsub: int) -> None:
    if work.shape[1] < WORK_DIM + noise_dim(nsub):
        raise ValueError("work rows are shorter than work_width(substeps)")
    if rng.shape[0] < work.shape[0] or rng.shape[1] < STATE_WORDS:
        raise ValueError("rng must have shape (N, 12): NoiseStreams.state")


def _control_step(
    work: np.ndarray, actions: np.ndarray, model: np.ndarray, rng: np.ndarray,
    chunks: int = 1,
) -> int:  # fmt: skip
    """Advance N robots by one control step, in place. Returns -1, or the index of the
    first robot whose action is not finite (then nothing at all has changed).

    ``actions`` is the flat ``(4 N,)`` float64 array of the N robots' commands. Per robot
    ``i`` (row ``work[i]``, layout ``W_*``): the action (fractions of the max wheel speed,
    ``actions[4 i : 4 i + 4]``) is clipped to [-1, 1] and scaled to rad/s; the truth
    takes ``substeps`` steps of eq. 25-26 driven by process normals drawn from the robot's
    streams ``rng[i]`` (:class:`ftc_gym.noise.NoiseStreams`: process, encoder, camera);
    the sensors read the new true state (:func:`sense_one`); the path progress is
    updated and the task quantities of :data:`TASK_NAMES` are written. ``chunks``: the
    robots are split into this many contiguous chunks (run on numba's threads by the
    parallel variant; pass its thread count).
    """
    n = work.shape[0]
    if actions.shape[0] < 4 * n:
        raise ValueError("actions must have 4 N entries")
    for i in range(n):
        for j in range(4):
            if not math.isfinite(actions[4 * i + j]):
                return i
    p, m, e, images, pts, cum = _unpack(model)
    nsub = int(model[2])
    _check_shapes(work, rng, nsub)
    o = 6 * nsub
    maxw = p[P_MAXW]
    win = p[P_WINDOW]
    last_seg = pts.shape[0] - 2
    nc = max(1, min(chunks, n))
    for c in nb.prange(nc):
        for i in range(c * n // nc, (c + 1) * n // nc):
            w = work[i]
            st = rng[i]
            s = vec(w, W_STATE, 6)
            wheels = vec(w, W_WHEELS, 4)
            bv = vec(w, W_BV, 3)
            z = vec(w, W_NOISE, o + 6)
            for j in range(4):
                wheels[j] = min(max(actions[4 * i + j], -1.0), 1.0) * maxw
            body_velocity_of(m, wheels, bv)
            fill_normals(st, 4 * STREAM_PROCESS, z, 0, o)
            _sensor_normals(st, z, o)
            truth_substeps(s, bv, p[P_DT], p[P_STD_POS], p[P_STD_VEL], z, nsub)
            w[W_CAM] = sense_one(s, e, p, images, z, o, vec(w, W_OBS, 7))
            s_new, ct, seg = project_on_path(pts, cum, s[IX], s[IY], w[W_PROGRESS], win, win)
            w[W_TASK + T_PROGRESS] = s_new - w[W_PROGRESS]
            w[W_PROGRESS] = s_new
            w[W_TASK + T_CROSS] = ct
            gx = pts[last_seg + 1, 0] - s[IX]
            gy = pts[last_seg + 1, 1] - s[IY]
            gd = math.sqrt(gx * gx + gy * gy)
            w[W_TASK + T_GOALDIST] = gd
            w[W_TASK + T_REACHED] = 1.0 if (seg == last_seg and gd <= p[P_GOAL_TOL]) else 0.0
            inside = p[P_XMIN] <= s[IX] <= p[P_XMAX] and p[P_YMIN] <= s[IY] <= p[P_YMAX]
            w[W_TASK + T_OFF] = 0.0 if inside else 1.0
    return -1


#: The control step, single-threaded (the default everywhere).
control_step = nb.njit(cache=True, _nrt=False)(variant(_control_step, "control_step"))
#: The same step with the robots spread over numba's threads (opt-in, batched envs).
control_step_parallel = nb.njit(cache=True, parallel=True, _nrt=False)(
    variant(_control_step, "control_step_parallel")
)
