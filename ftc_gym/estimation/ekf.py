"""A generic Extended Kalman Filter (paper eq. 9-18) in plain numpy, with filterpy's names.

The readable statement of the equations the C filter (``ftc_gym/_core/ekf.c``) runs:
``tests/test_ekf_oracle.py`` runs the paper's filter written with it on the C filter's
packets and checks that the two agree; ``tests/test_ekf.py`` checks it against filterpy.

The names are filterpy's: state ``x``, covariance ``P``, state Jacobian ``F`` (the
paper's ``A``), process noise ``Q``, measurement Jacobian ``H``, measurement noise ``R``,
residual ``y``, its covariance ``S``, gain ``K``. As in filterpy's
``ExtendedKalmanFilter``, ``z=None`` skips an update and the covariance update is in
Joseph form; besides, a row mask drops the measurement rows a sensor did not deliver (no
fake huge variance) and angle rows get a wrapped residual.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import NamedTuple

import numpy as np

from ftc_gym.state import wrap_angle_array

__all__ = ["Update", "ekf_predict", "ekf_update", "ExtendedKalmanFilter"]


def ekf_predict(P: np.ndarray, F: np.ndarray, Q: np.ndarray) -> np.ndarray:
    """The predicted covariance ``F P F^T + Q`` (eq. 9), symmetrised.

    ``F`` is the state Jacobian (the paper's ``A``, eq. 17) at the state before the
    prediction. The mean is predicted by the model (``x = f(x, u)``, eq. 15).
    """
    P = F @ P @ F.T + Q
    return 0.5 * (P + P.T)


class Update(NamedTuple):
    """What :func:`ekf_update` returns: the new ``x`` and ``P``; the residual ``y``, its
    covariance ``S`` and the gain ``K`` over the rows used; ``nis = y^T S^-1 y``."""

    x: np.ndarray
    P: np.ndarray
    y: np.ndarray
    S: np.ndarray
    K: np.ndarray
    nis: float


def ekf_update(
    x: np.ndarray,
    P: np.ndarray,
    z: np.ndarray,
    hx: np.ndarray,
    H: np.ndarray,
    R: np.ndarray,
    mask: np.ndarray | None = None,
    angle: np.ndarray | None = None,
) -> Update:
    """The measurement update (eq. 10-12, with eq. 16 and 18) over the rows where ``mask``.

    ``z`` the measurement ``(m,)``, ``hx = h(x)`` the predicted one (eq. 16), ``H`` its
    Jacobian ``(m, n)`` at ``x`` (eq. 18), ``R`` the measurement covariance ``(m, m)``.
    ``mask`` (default: all rows) selects the rows the sensors delivered; the others take
    no part (their ``z`` may be NaN). ``angle`` marks the rows whose residual is an
    angle (rad), wrapped to (-pi, pi]. Over the rows used::

        y = z - h(x)                               the residual (eq. 11)
        S = H P H^T + R                            its covariance (eq. 10)
        K = P H^T S^-1                             the gain (eq. 10)
        x = x + K y                                (eq. 11)
        P = (I - K H) P (I - K H)^T + K R K^T      (eq. 12 in Joseph form), symmetrised

    With no row used, ``x`` and ``P`` are returned unchanged. Raises
    ``numpy.linalg.LinAlgError`` when ``S`` is not positive definite.
    """
    rows = np.ones(z.shape[0], dtype=np.bool_) if mask is None else np.asarray(mask, np.bool_)
    H = H[rows]
    R = R[np.ix_(rows, rows)]
    y = z[rows] - hx[rows]
    if angle is not None:
        wrap = np.asarray(angle, dtype=np.bool_)[rows]
        y[wrap] = wrap_angle_array(y[wrap])
    n = x.shape[0]
    if not rows.any():
        return Update(x, P, y, np.zeros((0, 0)), np.zeros((n, 0)), 0.0)
    S = H @ P @ H.T + R
    try:
        np.linalg.cholesky(S)
    except np.linalg.LinAlgError:
        raise np.linalg.LinAlgError(
            f"the residual covariance S = H P H^T + R is not positive definite: {S.tolist()}"
        ) from None
    K = np.linalg.solve(S.T, H @ P.T).T  # K = P H^T S^-1, from S^T K^T = H P^T
    x = x + K @ y
    I_KH = np.eye(n) - K @ H
    P = I_KH @ P @ I_KH.T + K @ R @ K.T
    return Update(x, 0.5 * (P + P.T), y, S, K, float(y @ np.linalg.solve(S, y)))


def _matrix(name: str, value: object, shape: tuple[int, ...]) -> np.ndarray:
    """``value`` as a float64 array of ``shape`` (a copy), else ``ValueError``."""
    try:
        a = np.array(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a real array of shape {shape}, got {value!r}") from None
    if a.shape != shape:
        raise ValueError(f"{name} must have shape {shape}, got shape {a.shape}")
    return a


def _dimension(name: str, value: object) -> int:
    """``value`` as an int >= 1, else ``ValueError`` naming ``name``."""
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 1:
        raise ValueError(f"{name} must be an int >= 1, got {value!r}")
    return int(value)


class ExtendedKalmanFilter:
    """A generic EKF over ``dim_x`` states and ``dim_z`` measurement rows.

    Attributes (filterpy's names): ``x`` (state), ``P`` (covariance), ``Q`` (process
    noise), ``R`` (measurement noise); after a step, ``F`` and ``H`` (the last
    Jacobians), ``y`` and ``S`` (the last residual and its covariance over the rows
    used), ``K`` (the last gain, ``(dim_x, rows used)``) and ``nis``. ``angle_rows``
    lists the measurement rows whose residual is an angle, wrapped to (-pi, pi].
    """

    def __init__(self, dim_x: int, dim_z: int, angle_rows: Sequence[int] = ()) -> None:
        self.dim_x = _dimension("dim_x", dim_x)
        self.dim_z = _dimension("dim_z", dim_z)
        self.x = np.zeros(self.dim_x)
        self.P = np.eye(self.dim_x)
        self.Q = np.eye(self.dim_x)
        self.R = np.eye(self.dim_z)
        self.F = np.eye(self.dim_x)
        self.H = np.zeros((self.dim_z, self.dim_x))
        self.angle = np.zeros(self.dim_z, dtype=np.bool_)
        for r in angle_rows:
            if not 0 <= r < self.dim_z:
                raise ValueError(f"angle_rows entries must be in [0, {self.dim_z}), got {r}")
            self.angle[r] = True
        self._no_update()

    def _no_update(self) -> None:
        self.y = np.zeros(0)
        self.S = np.zeros((0, 0))
        self.K = np.zeros((self.dim_x, 0))
        self.nis = 0.0

    def predict(
        self,
        fx: Callable[..., np.ndarray],
        FJacobian: Callable[..., np.ndarray],
        u: object = None,
        Q: np.ndarray | None = None,
    ) -> None:
        """``x = fx(x, u)`` (eq. 15) and ``P = F P F^T + Q`` (eq. 9) with
        ``F = FJacobian(x, u)`` at the old ``x`` (eq. 17); ``Q`` defaults to ``self.Q``."""
        n = self.dim_x
        F = _matrix("FJacobian(x, u)", FJacobian(self.x, u), (n, n))
        Qm = _matrix("Q", self.Q if Q is None else Q, (n, n))
        x = _matrix("fx(x, u)", fx(self.x, u), (n,))
        self.F = F
        self.x = x
        self.P = ekf_predict(self.P, F, Qm)

    def update(
        self,
        z: np.ndarray | None,
        HJacobian: Callable[[np.ndarray], np.ndarray],
        Hx: Callable[[np.ndarray], np.ndarray],
        R: np.ndarray | None = None,
        mask: np.ndarray | None = None,
    ) -> None:
        """Update with ``z`` (:func:`ekf_update`; ``None`` skips it): ``H = HJacobian(x)``,
        ``h(x) = Hx(x)``; rows where ``mask`` is False are dropped; ``R`` defaults to
        ``self.R``. Non-finite values in the used rows of ``z`` raise ``ValueError`` and a
        ``S`` that is not positive definite ``LinAlgError`` (nothing changes)."""
        if z is None:
            self._no_update()
            return
        m, n = self.dim_z, self.dim_x
        z = _matrix("z", z, (m,))
        rows = np.ones(m, np.bool_) if mask is None else np.asarray(mask, dtype=np.bool_)
        if rows.shape != (m,):
            raise ValueError(f"mask must have shape ({m},), got {rows.shape}")
        if not np.isfinite(z[rows]).all():
            raise ValueError(f"z must be finite on the used rows, got {z}")
        Rm = _matrix("R", self.R if R is None else R, (m, m))
        H = _matrix("HJacobian(x)", HJacobian(self.x), (m, n))
        hx = _matrix("Hx(x)", Hx(self.x), (m,))
        u = ekf_update(self.x, self.P, z, hx, H, Rm, rows, self.angle)
        self.H = H
        self.x, self.P, self.y, self.S, self.K, self.nis = u
