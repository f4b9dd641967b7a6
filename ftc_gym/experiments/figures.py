"""The paper's figures (7-13) from recorded episodes and trial rows, saved as PNG.

Uses matplotlib's object-oriented API on an Agg canvas (no display needed).
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path as FsPath
from typing import Any

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.patches import Circle, Rectangle

from ftc_gym.config import EncoderNoise, ProcessNoise
from ftc_gym.field import CircleObstacle, Field, RectObstacle
from ftc_gym.paths import Path

__all__ = [
    "draw_field",
    "fig_paths",
    "fig_velocity_fusion",
    "fig_covariance",
    "fig_cycles",
    "fig_period",
]


#: The true path is drawn over the estimate, thin and black on a wide pale red band, so
#: both show where they overlap (the camera keeps them within an inch).
TRUE_STYLE: dict[str, Any] = {"color": "black", "lw": 0.9, "zorder": 4}
ESTIMATE_STYLE: dict[str, Any] = {"color": "tab:red", "lw": 2.2, "alpha": 0.45, "zorder": 3}


def _save(fig: Figure, path: FsPath) -> FsPath:
    FigureCanvasAgg(fig)
    fig.savefig(path, dpi=110, bbox_inches="tight")
    return path


def draw_field(ax: Any, field: Field, path: Path | None = None) -> None:
    """Walls, images, obstacles and (optionally) the path's polyline on ``ax`` (inches)."""
    ax.add_patch(
        Rectangle(
            (field.xmin, field.ymin),
            field.xmax - field.xmin,
            field.ymax - field.ymin,
            fill=False,
            lw=1.5,
            color="0.2",
        )
    )
    for im in field.images:
        ax.plot(
            [im.p1[0], im.p2[0]],
            [im.p1[1], im.p2[1]],
            color="tab:green",
            lw=5,
            solid_capstyle="butt",
        )
    for ob in field.obstacles:
        if isinstance(ob, CircleObstacle):
            ax.add_patch(Circle(ob.centre, ob.radius, color="0.7"))
        elif isinstance(ob, RectObstacle):
            ax.add_patch(
                Rectangle((ob.xmin, ob.ymin), ob.xmax - ob.xmin, ob.ymax - ob.ymin, color="0.7")
            )
    if path is not None:
        p = path.points
        ax.plot(p[:, 0], p[:, 1], "s--", color="0.5", ms=3, lw=1, label="path")
    ax.set_aspect("equal")
    m = 5.0
    ax.set_xlim(field.xmin - m, field.xmax + m)
    ax.set_ylim(field.ymin - m, field.ymax + m)
    ax.set_xlabel("x (in)")
    ax.set_ylabel("y (in)")


def _truth_and_estimate(ax: Any, log: dict[str, np.ndarray], estimate_label: str) -> None:
    """A recorded run's true (x, y) path (in) drawn over its estimated one (zorder), the
    truth first in the legend."""
    ax.plot(log["state"][:, 0], log["state"][:, 1], label="true", **TRUE_STYLE)
    ax.plot(log["estimate"][:, 0], log["estimate"][:, 1], label=estimate_label, **ESTIMATE_STYLE)


def fig_paths(
    out: FsPath, field: Field, path: Path, logs: dict[str, dict[str, np.ndarray]]
) -> FsPath:
    """Paper Fig. 7/10: true and estimated trajectories, one panel per mode."""
    fig = Figure(figsize=(5.2 * len(logs), 4.8))
    for k, (mode, log) in enumerate(logs.items()):
        ax = fig.add_subplot(1, len(logs), k + 1)
        draw_field(ax, field, path)
        _truth_and_estimate(ax, log, "estimate")
        fused = log["camera_fused"].astype(bool)
        if fused.any():
            ax.plot(
                log["estimate"][fused, 0],
                log["estimate"][fused, 1],
                ".",
                ms=2,
                color="tab:green",
                zorder=3.5,  # on the estimate's band, under the truth
                label="camera fix fused",
            )
        ax.set_title(mode)
        ax.legend(loc="upper left", fontsize=7)
    fig.suptitle("Accuracy-test path (paper Fig. 7 and 10)")
    return _save(fig, out)


