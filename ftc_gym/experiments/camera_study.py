"""``ftc-gym camera-study``: what today's camera does to the paper's EKF, on the same
seeded trials throughout.

Every row runs ``trials`` robots (trial i on seed ``seed + i``) over a path, the
controller (pure pursuit) driving on the truth so that every row of a path sees the same
robot path, the paper's EKF in the camera mode estimating beside it. The sweeps, each on
the accuracy path (wall images) and the DECODE path (its two goal tags):

- latency 0-150 ms at 30 Hz, the naive filter and ``FilterConfig(latency_compensation=True)``;
- frame rate 10-120 Hz, no latency;
- outlier rate 0-20 % at 30 Hz, without and with ``FilterConfig(gate=0.999)``;
- each camera preset (``ftc_gym.config.CAMERA_PRESETS``), no latency.

The cell is the true position RMSE (in), mean and standard error over the trials.
``report.md`` holds the tables, ``results.json`` every row, and ``latency.png``,
``rate.png``, ``outliers.png`` and ``presets.png`` the figures.
"""

from __future__ import annotations

import json
import os
import time
from dataclasses import dataclass
from pathlib import Path as FsPath
from typing import Any

from ftc_gym.config import CAMERA_PRESETS
from ftc_gym.experiments.runner import mean_sem, run_episodes
from ftc_gym.output import check_out_folder, staged_folder
from ftc_gym.progress import optional_bar

__all__ = ["camera_study", "STUDY_PATHS", "OUTPUT_FILES", "sweeps"]

#: The paths studied: the paper's accuracy path and DECODE's.
STUDY_PATHS = ("accuracy", "decode")
OUTPUT_FILES = (
    "report.md",
    "results.json",
    "latency.png",
    "rate.png",
    "outliers.png",
    "presets.png",
)
LATENCIES_MS = (0, 20, 40, 60, 90, 120, 150)
RATES_HZ = (10, 20, 30, 50, 60, 90, 120)
OUTLIER_RATES = (0.0, 0.05, 0.1, 0.15, 0.2)
GATE = 0.999
STUDY_RATE = 30.0


@dataclass(frozen=True)
class Row:
    """One row of the study: its sweep, the swept value, the variant and the settings."""

    sweep: str
    value: Any
    variant: str
    camera: dict[str, Any]
    filter_config: dict[str, Any]


def sweeps() -> list[Row]:
    """Every row of a path's study, in the report's order."""
    rows = []
    for ms in LATENCIES_MS:
        cam = {"rate": STUDY_RATE, "latency": ms / 1000.0}
        rows.append(Row("latency", ms, "naive", cam, {}))
        rows.append(Row("latency", ms, "compensated", cam, {"latency_compensation": True}))
    rows += [Row("rate", hz, "EKF", {"rate": float(hz)}, {}) for hz in RATES_HZ]
    for q in OUTLIER_RATES:
        cam = {"rate": STUDY_RATE, "outlier_rate": q}
        rows.append(Row("outliers", q, "no gate", cam, {}))
        rows.append(Row("outliers", q, f"gate {GATE}", cam, {"gate": GATE}))
    rows += [Row("preset", name, "EKF", {"preset": name}, {}) for name in CAMERA_PRESETS]
    return rows


def _run(path: str, row: Row, trials: int, seed: int) -> dict[str, Any]:
    """One row on ``path``: the trials' position RMSE."""
    from ftc_gym.agents.pure_pursuit import PurePursuit
    from ftc_gym.vector import FTCMecanumVectorEnv

    venv = FTCMecanumVectorEnv(
        trials, observation="truth", path=path, camera=row.camera, filter_config=row.filter_config
    )
    cfg = venv.config
    pp = PurePursuit(cfg.path, geometry=cfg.geometry, n_envs=trials)
    runs = run_episodes(venv, pp, [seed + i for i in range(trials)])
    venv.close()
    return {
        "path": path,
        "sweep": row.sweep,
        "value": row.value,
        "variant": row.variant,
        "camera": row.camera,
        "filter_config": row.filter_config,
        "rmse_xy": mean_sem([r["rmse_xy"] for r in runs]),
        "camera_fixes": int(sum(r["camera_fixes"] for r in runs)),
        "gated_fixes": int(sum(r["gated_fixes"] for r in runs)),
        "late_fixes": int(sum(r["late_fixes"] for r in runs)),
    }


