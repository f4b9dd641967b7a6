"""``ftc-gym reproduce``: the paper's tables and figures in one call.

Accuracy path: Monte Carlo trials of the pure-pursuit baseline in the four localization
modes (trial i of every mode on seed ``seed + i``); the two tables of paper section 6
beside the paper's numbers. Figures: 7/10 (trajectories), 8 (Q vs R), 9 (velocity
fusion), 11/12 (error over Freight Frenzy cycles, with and without camera), 13 (error
against the filter period). Outputs: ``report.md`` (:mod:`ftc_gym.experiments.report`),
``trials.csv``, ``summary.json`` and PNGs in the output folder, written into a staging
folder beside it and renamed into place at the end (:mod:`ftc_gym.output`).
"""

from __future__ import annotations

import contextlib
import csv
import dataclasses
import json
import os
import time
from dataclasses import dataclass
from pathlib import Path as FsPath
from typing import Any

import numpy as np

from ftc_gym.config import EnvConfig, FilterConfig, Timing, filter_config_of
from ftc_gym.estimation.builtin import check_estimator_name
from ftc_gym.estimation.consistency import monte_carlo
from ftc_gym.estimation.metrics import METRIC_NAMES
from ftc_gym.estimation.modes import MODES
from ftc_gym.experiments import figures
from ftc_gym.experiments.profiles import Profile, reference_periods
from ftc_gym.experiments.report import Z_SEM_FACTOR, report
from ftc_gym.experiments.runner import (
    Trial,
    check_backend,
    import_ray,
    mean_sem,
    progress_wrap,
    ray_cpus,
    ray_session,
    run_trials,
)
from ftc_gym.output import check_out_folder, staged_folder
from ftc_gym.paths import Path, cycle_path

__all__ = [
    "reproduce",
    "filter_periods",
    "SUMMARY_METRICS",
    "Z_SEM_FACTOR",
    "FIGURE_FILES",
    "OUTPUT_FILES",
]

#: The episode metrics the summary averages: all but the mean NIS, the counts it pools
#: and the step count, and each episode's own 95 % bands (the report gives the bands of
#: the Monte Carlo means: :func:`ftc_gym.estimation.consistency.nees_band`).
SUMMARY_METRICS = tuple(
    m
    for m in METRIC_NAMES
    if m not in ("mean_nis", "steps", "nis_updates", "nis_rows")
    and m not in ("anees_lo", "anees_hi", "anis_lo", "anis_hi")
)
CSV_FIELDS = (
    "experiment",
    "label",
    "mode",
    "seed",
    "period_s",
    *SUMMARY_METRICS,
    "mean_nis",
    "nis_updates",
    "nis_rows",
    "steps",
    "success",
    "time_s",
    "goal_time_s",
    "mean_cross_track",
    "ghost_fixes",
    "left_field",
)
#: The figures of a run with figures: title in the report -> file name, in report order.
FIGURE_FILES = {
    "Fig. 7/10: trajectories": "fig07_10_paths.png",
    "Fig. 8: Q vs R": "fig08_covariance.png",
    "Fig. 9: velocity fusion": "fig09_velocity_fusion.png",
    "Fig. 11/12: cycles": "fig11_12_cycles.png",
    "Fig. 13: filter period": "fig13_period.png",
}
#: Every file a run may write; the output folder holds nothing else.
OUTPUT_FILES = ("trials.csv", "summary.json", "report.md", *FIGURE_FILES.values())
#: Fig. 11/12's modes and their labels; five cycles of the Freight Frenzy path.
CYCLE_LABELS = {
    "model+odometry": "odometry + model",
    "model+odometry+camera": "odometry + model + camera",
}
CYCLES = 5


def filter_periods(count: int = 12) -> list[float]:
    """Fig. 13's filter periods (s): the reference code's sweep (0.01, 0.011, 0.0127,
    0.01559, ...: from 0.01 s, the increment 0.001 s multiplied by 1.7 each time)."""
    return reference_periods(count)


