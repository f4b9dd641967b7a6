"""A generic Extended Kalman Filter (paper eq. 9-18) with filterpy's names.

Plain functions :func:`ekf_predict` and :func:`ekf_update` do the work (the readable
statement of the equations the C filter, ``ftc_gym/_core/ekf.c``, runs); the
:class:`ExtendedKalmanFilter` class wraps them for Python use, after filterpy's
``ExtendedKalmanFilter``: ``x, P, Q, R, K, y, S``, ``z=None`` skips an update, a row
mask drops the measurement rows a sensor did not deliver (no fake huge variance), angle
rows get a wrapped residual, and the covariance update is in Joseph form.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence

import numpy as np

from ftc_gym.state import wrap_angle

__all__ = [
    "ekf_predict",
    "ekf_update",
    "cholesky_solve_inplace",
    "workspace_size",
    "ExtendedKalmanFilter",
]


def workspace_size(dim_x: int, dim_z: int) -> int:
    """Length of the float64 scratch array :func:`ekf_predict` / :func:`ekf_update` need."""
    n, m = dim_x, dim_z
    return max(n * n, m * n + m * m + m + n * m + m * m + m * (n + 1) + 2 * n * n + n * m)


def ekf_predict(P: np.ndarray, A: np.ndarray, Q: np.ndarray, work: np.ndarray) -> None:
    """In place, ``P <- A P A^T + Q`` (eq. 9 with the Jacobian A of eq. 17), symmetrised.

    The mean is predicted by the caller (``x <- f(x, u)``, eq. 15), since f is the model's.
    ``work``: scratch of :func:`workspace_size` floats (no allocation on the hot path).
    """
    n = P.shape[0]
    ap = work  # A P, row-major (n, n); flat indexing: a reshape costs ~40 ns
    for i in range(n * n):
        ap[i] = 0.0
    for i in range(n):
        for k in range(n):
            a = A[i, k]
            if a != 0.0:
                for j in range(n):
                    ap[i * n + j] += a * P[k, j]
    for i in range(n):
        for j in range(i, n):
            acc = Q[i, j]
            for k in range(n):
                acc += ap[i * n + k] * A[j, k]
            P[i, j] = acc
    for i in range(n):  # the lower triangle still holds the old P: mirror the new upper one
        for j in range(i):
            P[i, j] = P[j, i]


def cholesky_solve_inplace(S: np.ndarray, k: int, B: np.ndarray) -> bool:
    """Solve ``S[:k,:k] X = B[:k]`` for X in place of ``B`` (B: ``(k, c)``) by Cholesky.

    ``S`` is overwritten with its lower Cholesky factor. Returns False (B untouched
    beyond garbage) when ``S`` is not positive definite.
    """
    for j in range(k):
        d = S[j, j]
        for m in range(j):
            d -= S[j, m] * S[j, m]
        if not d > 0.0:
            return False
        d = math.sqrt(d)
        S[j, j] = d
        for i in range(j + 1, k):
            acc = S[i, j]
            for m in range(j):
                acc -= S[i, m] * S[j, m]
            S[i, j] = acc / d
    c = B.shape[1]
    for col in range(c):
        for i in range(k):  # forward: L w = b
            acc = B[i, col]
            for m in range(i):
                acc -= S[i, m] * B[m, col]
            B[i, col] = acc / S[i, i]
        for i in range(k - 1, -1, -1):  # backward: L^T x = w
            acc = B[i, col]
            for m in range(i + 1, k):
                acc -= S[m, i] * B[m, col]
            B[i, col] = acc / S[i, i]
    return True


def _chol_solve_flat(w: np.ndarray, so: int, k: int, bo: int, c: int) -> bool:
    """:func:`cholesky_solve_inplace` on flat scratch: ``S`` is ``w[so:]`` as ``(k, k)``,
    ``B`` is ``w[bo:]`` as ``(k, c)``, both row-major (same operations, same order)."""
    for j in range(k):
        d = w[so + j * k + j]
        for m in range(j):
            d -= w[so + j * k + m] * w[so + j * k + m]
        if not d > 0.0:
            return False
        d = math.sqrt(d)
        w[so + j * k + j] = d
        for i in range(j + 1, k):
            acc = w[so + i * k + j]
            for m in range(j):
                acc -= w[so + i * k + m] * w[so + j * k + m]
            w[so + i * k + j] = acc / d
    for col in range(c):
        for i in range(k):  # forward: L w = b
            acc = w[bo + i * c + col]
            for m in range(i):
                acc -= w[so + i * k + m] * w[bo + m * c + col]
            w[bo + i * c + col] = acc / w[so + i * k + i]
        for i in range(k - 1, -1, -1):  # backward: L^T x = w
            acc = w[bo + i * c + col]
            for m in range(i + 1, k):
                acc -= w[so + m * k + i] * w[bo + m * c + col]
            w[bo + i * c + col] = acc / w[so + i * k + i]
    return True


def ekf_update(
    x: np.ndarray,
    P: np.ndarray,
    z: np.ndarray,
    zp: np.ndarray,
    H: np.ndarray,
    R: np.ndarray,
    mask: np.ndarray,
    angle: np.ndarray,
    y_out: np.ndarray,
    S_out: np.ndarray,
    work: np.ndarray,
) -> tuple[int, float]:
    """In place, the measurement update (eq. 10-12, 16, 18) with the rows where ``mask``.

    ``z`` the measurement, ``zp = h(x)`` the predicted one, ``H`` the Jacobian ``(m, n)``,
    ``R`` the measurement covariance ``(m, m)``. Residual ``y = z - zp``, wrapped to
    (-pi, pi] on rows where ``angle``. ``S = H P H^T + R``, ``K = P H^T S^-1``,
    ``x += K y``, ``P = (I - K H) P (I - K H)^T + K R K^T`` (Joseph form), symmetrised.
    The used rows' ``y`` and ``S`` are written compacted to ``y_out[:k]``,
    ``S_out[:k, :k]`` (the rest zero). Returns ``(k, NIS = y^T S^-1 y)``; ``k = 0`` changes
    nothing; ``k = -1`` means S was not positive definite (nothing changed).
    ``work``: scratch of :func:`workspace_size` floats (no allocation on the hot path).
    """
    m = z.shape[0]
    for i in range(m):  # no slice assignment: it costs more than the loop
        y_out[i] = 0.0
        for j in range(m):
            S_out[i, j] = 0.0
    k = 0
    for i in range(m):
        if mask[i]:
            k += 1
    if k == 0:
        return 0, 0.0
    if k == m:  # all rows: the same update with k the array's size, which the compiler
        # knows when the caller's arrays have literal sizes (then it unrolls: ~2x faster)
        return _update_rows(x, P, z, zp, H, R, mask, angle, y_out, S_out, work, m)
    return _update_rows(x, P, z, zp, H, R, mask, angle, y_out, S_out, work, k)


def _update_rows(
    x: np.ndarray,
    P: np.ndarray,
    z: np.ndarray,
    zp: np.ndarray,
    H: np.ndarray,
    R: np.ndarray,
    mask: np.ndarray,
    angle: np.ndarray,
    y_out: np.ndarray,
    S_out: np.ndarray,
    work: np.ndarray,
    k: int,
) -> tuple[int, float]:
    """The body of :func:`ekf_update` for its ``k`` (> 0) used rows."""
    n = x.shape[0]
    m = z.shape[0]
    w = work
    hs = 0  # Hs (k, n)
    rs = hs + k * n  # Rs (k, k)
    yo = rs + k * k  # y (k)
    po = yo + k  # P H^T (n, k)
    so = po + n * k  # S = H P H^T + R (k, k)
    ro = so + k * k  # rhs (k, n + 1)
    io = ro + k * (n + 1)  # I - K H (n, n)
    to = io + n * n  # (I - K H) P (n, n)
    ko = to + n * n  # K Rs (n, k)
    c = n + 1
    a = 0
    for i in range(m):
        if mask[i]:
            d = z[i] - zp[i]
            w[yo + a] = wrap_angle(d) if angle[i] else d
            for j in range(n):
                w[hs + a * n + j] = H[i, j]
            b = 0
            for q in range(m):
                if mask[q]:
                    w[rs + a * k + b] = R[i, q]
                    b += 1
            a += 1
    for r in range(n):
        for b in range(k):
            acc = 0.0
            for j in range(n):
                h = w[hs + b * n + j]
                if h != 0.0:
                    acc += P[r, j] * h
            w[po + r * k + b] = acc
    for a in range(k):
        for b in range(k):
            acc = w[rs + a * k + b]
            for j in range(n):
                h = w[hs + a * n + j]
                if h != 0.0:
                    acc += h * w[po + j * k + b]
            w[so + a * k + b] = acc
    for a in range(k):
        y_out[a] = w[yo + a]
        for b in range(k):
            S_out[a, b] = w[so + a * k + b]
    for a in range(k):
        for j in range(n):
            w[ro + a * c + j] = w[po + j * k + a]
        w[ro + a * c + n] = w[yo + a]
    if not _chol_solve_flat(w, so, k, ro, c):
        return -1, np.nan
    nis = 0.0
    for a in range(k):
        nis += w[yo + a] * w[ro + a * c + n]
    for j in range(n):  # x += K y
        acc = 0.0
        for a in range(k):
            acc += w[ro + a * c + j] * w[yo + a]
        x[j] += acc
    for r in range(n):
        for j in range(n):
            acc = 1.0 if r == j else 0.0
            for a in range(k):
                acc -= w[ro + a * c + r] * w[hs + a * n + j]
            w[io + r * n + j] = acc
    for r in range(n):
        for j in range(n):
            acc = 0.0
            for q in range(n):
                acc += w[io + r * n + q] * P[q, j]
            w[to + r * n + j] = acc
    for r in range(n):
        for b in range(k):
            acc = 0.0
            for a in range(k):
                acc += w[ro + a * c + r] * w[rs + a * k + b]
            w[ko + r * k + b] = acc
    for r in range(n):
        for j in range(r, n):
            acc = 0.0
            for q in range(n):
                acc += w[to + r * n + q] * w[io + j * n + q]
            for b in range(k):
                acc += w[ko + r * k + b] * w[ro + b * c + j]
            P[r, j] = acc
    for r in range(n):
        for j in range(r):
            P[r, j] = P[j, r]
    return k, nis


def _matrix(name: str, value: object, shape: tuple[int, ...]) -> np.ndarray:
    """``value`` as a contiguous float64 array of ``shape``, else ``ValueError``."""
    try:
        a = np.ascontiguousarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a real array of shape {shape}, got {value!r}") from None
    if a.shape != shape:
        raise ValueError(f"{name} must have shape {shape}, got shape {a.shape}")
    return a.copy() if a is value else a


class ExtendedKalmanFilter:
    """A generic EKF over ``dim_x`` states and ``dim_z`` measurement rows.

    Attributes (filterpy's names): ``x`` (state), ``P`` (covariance), ``Q`` (process
    noise), ``R`` (measurement noise), ``K`` (last gain, ``(dim_x, k)``), ``y`` and ``S``
    (last residual and its covariance over the rows used), ``nis``. ``angle_rows`` lists
    measurement rows whose residual is wrapped to (-pi, pi].
    """

    def __init__(self, dim_x: int, dim_z: int, angle_rows: Sequence[int] = ()) -> None:
        if dim_x < 1 or dim_z < 1:
            raise ValueError(f"dim_x and dim_z must be >= 1, got {dim_x}, {dim_z}")
        self.dim_x = int(dim_x)
        self.dim_z = int(dim_z)
        self.x = np.zeros(dim_x)
        self.P = np.eye(dim_x)
        self.Q = np.eye(dim_x)
        self.R = np.eye(dim_z)
        self.angle = np.zeros(dim_z, dtype=np.bool_)
        for r in angle_rows:
            if not 0 <= r < dim_z:
                raise ValueError(f"angle_rows entries must be in [0, {dim_z}), got {r}")
            self.angle[r] = True
        self.y = np.zeros(0)
        self.S = np.zeros((0, 0))
        self.K = np.zeros((dim_x, 0))
        self.nis = 0.0
        self._work = np.empty(workspace_size(self.dim_x, self.dim_z))

    def predict(
        self,
        fx: Callable[..., np.ndarray],
        FJacobian: Callable[..., np.ndarray],
        u: object = None,
        Q: np.ndarray | None = None,
    ) -> None:
        """``x <- fx(x, u)``, ``P <- A P A^T + Q`` with ``A = FJacobian(x, u)`` at the old x."""
        n = self.dim_x
        A = _matrix("FJacobian(x, u)", FJacobian(self.x, u), (n, n))
        Qm = _matrix("Q", self.Q if Q is None else Q, (n, n))
        x_new = _matrix("fx(x, u)", fx(self.x, u), (n,))
        self.x = x_new
        ekf_predict(self.P, A, np.ascontiguousarray(Qm), self._work)

    def update(
        self,
        z: np.ndarray | None,
        HJacobian: Callable[[np.ndarray], np.ndarray],
        Hx: Callable[[np.ndarray], np.ndarray],
        R: np.ndarray | None = None,
        mask: np.ndarray | None = None,
    ) -> None:
        """Update with ``z`` (``None`` skips); rows where ``mask`` is False are dropped.

        ``HJacobian(x)`` gives H, ``Hx(x)`` the predicted measurement. Non-finite values in
        the used rows of ``z`` raise ``ValueError`` (nothing changes).
        """
        if z is None:
            self.y = np.zeros(0)
            self.S = np.zeros((0, 0))
            self.K = np.zeros((self.dim_x, 0))
            self.nis = 0.0
            return
        z = _matrix("z", z, (self.dim_z,))
        msk = np.ones(self.dim_z, np.bool_) if mask is None else np.asarray(mask, np.bool_)
        if not np.isfinite(z[msk]).all():
            raise ValueError(f"z must be finite on the used rows, got {z}")
        m, n = self.dim_z, self.dim_x
        Rm = _matrix("R", self.R if R is None else R, (m, m))
        H = _matrix("HJacobian(x)", HJacobian(self.x), (m, n))
        zp = _matrix("Hx(x)", Hx(self.x), (m,))
        if msk.shape != (m,):
            raise ValueError(f"mask must have shape ({m},), got {msk.shape}")
        P_prior = self.P.copy()
        y_out = np.zeros(self.dim_z)
        S_out = np.zeros((self.dim_z, self.dim_z))
        k, nis = ekf_update(
            self.x,
            self.P,
            z,
            zp,
            H,
            np.ascontiguousarray(Rm),
            msk,
            self.angle,
            y_out,
            S_out,
            self._work,
        )
        if k < 0:
            raise np.linalg.LinAlgError("innovation covariance S is not positive definite")
        self.y = y_out[:k].copy()
        self.S = S_out[:k, :k].copy()
        Hs = H[msk]
        self.K = P_prior @ Hs.T @ np.linalg.inv(self.S) if k else np.zeros((self.dim_x, 0))
        self.nis = float(nis)
