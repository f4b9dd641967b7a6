"""Localization error metrics: per-episode accumulators and their summary.

The accumulator is a float64 vector (layout ``A_*``) updated by the compiled filter step
(:func:`accumulate`) and summarised (:func:`summarize_batch`: the readable statement;
the envs use the C core's ``ftc_score_summary``, tied to it by a test). Errors are estimate
minus truth at the same instant, the heading error wrapped to (-pi, pi].

"RMSE" here is the true root mean square. The paper's tables call
``sqrt(mean(distance))`` the "(x, y) RMSE" (reference-parameters.md, "A metric to get
right"); it is reported as ``paper_xy`` so both can be compared.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from ftc_gym.estimation.consistency import PER_STEP_BAND, nis_band
from ftc_gym.state import wrap_angle_array

__all__ = [
    "ACC_DIM",
    "accumulate",
    "summarize",
    "summarize_batch",
    "localization_metrics",
    "METRIC_NAMES",
    "COUNT_METRICS",
    "COUNT_FLAGS",
]

A_SQ = 0  # 6: sums of squared errors per state
A_DIST = 6  # sum of the position error distance
A_NEES = 7  # sum of NEES
A_COUNT = 8  # number of filter steps
A_FIXES = 9  # number of steps that fused a camera fix
A_NIS = 10  # sum of NIS over steps with an update
A_NIS_DOF = 11  # sum of the rows used by those updates
A_NIS_N = 12  # number of steps with an update
A_GATED = 13  # number of steps whose camera fix failed the gate
A_INSIDE = 14  # number of steps whose NEES lies inside the per-step 95 % band
A_LATE = 15  # number of late camera fixes fused at their capture (latency compensation)
A_STALE = 16  # number of late camera fixes dropped: older than the history or out of order
A_RECOVERED = 17  # number of pose restarts from the camera (recovery)
ACC_DIM = 18

METRIC_NAMES = (
    "rmse_x",
    "rmse_y",
    "rmse_xy",
    "rmse_theta",
    "rmse_xdot",
    "rmse_ydot",
    "rmse_thetadot",
    "paper_xy",
    "mean_nees",
    "mean_nis",
    "camera_fixes",
    "steps",
    "final_position_error",
    "gated_fixes",
    "nees_in_band",
    "anees_lo",
    "anees_hi",
    "anis_lo",
    "anis_hi",
    "nis_updates",
    "nis_rows",
    "late_fixes",
    "stale_fixes",
    "recoveries",
)


#: The metrics that count (int64 in a summary; the rest are float64).
COUNT_METRICS = frozenset(
    {
        "camera_fixes",
        "steps",
        "gated_fixes",
        "nis_updates",
        "nis_rows",
        "late_fixes",
        "stale_fixes",
        "recoveries",
    }
)
#: Per entry of :data:`METRIC_NAMES`: True for the counts (ints in ``info``).
COUNT_FLAGS: tuple[bool, ...] = tuple(name in COUNT_METRICS for name in METRIC_NAMES)


def accumulate(
    acc: np.ndarray,
    err: np.ndarray,
    nees: float,
    fused: bool,
    k: int,
    nis: float,
    gated: bool = False,
    late: bool = False,
    stale: bool = False,
    recovered: bool = False,
) -> None:
    """Add one filter step: error ``err`` (6, heading wrapped), its NEES, whether a camera
    fix was fused, the update's row count ``k`` and NIS, whether a fix failed the
    gate, whether a late fix was fused at its capture or dropped (latency
    compensation), and whether the filter restarted from the camera (recovery)."""
    for i in range(6):
        acc[A_SQ + i] += err[i] * err[i]
    acc[A_DIST] += math.sqrt(err[0] * err[0] + err[1] * err[1])
    acc[A_NEES] += nees
    acc[A_COUNT] += 1.0
    if fused:
        acc[A_FIXES] += 1.0
    if k > 0:
        acc[A_NIS] += nis
        acc[A_NIS_DOF] += k
        acc[A_NIS_N] += 1.0
    if gated:
        acc[A_GATED] += 1.0
    if late:
        acc[A_LATE] += 1.0
    if stale:
        acc[A_STALE] += 1.0
    if recovered:
        acc[A_RECOVERED] += 1.0
    lo, hi = PER_STEP_BAND
    if lo <= nees <= hi:
        acc[A_INSIDE] += 1.0


def summarize_batch(acc: np.ndarray, final_error: np.ndarray) -> dict[str, np.ndarray]:
    """The metrics of M episodes as arrays, from accumulators ``(M, ACC_DIM)`` and the last
    errors ``(M, 6)``. ``rmse_xy = sqrt(mean(dx^2 + dy^2))``;
    ``paper_xy = sqrt(mean(sqrt(dx^2 + dy^2)))``."""
    a = np.asarray(acc, dtype=np.float64).reshape(-1, ACC_DIM)
    fe = np.asarray(final_error, dtype=np.float64).reshape(-1, 6)
    n = np.maximum(a[:, A_COUNT], 1.0)
    ms = a[:, A_SQ : A_SQ + 6] / n[:, None]
    nis_n = a[:, A_NIS_N]
    return {
        "rmse_x": np.sqrt(ms[:, 0]),
        "rmse_y": np.sqrt(ms[:, 1]),
        "rmse_xy": np.sqrt(ms[:, 0] + ms[:, 1]),
        "rmse_theta": np.sqrt(ms[:, 2]),
        "rmse_xdot": np.sqrt(ms[:, 3]),
        "rmse_ydot": np.sqrt(ms[:, 4]),
        "rmse_thetadot": np.sqrt(ms[:, 5]),
        "paper_xy": np.sqrt(a[:, A_DIST] / n),
        "mean_nees": a[:, A_NEES] / n,
        "mean_nis": np.where(nis_n > 0, a[:, A_NIS] / np.maximum(nis_n, 1.0), 0.0),
        "camera_fixes": a[:, A_FIXES].astype(np.int64),
        "steps": a[:, A_COUNT].astype(np.int64),
        "final_position_error": np.hypot(fe[:, 0], fe[:, 1]),
        "gated_fixes": a[:, A_GATED].astype(np.int64),
        "nees_in_band": a[:, A_INSIDE] / n,
        **_bands(a),
        "nis_updates": a[:, A_NIS_N].astype(np.int64),
        "nis_rows": a[:, A_NIS_DOF].astype(np.int64),
        "late_fixes": a[:, A_LATE].astype(np.int64),
        "stale_fixes": a[:, A_STALE].astype(np.int64),
        "recoveries": a[:, A_RECOVERED].astype(np.int64),
    }


def _bands(a: np.ndarray) -> dict[str, np.ndarray]:
    """The 95 % bands of each episode's ANEES (one run of 6 dimensions: the per-step
    band) and ANIS (the mean of its updates' NIS: chi-square with their rows summed, over
    their count); NaN without steps or updates."""
    steps = a[:, A_COUNT] > 0
    dof, updates = a[:, A_NIS_DOF], a[:, A_NIS_N]
    lo, hi = PER_STEP_BAND
    anis = [
        nis_band(d, int(u)) if d > 0 and u > 0 else (math.nan, math.nan)
        for d, u in zip(dof, updates, strict=True)
    ]
    return {
        "anees_lo": np.where(steps, lo, np.nan),
        "anees_hi": np.where(steps, hi, np.nan),
        "anis_lo": np.array([b[0] for b in anis], dtype=np.float64),
        "anis_hi": np.array([b[1] for b in anis], dtype=np.float64),
    }


def summarize(acc: np.ndarray, final_error: np.ndarray) -> dict[str, Any]:
    """One episode's metrics as Python floats/ints (see :func:`summarize_batch`)."""
    return {k: v[0].item() for k, v in summarize_batch(acc, final_error).items()}


def localization_metrics(estimates: np.ndarray, truths: np.ndarray) -> dict[str, float]:
    """Offline RMSE metrics from logged ``(T, 6)`` estimates and true states (same instants)."""
    e = np.asarray(estimates, dtype=np.float64) - np.asarray(truths, dtype=np.float64)
    e[:, 2] = wrap_angle_array(e[:, 2])
    ms = (e**2).mean(axis=0)
    dist = np.hypot(e[:, 0], e[:, 1])
    names = ("x", "y", "theta", "xdot", "ydot", "thetadot")
    out = {f"rmse_{k}": float(math.sqrt(v)) for k, v in zip(names, ms, strict=True)}
    out["rmse_xy"] = float(math.sqrt(ms[0] + ms[1]))
    out["paper_xy"] = float(math.sqrt(dist.mean()))
    out["final_position_error"] = float(dist[-1])
    return out