@dataclass(frozen=True)
class _Run:
    """What the experiments of one run share: its checked arguments, the number of
    workers (or Ray batches) and the folder the files go to (the staging folder)."""

    profile: Profile
    trials: int
    seed: int
    workers: int
    quick: bool
    progress: bool
    backend: str
    folder: FsPath
    estimator: str = "ekf"
    base_filter: FilterConfig | None = None

    def filter_config(self, profile: Profile, period: float | None = None) -> FilterConfig:
        """The trials' filter configuration: the run's (``--filter-config``) with
        ``profile``'s options; ``period`` (s) as :meth:`Profile.filter_config`."""
        return profile.filter_config(period, self.base_filter)

    def run(self, trials: list[Trial], desc: str) -> list[dict[str, Any]]:
        """The rows of ``trials`` (in their order), with a progress bar named ``desc``."""
        bar = progress_wrap(self.progress, desc)
        return run_trials(trials, self.workers, bar, backend=self.backend)

    def figure(self, title: str) -> FsPath:
        """Where the figure of :data:`FIGURE_FILES` titled ``title`` goes."""
        return self.folder / FIGURE_FILES[title]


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
    estimator: str = "ekf",
    filter_config: FilterConfig | dict[str, Any] | str | None = None,
) -> dict[str, Any]:
    """Run the paper's experiments and write the report; returns the summary dict.

    ``out``: the output folder. Every file goes to a staging folder beside it and is
    moved in when all are written, replacing a previous run's files
    (:data:`OUTPUT_FILES`) and leaving anything else there alone, so an interrupted run
    leaves ``out`` as it was. An empty path, an existing file or a location that cannot
    be written raises ``ValueError`` naming ``out`` before any trial runs.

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

    ``estimator``: the built-in estimator every trial runs
    (:data:`~ftc_gym.estimation.builtin.ESTIMATORS`; default the paper's EKF);
    ``filter_config``: its configuration (a :class:`~ftc_gym.config.FilterConfig`, a dict,
    a preset's name or a JSON file: :func:`~ftc_gym.config.filter_config_of`), the
    profile's options applied on top. ``summary.json`` names both.
    """
    t0 = time.perf_counter()
    check_backend(backend, address)
    if backend == "ray":
        import_ray()  # before anything is written
    profile = _checked_profile(profile, wrap_heading)
    _check_counts(trials, seed, workers)
    check_estimator_name(estimator)
    base_filter = filter_config_of(filter_config)
    if quick:
        trials = min(trials, 5)
    outdir = check_out_folder(out, OUTPUT_FILES)
    # one Ray connection for every sweep of the run
    session = ray_session(address, workers) if backend == "ray" else contextlib.nullcontext()
    with staged_folder(outdir, OUTPUT_FILES) as stage, session:
        n = workers or (ray_cpus() if backend == "ray" else os.cpu_count() or 1)
        run = _Run(
            profile, trials, seed, n, quick, progress, backend, stage, estimator, base_filter
        )
        res = _reproduce(run, figures_on, ablation, t0)
    return {**res, "out": str(FsPath(out))}


def _checked_profile(profile: Profile | None, wrap_heading: bool | None) -> Profile:
    """``profile`` (None: the default) with ``wrap_heading`` applied when given."""
    profile = Profile() if profile is None else profile
    if not isinstance(profile, Profile):
        raise ValueError(f"profile must be a Profile, got {profile!r}")
    if wrap_heading is not None:
        profile = dataclasses.replace(profile, wrap_heading=bool(wrap_heading))
    return profile


