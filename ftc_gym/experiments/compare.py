"""``ftc-gym compare-estimators``: estimators side by side on the same seeded runs.

The accuracy path of the reproduction (the default profile: the paper's pure pursuit,
15 s episodes), trial i of every row on seed ``seed + i``, all trials of a row as one
batch of the vector env. Two tables:

- **A**: the controller drives on the TRUTH (``observation="truth"``), so every
  estimator sees the same robot path and the same packets; the truth trajectories are
  checked to be identical across the rows of a mode (``truth_identical``).
- **B**: the controller acts on each estimate (``observation="estimate"``).

Per estimator and mode: the true position RMSE (``rmse_xy``, in) and the heading RMSE
(rad), mean and sem over the runs; ANEES (the mean NEES over runs and steps) with its
two-sided 95 % chi-square band for that many runs and 6 dimensions (:func:`anees_band`;
"n/a" for an estimator whose covariance is nominal, :class:`WPILibMecanum`); ANIS (the
mean of the runs' mean NIS); the camera fixes gated out (``gated_fixes``, where the
estimator reports them); and the wall time of an env step per robot (the simulation,
the filter and the scoring; the simulation and the scoring are the same for every row,
so the differences are the filter's). Writes ``table.md``, ``results.json`` and
``error_bounds.png`` (each estimator's x and y error over one trial of table A, mode
model+odometry+camera, with its 2-sigma bounds).

Estimators by name: ``"ekf"`` is the paper's EKF (passed as the env's default);
``"ukf"`` and ``"pf"`` are passed straight through as ``estimator=NAME`` (the built-in
ones, by name); the peers of :data:`~ftc_gym.estimation.peers.PEERS` are built with
``localization=`` the row's mode.
"""

from __future__ import annotations

import dataclasses
import functools
import hashlib
import json
import os
import time
from dataclasses import dataclass
from pathlib import Path as FsPath
from typing import Any

import numpy as np

from ftc_gym.config import FilterConfig, Timing, filter_config_of
from ftc_gym.estimation.builtin import ESTIMATORS as BUILTIN
from ftc_gym.estimation.consistency import monte_carlo
from ftc_gym.estimation.modes import MODES
from ftc_gym.estimation.peers import PEER_MODES, PEERS
from ftc_gym.experiments.profiles import Profile
from ftc_gym.experiments.runner import mean_sem, run_episodes
from ftc_gym.output import check_out_folder, staged_folder
from ftc_gym.progress import optional_bar

__all__ = [
    "ESTIMATORS",
    "TABLES",
    "OUTPUT_FILES",
    "Row",
    "check_estimators",
    "compare_estimators",
]

#: The names ``--estimators`` accepts.
ESTIMATORS = (*BUILTIN, *PEERS)
#: Table -> the controller's observation.
TABLES = {"A": "truth", "B": "estimate"}
OUTPUT_FILES = ("table.md", "results.json", "error_bounds.png")
#: The mode and table of the figure.
FIGURE_MODE, FIGURE_TABLE = "model+odometry+camera", "A"


@dataclass(frozen=True)
class Row:
    """One estimator of the comparison: its ``label`` in the tables (``name`` or
    ``name:config``), the estimator's ``name`` (:data:`ESTIMATORS`) and its filter
    configuration (:func:`ftc_gym.config.filter_config_of` of ``config``: a preset's name
    or a JSON file; the paper's without one)."""

    label: str
    name: str
    filter_config: FilterConfig


def check_estimators(names: Any) -> tuple[Row, ...]:
    """``names`` (a comma-separated string or a sequence) as the comparison's rows, each
    ``NAME`` or ``NAME:CONFIG`` (``ekf:consistent``, ``ukf:tuned.json``); ``ValueError``
    naming ``--estimators`` and listing the names, or naming a bad config. Rows already
    checked pass as they are."""
    items = names.split(",") if isinstance(names, str) else list(names)
    if items and all(isinstance(n, Row) for n in items):
        items = [n.label for n in items]
    items = [str(n).strip() for n in items]
    bad = [n for n in items if n.partition(":")[0] not in ESTIMATORS]
    if bad or not items or len(set(items)) != len(items):
        raise ValueError(
            f"--estimators must be distinct names among {', '.join(ESTIMATORS)} (each "
            f"optionally NAME:CONFIG), got {', '.join(map(repr, items)) or 'none'}"
            + (f" ({', '.join(map(repr, bad))} not accepted)" if bad else "")
        )
    rows = []
    for item in items:
        name, _, config = item.partition(":")
        try:
            fc = filter_config_of(config or None)
        except (ValueError, FileNotFoundError) as exc:
            raise ValueError(f"--estimators {item!r}: {exc}") from None
        if name in PEERS and (fc.prediction != "paper" or fc.gate is not None):
            raise ValueError(
                f"--estimators {item!r}: the peers run the paper's prediction without a gate"
            )
        rows.append(Row(item, name, fc))
    return tuple(rows)