def fig_velocity_fusion(
    out: FsPath, logs: dict[str, dict[str, np.ndarray]], window: tuple[float, float] = (2.0, 5.0)
) -> FsPath:
    """Paper Fig. 9: body velocity xdot over time, truth vs model / odometry / fused."""
    fig = Figure(figsize=(9, 6))
    names = ("xdot (in/s)", "ydot (in/s)", "thetadot (rad/s)")
    for j in range(3):
        ax = fig.add_subplot(3, 1, j + 1)
        first = True
        for mode, log in logs.items():
            t = log["time"]
            sel = (t >= window[0]) & (t <= window[1])
            if first:
                ax.plot(t[sel], log["state"][sel, 3 + j], color="k", lw=1.6, label="true")
                first = False
            ax.plot(t[sel], log["estimate"][sel, 3 + j], lw=0.9, label=mode)
        ax.set_ylabel(names[j])
        if j == 0:
            ax.legend(fontsize=7, ncol=4)
    ax.set_xlabel("time (s)")
    fig.suptitle("Velocity fusion (paper Fig. 9): each mode's run on the same seed")
    return _save(fig, out)


def fig_covariance(
    out: FsPath, log: dict[str, np.ndarray], process: ProcessNoise, encoder: EncoderNoise
) -> FsPath:
    """Paper Fig. 8: summed velocity variances of Q and of R (from the encoder readings)."""
    t = log["time"]
    enc = log["raw"][:, 0:3]
    r_sum = (encoder.slope * enc**2 + encoder.floor).sum(axis=1)
    q_sum = np.full_like(t, 3.0 * process.velocity_var)
    fig = Figure(figsize=(8, 3.5))
    ax = fig.add_subplot(1, 1, 1)
    ax.plot(t, q_sum, label="Q: var(xdot)+var(ydot)+var(thetadot)")
    ax.plot(t, r_sum, label="R: var(E_L)+var(E_R)+var(E_a)")
    ax.set_xlabel("time (s)")
    ax.set_ylabel("summed variance")
    ax.set_title("Covariance comparison (paper Fig. 8)")
    ax.legend(fontsize=8)
    return _save(fig, out)


def fig_cycles(
    out: FsPath,
    curves: dict[str, tuple[np.ndarray, np.ndarray, np.ndarray]],
    field: Field,
    path: Path,
    example: dict[str, np.ndarray] | None = None,
) -> FsPath:
    """Paper Fig. 11-12: the cycle path, and position error against cycles (mean +- sem)."""
    fig = Figure(figsize=(11, 4.8))
    ax0 = fig.add_subplot(1, 2, 1)
    draw_field(ax0, field, path)
    if example is not None:
        _truth_and_estimate(ax0, example, "estimate (camera)")
        ax0.legend(fontsize=7, loc="upper right")
    ax0.set_title("Cycle path (paper Fig. 11)")
    ax = fig.add_subplot(1, 2, 2)
    for label, (x, mean, sem) in curves.items():
        ax.plot(x, mean, label=label)
        ax.fill_between(x, mean - sem, mean + sem, alpha=0.25)
    ax.set_xlabel("cycles")
    ax.set_ylabel("position error (in)")
    ax.set_title("Error accumulation over cycles (paper Fig. 12)")
    ax.legend(fontsize=8)
    return _save(fig, out)


def fig_period(
    out: FsPath, periods: Sequence[float], stats: dict[str, Sequence[dict[str, float]]]
) -> FsPath:
    """Paper Fig. 13: (x, y) error against the EKF period, log time axis."""
    fig = Figure(figsize=(7, 4))
    ax = fig.add_subplot(1, 1, 1)
    for metric, rows in stats.items():
        m = np.array([r["mean"] for r in rows])
        s = np.array([r["sem"] for r in rows])
        ax.errorbar(periods, m, yerr=s, marker="o", capsize=3, label=metric)
    ax.set_xscale("log")
    ax.set_xlabel("EKF and control period (s)")
    ax.set_ylabel("(x, y) error (in)")
    ax.set_title("Error against the filter period (paper Fig. 13)")
    ax.legend(fontsize=8)
    return _save(fig, out)
