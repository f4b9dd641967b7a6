"""The robot's sensors: three dead-wheel encoders and a field-of-view-gated camera.

Paper eq. 30-32 and the camera of reference-parameters.md, in plain Python: the readable
statement of what the C core (``ftc_gym/_core/sense.c``) runs. Units: inches, radians, in/s.
"""

from __future__ import annotations

import math

import numpy as np

from ftc_gym.state import ITH, IVX, IVY, IW, IX, IY, wrap_angle

__all__ = ["measurement_function", "encoder_velocities", "camera_select", "noisy_reading"]


def encoder_velocities(s: np.ndarray, e: np.ndarray, out: np.ndarray, offset: int) -> None:
    """``out[offset:offset+3] = E @ [xdot, ydot, thetadot]``: ``[E_L, E_R, E_a]`` in in/s (eq. 30).

    ``e`` is :func:`ftc_gym.kinematics.encoder_matrix`.
    """
    for i in range(3):
        out[offset + i] = e[i, 0] * s[IVX] + e[i, 1] * s[IVY] + e[i, 2] * s[IW]


def measurement_function(s: np.ndarray, e: np.ndarray, out: np.ndarray) -> None:
    """``out[:] = h(s)`` of paper eq. 31: ``[x, y, theta, E_L, E_R, E_a]``."""
    out[0] = s[IX]
    out[1] = s[IY]
    out[2] = s[ITH]
    encoder_velocities(s, e, out, 3)


def noisy_reading(value: float, slope: float, floor: float, normal: float) -> float:
    """``value`` plus noise of variance ``slope * value^2 + floor`` (eq. 32) from a N(0, 1) draw."""
    return value + math.sqrt(slope * value * value + floor) * normal


def camera_select(
    x: float, y: float, theta: float, images: np.ndarray, half_fov: float
) -> tuple[int, float]:
    """The image the camera detects from pose ``(x, y, theta)`` and the distance to its centre.

    An image ``[x1, y1, x2, y2]`` is detected only when both end points lie within
    ``half_fov`` (radians, boundary included) of the heading; of several, the nearest by
    distance to its centre wins. No occlusion, no range limit. Returns ``(-1, nan)`` when
    none is in view.
    """
    best = -1
    best_d = np.nan
    for k in range(images.shape[0]):
        b1 = wrap_angle(math.atan2(images[k, 1] - y, images[k, 0] - x) - theta)
        b2 = wrap_angle(math.atan2(images[k, 3] - y, images[k, 2] - x) - theta)
        if abs(b1) <= half_fov and abs(b2) <= half_fov:
            cx = 0.5 * (images[k, 0] + images[k, 2])
            cy = 0.5 * (images[k, 1] + images[k, 3])
            d = math.hypot(cx - x, cy - y)
            if best < 0 or d < best_d:
                best = k
                best_d = d
    return best, best_d
