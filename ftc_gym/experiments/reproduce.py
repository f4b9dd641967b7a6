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
import dataclasses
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
from ftc_gym.experiments.profiles import Profile, reference_periods
from ftc_gym.experiments.runner import (
    Trial,
    check_backend,
    import_ray,
    mean_sem,
    ray_cpus,
    ray_session,
    run_trials,
)
from ftc_gym.paths import cycle_path

__all__ = ["reproduce", "filter_periods", "SUMMARY_METRICS", "Z_SEM_FACTOR"]

#: z of an entry = (ours - paper) / (Z_SEM_FACTOR * our sem): the paper's own 100 trials
#: have about the same spread as ours, so the difference of two means has sqrt(2) x sem.
Z_SEM_FACTOR = math.sqrt(2.0)

SUMMARY_METRICS = (
    "rmse_x",
    "rmse_y",
    "rmse_xy",
    "rmse_theta",
    "rmse_xdot",
    "rmse_ydot",
    "rmse_thetadot",
    "paper_xy",
    "mean_nees",
    "camera_fixes",
    "final_position_error",
)
CSV_FIELDS = (
    "experiment",
    "label",
    "mode",
    "seed",
    "period_s",
    *SUMMARY_METRICS,
    "mean_nis",
    "steps",
    "success",
    "time_s",
    "goal_time_s",
    "mean_cross_track",
    "ghost_fixes",
    "left_field",
)


def filter_periods(count: int = 12) -> list[float]:
    """Fig. 13's filter periods (s): the reference code's sweep (0.01, 0.011, 0.0127,
    0.01559, ...: from 0.01 s, the increment 0.001 s multiplied by 1.7 each time)."""
    return reference_periods(count)


def _progress(enabled: bool, desc: str):  # noqa: ANN202 - returns a wrapper function
    def wrap(it: Iterable[Any], total: int) -> Iterable[Any]:
        if not enabled:
            return it
        from ftc_gym.progress import progress_bar

        return progress_bar(it, total=total, desc=desc, unit="ep", leave=True, dynamic_ncols=True)

    return wrap


def z_value(ours: dict[str, float], paper: float | None) -> float | None:
    """(ours - paper) / (sqrt(2) sem), or None without a paper value or a spread."""
    if paper is None or not ours["sem"] > 0.0:
        return None
    return (ours["mean"] - paper) / (Z_SEM_FACTOR * ours["sem"])


def _table(
    title: str,
    spec: dict[str, Any],
    paper: dict[str, dict[str, float]],
    summary: dict[str, dict[str, dict[str, float]]],
    substitute: dict[str, dict[str, float]] | None = None,
) -> str:
    """A paper table beside ours; ``substitute`` (mode -> metric -> value) replaces a paper
    value by the reference implementation's (marked with a dagger)."""
    modes = spec["modes"]
    substitute = substitute or {}
    head = "| metric | " + " | ".join(f"{m}: ours | {m}: paper | z" for m in modes) + " |"
    lines = [f"### {title}", "", head, "|" + " --- |" * (1 + 3 * len(modes))]
    for metric in spec["metrics"]:
        cells = [METRIC_LABELS.get(metric, metric)]
        for m in modes:
            s = summary[m][metric]
            p = paper.get(m, {}).get(metric)
            sub = substitute.get(m, {}).get(metric)
            cells.append(f"{s['mean']:.4f} ± {s['sem']:.4f}")
            if sub is not None:
                cells.append(f"{p:.4f} ({sub:.4f}†)")
                p = sub
            else:
                cells.append("—" if p is None else f"{p:.4f}")
            z = z_value(s, p)
            cells.append("—" if z is None else f"{z:+.1f}")
        lines.append("| " + " | ".join(cells) + " |")
    lines.append("")
    lines.append(
        "ours: mean ± standard error over the trials; z = (ours - paper) / (sqrt(2) "
        "sem): the paper's 100 trials have about the same spread as ours."
    )
    if substitute:
        lines.append(
            "† compared with the reference implementation's value instead of the "
            "paper's (see below)."
        )
    return "\n".join(lines)