def check_modes(modes: Any) -> tuple[str, ...]:
    """``modes`` (comma-separated or a sequence) as a tuple of :data:`MODES`, else
    ``ValueError`` naming ``--modes`` and listing them."""
    items = [m.strip() for m in (modes.split(",") if isinstance(modes, str) else modes)]
    bad = [m for m in items if m not in MODES]
    if bad or not items:
        raise ValueError(f"--modes must be names among {', '.join(MODES)}, got {items!r}")
    return tuple(items)


def runs_in(name: str, mode: str) -> bool:
    """Whether estimator ``name`` runs in ``mode`` (WPILib needs the encoders)."""
    return mode in PEER_MODES.get(name, MODES)


def estimator_arg(name: str, mode: str) -> Any:
    """The env's ``estimator=`` for ``name`` in ``mode``: None for ``"ekf"`` (the
    default, the paper's EKF in its one-call path), the name itself for the other
    built-ins, a factory for a peer."""
    if name == "ekf":
        return None
    if name in PEERS:
        return functools.partial(PEERS[name], localization=mode)
    return name


class _Recorder:
    """The vector env as :func:`run_episodes` drives it, recording on the way: each
    robot's truth digest over its first episode, the wall time of the steps, and robot
    0's error and covariance diagonal for the figure."""

    def __init__(self, venv: Any, bar: Any) -> None:
        self.venv = venv
        self.num_envs = n = venv.num_envs
        self.bar = bar
        self.digests = [hashlib.sha256() for _ in range(n)]
        self.ended = np.zeros(n, dtype=bool)
        self.seconds = 0.0
        self.robot_steps = 0
        self.trace: dict[str, list] = {"time": [], "error": [], "covariance_diag": []}

    def reset(self, **kw: Any) -> Any:
        return self.venv.reset(**kw)

    def step(self, action: Any) -> Any:
        t0 = time.perf_counter()
        out = self.venv.step(action)
        self.seconds += time.perf_counter() - t0
        _, _, term, trunc, info = out
        live = ~self.ended
        self.robot_steps += int(live.sum())
        for i in np.flatnonzero(live):
            self.digests[i].update(np.ascontiguousarray(info["state"][i]).tobytes())
        if live[0]:
            for k, v in self.trace.items():
                v.append(np.array(info[k][0]))
        self.ended |= term | trunc
        if self.bar is not None:
            self.bar.update(1)
        return out


@dataclass(frozen=True)
class _Setup:
    """What every row of a comparison shares."""

    trials: int
    seed: int
    episode_time: float
    profile: Profile


def _run_row(setup: _Setup, est: Row, mode: str, table: str, bar: Any) -> dict[str, Any]:
    """One row: the estimator ``est`` in ``mode`` on the trials' seeds, table ``table``'s
    controller input; the row's summary and its recordings."""
    from ftc_gym.agents.pure_pursuit import PurePursuit
    from ftc_gym.vector import FTCMecanumVectorEnv

    kw = dict(setup.profile.env_kwargs(Timing(episode_time=setup.episode_time)))
    venv = FTCMecanumVectorEnv(
        setup.trials,
        localization=mode,
        observation=TABLES[table],
        filter_config=setup.profile.filter_config(base=est.filter_config),
        estimator=estimator_arg(est.name, mode),
        **kw,
    )
    rec = _Recorder(venv, bar)
    cfg = venv.config
    pp = PurePursuit(cfg.path, setup.profile.controller(), cfg.geometry, n_envs=setup.trials)
    rows = run_episodes(rec, pp, [setup.seed + i for i in range(setup.trials)])
    nominal = bool(getattr(venv.estimator, "nominal_covariance", False))
    has_nis = getattr(venv.estimator, "nis", None) is not None
    venv.close()
    row = _summary(rows, nominal, setup.trials)
    row["anis"] = row["anis"] if has_nis else None
    row.update(estimator=est.label, mode=mode, table=table)
    row["filter_config"] = dataclasses.asdict(est.filter_config)
    row["us_per_robot_step"] = 1e6 * rec.seconds / max(rec.robot_steps, 1)
    row["truth_digests"] = [d.hexdigest() for d in rec.digests]
    trace = {k: np.asarray(v).tolist() for k, v in rec.trace.items()}
    return {"row": row, "trace": trace}