def _check_counts(trials: int, seed: int, workers: int | None) -> None:
    """``ValueError`` naming the argument for a bad trial count, seed or worker count."""
    if isinstance(trials, bool) or not isinstance(trials, int) or trials < 2:
        raise ValueError(f"trials must be an int >= 2 (a standard error needs two), got {trials!r}")
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise ValueError(f"seed must be an int >= 0, got {seed!r}")
    if workers is not None and (
        isinstance(workers, bool) or not isinstance(workers, int) or workers < 1
    ):
        raise ValueError(f"workers must be an int >= 1 or None (all cores), got {workers!r}")


def _reproduce(run: _Run, figures_on: bool, ablation: bool, t0: float) -> dict[str, Any]:
    """The experiments of :func:`reproduce` in turn, then its files (into ``run.folder``)."""
    rows, summary, success = _accuracy(run, record=figures_on)
    all_rows = list(rows)
    extra: dict[str, Any] = {}
    if figures_on:
        _accuracy_figures(run, rows)
        cycle_rows, extra["cycles"] = _cycles(run)
        period_rows, extra["period"] = _periods(run)
        all_rows += cycle_rows + period_rows
    if ablation and not run.quick:
        extra["ablation"] = _ablation(run)
    extra["consistency"] = {m: monte_carlo([r for r in rows if r["mode"] == m]) for m in MODES}
    ghost = [r["ghost_fixes"] for r in rows if r["mode"] == "model+odometry+camera"]
    extra["ghost_fixes_per_run"] = float(np.mean(ghost)) if ghost else 0.0
    elapsed = time.perf_counter() - t0
    fig_files = dict(FIGURE_FILES) if figures_on else {}
    text = report(summary, success, run.trials, run.seed, run.profile, fig_files, extra, elapsed)
    _write(run.folder, all_rows, {**summary, "run": _run_info(run)}, text)
    return {"summary": summary, "success": success, "extra": extra, "elapsed_s": elapsed}


def _summary(rows: list[dict[str, Any]], prefix: str = "") -> dict[str, dict[str, Any]]:
    """Mode -> metric -> mean/sem over the rows labelled ``prefix + mode``."""
    return {
        m: {k: mean_sem([r[k] for r in rows if r["label"] == prefix + m]) for k in SUMMARY_METRICS}
        for m in MODES
    }


def _accuracy(
    run: _Run, record: bool
) -> tuple[list[dict[str, Any]], dict[str, Any], dict[str, float]]:
    """The two tables' trials: every mode on seeds ``seed .. seed + trials - 1`` (with
    ``record``, the first of each mode logged for the figures). Returns the rows, the
    summary (mode -> metric -> mean/sem) and each mode's fraction reaching the end."""
    ctl, flt, kw = (
        run.profile.controller(),
        run.filter_config(run.profile),
        run.profile.env_kwargs(),
    )
    jobs = [
        Trial(
            mode,
            run.seed + i,
            kw,
            ctl,
            label=mode,
            record=record and i == 0,
            filter_config=flt,
            estimator=run.estimator,
        )
        for mode in MODES
        for i in range(run.trials)
    ]
    rows = run.run(jobs, "accuracy path")
    for r in rows:
        r["experiment"] = "accuracy"
    success = {m: float(np.mean([r["success"] for r in rows if r["mode"] == m])) for m in MODES}
    return rows, _summary(rows), success


def _accuracy_figures(run: _Run, rows: list[dict[str, Any]]) -> None:
    """Figs. 7/10, 8 and 9 from the recorded accuracy trials (their logs taken out)."""
    cfg = EnvConfig()
    logs = {r["mode"]: r.pop("log") for r in rows if "log" in r}
    figures.fig_paths(
        run.figure("Fig. 7/10: trajectories"),
        cfg.field,
        cfg.path,
        {m: logs[m] for m in CYCLE_LABELS},
    )
    figures.fig_covariance(
        run.figure("Fig. 8: Q vs R"), logs["model+odometry"], cfg.process_noise, cfg.encoder_noise
    )
    figures.fig_velocity_fusion(
        run.figure("Fig. 9: velocity fusion"),
        {m: logs[m] for m in ("model", "odometry", "model+odometry")},
    )


