"""The localization modes of the paper's tables (section 6.2-6.3), chosen by name.

How each maps onto the filter (``ekf.c``, ``ftc_ekf_step``):

``"model"``
    Prediction only (eq. 15 and 9): ``x <- f(x, u)``, ``P <- A P A^T + Q``; no update.
    The velocity estimate is the commanded body velocity ``M u``.
``"odometry"``
    The encoders alone give the velocity: the paper makes the velocity prediction
    uninformative through its variance; we take that limit exactly (Q's velocity
    variance -> infinity). The prediction moves the pose with the previous velocity
    estimate; then ``v = E^-1 z_enc``, ``P_vv = E^-1 R_enc E^-T`` and the pose/velocity
    cross-covariance is zero (it is zero after every prediction, since eq. 27's velocity
    rows are zero). The pose is never updated.
``"model+odometry"``
    Prediction, then the EKF update with the three encoder rows (eq. 31-33).
``"model+odometry+camera"`` (the default)
    As above, plus the three camera rows on steps where the camera reported an image;
    other steps have no camera rows (a mask), not a huge variance.
"""

from __future__ import annotations

__all__ = ["MODES", "MODE_IDS", "mode_id", "uses_camera"]

MODES = ("model", "odometry", "model+odometry", "model+odometry+camera")
MODE_IDS = {name: i for i, name in enumerate(MODES)}
MODEL, ODOMETRY, MODEL_ODOMETRY, MODEL_ODOMETRY_CAMERA = range(4)


def mode_id(name: str) -> int:
    """The integer id of a mode name, or ``ValueError`` listing the modes."""
    try:
        return MODE_IDS[name]
    except (KeyError, TypeError):
        raise ValueError(f"localization must be one of {list(MODES)}, got {name!r}") from None


def uses_camera(name: str) -> bool:
    """True for the modes that fuse the camera."""
    return mode_id(name) == MODEL_ODOMETRY_CAMERA
