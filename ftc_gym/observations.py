"""What a policy can observe: the layouts and bounds of the raw readings and of the
policy features.

- The raw readings (:data:`RAW_OBS_NAMES`): a sensor packet's encoder velocities (in/s,
  eq. 30-32), camera fix (in, rad; eq. 32) and whether the fix is a reading, written by
  the C core (``ftc_readings``) as float32; they saturate at :func:`sensor_limits`.
- The policy features (:data:`OBS_NAMES`): an estimate (or, for the oracle, the truth),
  the log of its covariance's diagonal and the path-following task's terms, computed by
  the C core every control step (``task.c``, ``ftc_features_update``); they saturate at
  :func:`observation_bounds`.

:mod:`ftc_gym.regimes` selects an observation's columns from these two.
"""

from __future__ import annotations

import math

import numpy as np

from ftc_gym.config import EnvConfig

__all__ = [
    "RAW_OBS_DIM",
    "RAW_OBS_NAMES",
    "UNWRAPPED_HEADING_LIMIT",
    "sensor_limits",
    "OBS_NAMES",
    "OBS_DIM",
    "observation_bounds",
]

#: Layout of the raw observation: the packet's readings (encoders in in/s, the camera fix
#: in in and rad, and 1.0 when the fix is a reading).
RAW_OBS_NAMES = ("E_L", "E_R", "E_a", "camera_x", "camera_y", "camera_theta", "camera_valid")
RAW_OBS_DIM = len(RAW_OBS_NAMES)
#: Bound of the reference camera's unwrapped heading reading (rad), see :func:`sensor_limits`.
UNWRAPPED_HEADING_LIMIT = 1000.0

#: Layout of the policy observation (estimate, or truth for the oracle).
OBS_NAMES = (
    "x",
    "y",
    "theta",
    "xdot",
    "ydot",
    "thetadot",
    "log_var_x",
    "log_var_y",
    "log_var_theta",
    "log_var_xdot",
    "log_var_ydot",
    "log_var_thetadot",
    "lookahead_x_body",
    "lookahead_y_body",
    "progress_fraction",
    "distance_to_goal",
)
OBS_DIM = len(OBS_NAMES)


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
    enc = 10.0 * v * (1.0 + max(abs(p) for p in g.pod_positions) / (g.L + g.l))
    f = config.field
    sx = f.xmax - f.xmin
    sy = f.ymax - f.ymin
    th = UNWRAPPED_HEADING_LIMIT if config.camera.report == "always" else math.pi
    lo = np.array([-enc, -enc, -enc, f.xmin - sx, f.ymin - sy, -th, 0.0])
    hi = np.array([enc, enc, enc, f.xmax + sx, f.ymax + sy, th, 1.0])
    return lo, hi


def observation_bounds(env: EnvConfig) -> tuple[np.ndarray, np.ndarray]:
    """Low and high bounds of the policy observation (:data:`OBS_NAMES`); it saturates
    there, like the raw sensors (:func:`sensor_limits`).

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
    w = v / (g.L + g.l)
    hi = np.array([f.xmax + sx, f.ymax + sy, math.pi, v, v, w, *([710.0] * 6), far, far, 1.0, far])
    lo = np.array(
        [f.xmin - sx, f.ymin - sy, -math.pi, -v, -v, -w, *([-710.0] * 6), -far, -far, 0.0, 0.0]
    )
    return lo, hi
