"""The replay figure: the estimate and the camera fixes over the field (the truth and a
reference estimate when the log has them), and the error over time inside the filter's
95 % bounds."""

from __future__ import annotations

from pathlib import Path as FsPath
from typing import Any

import numpy as np
from matplotlib.figure import Figure

from ftc_gym.experiments.figures import ESTIMATE_STYLE, TRUE_STYLE, _save, draw_field
from ftc_gym.replay.run import ReplayResult
from ftc_gym.state import wrap_angle_array

__all__ = ["fig_replay"]

#: The two-sided 95 % bound of a normal, in standard deviations.
Z95 = 1.959963984540054


def fig_replay(res: ReplayResult, out: FsPath) -> FsPath:
    """Save the replay's figure to ``out`` (PNG): the field on the left, the x, y and
    heading errors (or, without truth, the difference to the reference estimate, else
    the 95 % bounds alone) over time on the right."""
    fig = Figure(figsize=(13, 6.5))
    grid = fig.add_gridspec(3, 2, width_ratios=(1.1, 1.0))
    _field_panel(fig.add_subplot(grid[:, 0]), res)
    axes = [fig.add_subplot(grid[i, 1]) for i in range(3)]
    _error_panels(axes, res)
    fig.suptitle(
        f"{res.estimator} over {len(res.t)} packets ({res.t[-1]:.2f} s)"
        + (f", {len(res.gaps)} gaps" if res.gaps else "")
    )
    fig.tight_layout()
    return _save(fig, out)


def _field_panel(ax: Any, res: ReplayResult) -> None:
    log = res.log
    draw_field(ax, log.meta.field)
    if log.truth is not None:
        ax.plot(log.truth[:, 0], log.truth[:, 1], label="true", **TRUE_STYLE)
    ax.plot(res.mean[:, 0], res.mean[:, 1], label=f"{res.estimator} estimate", **ESTIMATE_STYLE)
    if log.reference is not None:
        ok = np.isfinite(log.reference[:, 0])
        ax.plot(*log.reference[ok, :2].T, ":", color="tab:blue", lw=1.2, label="reference")
    seen = log.camera_valid == 1
    if np.any(seen):
        ax.scatter(*log.camera[seen, :2].T, s=6, color="tab:green", label="camera fixes", zorder=5)
    ax.legend(loc="best", fontsize=8)


def _error_panels(axes: list[Any], res: ReplayResult) -> None:
    log = res.log
    t = res.t
    sd = np.sqrt(np.maximum(np.diagonal(res.covariance, axis1=1, axis2=2)[:, :3], 0.0))
    other, what = None, "error"
    if log.truth is not None:
        other = log.truth[:, :3]
    elif log.reference is not None:
        other, what = log.reference, "minus reference"
    labels = ("x (in)", "y (in)", "heading (rad)")
    for j, ax in enumerate(axes):
        ax.fill_between(t, -Z95 * sd[:, j], Z95 * sd[:, j], color="0.85", label="95 % bound")
        if other is not None:
            d = res.mean[:, j] - other[:, j]
            if j == 2:
                d = wrap_angle_array(d)
            ax.plot(t, d, color="tab:red", lw=0.9, label=what)
        for g in res.gaps:
            ax.axvline(g["t"], color="tab:orange", lw=0.6, alpha=0.6)
        ax.set_ylabel(labels[j])
        ax.grid(alpha=0.3)
    axes[0].legend(loc="upper right", fontsize=8)
    axes[-1].set_xlabel("t (s)")
