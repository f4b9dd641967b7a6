"""Names of the state and measurement indices, and the one angle-wrapping helper.

State (paper eq. 19): ``s = [x, y, theta, xdot, ydot, thetadot]`` -- position in the
field frame (inches, radians), velocity in the body frame (in/s, rad/s).

Measurement (paper eq. 21): ``z = [x_m, y_m, theta_m, E_L, E_R, E_a]`` -- the camera's
pose fix (inches, radians) and the three dead-wheel encoder velocities (in/s).
"""

from __future__ import annotations

import math
from enum import IntEnum

import numpy as np

__all__ = ["S", "Z", "STATE_DIM", "MEAS_DIM", "wrap_angle", "wrap_angle_array"]


class S(IntEnum):
    """Indices of the state vector (paper eq. 19)."""

    X = 0
    Y = 1
    THETA = 2
    XDOT = 3
    YDOT = 4
    THETADOT = 5


class Z(IntEnum):
    """Indices of the measurement vector (paper eq. 21)."""

    X_M = 0
    Y_M = 1
    THETA_M = 2
    E_L = 3
    E_R = 4
    E_A = 5


STATE_DIM = 6
MEAS_DIM = 6

# Plain ints for the readable kernels (dynamics, sensors, models).
IX, IY, ITH, IVX, IVY, IW = 0, 1, 2, 3, 4, 5
IEL, IER, IEA = 3, 4, 5

_TWO_PI = 2.0 * math.pi
_PI = math.pi
_fmod = math.fmod


def wrap_angle(a: float) -> float:
    """Wrap an angle (radians) to the half-open interval (-pi, pi].

    Correct for every finite angle: ``fmod`` is exact, so even 1e20 rad wraps to the
    remainder of the nearest multiple of (the float) 2 pi, as ``math.remainder`` does.
    """
    if -_PI < a <= _PI:  # already wrapped: fmod would return it unchanged (the hot path)
        return float(a)
    r = _fmod(a, _TWO_PI)
    if r > _PI:
        r -= _TWO_PI
    elif r <= -_PI:
        r += _TWO_PI
    return r


def wrap_angle_array(a: np.ndarray) -> np.ndarray:
    """Vectorised :func:`wrap_angle` (radians, to (-pi, pi]) for numpy arrays."""
    x = np.array(a, dtype=np.float64)  # a copy
    out = (x > _PI) | ~(x > -_PI)  # those not in (-pi, pi] yet (and NaN)
    if out.any():  # the rest are returned as they are: fmod would not change them
        r = np.fmod(x[out], _TWO_PI)
        r = np.where(r > np.pi, r - _TWO_PI, r)
        x[out] = np.where(r <= -np.pi, r + _TWO_PI, r)
    return x
