"""Replay: any estimator over a log's packets, offline, as it runs online.

A log (:class:`~ftc_gym.replay.format.Log`) becomes an array of packets
(:data:`~ftc_gym.core.PACKET_DTYPE`), one per row, and each goes through the estimator's
step in turn: a built-in estimator (``"ekf"``, ``"ukf"``, ``"pf"``) in one C call
(``ftc_filter_series``, the same ``ftc_estimator_step`` the envs run), any other
:class:`~ftc_gym.estimation.base.Estimator` row by row. Each packet is integrated over
its own time step (``FilterConfig.period`` None, the default: Q's pose rows scale with
it), so a log of an uneven loop replays at its own pace. With the log's truth the
metrics are those of ``info["localization"]``, from the same C scoring.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass
from typing import Any

import numpy as np

from ftc_gym import _ftc_core
from ftc_gym.config import EnvConfig, FilterConfig, RobotGeometry, filter_config_of, make_config
from ftc_gym.core import EKF_DTYPE, PACKET_DTYPE, SCORE_DTYPE
from ftc_gym.estimation.base import NonFiniteEstimate, check_estimator
from ftc_gym.estimation.builtin import CoreEstimator, make_estimator
from ftc_gym.estimation.checks import first_fault, read_outputs
from ftc_gym.estimation.localization import estimator_name_of
from ftc_gym.estimation.metrics import COUNT_FLAGS, METRIC_NAMES
from ftc_gym.field import Field
from ftc_gym.kinematics import encoder_matrix, wheel_mix
from ftc_gym.replay.format import Log, LogMeta, preset_name

__all__ = ["ReplayResult", "replay", "packets_of", "world_of", "GAP_FACTOR"]

#: A time step longer than this many times the log's median is reported as a gap.
GAP_FACTOR = 1.5
STATE = ("x", "y", "theta", "xdot", "ydot", "thetadot")


@dataclass(frozen=True)
class ReplayResult:
    """What a replay gives: per row the estimate ``mean`` (T, 6: in, rad, in/s, rad/s)
    and its ``covariance`` (T, 6, 6), ``steps`` (the filter's state after each row,
    :data:`~ftc_gym.core.EKF_DTYPE`: NIS, rows, fused, gated ...), the ``metrics`` of
    ``info["localization"]`` when the log has truth (else None), the ``gaps`` (row,
    t, dt of each step over :data:`GAP_FACTOR` times the median), the estimator's
    name and the log."""

    t: np.ndarray
    mean: np.ndarray
    covariance: np.ndarray
    steps: np.ndarray
    metrics: dict[str, Any] | None
    gaps: list[dict[str, float]]
    estimator: str
    log: Log

    def estimates(self) -> dict[str, np.ndarray]:
        """``estimates.csv``'s columns: t, the state, then the covariance's diagonal
        (``var_x`` .. ``var_thetadot``, the state's units squared)."""
        out = {"t": self.t}
        out.update(zip(STATE, self.mean.T, strict=True))
        diag = np.diagonal(self.covariance, axis1=1, axis2=2)
        out.update(zip((f"var_{s}" for s in STATE), diag.T, strict=True))
        return out


def world_of(meta: LogMeta, duration: float) -> EnvConfig:
    """The world a log's estimator needs (geometry, camera, landmarks, period) as an
    :class:`~ftc_gym.config.EnvConfig`; the path is the field's preset one, or a short
    one at a clear point of a custom field (the filter does not read it)."""
    period, dt = meta.period, meta.dt
    episode = period * max(1, math.ceil(duration / period - 1e-9))
    timing = {"dt": dt, "control_period": period, "episode_time": min(episode, 1e6)}
    kwargs = {"geometry": meta.geometry, "camera": meta.camera, "timing": timing}
    fld = meta.field
    try:
        return make_config(field=preset_name(fld) or fld, **kwargs)
    except ValueError:
        return make_config(field=fld, path=_clear_path(fld), **kwargs)


def _clear_path(fld: Field) -> list[tuple[float, float]]:
    """A 1 in path at the clearest of a grid of the field's points."""
    xs = np.linspace(fld.xmin, fld.xmax, 9)[1:-1]
    ys = np.linspace(fld.ymin, fld.ymax, 9)[1:-1]
    best = max(((x, y) for x in xs for y in ys), key=lambda p: fld.clearance(*p))
    return [(float(best[0]), float(best[1])), (float(best[0]) + 1.0, float(best[1]))]


def packets_of(log: Log, geometry: RobotGeometry | None = None) -> np.ndarray:
    """The log's rows as packets (``(T,)`` :data:`~ftc_gym.core.PACKET_DTYPE`). Without
    wheel speeds the prediction holds the previous row's velocity as the encoders
    measured it (wheel speeds whose eq. 24 body velocity is E^-1 of those readings, the
    start state's velocity for the first row)."""
    g = geometry or log.meta.geometry
    pk = np.zeros(len(log), dtype=PACKET_DTYPE)
    pk["time"] = log.t
    pk["wheels"] = log.wheels if log.wheels is not None else _held_wheels(log, g)
    pk["encoders"] = log.encoders
    pk["camera"] = log.camera
    pk["camera_time"] = log.camera_time
    pk["camera_valid"] = log.camera_valid
    pk["image"] = np.where(log.camera_valid == 1, log.camera_image, -1)
    pk["camera_sd"] = log.camera_sd
    return pk


def _held_wheels(log: Log, g: RobotGeometry) -> np.ndarray:
    body = log.encoders @ np.linalg.inv(encoder_matrix(g)).T
    start = np.asarray(log.meta.start[3:], dtype=np.float64)
    prev = np.vstack([start, body[:-1]])
    # a row without all three readings holds the last that had them (the start's finite)
    ok = np.isfinite(prev).all(axis=1)
    held = np.maximum.accumulate(np.where(ok, np.arange(prev.shape[0]), 0))
    return prev[held] @ wheel_mix(g).T


def replay(
    log: Log | str | os.PathLike[str],
    estimator: str | Any = "ekf",
    filter_config: FilterConfig | dict | str | None = None,
    *,
    geometry: RobotGeometry | dict | None = None,
    field: Field | str | dict | None = None,
    localization: str = "model+odometry+camera",
    seed: int | None = 0,
) -> ReplayResult:
    """Run ``estimator`` over ``log`` and return the estimates (:class:`ReplayResult`).

    Args:
        log: the log (:func:`~ftc_gym.replay.sources.load_log`), or its path (a CSV or
            Parquet file with its sidecar, or a Road Runner ``.log``).
        estimator: a built-in estimator's name (``"ekf"``, ``"ukf"``, ``"pf"``), an
            :class:`~ftc_gym.estimation.base.Estimator` for one robot, or a factory
            ``(config, n[, filter_config=])``, as ``gymnasium.make`` takes them.
        filter_config: the built-in filter's noise model and options (a
            :class:`~ftc_gym.config.FilterConfig`, a dict of its fields, a preset name or
            a JSON file).
        geometry, field: replace the log's sidecar's (a robot of other dimensions, the
            field its camera saw).
        localization: the built-in filter's mode.
        seed: the particle filter's stream (the others draw nothing).

    The estimator starts at the log's start state with ``FilterConfig.initial_variance``.
    Raises :class:`~ftc_gym.estimation.base.NonFiniteEstimate` naming the row whose
    estimate became non-finite.
    """
    if not isinstance(log, Log):
        from ftc_gym.replay.sources import load_log

        log = load_log(log)
    log = log.with_world(geometry, field)
    meta = log.meta
    flt = filter_config_of(filter_config)
    config = world_of(meta, float(log.t[-1]))
    est = _estimator(estimator, config, localization, flt)
    packets = packets_of(log)
    mean0 = np.asarray(meta.start, dtype=np.float64)[None, :]
    cov0 = np.diag(np.asarray(flt.initial_variance, dtype=np.float64))[None, :, :]
    if seed is not None and callable(getattr(est, "seed", None)):
        est.seed(np.array([0]), [np.random.default_rng(seed)])
    est.reset(np.array([0], dtype=np.int64), mean0, cov0)
    steps = _run(est, packets)
    metrics = _metrics(steps, log.truth) if log.truth is not None else None
    return ReplayResult(
        t=log.t,
        mean=steps["mean"].copy(),
        covariance=steps["cov"].copy(),
        steps=steps,
        metrics=metrics,
        gaps=gaps_of(log.t),
        estimator=estimator_name_of(est),
        log=log,
    )


def _estimator(estimator: Any, config: EnvConfig, mode: str, flt: FilterConfig) -> Any:
    if isinstance(estimator, str):
        return make_estimator(estimator, config, 1, mode, flt)
    return check_estimator(estimator, config, 1, "estimator", flt)


def _run(est: Any, packets: np.ndarray) -> np.ndarray:
    """The filter's state after each packet: one C call for a built-in, else row by
    row through the estimator's step and the envs' output checks."""
    if isinstance(est, CoreEstimator):
        return est.series(packets)
    steps = np.zeros(packets.shape[0], dtype=EKF_DTYPE)
    rows = np.array([0])
    for k in range(packets.shape[0]):
        view = packets[k : k + 1].view()
        view.flags.writeable = False
        est.step(view)
        outputs = read_outputs(est, 1)
        bad, error = first_fault(est, outputs, rows, True)
        mean, cov, optional = outputs
        steps[k]["mean"], steps[k]["cov"] = mean[0], cov[0]
        for name, v in optional.items():
            steps[k][name] = v[0]
        if error is not None:
            steps[k]["bad"] = 1
            if isinstance(error, NonFiniteEstimate):
                raise NonFiniteEstimate(f"row {k + 1}: {error}", 0) from None
            raise error
    return steps


def _metrics(steps: np.ndarray, truth: np.ndarray) -> dict[str, Any]:
    """``info["localization"]`` of the replay: the C scoring over every row."""
    score = np.zeros(1, dtype=SCORE_DTYPE)
    v = _ftc_core.score_series(steps, np.ascontiguousarray(truth, dtype=np.float64), score)
    return {
        name: int(x) if count else float(x)
        for name, count, x in zip(METRIC_NAMES, COUNT_FLAGS, v.tolist(), strict=True)
    }


def gaps_of(t: np.ndarray, factor: float = GAP_FACTOR) -> list[dict[str, float]]:
    """The rows whose time step exceeds ``factor`` times the log's median step: a
    dropped or late packet. Each: the row (1-based), its time and step (s)."""
    dt = np.diff(np.concatenate([[0.0], t]))
    if dt.shape[0] < 2:
        return []
    limit = factor * float(np.median(dt))
    return [
        {"row": int(k + 1), "t": float(t[k]), "dt": float(dt[k])}
        for k in np.flatnonzero(dt > limit)
    ]