def reproduce(
    out: str | os.PathLike[str] = "results",
    trials: int = 100,
    seed: int = 0,
    workers: int | None = None,
    wrap_heading: bool | None = None,
    figures_on: bool = True,
    quick: bool = False,
    progress: bool = True,
    profile: Profile | None = None,
    ablation: bool = True,
    backend: str = "local",
    address: str | None = None,
) -> dict[str, Any]:
    """Run the paper's experiments and write the report; returns the summary dict.

    ``profile`` (:class:`~ftc_gym.experiments.profiles.Profile`): the default, or the
    reference code's behaviours (``Profile.reference_code()``), or any mix of them;
    ``wrap_heading=False`` is short for a profile with that one option switched.
    ``quick`` runs few trials (5 per mode, fewer for the figures) for a look in seconds.
    ``ablation``: also run the accuracy trials once per reference-code option with just
    that option switched (what each behaviour changes, in the report; off with
    ``quick``).

    ``backend``: where the trials run (:func:`~ftc_gym.experiments.runner.run_trials`):
    ``"local"`` (default), a process pool of ``workers`` processes (None: one per core),
    or ``"ray"``, the same batches as Ray core tasks (the ``ray`` extra), on the cluster
    at ``address`` (``"auto"``, ``"HOST:6379"``, ``"ray://HOST:10001"``) or, with
    ``address=None``, on a local Ray instance of ``workers`` CPUs (None: one per core)
    started for the run and shut down after it (a connection already open in this
    process is used instead). With Ray, ``workers`` (None: the cluster's CPUs) is the
    number of batches each group of trials is split into. ``trials.csv`` and
    ``summary.json`` are identical, row for row, on either backend and for any
    ``workers``.
    """
    t0 = time.perf_counter()
    check_backend(backend, address)
    if backend == "ray":
        import_ray()  # before anything is written
    profile = Profile() if profile is None else profile
    if not isinstance(profile, Profile):
        raise ValueError(f"profile must be a Profile, got {profile!r}")
    if wrap_heading is not None:
        profile = dataclasses.replace(profile, wrap_heading=bool(wrap_heading))
    if quick:
        trials = min(trials, 5)
    if isinstance(trials, bool) or not isinstance(trials, int) or trials < 2:
        raise ValueError(f"trials must be an int >= 2 (a standard error needs two), got {trials!r}")
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise ValueError(f"seed must be an int >= 0, got {seed!r}")
    if workers is not None and (
        isinstance(workers, bool) or not isinstance(workers, int) or workers < 1
    ):
        raise ValueError(f"workers must be an int >= 1 or None (all cores), got {workers!r}")
    outdir = FsPath(out)
    if outdir.exists() and not outdir.is_dir():
        raise ValueError(f"out must be a folder, got the existing file {str(outdir)!r}")
    if backend == "ray":  # one Ray connection for every sweep of the run
        with ray_session(address, workers):
            return _reproduce(
                outdir,
                trials,
                seed,
                workers or ray_cpus(),
                figures_on,
                quick,
                progress,
                profile,
                ablation,
                t0,
                "ray",
            )
    return _reproduce(
        outdir,
        trials,
        seed,
        workers or os.cpu_count() or 1,
        figures_on,
        quick,
        progress,
        profile,
        ablation,
        t0,
        "local",
    )


