"""Fit the filter's noise parameters to consistency (``ftc-gym tune``).

After Chen et al. 2018, "Weak in the NEES?: Auto-tuning Kalman filters with Bayesian
optimization" (FUSION 2018): scale factors of the filter's process noise Q (eq. 26) and
measurement noise R (eq. 32), log-uniform relative to a start :class:`FilterConfig`, are
searched by Optuna's TPE sampler to minimise a consistency cost of a batched Monte Carlo
run on the vector env:

- ``"nees"`` (needs the truth): ``J = |log(ANEES / 6)|``, ANEES the mean over robots of
  each robot's mean NEES over its episode; 0 when the filter's covariance matches its
  errors on average (Chen et al., eq. 13).
- ``"nis"`` (innovations only, for data without truth): ``J = |log(ANIS / k)|``, ANIS the
  mean NIS per update and ``k`` the mean rows per update (Chen et al., eq. 14). The NIS
  sees only what the sensors reveal, so it can be consistent while the NEES is not.

Every trial runs the same robots (seeds ``seed .. seed + robots - 1``) on the accuracy
path of the default world for the full episode (``goal_ends_episode=False``, as the
paper's 15 s trials), the pure-pursuit controller driving on the TRUE pose
(``observation="truth"``), so the robot paths are the same in every trial and only the
filter differs. The filter's other fields pass through unchanged
(``dataclasses.replace``).
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import time
from dataclasses import dataclass
from typing import Any

import numpy as np

from ftc_gym._validate import check_range
from ftc_gym.config import FilterConfig, Timing, filter_config_of, read_filter_config
from ftc_gym.estimation.builtin import check_estimator_name
from ftc_gym.estimation.consistency import STATE_DOF, Consistency, consistency
from ftc_gym.estimation.modes import MODES

__all__ = [
    "COSTS",
    "SCALES",
    "DEFAULT_SCALES",
    "OUTPUT_FILES",
    "TUNE_INSTALL_HINT",
    "TuneSettings",
    "Evaluation",
    "nees_cost",
    "nis_cost",
    "scaled",
    "monte_carlo",
    "load_filter_config",
    "tune",
]

#: The consistency costs :func:`tune` minimises.
COSTS = ("nees", "nis", "nees+nis")
#: Scale factors by name: the :class:`FilterConfig` fields each multiplies.
SCALES = {
    "q": ("position_var_rate", "velocity_var"),
    "q_position": ("position_var_rate",),
    "q_velocity": ("velocity_var",),
    "r": ("encoder_slope", "encoder_floor", "camera_slope", "camera_floor"),
    "r_encoder": ("encoder_slope", "encoder_floor"),
    "r_camera": ("camera_slope", "camera_floor"),
}
DEFAULT_SCALES = ("q_position", "q_velocity", "r")
#: The files :func:`tune` writes into its output folder.
OUTPUT_FILES = ("filter_config.json", "trials.json", "report.md", "cost.png")
TUNE_INSTALL_HINT = "pip install 'ftc_gym[tune]'"
#: The modes whose filter makes measurement updates (the NIS cost needs them).
UPDATE_MODES = ("model+odometry", "model+odometry+camera")


def nees_cost(anees: float, dim: int = STATE_DOF) -> float:
    """Chen et al.'s NEES cost ``|log(anees / dim)|`` (0 for a consistent filter)."""
    return abs(math.log(check_range("anees", anees, 0.0, low_open=True) / dim))


def nis_cost(anis: float, dof: float) -> float:
    """Chen et al.'s NIS cost ``|log(anis / dof)|``, ``dof`` the mean rows per update."""
    a = check_range("anis", anis, 0.0, low_open=True)
    return abs(math.log(a / check_range("dof", dof, 0.0, low_open=True, unit="rows")))


@dataclass(frozen=True)
class TuneSettings:
    """What :func:`tune` searches: ``trials`` Optuna trials (TPE seeded with ``seed``),
    each a Monte Carlo run of ``robots`` robots (seeds ``seed`` ...) in localization
    ``mode`` over ``episode_time`` s with the built-in ``estimator``
    (:data:`~ftc_gym.estimation.builtin.ESTIMATORS`); the ``cost`` (:data:`COSTS`) and
    the ``scales`` (names of :data:`SCALES`), each log-uniform in ``scale_range`` (which
    holds 1, the start)."""

    trials: int = 50
    robots: int = 100
    seed: int = 0
    cost: str = "nees"
    mode: str = "model+odometry+camera"
    scales: tuple[str, ...] = DEFAULT_SCALES
    scale_range: tuple[float, float] = (1e-3, 1e3)
    episode_time: float = 15.0
    estimator: str = "ekf"

    def __post_init__(self) -> None:
        for name, low in (("trials", 1), ("robots", 1), ("seed", 0)):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or v < low:
                raise ValueError(f"{name} must be an integer >= {low}, got {v!r}")
        if self.cost not in COSTS:
            raise ValueError(f"cost must be one of {COSTS}, got {self.cost!r}")
        if self.mode not in MODES:
            raise ValueError(f"mode must be one of {MODES}, got {self.mode!r}")
        if self.cost != "nees" and self.mode not in UPDATE_MODES:
            raise ValueError(
                f"cost {self.cost!r} needs a mode with updates {UPDATE_MODES}, got {self.mode!r}"
            )
        _check_scales(self.scales)
        object.__setattr__(self, "scales", tuple(self.scales))
        what = "scale_range must be a pair (low, high) with 0 < low <= 1 <= high <= 1e6"
        try:
            lo, hi = self.scale_range
        except (TypeError, ValueError):
            raise ValueError(f"{what}, got {self.scale_range!r}") from None
        lo = check_range("scale_range[0]", lo, 0.0, 1.0, low_open=True)
        hi = check_range("scale_range[1]", hi, 1.0, 1e6)
        object.__setattr__(self, "scale_range", (lo, hi))
        Timing(episode_time=self.episode_time)  # a whole number of control periods
        check_estimator_name(self.estimator)


