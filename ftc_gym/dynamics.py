"""The 1 ms truth of the robot (paper eq. 22, 24, 25, 26).

Plain Python on float64 arrays: the readable statement of the equations the C core
(``ftc_gym/_core/simulate.c``) runs, and what the tests hold it to. Units: inches,
radians, seconds, rad/s for wheels.
"""

from __future__ import annotations

import math

import numpy as np

from ftc_gym.state import ITH, IVX, IVY, IW, IX, IY

__all__ = ["body_velocity_of", "transition", "truth_substeps"]


def body_velocity_of(m: np.ndarray, wheels: np.ndarray, out: np.ndarray) -> None:
    """``out[:] = m @ wheels``: the body velocity (in/s, rad/s) of wheel speeds (rad/s), eq. 24.

    ``m`` is :func:`ftc_gym.kinematics.wheel_matrix`.
    """
    for i in range(3):
        acc = 0.0
        for j in range(4):
            acc += m[i, j] * wheels[j]
        out[i] = acc


def transition(s: np.ndarray, body_vel: np.ndarray, dt: float) -> None:
    """In place, ``s <- f(s, u)`` of paper eq. 25 over ``dt`` seconds, noise-free.

    The position moves with the *previous* body velocity rotated into the field frame
    (eq. 22); the velocity becomes ``body_vel`` (eq. 24, ``body_vel = M u``). The truth and
    the EKF's prediction both call this function.
    """
    c = math.cos(s[ITH])
    sn = math.sin(s[ITH])
    vx = s[IVX]
    vy = s[IVY]
    s[IX] += dt * (vx * c - vy * sn)
    s[IY] += dt * (vx * sn + vy * c)
    s[ITH] += dt * s[IW]
    s[IVX] = body_vel[0]
    s[IVY] = body_vel[1]
    s[IW] = body_vel[2]


def truth_substeps(
    s: np.ndarray,
    body_vel: np.ndarray,
    dt: float,
    std_pos: float,
    std_vel: float,
    noise: np.ndarray,
    substeps: int,
) -> None:
    """In place, ``substeps`` truth steps of ``dt`` s under a constant wheel command.

    Each step is eq. 25 plus the process noise of eq. 26: the standard normals
    ``noise[6k : 6k + 6]`` of step ``k`` scaled by ``std_pos`` (x, y, theta) and
    ``std_vel`` (body velocity).
    """
    for k in range(substeps):
        transition(s, body_vel, dt)
        o = 6 * k
        s[IX] += std_pos * noise[o]
        s[IY] += std_pos * noise[o + 1]
        s[ITH] += std_pos * noise[o + 2]
        s[IVX] += std_vel * noise[o + 3]
        s[IVY] += std_vel * noise[o + 4]
        s[IW] += std_vel * noise[o + 5]