def _reproduce(
    outdir: FsPath,
    trials: int,
    seed: int,
    workers: int,
    figures_on: bool,
    quick: bool,
    progress: bool,
    profile: Profile,
    ablation: bool,
    t0: float,
    backend: str,
) -> dict[str, Any]:
    """:func:`reproduce` once its arguments are checked (and Ray connected, for
    ``backend="ray"``)."""
    outdir.mkdir(parents=True, exist_ok=True)
    controller = profile.controller()
    filter_config = profile.filter_config()

    # -- the two tables: every mode on seeds seed .. seed + trials - 1 ------------------
    acc_trials = [
        Trial(
            mode,
            seed + i,
            profile.env_kwargs(),
            controller,
            label=mode,
            record=figures_on and i == 0,
            filter_config=filter_config,
        )
        for mode in MODES
        for i in range(trials)
    ]
    rows = run_trials(acc_trials, workers, _progress(progress, "accuracy path"), backend=backend)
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
        f = figures.fig_covariance(
            outdir / "fig08_covariance.png",
            logs["model+odometry"],
            cfg.process_noise,
            cfg.encoder_noise,
        )
        fig_files["Fig. 8: Q vs R"] = f.name
        f = figures.fig_velocity_fusion(
            outdir / "fig09_velocity_fusion.png",
            {m: logs[m] for m in ("model", "odometry", "model+odometry")},
        )
        fig_files["Fig. 9: velocity fusion"] = f.name

        # -- Fig. 11/12: cycles on the Freight Frenzy field, with and without camera -----
        n_cyc = 2 if quick else 10
        cyc_path = cycle_path(5)
        # the cycles end at the goal (five cycles, not a fixed time)
        cyc_kwargs = (
            *dataclasses.replace(profile, full_episode=False).env_kwargs(),
            ("field", "freight_frenzy"),
            ("path", cyc_path),
            ("timing", Timing(episode_time=120.0)),
        )
        cyc_trials = [
            # the controller drives on the true pose, so both modes drive the same robot
            # paths and the curves differ only by the localization (see the report)
            Trial(
                mode,
                seed + i,
                cyc_kwargs,
                controller,
                label=f"cycles/{mode}",
                record=True,
                observation="truth",
                filter_config=filter_config,
            )
            for mode in ("model+odometry", "model+odometry+camera")
            for i in range(n_cyc)
        ]
        cyc_rows = run_trials(
            cyc_trials, workers, _progress(progress, "cycle path"), backend=backend
        )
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
        f = figures.fig_cycles(
            outdir / "fig11_12_cycles.png",
            curves,
            EnvConfig(field="freight_frenzy", path=cyc_path).field,
            cyc_path,
            example,
        )
        fig_files["Fig. 11/12: cycles"] = f.name
        extra["cycles"] = {"trials_per_mode": n_cyc, "mean_error_after_cycle": end_errors}

        # -- Fig. 13: error against the filter period (truth stays at 1 ms) ---------------
        n_per = 3 if quick else 30
        periods = filter_periods()
        per_trials = []
        for p in periods:
            timing, flt_period = profile.period_setup(p)
            per_trials += [
                Trial(
                    "model+odometry+camera",
                    seed + i,
                    profile.env_kwargs(timing),
                    controller,
                    label=f"period/{p:g}",
                    filter_config=profile.filter_config(flt_period),
                )
                for i in range(n_per)
            ]
        per_rows = run_trials(
            per_trials, workers, _progress(progress, "filter period"), backend=backend
        )
        stats: dict[str, list[dict[str, float]]] = {"rmse_xy (true)": [], "paper_xy": []}
        reached, left = [], []
        for p in periods:
            sel = [r for r in per_rows if r["label"] == f"period/{p:g}"]
            stats["rmse_xy (true)"].append(mean_sem([r["rmse_xy"] for r in sel]))
            stats["paper_xy"].append(mean_sem([r["paper_xy"] for r in sel]))
            reached.append(float(np.mean([r["success"] for r in sel])))
            left.append(float(np.mean([r["left_field"] for r in sel])))
        for r, p in zip(per_rows, [p for p in periods for _ in range(n_per)], strict=True):
            r["experiment"] = "period"
            r["period_s"] = p
        all_rows += per_rows
        f = figures.fig_period(outdir / "fig13_period.png", periods, stats)
        fig_files["Fig. 13: filter period"] = f.name
        extra["period"] = {
            "periods_s": periods,
            "trials_per_period": n_per,
            **stats,
            "reached_end": reached,
            "left_field": left,
        }

    # -- one option at a time: what each reference-code behaviour changes ----------------
    if ablation and not quick:
        extra["ablation"] = _ablation(profile, trials, seed, workers, progress, backend)
    ghost = [r["ghost_fixes"] for r in rows if r["mode"] == "model+odometry+camera"]
    extra["ghost_fixes_per_run"] = float(np.mean(ghost)) if ghost else 0.0

    # -- outputs -------------------------------------------------------------------------
    with open(outdir / "trials.csv", "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=CSV_FIELDS, extrasaction="ignore")
        w.writeheader()
        for r in all_rows:
            w.writerow({k: r.get(k, "") for k in CSV_FIELDS})
    with open(outdir / "summary.json", "w") as fh:
        json.dump(summary, fh, indent=2)
    elapsed = time.perf_counter() - t0
    report = _report(summary, success, trials, seed, profile, fig_files, extra, elapsed)
    (outdir / "report.md").write_text(report)
    return {
        "summary": summary,
        "success": success,
        "extra": extra,
        "elapsed_s": elapsed,
        "out": str(outdir),
    }


#: Options of the ablation: the reference-code behaviours that act on the accuracy path
#: (``whole_ms_truth`` acts on the period sweep only).
ABLATION_OPTIONS = tuple(o for o in Profile.reference_code().switched() if o != "whole_ms_truth")


def _ablation(
    profile: Profile, trials: int, seed: int, workers: int, progress: bool, backend: str = "local"
) -> dict[str, dict[str, dict[str, dict[str, float]]]]:
    """The accuracy trials once per option of :data:`ABLATION_OPTIONS`, that option alone
    flipped from ``profile``: option -> mode -> metric -> mean/sem."""
    out = {}
    jobs = []
    for opt in ABLATION_OPTIONS:
        flipped = dataclasses.replace(profile, **{opt: not getattr(profile, opt)})
        ctl, flt, kw = flipped.controller(), flipped.filter_config(), flipped.env_kwargs()
        jobs += [
            Trial(mode, seed + i, kw, ctl, label=f"{opt}/{mode}", filter_config=flt)
            for mode in MODES
            for i in range(trials)
        ]
    rows = run_trials(jobs, workers, _progress(progress, "one option at a time"), backend=backend)
    for opt in ABLATION_OPTIONS:
        out[opt] = {
            m: {
                k: mean_sem([r[k] for r in rows if r["label"] == f"{opt}/{m}"])
                for k in SUMMARY_METRICS
            }
            for m in MODES
        }
    return out


#: Values of the reference implementation that differ from the paper's print, compared
#: instead in the reference-code profile (100 trials of the reference code, run
#: separately: mean ± sem).
REFERENCE_IMPLEMENTATION = {"odometry": {"rmse_ydot": 0.421}}


def _profile_text(profile: Profile) -> str:
    if profile.is_reference_code:
        return (
            "profile **reference code** (every behaviour of the reference implementation "
            "the numbers depend on, `--reference-code`)"
        )
    sw = profile.switched()
    if not sw:
        return (
            "**default** profile (the paper's equations; heading errors wrapped; the "
            "camera reports only what it sees from the true pose)"
        )
    return "default profile with " + ", ".join(f"`{o}` switched" for o in sw)


def _report(
    summary: dict[str, Any],
    success: dict[str, float],
    trials: int,
    seed: int,
    profile: Profile,
    fig_files: dict[str, str],
    extra: dict[str, Any],
    elapsed: float,
) -> str:
    sub = REFERENCE_IMPLEMENTATION if profile.is_reference_code else None
    parts = [
        "# ftc_gym: reproduction of Kou & Haggenmiller, section 6",
        "",
        f"Accuracy-test path, pure-pursuit baseline, {trials} trials per localization mode "
        f"(seeds {seed}..{seed + trials - 1}, the same seeds for every mode), "
        f"{_profile_text(profile)}; each trial lasts "
        f"{'the full 15 s' if profile.full_episode else 'until the goal or 15 s'}. "
        f"Wall time {elapsed:.1f} s.",
        "",
        _table(
            "Localization without camera (paper section 6.2)",
            TABLE_NO_CAMERA,
            PAPER_NO_CAMERA,
            summary,
            sub,
        ),
        "",
        _table("Localization with camera (paper section 6.3)", TABLE_CAMERA, PAPER_CAMERA, summary),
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
            f"{p['trials_per_period']} trials per period, model+odometry+camera, the "
            "reference code's periods. "
            + (
                "As the reference: the truth advances int(dt / 1 ms) ms per filter step of dt, "
                "the robot drives on when it leaves the field. "
                if profile.whole_ms_truth
                else "Each period rounded to whole ms (filter = control period); a trial ends when "
                "the robot leaves the field (which caps its error at long periods). "
            )
            + "`ftc-gym reference-check` holds the reference profile's sweep against a "
            "transcription of the reference loop.",
            "",
            "| period (s) | (x, y) RMSE, true (in) | paper metric (in) | reached the end | "
            "left the field |",
            "| --- | --- | --- | --- | --- |",
        ]
        for k, per in enumerate(p["periods_s"]):
            a = p["rmse_xy (true)"][k]
            b = p["paper_xy"][k]
            parts.append(
                f"| {per:g} | {a['mean']:.3f} ± {a['sem']:.3f} | {b['mean']:.3f} ± "
                f"{b['sem']:.3f} | {100 * p['reached_end'][k]:.0f} % | "
                f"{100 * p['left_field'][k]:.0f} % |"
            )
        parts.append("")
    if fig_files:
        parts += ["## Figures", ""]
        for title, name in fig_files.items():
            parts += [f"**{title}**", "", f"![{title}]({name})", ""]
    parts += [_differences(summary, profile, extra)]
    return "\n".join(parts)


#: The entries of the two paper tables: (mode, metric, paper value), each once.
def paper_entries() -> list[tuple[str, str, float]]:
    """Every (mode, metric, paper value) of the two tables, the shared column once."""
    out: list[tuple[str, str, float]] = []
    for table in (PAPER_NO_CAMERA, PAPER_CAMERA):
        for mode, row in table.items():
            for k, v in row.items():
                if (mode, k) not in {(m, kk) for m, kk, _ in out}:
                    out.append((mode, k, v))
    return out


def entry_z(
    summary: dict[str, Any],
    mode: str,
    metric: str,
    paper: float,
    substitute: dict[str, dict[str, float]] | None = None,
) -> float:
    """z of one table entry (NaN without a spread); ``substitute`` replaces paper values."""
    ref = (substitute or {}).get(mode, {}).get(metric, paper)
    z = z_value(summary[mode][metric], ref)
    return float("nan") if z is None else z


def _name(mode: str, metric: str) -> str:
    return f"{mode} {metric.removeprefix('rmse_')}"


def _differences(summary: dict[str, Any], profile: Profile, extra: dict[str, Any]) -> str:
    """Why our numbers differ from the paper's, from this run's z values and ablation."""
    sub = REFERENCE_IMPLEMENTATION if profile.is_reference_code else None
    lines = ["## How our numbers compare with the paper's", ""]
    zs = {(m, k): entry_z(summary, m, k, v, sub) for m, k, v in paper_entries()}
    if not all(math.isfinite(z) for z in zs.values()):
        return "\n".join([*lines, "(too few trials for standard errors)", ""])
    off = {e: z for e, z in zs.items() if abs(z) > 3.0}
    lines.append(
        f"Largest |z| over all {len(zs)} entries of both tables: "
        f"{max(abs(z) for z in zs.values()):.1f}."
    )
    if not off:
        lines.append(
            "Every entry lies within 3 standard errors (z as in the tables) of the "
            + (
                "paper's value (the reference implementation's where marked)."
                if sub
                else "paper's value."
            )
        )
    else:
        lines += [
            "",
            "Entries more than 3 standard errors from the paper's value, and the "
            "single options that (switched alone, same seeds) bring them within 3:",
            "",
        ]
        abl = extra.get("ablation", {})
        paper = paper_entries_map()
        for (m, k), z in off.items():
            alt = {o: entry_z(a, m, k, paper[(m, k)], sub) for o, a in abl.items()}
            fixes = [f"`{o}` (z {za:+.1f})" for o, za in alt.items() if abs(za) <= 3.0]
            why = (
                ", ".join(fixes)
                if fixes
                else ("none of the single options" if abl else "(run without the ablation)")
            )
            lines.append(f"- {_name(m, k)}: z = {z:+.1f}; within 3 with {why}")
    if sub:
        lines += [
            "",
            "† odometry ydot: the reference implementation itself gives "
            "0.421 ± 0.001 in/s over 100 trials where the paper prints 0.412, so that "
            "entry is compared with 0.421.",
        ]
    abl = extra.get("ablation")
    if abl:
        lines += [
            "",
            "### One option at a time",
            "",
            "Each reference-code option switched alone from this run's profile (same "
            "seeds, the same trials): the entries "
            "whose z moves by more than 2.",
            "",
            "| option switched | entries (z here -> z with the option) |",
            "| --- | --- |",
        ]
        for o, a in abl.items():
            moved = []
            for m, k, v in paper_entries():
                z0, z1 = zs[(m, k)], entry_z(a, m, k, v, sub)
                if abs(z1 - z0) > 2.0:
                    moved.append(f"{_name(m, k)} {z0:+.1f} -> {z1:+.1f}")
            lines.append(f"| `{o}` | {'; '.join(moved) if moved else 'no entry moves by 2'} |")
        if "predicted_gating" in abl:
            g = abl["predicted_gating"]["model+odometry+camera"]
            h = summary["model+odometry+camera"]
            lines += [
                "",
                f"Camera fixes: this profile's camera-mode filter fused "
                f"{h['camera_fixes']['mean']:.0f} fixes per run "
                f"({extra.get('ghost_fixes_per_run', 0.0):.0f} of them readings that "
                "no real camera delivers: no image in view of the true pose); with "
                f"`predicted_gating` switched it fused {g['camera_fixes']['mean']:.0f}, "
                f"and its true (x, y) RMSE went from {h['rmse_xy']['mean']:.2f} to "
                f"{g['rmse_xy']['mean']:.2f} in.",
            ]
    lines += ["", NOTES]
    return "\n".join(lines)


def paper_entries_map() -> dict[tuple[str, str], float]:
    """(mode, metric) -> the paper's value, for every entry of both tables."""
    return {(m, k): v for m, k, v in paper_entries()}


NOTES = """### Notes

- **Metric.** The paper's "(x, y) RMSE" is sqrt(mean(distance)) (the authors' code), not an
  RMSE; we report it as `paper_xy` and also the true RMSE `rmse_xy` = sqrt(mean(dx^2 + dy^2)).
  Compare the paper's (x, y) column with `paper_xy`.
- **Heading loop units.** The pure pursuit's heading gain (P = 15) is a wheel-rim speed per
  radian, as in the reference mix (m1 = x - y - t, ...): the robot turns at
  15 r / (L + l) = 1.30 rad/s per radian of error. Before this was fixed, our heading loop
  was 11.5 times stiffer and every velocity RMSE of the encoder modes was 15 to 48 standard
  errors from the paper's.
- **Heading wrap.** The reference controller does not wrap its heading error: about 11.7 s
  into the path it turns about 5 rad the long way in every run, slowing the robot's forward
  motion over the last seconds. That turn is in the paper's velocity RMSEs; the default
  profile wraps the error (the short turn) and keeps driving forward there (see the
  one-option table: `wrap_heading` moves the velocity entries).
- **The reference camera** returns a reading at every step, and its filter fuses it whenever
  an image is in view of the *predicted* pose, R from there; so it fuses readings no real
  camera would deliver (counted above). The default profile gates the camera on the true
  pose (what a camera sees). This qualifies the paper's camera table.
- **Checked against the reference loop.** `ftc-gym reference-check` runs a plain-numpy
  transcription of the reference implementation's loop (`ftc_gym/experiments/reference_loop.py`)
  beside `--reference-code`: noise-free the two agree step for step (tested), and with noise
  every entry of both tables and every period of the sweep agree statistically.
- **Soft skips.** Where no image is fused the reference filter uses R = 1e25, in model mode
  encoder R = 1e8, in odometry mode a velocity Q of 1e10; we drop the rows (or take the exact
  limit). A test holds our compiled filter (with every reference option) against a numpy
  transcription of the reference filter with its soft values on recorded packets: the
  estimates agree to 1e-9 relative per step (model mode 1.1e-7: its R = 1e8 is that soft),
  and R = 1e25 equals dropping the camera rows to 1e-12.
- **Trials** last the full 15 s (1500 filter steps), as the paper's: after reaching the goal
  the robot holds the end pose ("success" counts the trials that reached it at any time).
- **Random streams** differ from the authors' code (per robot, one xoshiro256++ stream per
  noise source, seeded from the env's `np_random`: `ftc_gym.noise`), so individual trials
  differ; only the statistics are comparable.
- **Fig. 13 in the reference code** plots, per period, the sum of two runs' sqrt(mean
  distance) (one without images, one with: both append to the list it sums), in the stored
  version of its `main.py`; our figure shows each quantity for the camera mode alone.
"""