def _check_scales(scales: Any) -> None:
    """``ValueError`` unless ``scales`` are names of :data:`SCALES`, none twice and no
    field scaled by two of them."""
    if isinstance(scales, str) or not scales:
        raise ValueError(f"scales must be a non-empty list of {sorted(SCALES)}, got {scales!r}")
    seen: dict[str, str] = {}
    for s in scales:
        if s not in SCALES:
            raise ValueError(f"scales: unknown scale {s!r}; accepted: {sorted(SCALES)}")
        for f in SCALES[s]:
            if f in seen:
                raise ValueError(f"scales {seen[f]!r} and {s!r} both scale {f}: choose one")
            seen[f] = s


def scaled(start: FilterConfig, factors: dict[str, float]) -> FilterConfig:
    """``start`` with each field of scale ``name`` (:data:`SCALES`) times
    ``factors[name]``; every other field (new ones too) as it is."""
    changes = {}
    for name, k in factors.items():
        for f in SCALES[name]:
            changes[f] = getattr(start, f) * k
    return dataclasses.replace(start, **changes)


@dataclass(frozen=True)
class Evaluation:
    """One Monte Carlo run of a filter: its :class:`Consistency` and the true position
    RMSE over all robots and steps (in)."""

    consistency: Consistency
    rmse_xy: float

    def cost(self, kind: str) -> float:
        """The ``kind`` cost (:data:`COSTS`): :func:`nees_cost` or :func:`nis_cost`."""
        c = self.consistency
        if kind == "nees":
            return nees_cost(c.anees)
        if c.anis is None or c.nis_dof is None:
            raise ValueError(f"cost {kind!r} needs measurement updates; this run made none")
        nis = nis_cost(c.anis, c.nis_dof)
        return nis if kind == "nis" else nees_cost(c.anees) + nis

    def as_dict(self) -> dict[str, Any]:
        """JSON-ready: the consistency entries and ``rmse_xy``."""
        return {**self.consistency.as_dict(), "rmse_xy": self.rmse_xy}


def monte_carlo(
    filter_config: FilterConfig,
    robots: int = 100,
    seed: int = 0,
    mode: str = "model+odometry+camera",
    episode_time: float = 15.0,
    estimator: str = "ekf",
) -> Evaluation:
    """One batched run of ``robots`` robots (seeds ``seed`` ...) for ``episode_time`` s,
    the built-in ``estimator`` with ``filter_config`` in ``mode`` and pure pursuit on the
    truth (see the
    module's docstring); every robot runs the whole episode, so all end together."""
    from ftc_gym.agents.pure_pursuit import PurePursuit
    from ftc_gym.vector import FTCMecanumVectorEnv

    venv = FTCMecanumVectorEnv(
        robots,
        observation="truth",
        localization=mode,
        filter_config=filter_config,
        estimator=estimator,
        goal_ends_episode=False,
        off_field_ends_episode=False,
        timing={"episode_time": episode_time},
    )
    pp = PurePursuit(venv.config.path, None, venv.config.geometry, n_envs=robots)
    obs, _ = venv.reset(seed=list(range(seed, seed + robots)))
    steps = []
    start, state = np.ones(robots, dtype=bool), None
    ended = np.zeros(robots, dtype=bool)
    while not ended.any():
        action, state = pp.predict(obs, state=state, episode_start=start)
        start[:] = False
        obs, _, terminated, truncated, info = venv.step(action)
        steps.append(info["nees"])
        ended = terminated | truncated
    if not ended.all():  # (cannot happen: no robot's episode ends early)
        raise RuntimeError(f"robots {np.flatnonzero(~ended).tolist()} did not end with the rest")
    loc = info["localization"]
    venv.close()
    updates = loc["nis_updates"]
    nis = (loc["mean_nis"] * updates, loc["nis_rows"], updates)  # sums, rows, updates
    c = consistency(loc["mean_nees"], *nis, step_nees=np.asarray(steps))
    return Evaluation(c, float(np.sqrt(np.mean(loc["rmse_xy"] ** 2))))