def _cycle_trials(run: _Run, path: Path, n: int) -> list[Trial]:
    """``n`` recorded runs per mode of :data:`CYCLE_LABELS` on the cycle ``path``."""
    # the cycles end at the goal (five cycles, not a fixed time)
    kwargs = (
        *dataclasses.replace(run.profile, full_episode=False).env_kwargs(),
        ("field", "freight_frenzy"),
        ("path", path),
        ("timing", Timing(episode_time=120.0)),
    )
    ctl, flt = run.profile.controller(), run.filter_config(run.profile)
    # the controller drives on the true pose, so both modes drive the same robot paths
    # and the curves differ only by the localization (see the report)
    return [
        Trial(mode, run.seed + i, kwargs, ctl, f"cycles/{mode}", True, "truth", flt, run.estimator)
        for mode in CYCLE_LABELS
        for i in range(n)
    ]


def _cycle_curve(
    rows: list[dict[str, Any]], mode: str, cycle_len: float, grid: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Mean and sem of ``mode``'s position error (in) over its runs at ``grid`` (cycles;
    one cycle is ``cycle_len`` in of path), NaN where fewer than half the runs (or 2)
    still have data."""
    errs = []
    for r in rows:
        if r["mode"] != mode:
            continue
        lg = r["log"]
        d = np.hypot(*(lg["estimate"][:, :2] - lg["state"][:, :2]).T)
        cyc = np.maximum.accumulate(lg["progress"] / cycle_len)
        # a finished run ends within the goal tolerance short of 5 cycles: hold its
        # last error to the end of the grid; an unfinished one has no data there
        right = d[-1] if r["success"] else np.nan
        errs.append(np.interp(grid, cyc, d, right=right))
    e = np.array(errs)
    n_ok = np.sum(np.isfinite(e), axis=0)
    e = np.where(n_ok >= max(2, (e.shape[0] + 1) // 2), e, np.nan)
    mean = np.array([np.nan if not np.isfinite(c).any() else np.nanmean(c) for c in e.T])
    sd = np.array([np.nanstd(c, ddof=1) if np.isfinite(c).sum() > 1 else 0.0 for c in e.T])
    return mean, sd / np.sqrt(np.maximum(n_ok, 1))


def _cycles(run: _Run) -> tuple[list[dict[str, Any]], dict[str, Any]]:
    """Figs. 11/12: five Freight Frenzy cycles with and without camera (2 runs per mode
    with ``quick``, else 10). Returns the rows and the report's numbers."""
    n = 2 if run.quick else 10
    path = cycle_path(CYCLES)
    rows = run.run(_cycle_trials(run, path, n), "cycle path")
    grid = np.linspace(0.0, 5.0, 201)
    curves, end_errors = {}, {}
    for mode, label in CYCLE_LABELS.items():
        mean, sem = _cycle_curve(rows, mode, path.length / CYCLES, grid)
        curves[label] = (grid, mean, sem)
        end_errors[label] = [float(mean[np.searchsorted(grid, c)]) for c in range(1, 6)]
    example = next(r["log"] for r in rows if r["mode"] == "model+odometry+camera")
    field = EnvConfig(field="freight_frenzy", path=path).field
    figures.fig_cycles(run.figure("Fig. 11/12: cycles"), curves, field, path, example)
    for r in rows:
        r.pop("log", None)
        r["experiment"] = "cycles"
    return rows, {"trials_per_mode": n, "mean_error_after_cycle": end_errors}


