"""Mecanum and dead-wheel kinematics: THE wheel matrix and everything derived from it.

Units: wheel speeds in rad/s, body velocities ``[xdot, ydot, thetadot]`` in in/s and rad/s
(body frame: x forward, y left), encoder velocities in in/s.
"""

from __future__ import annotations

import numpy as np

from ftc_gym.config import RobotGeometry

__all__ = [
    "wheel_matrix",
    "wheel_mix",
    "encoder_matrix",
    "body_velocity",
    "wheel_speeds_for",
    "desaturate",
    "turn_rate_per_rim_speed",
]


def wheel_matrix(geometry: RobotGeometry) -> np.ndarray:
    """The ``(3, 4)`` matrix of paper eq. 23 mapping wheel speeds (rad/s) to body velocity.

    ``[xdot, ydot, thetadot] = M @ [m1, m2, m3, m4]``. The sign of the ``ydot`` row follows
    eq. 24 (``ydot = r/4 (m1 - m2 - m3 + m4)``), not the authors' code.
    """
    g = geometry
    k = 1.0 / (g.L + g.l)
    m = (g.r / 4.0) * np.array(
        [[1.0, 1.0, 1.0, 1.0], [1.0, -1.0, -1.0, 1.0], [-k, k, -k, k]], dtype=np.float64
    )
    m.setflags(write=False)
    return m


def wheel_mix(geometry: RobotGeometry) -> np.ndarray:
    """The ``(4, 3)`` pseudo-inverse of :func:`wheel_matrix`: body velocity -> wheel speeds.

    Controllers use it to turn a desired ``[xdot, ydot, thetadot]`` into wheel speeds, so
    they can never disagree with the simulated robot.

    The rows of the wheel matrix are orthogonal, so the pseudo-inverse is
    ``M.T / (row norms squared)``, computed element by element. ``np.linalg.pinv`` gives
    the same matrix to a few ulps, but its last bits depend on the CPU's BLAS kernels
    (``[1, 0.9999999999999997, -11.5]`` on an AVX2 machine, ``[1, 1, -11.5]`` under
    valgrind's CPU), and the controllers' commands with them.
    """
    m = wheel_matrix(geometry)
    norm2 = m[:, 0] * m[:, 0] + m[:, 1] * m[:, 1] + m[:, 2] * m[:, 2] + m[:, 3] * m[:, 3]
    mix = (m / norm2[:, None]).T.copy()
    mix.setflags(write=False)
    return mix


def turn_rate_per_rim_speed(geometry: RobotGeometry) -> float:
    """Body turn rate (rad/s) per unit of a heading command added to every wheel.

    The reference controller adds its heading output ``t`` to each wheel with coefficient
    +-1 in the turning pattern of :func:`wheel_mix`'s heading column (``m1 = x - y - t``,
    ``m2 = x + y + t``, ...). Through :func:`wheel_matrix` that pattern turns the robot at
    ``r / (L + l)`` rad/s per unit of ``t`` (1 / 11.5 with the reference geometry).
    """
    m = wheel_matrix(geometry)
    pattern = np.sign(wheel_mix(geometry)[:, 2])
    return float(m[2] @ pattern)


def encoder_matrix(geometry: RobotGeometry) -> np.ndarray:
    """The ``(3, 3)`` matrix of paper eq. 30: ``[E_L, E_R, E_a] = E @ [xdot, ydot, thetadot]``.

    A parallel pod at signed lateral position y reads ``xdot - y thetadot``, the
    perpendicular pod at signed forward position x reads ``ydot + x thetadot``
    (:attr:`~ftc_gym.config.RobotGeometry.pod_positions`; the paper's W, -W, -D).
    """
    left, right, perp = geometry.pod_positions
    e = np.array([[1.0, 0.0, -left], [1.0, 0.0, -right], [0.0, 1.0, perp]], dtype=np.float64)
    e.setflags(write=False)
    return e


def body_velocity(wheel_speeds: np.ndarray, geometry: RobotGeometry) -> np.ndarray:
    """Body velocity ``(..., 3)`` (in/s, rad/s) of wheel speeds ``(..., 4)`` (rad/s), eq. 24."""
    return np.asarray(wheel_speeds, dtype=np.float64) @ wheel_matrix(geometry).T


def wheel_speeds_for(body_vel: np.ndarray, geometry: RobotGeometry) -> np.ndarray:
    """Wheel speeds ``(..., 4)`` (rad/s) producing body velocity ``(..., 3)``, via the wheel mix."""
    return np.asarray(body_vel, dtype=np.float64) @ wheel_mix(geometry).T


def desaturate(wheels: np.ndarray, limit: float) -> np.ndarray:
    """Scale each row of wheel speeds ``(..., 4)`` down together so none exceeds ``limit``.

    Keeps the direction of the commanded body velocity (unlike clipping each wheel).
    Returns a new array; rows already inside the limit are unchanged.
    """
    w = np.asarray(wheels, dtype=np.float64)
    peak = np.abs(w).max(axis=-1, keepdims=True)
    return w / np.maximum(peak / limit, 1.0)
