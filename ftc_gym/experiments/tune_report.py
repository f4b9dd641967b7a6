"""``ftc-gym tune``'s results: the ``trials.json`` document, ``report.md`` and ``cost.png``."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path as FsPath
from typing import Any

from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from ftc_gym.config import FilterConfig
from ftc_gym.estimation.consistency import nees_band
from ftc_gym.experiments.tune import SCALES, TuneSettings

__all__ = ["COST_TEXT", "document", "report", "plot_cost"]

#: Each cost as the report states it (Chen et al. 2018, eq. 13 and 14).
COST_TEXT = {
    "nees": "|log(ANEES / 6)|: ANEES the mean over robots of each robot's mean NEES "
    "(needs the truth)",
    "nis": "|log(ANIS / k)|: ANIS the mean NIS per update, k the mean rows per update "
    "(innovations only)",
    "nees+nis": "|log(ANEES / 6)| + |log(ANIS / k)|: both consistent at once (needs the truth)",
}


def document(
    s: TuneSettings,
    start: FilterConfig,
    tuned: FilterConfig,
    rows: list[dict[str, Any]],
    best: int,
    wall_time_s: float,
) -> dict[str, Any]:
    """The run as a JSON-ready dict: settings, cost, the ANEES band for ``s.robots``
    runs, the start and tuned configs, the start trial (0) and the ``best`` trial, the
    trials until the ANEES first lay inside its band (None: never), every trial's row."""
    import optuna

    import ftc_gym

    inside = [r["number"] for r in rows if r.get("nees_inside")]
    return {
        "settings": dataclasses.asdict(s),
        "cost": COST_TEXT[s.cost],
        "nees_band": list(nees_band(s.robots)),
        "start": dataclasses.asdict(start),
        "tuned": dataclasses.asdict(tuned),
        "start_trial": rows[0],
        "best": rows[best],
        "trials_to_band": inside[0] + 1 if inside else None,
        "wall_time_s": wall_time_s,
        "versions": {"ftc_gym": ftc_gym.__version__, "optuna": optuna.__version__},
        "trials": rows,
    }


def _fmt(v: Any, spec: str = ".3f") -> str:
    if v is None:
        return "—"
    if isinstance(v, bool):
        return "yes" if v else "no"
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(format(x, spec) for x in v) + "]"
    return format(v, spec)


def _row(label: str, r: dict[str, Any]) -> str:
    if r["state"] != "complete":
        return f"| {label} | failed: {r.get('error', '')} |" + " |" * 8
    cells = [
        _fmt(r["anees"]),
        _fmt(r["nees_band"]),
        _fmt(r["nees_inside"]),
        _fmt(r["anis"]),
        _fmt(r["nis_dof"]),
        _fmt(r["nis_inside"]),
        _fmt(r["step_fraction"], ".1%"),
        _fmt(r["rmse_xy"]),
        _fmt(r["cost"], ".4f"),
    ]
    return f"| {label} | " + " | ".join(cells) + " |"


def report(doc: dict[str, Any]) -> str:
    """``report.md``: what was searched, the start and best trials side by side, the
    trials to the band, the wall time and the tuned scales."""
    s, best = doc["settings"], doc["best"]
    reached = doc["trials_to_band"]
    lines = [
        "# Filter tuning (`ftc-gym tune`)",
        "",
        f"Cost ({s['cost']}): {doc['cost']} (Chen et al. 2018). {s['trials']} Optuna TPE "
        f"trials (seed {s['seed']}), each {s['robots']} robots (seeds {s['seed']} .. "
        f"{s['seed'] + s['robots'] - 1}), mode {s['mode']}, {s['episode_time']:g} s episodes, "
        "pure pursuit on the truth; scales "
        f"{', '.join(s['scales'])} log-uniform in [{s['scale_range'][0]:g}, "
        f"{s['scale_range'][1]:g}] times the start config.",
        "",
        "| trial | ANEES | 95 % band | inside | ANIS | rows/update | ANIS inside | steps in "
        "per-step band | RMSE xy (in) | cost |",
        "|---|---|---|---|---|---|---|---|---|---|",
        _row("0 (start)", doc["start_trial"]),
        _row(f"{best['number']} (best)", best),
        "",
        f"ANEES inside its band ({_fmt(doc['nees_band'])}) "
        + (
            f"from trial {reached} of {s['trials']}."
            if reached
            else f"in none of {s['trials']} trials."
        )
        + f" Wall time {doc['wall_time_s']:.1f} s.",
        "",
        "Tuned scales (relative to the start):",
        "",
    ]
    for name, k in best["params"].items():
        lines.append(f"- {name} = {k:.4g} ({', '.join(SCALES[name])})")
    return "\n".join(lines) + "\n"


def plot_cost(path: FsPath, doc: dict[str, Any]) -> Figure:
    """``cost.png``: each trial's cost and the best so far; each trial's ANEES against
    its band (log scale)."""
    done = [r for r in doc["trials"] if r["state"] == "complete"]
    n = [r["number"] for r in done]
    best, low = [], math.inf
    for r in done:
        low = min(low, r["cost"])
        best.append(low)
    fig = Figure(figsize=(9, 3.6))
    FigureCanvasAgg(fig)
    ax = fig.add_subplot(1, 2, 1)
    ax.plot(n, [r["cost"] for r in done], "o", ms=3, label="trial")
    ax.step(n, best, where="post", color="k", lw=1.2, label="best so far")
    ax.set(xlabel="trial", ylabel=f"cost ({doc['settings']['cost']})", yscale="symlog")
    ax.legend(fontsize=8)
    ax = fig.add_subplot(1, 2, 2)
    lo, hi = doc["nees_band"]
    ax.axhspan(lo, hi, color="tab:green", alpha=0.25, label="95 % band")
    ax.plot(n, [r["anees"] for r in done], "o", ms=3, label="ANEES")
    ax.set(xlabel="trial", ylabel="ANEES", yscale="log")
    ax.legend(fontsize=8)
    fig.suptitle(f"ftc-gym tune: {doc['settings']['robots']} robots per trial", fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    return fig
