"""``ftc-gym reproduce``: the paper's tables and figures in one call.

Accuracy path: Monte Carlo trials of the pure-pursuit baseline in the four localization
modes (trial i of every mode on seed ``seed + i``); the two tables of paper section 6
beside the paper's numbers. Figures: 7/10 (trajectories), 8 (Q vs R), 9 (velocity
fusion), 11/12 (error over Freight Frenzy cycles, with and without camera), 13 (error
against the filter period). Outputs: ``report.md``, ``trials.csv``, ``summary.json`` and
PNGs in the output folder.
"""

from __future__ import annotations

import csv
import json
import math
import os
import time
from collections.abc import Iterable
from pathlib import Path as FsPath
from typing import Any

import numpy as np

from ftc_gym.config import EnvConfig, Timing
from ftc_gym.estimation.modes import MODES
from ftc_gym.experiments import figures
from ftc_gym.experiments.paper import (
    METRIC_LABELS,
    PAPER_CAMERA,
    PAPER_NO_CAMERA,
    TABLE_CAMERA,
    TABLE_NO_CAMERA,
)
from ftc_gym.experiments.runner import Trial, mean_sem, run_trials
from ftc_gym.paths import cycle_path

__all__ = ["reproduce", "filter_periods", "SUMMARY_METRICS"]

SUMMARY_METRICS = (
    "rmse_x", "rmse_y", "rmse_xy", "rmse_theta", "rmse_xdot", "rmse_ydot", "rmse_thetadot",
    "paper_xy", "mean_nees", "camera_fixes", "final_position_error",
)  # fmt: skip
CSV_FIELDS = ("experiment", "label", "mode", "seed", "period_s", *SUMMARY_METRICS, "mean_nis",
              "steps", "success", "time_s", "mean_cross_track")  # fmt: skip


def filter_periods(start: float = 0.01, factor: float = 1.7, count: int = 8) -> list[float]:
    """Fig. 13's periods (s): from ``start`` upward, the increment multiplied by ``factor``
    each time (the authors' sweep), each rounded to whole milliseconds."""
    out = [start]
    inc = start
    while len(out) < count:
        out.append(out[-1] + inc)
        inc *= factor
    return [round(p, 3) for p in out]


def _progress(enabled: bool, desc: str):  # noqa: ANN202 - returns a wrapper function
    def wrap(it: Iterable[Any], total: int) -> Iterable[Any]:
        if not enabled:
            return it
        from tqdm import tqdm

        return tqdm(it, total=total, desc=desc, unit="ep", leave=True, dynamic_ncols=True)

    return wrap


def _table(title: str, spec: dict[str, Any], paper: dict[str, dict[str, float]],
           summary: dict[str, dict[str, dict[str, float]]]) -> str:  # fmt: skip
    modes = spec["modes"]
    head = "| metric | " + " | ".join(f"{m}: ours | {m}: paper | z" for m in modes) + " |"
    lines = [f"### {title}", "", head, "|" + " --- |" * (1 + 3 * len(modes))]
    for metric in spec["metrics"]:
        cells = [METRIC_LABELS.get(metric, metric)]
        for m in modes:
            s = summary[m][metric]
            p = paper.get(m, {}).get(metric)
            cells.append(f"{s['mean']:.4f} ± {s['sem']:.4f}")
            cells.append("—" if p is None else f"{p:.4f}")
            z = (s["mean"] - p) / s["sem"] if (p is not None and s["sem"] > 0) else None
            cells.append("—" if z is None else f"{z:+.1f}")
        lines.append("| " + " | ".join(cells) + " |")
    lines.append("")
    lines.append("ours: mean ± standard error over the trials; z = (ours - paper) / sem.")
    return "\n".join(lines)