def _summary(rows: list[dict[str, Any]], nominal: bool, runs: int) -> dict[str, Any]:
    """A row's metrics from its runs' ``info["localization"]`` entries, with their
    consistency (:func:`ftc_gym.estimation.consistency.monte_carlo`: ANEES and ANIS with
    their 95 % bands; None where the estimator's covariance is nominal)."""
    cons = monte_carlo(rows)
    return {
        "runs": runs,
        "rmse_xy": mean_sem([r["rmse_xy"] for r in rows]),
        "rmse_theta": mean_sem([r["rmse_theta"] for r in rows]),
        "anees": None if nominal else cons["anees"],
        "anees_band": None if nominal else cons["nees_band"],
        "nees_in_band": None if nominal else cons["nees_in_band"],
        "nominal_covariance": nominal,
        "anis": None if nominal else cons["anis"],
        "anis_band": None if nominal else cons["nis_band"],
        "gated_fixes": int(sum(r["gated_fixes"] for r in rows)),
        "camera_fixes": int(sum(r["camera_fixes"] for r in rows)),
        "success": float(np.mean([r["success"] for r in rows])),
    }


def compare_estimators(
    out: str | os.PathLike[str] = "compare",
    trials: int = 100,
    seed: int = 0,
    estimators: Any = ESTIMATORS,
    modes: Any = MODES,
    figures_on: bool = True,
    progress: bool = True,
    episode_time: float = 15.0,
) -> dict[str, Any]:
    """Run the comparison and write ``table.md``, ``results.json`` and (with
    ``figures_on``) ``error_bounds.png`` into ``out`` (staged beside it, moved in at the
    end; other files there are left alone). ``trials`` runs per row (>= 2), trial i on
    seed ``seed + i``; ``episode_time`` (s) the episodes' length (the paper's 15 s).
    A peer is skipped in a mode it cannot run in (WPILib without the encoders).
    Returns the results (``rows``, ``truth_identical`` per mode, ``elapsed_s``, ``out``).
    Raises ``RuntimeError`` if table A's truth trajectories differ between rows."""
    t0 = time.perf_counter()
    if isinstance(trials, bool) or not isinstance(trials, int) or trials < 2:
        raise ValueError(f"trials must be an int >= 2 (a standard error needs two), got {trials!r}")
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise ValueError(f"seed must be an int >= 0, got {seed!r}")
    names, modes = check_estimators(estimators), check_modes(modes)
    setup = _Setup(trials, seed, float(Timing(episode_time=episode_time).episode_time), Profile())
    outdir = check_out_folder(out, OUTPUT_FILES)
    jobs = [(e, m, t) for t in TABLES for m in modes for e in names if runs_in(e.name, m)]
    steps = len(jobs) * round(setup.episode_time / Timing().control_period)
    bar = optional_bar(progress, steps, "compare-estimators", "step")
    try:
        done = [_run_row(setup, n, m, t, bar) for n, m, t in jobs]
    finally:
        if bar is not None:
            bar.close()
    rows = [d["row"] for d in done]
    identical = truth_identical(rows)
    if not all(identical.values()):
        raise RuntimeError(
            f"table A: the truth trajectories differ between estimators: {identical}"
        )
    results = {
        "trials": trials,
        "seed": seed,
        "episode_time_s": setup.episode_time,
        "truth_identical": identical,
        "rows": rows,
        "elapsed_s": time.perf_counter() - t0,
    }
    with staged_folder(outdir, OUTPUT_FILES) as stage:
        if figures_on:
            traces = {d["row"]["estimator"]: d for d in done if _in_figure(d["row"])}
            error_bounds_figure(stage / "error_bounds.png", traces)
        (stage / "results.json").write_text(json.dumps(results, indent=2))
        (stage / "table.md").write_text(table_markdown(results))
    return {**results, "out": str(FsPath(out))}


def _in_figure(row: dict[str, Any]) -> bool:
    return row["mode"] == FIGURE_MODE and row["table"] == FIGURE_TABLE