def load_filter_config(path: str | os.PathLike[str]) -> FilterConfig:
    """The :class:`FilterConfig` in a JSON file (:func:`ftc_gym.config.read_filter_config`:
    what :func:`tune` writes as ``filter_config.json``)."""
    return read_filter_config(path)


def _import_optuna() -> Any:
    """The ``optuna`` module, or ``ImportError`` saying how to install it."""
    try:
        import optuna
    except ImportError as exc:
        raise ImportError(
            f"ftc-gym tune needs Optuna, which is not installed: {TUNE_INSTALL_HINT}"
        ) from exc
    return optuna


def _check_extremes(start: FilterConfig, s: TuneSettings) -> None:
    """``ValueError`` before any trial if the scale range takes a field of ``start``
    outside :class:`FilterConfig`'s accepted range (each field has one scale, so the
    two corners are the extremes)."""
    for k in s.scale_range:
        try:
            scaled(start, dict.fromkeys(s.scales, k))
        except ValueError as exc:
            raise ValueError(
                f"scale_range {s.scale_range} times the start config leaves the accepted "
                f"range at scale {k:g}: {exc}; narrow the range or change the start"
            ) from None


def _run_study(
    start: FilterConfig, s: TuneSettings, rows: list[dict[str, Any]], progress: bool
) -> Any:
    """The Optuna study of ``s.trials`` trials from ``start`` (trial 0: the start itself,
    all scales 1), each trial's row appended to ``rows``; returns the study."""
    optuna = _import_optuna()
    from ftc_gym.estimation.base import NonFiniteEstimate

    lo, hi = s.scale_range
    bar = None
    if progress:
        from ftc_gym.progress import progress_bar

        bar = progress_bar(total=s.trials, desc="tune", unit="trial", dynamic_ncols=True)

    def objective(trial: Any) -> float:
        factors = {n: trial.suggest_float(n, lo, hi, log=True) for n in s.scales}
        row: dict[str, Any] = {"number": trial.number, "params": factors, "state": "complete"}
        rows.append(row)
        t = time.perf_counter()
        try:
            ev = monte_carlo(
                scaled(start, factors), s.robots, s.seed, s.mode, s.episode_time, s.estimator
            )
        except NonFiniteEstimate as exc:
            row.update(state="failed", error=str(exc), seconds=time.perf_counter() - t)
            raise
        finally:
            if bar is not None:
                bar.update(1)
        row.update(cost=ev.cost(s.cost), seconds=time.perf_counter() - t, **ev.as_dict())
        if bar is not None:
            bar.set_postfix(best=min(r.get("cost", math.inf) for r in rows), refresh=False)
        return row["cost"]

    verbosity = optuna.logging.get_verbosity()
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    try:
        sampler = optuna.samplers.TPESampler(seed=s.seed)
        study = optuna.create_study(direction="minimize", sampler=sampler)
        study.enqueue_trial(dict.fromkeys(s.scales, 1.0))
        study.optimize(objective, n_trials=s.trials, catch=(NonFiniteEstimate,))
    finally:
        optuna.logging.set_verbosity(verbosity)
        if bar is not None:
            bar.close()
    return study


def tune(
    out: str | os.PathLike[str],
    settings: TuneSettings | None = None,
    start: FilterConfig | dict[str, Any] | None = None,
    progress: bool = True,
) -> dict[str, Any]:
    """Tune ``start``'s noise scales (default :class:`FilterConfig`) by ``settings``
    (default :class:`TuneSettings`) and write :data:`OUTPUT_FILES` into the folder
    ``out`` (checked before any trial; replaced whole when done): the tuned config
    (``filter_config.json``, for :func:`load_filter_config` and ``filter_config=``),
    every trial (``trials.json``), ``report.md`` and the cost figure ``cost.png``.
    Returns the ``trials.json`` document."""
    from ftc_gym.experiments.tune_report import document, plot_cost, report
    from ftc_gym.output import check_out_folder, staged_folder

    s = TuneSettings() if settings is None else settings
    if not isinstance(s, TuneSettings):
        raise ValueError(f"settings must be a TuneSettings, got {s!r}")
    start_cfg = filter_config_of(start)
    outdir = check_out_folder(out, OUTPUT_FILES)
    _check_extremes(start_cfg, s)
    _import_optuna()
    t0 = time.perf_counter()
    rows: list[dict[str, Any]] = []
    study = _run_study(start_cfg, s, rows, progress)
    if not any(r["state"] == "complete" for r in rows):
        raise RuntimeError("every trial failed (the filter diverged): see the errors above")
    tuned = scaled(start_cfg, study.best_trial.params)
    doc = document(s, start_cfg, tuned, rows, study.best_trial.number, time.perf_counter() - t0)
    with staged_folder(outdir, OUTPUT_FILES) as stage:
        (stage / "filter_config.json").write_text(
            json.dumps(dataclasses.asdict(tuned), indent=2) + "\n", encoding="utf-8"
        )
        (stage / "trials.json").write_text(json.dumps(doc, indent=2) + "\n", encoding="utf-8")
        (stage / "report.md").write_text(report(doc), encoding="utf-8")
        plot_cost(stage / "cost.png", doc)
    return doc