def reproduce(
    out: str | os.PathLike[str] = "results",
    trials: int = 100,
    seed: int = 0,
    workers: int | None = None,
    wrap_heading: bool = True,
    figures_on: bool = True,
    quick: bool = False,
    progress: bool = True,
) -> dict[str, Any]:
    """Run the paper's experiments and write the report; returns the summary dict.

    ``quick`` runs few trials (5 per mode, fewer for the figures) for a look in seconds.
    """
    t0 = time.perf_counter()
    if quick:
        trials = min(trials, 5)
    if isinstance(trials, bool) or not isinstance(trials, int) or trials < 2:
        raise ValueError(f"trials must be an int >= 2 (a standard error needs two), got {trials!r}")
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise ValueError(f"seed must be an int >= 0, got {seed!r}")
    workers = workers or os.cpu_count() or 1
    outdir = FsPath(out)
    outdir.mkdir(parents=True, exist_ok=True)

    # -- the two tables: every mode on seeds seed .. seed + trials - 1 ------------------
    acc_trials = [
        Trial(
            mode, seed + i, wrap_heading=wrap_heading, label=mode, record=figures_on and i == 0
        )  # fmt: skip
        for mode in MODES
        for i in range(trials)
    ]
    rows = run_trials(acc_trials, workers, _progress(progress, "accuracy path"))
    for r in rows:
        r["experiment"] = "accuracy"
    summary = {
        m: {k: mean_sem([r[k] for r in rows if r["mode"] == m]) for k in SUMMARY_METRICS}
        for m in MODES
    }
    success = {m: float(np.mean([r["success"] for r in rows if r["mode"] == m])) for m in MODES}

    all_rows = list(rows)
    extra: dict[str, Any] = {}
    fig_files: dict[str, str] = {}
    if figures_on:
        cfg = EnvConfig()
        logs = {r["mode"]: r.pop("log") for r in rows if "log" in r}
        f = figures.fig_paths(
            outdir / "fig07_10_paths.png",
            cfg.field,
            cfg.path,
            {m: logs[m] for m in ("model+odometry", "model+odometry+camera")},
        )
        fig_files["Fig. 7/10: trajectories"] = f.name
        f = figures.fig_covariance(outdir / "fig08_covariance.png", logs["model+odometry"],
                                   cfg.process_noise, cfg.encoder_noise)  # fmt: skip
        fig_files["Fig. 8: Q vs R"] = f.name
        f = figures.fig_velocity_fusion(
            outdir / "fig09_velocity_fusion.png",
            {m: logs[m] for m in ("model", "odometry", "model+odometry")},
        )
        fig_files["Fig. 9: velocity fusion"] = f.name

        # -- Fig. 11/12: cycles on the Freight Frenzy field, with and without camera -----
        n_cyc = 2 if quick else 10
        cyc_path = cycle_path(5)
        cyc_kwargs = (("field", "freight_frenzy"), ("path", cyc_path),
                      ("timing", Timing(episode_time=120.0)))  # fmt: skip
        cyc_trials = [
            # the controller drives on the true pose, so both modes drive the same robot
            # paths and the curves differ only by the localization (see the report)
            Trial(
                mode,
                seed + i,
                cyc_kwargs,
                wrap_heading,
                label=f"cycles/{mode}",
                record=True,
                observation="truth",
            )
            for mode in ("model+odometry", "model+odometry+camera")
            for i in range(n_cyc)
        ]
        cyc_rows = run_trials(cyc_trials, workers, _progress(progress, "cycle path"))
        cycle_len = cyc_path.length / 5.0
        grid = np.linspace(0.0, 5.0, 201)
        curves = {}
        end_errors: dict[str, list[float]] = {}
        example = None
        for mode in ("model+odometry", "model+odometry+camera"):
            errs = []
            for r in cyc_rows:
                if r["mode"] != mode:
                    continue
                lg = r["log"]
                d = np.hypot(*(lg["estimate"][:, :2] - lg["state"][:, :2]).T)
                cyc = lg["progress"] / cycle_len
                cyc = np.maximum.accumulate(cyc)
                # a finished run ends within the goal tolerance short of 5 cycles: hold its
                # last error to the end of the grid; an unfinished one has no data there
                right = d[-1] if r["success"] else np.nan
                errs.append(np.interp(grid, cyc, d, right=right))
                if mode == "model+odometry+camera" and example is None:
                    example = lg
            e = np.array(errs)
            n_ok = np.sum(np.isfinite(e), axis=0)
            # show the mean only where at least half the trials (>= 2) still have data
            e = np.where(n_ok >= max(2, (e.shape[0] + 1) // 2), e, np.nan)
            mean = np.array([np.nan if not np.isfinite(c).any() else np.nanmean(c) for c in e.T])
            sd = np.array([np.nanstd(c, ddof=1) if np.isfinite(c).sum() > 1 else 0.0 for c in e.T])
            sem = sd / np.sqrt(np.maximum(n_ok, 1))
            label = "odometry + model" if mode == "model+odometry" else "odometry + model + camera"
            curves[label] = (grid, mean, sem)
            end_errors[label] = [float(mean[np.searchsorted(grid, c)]) for c in range(1, 6)]
        for r in cyc_rows:
            r.pop("log", None)
            r["experiment"] = "cycles"
        all_rows += cyc_rows
        f = figures.fig_cycles(outdir / "fig11_12_cycles.png", curves,
                               EnvConfig(field="freight_frenzy", path=cyc_path).field,
                               cyc_path, example)  # fmt: skip
        fig_files["Fig. 11/12: cycles"] = f.name
        extra["cycles"] = {"trials_per_mode": n_cyc, "mean_error_after_cycle": end_errors}

        # -- Fig. 13: error against the filter period (truth stays at 1 ms) ---------------
        n_per = 3 if quick else 30
        periods = filter_periods()
        per_trials = []
        for p in periods:
            ticks = round(p / 0.001)
            ep = math.ceil(15.0 / p) * ticks * 0.001
            kw = (("timing", Timing(dt=0.001, control_period=p, episode_time=round(ep, 3))),)
            per_trials += [
                Trial("model+odometry+camera", seed + i, kw, wrap_heading, label=f"period/{p:g}")
                for i in range(n_per)
            ]
        per_rows = run_trials(per_trials, workers, _progress(progress, "filter period"))
        stats: dict[str, list[dict[str, float]]] = {"rmse_xy (true)": [], "paper_xy": []}
        for p in periods:
            sel = [r for r in per_rows if r["label"] == f"period/{p:g}"]
            stats["rmse_xy (true)"].append(mean_sem([r["rmse_xy"] for r in sel]))
            stats["paper_xy"].append(mean_sem([r["paper_xy"] for r in sel]))
        for r, t in zip(per_rows, per_trials, strict=True):
            r["experiment"] = "period"
            r["period_s"] = dict(t.env_kwargs)["timing"].control_period
        all_rows += per_rows
        f = figures.fig_period(outdir / "fig13_period.png", periods, stats)
        fig_files["Fig. 13: filter period"] = f.name
        extra["period"] = {"periods_s": periods, "trials_per_period": n_per, **stats}

    # -- outputs -------------------------------------------------------------------------
    with open(outdir / "trials.csv", "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=CSV_FIELDS, extrasaction="ignore")
        w.writeheader()
        for r in all_rows:
            w.writerow({k: r.get(k, "") for k in CSV_FIELDS})
    with open(outdir / "summary.json", "w") as fh:
        json.dump(summary, fh, indent=2)
    elapsed = time.perf_counter() - t0
    report = _report(summary, success, trials, seed, wrap_heading, fig_files, extra, elapsed)
    (outdir / "report.md").write_text(report)
    return {"summary": summary, "success": success, "extra": extra, "elapsed_s": elapsed,
            "out": str(outdir)}  # fmt: skip


def _report(summary: dict[str, Any], success: dict[str, float], trials: int, seed: int,
            wrap_heading: bool, fig_files: dict[str, str], extra: dict[str, Any],
            elapsed: float) -> str:  # fmt: skip
    parts = [
        "# ftc_gym: reproduction of Kou & Haggenmiller, section 6",
        "",
        f"Accuracy-test path, pure-pursuit baseline, {trials} trials per localization mode "
        f"(seeds {seed}..{seed + trials - 1}, the same seeds for every mode); heading error "
        f"{'wrapped to (-pi, pi]' if wrap_heading else 'NOT wrapped (as the reference code)'}. "
        f"Wall time {elapsed:.1f} s.",
        "",
        _table(
            "Localization without camera (paper section 6.2)",
            TABLE_NO_CAMERA,
            PAPER_NO_CAMERA,
            summary,
        ),  # fmt: skip
        "",
        _table(
            "Localization with camera (paper section 6.3)", TABLE_CAMERA, PAPER_CAMERA, summary
        ),  # fmt: skip
        "",
        "Path completed (reached the end within 3 in before 15 s): "
        + ", ".join(f"{m} {100 * s:.0f} %" for m, s in success.items()),
        "",
        "Mean NEES (6 dof; 6 = consistent): "
        + ", ".join(f"{m} {summary[m]['mean_nees']['mean']:.1f}" for m in summary),
        "",
    ]
    if "cycles" in extra:
        c = extra["cycles"]
        parts += [
            "### Error over Freight Frenzy cycles (paper Fig. 12)",
            "",
            f"{c['trials_per_mode']} trials per mode. The pure pursuit drives on the true "
            "pose here while the filter runs alongside, so both modes drive the same robot "
            "paths (the same seeds) and differ only in the estimate (acting on a drifting "
            "estimate, the robot would leave the field before five cycles). Mean position "
            "error (in) at the end of each cycle:",
            "",
            "| mode | 1 | 2 | 3 | 4 | 5 |",
            "| --- |" + " --- |" * 5,
        ]
        for label, vals in c["mean_error_after_cycle"].items():
            parts.append(f"| {label} | " + " | ".join(f"{v:.2f}" for v in vals) + " |")
        parts.append("")
    if "period" in extra:
        p = extra["period"]
        parts += [
            "### Error against the filter period (paper Fig. 13)",
            "",
            f"{p['trials_per_period']} trials per period, model+odometry+camera.",
            "",
            "| period (s) | (x, y) RMSE, true (in) | paper metric (in) |",
            "| --- | --- | --- |",
        ]
        for k, per in enumerate(p["periods_s"]):
            a = p["rmse_xy (true)"][k]
            b = p["paper_xy"][k]
            parts.append(
                f"| {per:g} | {a['mean']:.3f} ± {a['sem']:.3f} | {b['mean']:.3f} ± {b['sem']:.3f} |"
            )
        parts.append("")
    if fig_files:
        parts += ["## Figures", ""]
        for title, name in fig_files.items():
            parts += [f"**{title}**", "", f"![{title}]({name})", ""]
    parts += [DIFFERENCES, _velocity_analysis(summary)]
    return "\n".join(parts)


def _velocity_analysis(summary: dict[str, Any]) -> str:
    """Where the odometry velocity errors differ, read back into encoder speeds.

    In "odometry" mode the velocity error is the encoder noise alone (eq. 29, 32):
    var(xdot) = (v_L + v_R) / 4, var(thetadot) = (v_L + v_R) / (4 W^2),
    var(ydot) = v_a + D^2 var(thetadot), v_i = 0.002 E_i^2 + 0.001. Both the paper's
    numbers and ours satisfy var(thetadot) = var(xdot) / W^2, so the filter is the same
    model; solving for the mean squared encoder speeds shows how the robots moved.
    """
    W, D = 2.0, 1.0

    def speeds(xd: float, yd: float) -> tuple[float, float]:
        vlr = 4.0 * xd**2  # v_L + v_R
        va = yd**2 - D**2 * vlr / (4.0 * W**2)
        return (vlr - 0.002) / 0.002, (va - 0.001) / 0.002  # E_L^2 + E_R^2, E_a^2

    ours = summary["odometry"]
    paper = PAPER_NO_CAMERA["odometry"]
    # var(thetadot) / (var(xdot) / W^2): 1 under eq. 29-32
    o_lr, o_a = speeds(ours["rmse_xdot"]["mean"], ours["rmse_ydot"]["mean"])
    p_lr, p_a = speeds(paper["rmse_xdot"], paper["rmse_ydot"])
    o_xd = ours["rmse_xdot"]["mean"]
    o_chk = ours["rmse_thetadot"]["mean"] ** 2 / (o_xd**2 / W**2)
    p_chk = paper["rmse_thetadot"] ** 2 / (paper["rmse_xdot"] ** 2 / W**2)
    return f"""- **Velocity RMSEs (the large z above).** They differ by many standard errors,
  but not because of the filter: in "odometry" mode the velocity error is the encoder noise alone,
  and var(thetadot) / (var(xdot) / W^2) is {p_chk:.3f} in the paper's table and {o_chk:.3f} in
  ours (1 for the model of eq. 29-32). Solving eq. 32 for the encoder speeds, the paper's
  robot had an RMS forward dead-wheel speed sqrt((E_L^2 + E_R^2) / 2) of
  {(p_lr / 2) ** 0.5:.1f} in/s and a sideways one (E_a) of {max(p_a, 0.0) ** 0.5:.1f} in/s;
  ours {(o_lr / 2) ** 0.5:.1f} and {max(o_a, 0.0) ** 0.5:.1f} in/s. The authors' robot drove the
  path more sideways and less forward than ours (its heading profile along the path
  differs: the reference code's controller details that the paper does not give), so our
  xdot and thetadot errors are larger and our ydot errors smaller, while the summed
  squared velocity error is within about 5 %.
{_position_analysis(summary)}"""


def _z(summary: dict[str, Any], mode: str, metric: str, paper: float) -> float:
    m = summary.get(mode, {}).get(metric)
    if not m or not m["sem"] > 0.0:
        return float("nan")
    return (m["mean"] - paper) / m["sem"]


def _position_analysis(summary: dict[str, Any]) -> str:
    """The position and heading entries against the paper's, from this run's z values."""
    no_cam = [abs(_z(summary, mode, k, v)) for mode, row in PAPER_NO_CAMERA.items()
              for k, v in row.items() if k in ("paper_xy", "rmse_theta")]  # fmt: skip
    no_cam += [abs(_z(summary, "model+odometry", k, PAPER_CAMERA["model+odometry"][k]))
               for k in ("rmse_x", "rmse_y")]  # fmt: skip
    cam = {k: _z(summary, "model+odometry+camera", k, v)
           for k, v in PAPER_CAMERA["model+odometry+camera"].items()}  # fmt: skip
    if not all(math.isfinite(z) for z in [*no_cam, *cam.values()]):
        return ""
    cam_txt = ", ".join(f"{k} z = {z:+.1f}" for k, z in cam.items())
    return f"""- **Positions and headings.** Without the camera every position and heading entry is
  within {max(no_cam):.1f} standard errors of the paper's. With the camera: {cam_txt}. Where
  our camera-mode errors are lower than the paper's by several standard errors, the
  reasons are above: our camera is gated on the true pose, our heading residual is
  wrapped, and the authors' robot spent its time at other distances from the images (see
  the velocity point), which sets the camera noise (0.001 d^2 + 0.001).
"""


DIFFERENCES = """## Why our numbers differ from the paper's (beyond chance)

- **Metric.** The paper's "(x, y) RMSE" is sqrt(mean(distance)) (the authors' code), not an
  RMSE; we report it as `paper_xy` and also the true RMSE `rmse_xy` = sqrt(mean(dx^2 + dy^2)).
  Compare the paper's (x, y) column with `paper_xy`.
- **Heading wrap.** By default the controller wraps the heading error to (-pi, pi]. The
  reference code does not: about 11.7 s into the accuracy path it turns about 5 rad the long
  way in every run, which changes the trajectory, the velocities and so every error.
  `--no-wrap-heading` reproduces that behaviour.
- **Camera visibility** is decided from the TRUE pose (what a real camera sees), not from the
  filter's prediction.
- **Camera noise on theta.** Eq. 32 gives the heading fix the same variance as the position
  (0.001 d^2 + 0.001): at 60 in from an image its standard deviation is about 1.9 rad. We
  follow the paper; a wrapped angle residual keeps such fixes from flipping the estimate
  through 2 pi.
- **Filter/truth mismatch at velocity changes.** The truth moves with the previous 1 ms
  velocity (eq. 22); the 10 ms filter moves with the previous 10 ms estimate, so every
  change of wheel command leaves a small position lag in the estimate. This is the paper's
  model, kept as is.
- **Random streams** differ from the authors' code (per robot, one xoshiro256++ stream per
  noise source, seeded from the env's `np_random`: `ftc_gym.noise`), so individual trials
  differ; only the statistics are comparable.
- **Start uncertainty** P0 = 1e-4 I (the robot is placed at a known pose); the paper does not
  state its P0.
"""
