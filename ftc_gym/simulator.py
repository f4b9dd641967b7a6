"""The raw sensor readings' layout and their saturation limits.

One control step of N robots (saturation, 1 ms truth steps, sensors, path tracking) is
the C core's (:class:`ftc_gym.core.CoreSimulator`, ``ftc_gym/_core/simulate.c``,
``sense.c``, ``task.c``); readable numpy versions of its equations are in
:mod:`ftc_gym.dynamics`, :mod:`ftc_gym.sensors` and :mod:`ftc_gym.paths`.
"""

from __future__ import annotations

import math

import numpy as np

from ftc_gym.config import EnvConfig

__all__ = ["RAW_OBS_DIM", "RAW_OBS_NAMES", "UNWRAPPED_HEADING_LIMIT", "sensor_limits"]

#: Layout of the raw observation: the packet's readings (encoders in in/s, the camera fix
#: in in and rad, and 1.0 when the fix is a reading).
RAW_OBS_NAMES = ("E_L", "E_R", "E_a", "camera_x", "camera_y", "camera_theta", "camera_valid")
RAW_OBS_DIM = len(RAW_OBS_NAMES)
#: Bound of the reference camera's unwrapped heading reading (rad), see :func:`sensor_limits`.
UNWRAPPED_HEADING_LIMIT = 1000.0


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