def _periods(run: _Run) -> tuple[list[dict[str, Any]], dict[str, Any]]:
    """Fig. 13: camera-mode trials at each filter period (the truth stays at 1 ms; 3 per
    period with ``quick``, else 30). Returns the rows and the report's numbers."""
    n = 3 if run.quick else 30
    periods = filter_periods()
    ctl = run.profile.controller()
    jobs = []
    for p in periods:
        timing, flt_period = run.profile.period_setup(p)
        kw, flt = run.profile.env_kwargs(timing), run.filter_config(run.profile, flt_period)
        jobs += [
            Trial(
                "model+odometry+camera",
                run.seed + i,
                kw,
                ctl,
                f"period/{p:g}",
                filter_config=flt,
                estimator=run.estimator,
            )
            for i in range(n)
        ]
    rows = run.run(jobs, "filter period")
    stats: dict[str, list[dict[str, float]]] = {"rmse_xy (true)": [], "paper_xy": []}
    reached, left = [], []
    for p in periods:
        sel = [r for r in rows if r["label"] == f"period/{p:g}"]
        stats["rmse_xy (true)"].append(mean_sem([r["rmse_xy"] for r in sel]))
        stats["paper_xy"].append(mean_sem([r["paper_xy"] for r in sel]))
        reached.append(float(np.mean([r["success"] for r in sel])))
        left.append(float(np.mean([r["left_field"] for r in sel])))
    for r, p in zip(rows, [p for p in periods for _ in range(n)], strict=True):
        r["experiment"] = "period"
        r["period_s"] = p
    figures.fig_period(run.figure("Fig. 13: filter period"), periods, stats)
    extra = {"periods_s": periods, "trials_per_period": n, **stats}
    return rows, {**extra, "reached_end": reached, "left_field": left}


#: Options of the ablation: the reference-code behaviours that act on the accuracy path
#: (``whole_ms_truth`` acts on the period sweep only).
ABLATION_OPTIONS = tuple(o for o in Profile.reference_code().switched() if o != "whole_ms_truth")


def _ablation(run: _Run) -> dict[str, dict[str, dict[str, dict[str, float]]]]:
    """The accuracy trials once per option of :data:`ABLATION_OPTIONS`, that option alone
    flipped from the run's profile: option -> mode -> metric -> mean/sem."""
    jobs = []
    for opt in ABLATION_OPTIONS:
        flipped = dataclasses.replace(run.profile, **{opt: not getattr(run.profile, opt)})
        ctl, flt, kw = flipped.controller(), run.filter_config(flipped), flipped.env_kwargs()
        jobs += [
            Trial(
                mode,
                run.seed + i,
                kw,
                ctl,
                label=f"{opt}/{mode}",
                filter_config=flt,
                estimator=run.estimator,
            )
            for mode in MODES
            for i in range(run.trials)
        ]
    rows = run.run(jobs, "one option at a time")
    return {opt: _summary(rows, f"{opt}/") for opt in ABLATION_OPTIONS}


def _run_info(run: _Run) -> dict[str, Any]:
    """``summary.json``'s ``"run"`` entry: the estimator and filter configuration every
    trial of the accuracy path used, the trial count and the first seed."""
    return {
        "estimator": run.estimator,
        "filter_config": dataclasses.asdict(run.filter_config(run.profile)),
        "profile": run.profile.switched(),
        "trials": run.trials,
        "seed": run.seed,
    }


def _write(folder: FsPath, rows: list[dict[str, Any]], summary: dict[str, Any], text: str) -> None:
    """``trials.csv`` (one row per trial), ``summary.json`` (``summary``: mode -> metric ->
    mean and sem, and ``"run"``: what ran) and ``report.md`` (``text``)."""
    with open(folder / "trials.csv", "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=CSV_FIELDS, extrasaction="ignore")
        w.writeheader()
        for r in rows:
            w.writerow({k: r.get(k, "") for k in CSV_FIELDS})
    with open(folder / "summary.json", "w") as fh:
        json.dump(summary, fh, indent=2)
    _write_report(folder / "report.md", text)


def _write_report(path: FsPath, text: str) -> None:
    """The last file of a run (an interrupted write leaves the previous results whole)."""
    path.write_text(text)