def camera_study(
    out: str | os.PathLike[str] = "camera-study",
    trials: int = 100,
    seed: int = 0,
    paths: tuple[str, ...] = STUDY_PATHS,
    figures_on: bool = True,
    progress: bool = True,
) -> dict[str, Any]:
    """Run the study and write :data:`OUTPUT_FILES` into ``out`` (staged beside it, moved
    in at the end; other files there are left alone). ``trials`` (>= 2) robots per row,
    trial i on seed ``seed + i``. Returns the results (``rows``, ``elapsed_s``, ``out``)."""
    t0 = time.perf_counter()
    if isinstance(trials, bool) or not isinstance(trials, int) or trials < 2:
        raise ValueError(f"trials must be an int >= 2 (a standard error needs two), got {trials!r}")
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise ValueError(f"seed must be an int >= 0, got {seed!r}")
    bad = [p for p in paths if p not in STUDY_PATHS]
    if bad or not paths:
        raise ValueError(f"paths must be among {STUDY_PATHS}, got {paths!r}")
    outdir = check_out_folder(out, OUTPUT_FILES)
    jobs = [(p, r) for p in paths for r in sweeps()]
    bar = optional_bar(progress, len(jobs), "camera-study", "row")
    rows = []
    try:
        for p, r in jobs:
            rows.append(_run(p, r, trials, seed))
            if bar is not None:
                bar.update(1)
    finally:
        if bar is not None:
            bar.close()
    results = {
        "trials": trials,
        "seed": seed,
        "paths": list(paths),
        "rows": rows,
        "elapsed_s": time.perf_counter() - t0,
    }
    with staged_folder(outdir, OUTPUT_FILES) as stage:
        (stage / "results.json").write_text(json.dumps(results, indent=2))
        (stage / "report.md").write_text(report_markdown(results))
        if figures_on:
            from ftc_gym.experiments.camera_figures import study_figures

            study_figures(stage, results)
    return {**results, "out": str(FsPath(out))}


def _cell(r: dict[str, Any]) -> str:
    m = r["rmse_xy"]
    return f"{m['mean']:.3f} +- {m['sem']:.3f}"


def _table(rows: list[dict[str, Any]], sweep: str, head: str, fmt: Any) -> list[str]:
    """One sweep's table: a row per swept value, a column per variant."""
    mine = [r for r in rows if r["sweep"] == sweep]
    variants = list(dict.fromkeys(r["variant"] for r in mine))
    values = list(dict.fromkeys(r["value"] for r in mine))
    out = [f"| {head} | " + " | ".join(variants) + " |", "|---" * (len(variants) + 1) + "|"]
    for v in values:
        cells = [
            _cell(r) for var in variants for r in mine if r["value"] == v and r["variant"] == var
        ]
        out.append(f"| {fmt(v)} | " + " | ".join(cells) + " |")
    return out


def report_markdown(results: dict[str, Any]) -> str:
    """The study's tables, one section per path (position RMSE, in, mean +- s.e.m.)."""
    lines = [
        "# Camera study",
        "",
        f"{results['trials']} seeded trials per cell (seeds {results['seed']}.."
        f"{results['seed'] + results['trials'] - 1}), pure pursuit driving on the truth, the "
        "paper's EKF in the camera mode; true position RMSE (in), mean +- s.e.m.",
    ]
    for path in results["paths"]:
        rows = [r for r in results["rows"] if r["path"] == path]
        lines += ["", f"## Path `{path}`", "", f"Latency ({STUDY_RATE:g} Hz camera):", ""]
        lines += _table(rows, "latency", "latency", lambda v: f"{v} ms")
        lines += ["", "Frame rate (no latency):", ""]
        lines += _table(rows, "rate", "frame rate", lambda v: f"{v} Hz")
        lines += ["", f"Outliers ({STUDY_RATE:g} Hz camera):", ""]
        lines += _table(rows, "outliers", "outlier rate", lambda v: f"{100 * v:g} %")
        lines += ["", "Camera presets (no latency):", ""]
        lines += _table(rows, "preset", "preset", lambda v: f"`{v}`")
    return "\n".join(lines) + "\n"
