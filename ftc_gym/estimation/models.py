"""The paper's robot model for the EKF: f, A (eq. 25, 27), h, H (eq. 31, 33), Q (eq. 26),
R (eq. 32), over the state of eq. 19 and the measurement of eq. 21.

f and h are the very functions the truth uses (:func:`ftc_gym.dynamics.transition`,
:func:`ftc_gym.sensors.measurement_function`), here without noise. Each function fills
the array it is given. With :mod:`ftc_gym.estimation.ekf` they are the readable
statement of the filter the C core (``ftc_gym/_core/ekf.c``) runs
(``tests/test_ekf_oracle.py`` checks that the two agree). Units: inches, radians,
seconds.
"""

from __future__ import annotations

import math

import numpy as np

from ftc_gym.dynamics import body_velocity_of, transition
from ftc_gym.sensors import measurement_function
from ftc_gym.state import ITH, IVX, IVY, IW, IX, IY

__all__ = [
    "predict_state",
    "state_jacobian",
    "state_jacobian_at",
    "measure",
    "measurement_jacobian",
    "process_covariance",
    "measurement_covariance",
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


def measure(x: np.ndarray, e: np.ndarray, out: np.ndarray) -> None:
    """``out = h(x)`` of eq. 31 (eq. 16): the pose (eq. 28), and the encoder readings
    ``e v`` of the velocity (``e``: the encoder matrix of eq. 30)."""
    measurement_function(x, e, out)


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