def truth_identical(rows: list[dict[str, Any]]) -> dict[str, bool]:
    """Per mode of table A: whether every row's truth digests (robot by robot) agree."""
    out: dict[str, bool] = {}
    for r in rows:
        if r["table"] != "A":
            continue
        first = next(q for q in rows if q["table"] == "A" and q["mode"] == r["mode"])
        same = r["truth_digests"] == first["truth_digests"]
        out[r["mode"]] = out.get(r["mode"], True) and same
    return out


def _cell(v: dict[str, float], digits: int) -> str:
    return f"{v['mean']:.{digits}f} ± {v['sem']:.{digits}f}"


def _band_cell(value: float | None, band: tuple[float, float] | None, what: str) -> str:
    if value is None or band is None:
        return f"n/a ({what})"
    inside = "in" if band[0] <= value <= band[1] else "out"
    return f"{value:.2f} [{band[0]:.2f}, {band[1]:.2f}] {inside}"


def _anees_cell(r: dict[str, Any]) -> str:
    text = _band_cell(r["anees"], r["anees_band"], "nominal covariance")
    if r["nees_in_band"] is not None:
        text += f", {100 * r['nees_in_band']:.0f} % of steps in band"
    return text


def _anis_cell(r: dict[str, Any]) -> str:
    return _band_cell(r["anis"], r["anis_band"], "no update" if r["anis"] is None else "")


def table_markdown(results: dict[str, Any]) -> str:
    """The two tables as Markdown, one line per estimator and mode."""
    head = (
        "| mode | estimator | rmse_xy (in) | rmse_theta (rad) | ANEES [95 % band] | "
        "ANIS [95 % band] "
        "| gated fixes | camera fixes | success | µs / robot step |\n"
        "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |"
    )
    lines = [
        f"# Estimators compared: {results['trials']} trials per row, seeds "
        f"{results['seed']}..{results['seed'] + results['trials'] - 1}, "
        f"{results['episode_time_s']:g} s episodes (accuracy path)",
        "",
        "ANEES: the mean over runs of each run's mean NEES, with the two-sided 95 % "
        "chi-square band for that many runs and 6 dimensions, and the share of steps whose "
        "NEES lies in the per-step band; ANIS: the mean NIS per update with its band "
        "(ftc_gym.estimation.consistency). µs / robot step: the wall time of an env "
        "step (simulation, filter, scoring) per robot.",
    ]
    titles = {
        "A": "Table A: the controller drives on the truth (the same robot path for every row; "
        f"truth identical: {results['truth_identical']})",
        "B": "Table B: the controller acts on each estimate",
    }
    for table, title in titles.items():
        lines += ["", f"## {title}", "", head]
        for r in (r for r in results["rows"] if r["table"] == table):
            lines.append(
                f"| {r['mode']} | {r['estimator']} | {_cell(r['rmse_xy'], 3)} "
                f"| {_cell(r['rmse_theta'], 4)} | {_anees_cell(r)} | {_anis_cell(r)} "
                f"| {r['gated_fixes']} | {r['camera_fixes']} | {r['success']:.2f} "
                f"| {r['us_per_robot_step']:.1f} |"
            )
    return "\n".join(lines) + "\n"


def error_bounds_figure(path: FsPath, traces: dict[str, dict[str, Any]]) -> FsPath:
    """Per estimator, the x and y error (in) of one trial over time with +-2 sigma from
    its covariance (the 95 % bounds; nominal for WPILib)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    n = max(len(traces), 1)
    fig = Figure(figsize=(10, 2.4 * n), layout="constrained")
    axes = fig.subplots(n, 2, squeeze=False, sharex=True)
    for row, (name, d) in enumerate(traces.items()):
        t = np.asarray(d["trace"]["time"])
        err = np.asarray(d["trace"]["error"])
        sd = np.sqrt(np.maximum(np.asarray(d["trace"]["covariance_diag"]), 0.0))
        nominal = " (nominal)" if d["row"]["nominal_covariance"] else ""
        for col, axis in enumerate("xy"):
            ax = axes[row, col]
            ax.fill_between(t, -2 * sd[:, col], 2 * sd[:, col], alpha=0.3, label="±2σ" + nominal)
            ax.plot(t, err[:, col], lw=0.8, label=f"{axis} error")
            ax.set_title(f"{name}: {axis} error (in)", fontsize=9)
            ax.legend(fontsize=7, loc="upper left")
    for ax in axes[-1]:
        ax.set_xlabel("time (s)")
    FigureCanvasAgg(fig)
    fig.savefig(path, dpi=110)
    return path
