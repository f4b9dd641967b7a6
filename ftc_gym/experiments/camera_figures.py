"""The camera study's figures (:mod:`ftc_gym.experiments.camera_study`): position RMSE
against latency, frame rate and outlier rate, one line per path and variant with its
standard error, and a bar per camera preset."""

from __future__ import annotations

from pathlib import Path as FsPath
from typing import Any

import numpy as np
from matplotlib.figure import Figure

from ftc_gym.experiments.figures import _save

__all__ = ["study_figures"]

#: Per sweep: the figure's file, its x label and how the swept value is plotted.
SWEEPS = {
    "latency": ("latency.png", "latency (ms), 30 Hz camera", lambda v: v),
    "rate": ("rate.png", "frame rate (Hz), no latency", lambda v: v),
    "outliers": ("outliers.png", "outlier rate (%), 30 Hz camera", lambda v: 100 * v),
}


def _line_figure(path: FsPath, rows: list[dict[str, Any]], sweep: str) -> FsPath:
    name, xlabel, x_of = SWEEPS[sweep]
    fig = Figure(figsize=(6.4, 4.0))
    ax = fig.add_subplot()
    mine = [r for r in rows if r["sweep"] == sweep]
    for key in dict.fromkeys((r["path"], r["variant"]) for r in mine):
        pts = [r for r in mine if (r["path"], r["variant"]) == key]
        x = np.array([x_of(r["value"]) for r in pts], dtype=float)
        y = np.array([r["rmse_xy"]["mean"] for r in pts])
        e = np.array([r["rmse_xy"]["sem"] for r in pts])
        label = f"{key[0]} path" + ("" if key[1] == "EKF" else f", {key[1]}")
        ax.errorbar(x, y, yerr=e, marker="o", ms=4, capsize=3, label=label)
    ax.set_xlabel(xlabel)
    ax.set_ylabel("true position RMSE (in)")
    ax.set_ylim(bottom=0.0)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    return _save(fig, path / name)


def _preset_figure(path: FsPath, rows: list[dict[str, Any]]) -> FsPath:
    mine = [r for r in rows if r["sweep"] == "preset"]
    presets = list(dict.fromkeys(r["value"] for r in mine))
    paths = list(dict.fromkeys(r["path"] for r in mine))
    fig = Figure(figsize=(6.4, 4.0))
    ax = fig.add_subplot()
    width = 0.8 / max(len(paths), 1)
    for j, p in enumerate(paths):
        cells = {r["value"]: r["rmse_xy"] for r in mine if r["path"] == p}
        x = np.arange(len(presets)) + (j - (len(paths) - 1) / 2) * width
        ax.bar(
            x,
            [cells[v]["mean"] for v in presets],
            width,
            yerr=[cells[v]["sem"] for v in presets],
            capsize=3,
            label=f"{p} path",
        )
    ax.set_xticks(np.arange(len(presets)), presets, rotation=15)
    ax.set_ylabel("true position RMSE (in)")
    ax.grid(alpha=0.3, axis="y")
    ax.legend(fontsize=8)
    return _save(fig, path / "presets.png")


def study_figures(folder: FsPath, results: dict[str, Any]) -> list[FsPath]:
    """Write the four figures into ``folder``; returns their paths."""
    rows = results["rows"]
    out = [_line_figure(folder, rows, s) for s in SWEEPS]
    out.append(_preset_figure(folder, rows))
    return out
