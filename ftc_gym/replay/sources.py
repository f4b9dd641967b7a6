"""Where logs come from: the format's CSV / Parquet files and Road Runner's ``.log`` files,
read into one :class:`~ftc_gym.replay.format.Log` by :func:`load_log`."""

from __future__ import annotations

import math
import os
from pathlib import Path as FsPath
from typing import Any

import numpy as np

from ftc_gym.config import RobotGeometry
from ftc_gym.replay.format import Log, LogError, LogMeta, read_log
from ftc_gym.replay.roadrunner import MECANUM_PARAMS, read_road_runner, road_runner_data

__all__ = ["load_log", "road_runner_log", "geometry_of", "DRIVETRAIN_TERMS"]

#: The keys of :meth:`~ftc_gym.config.RobotGeometry.from_drivetrain` (teams' terms).
DRIVETRAIN_TERMS = frozenset(
    {"track_width", "wheelbase", "wheel_diameter", "par0_y", "par1_y", "perp_x"}
)


def geometry_of(value: str | dict[str, Any] | RobotGeometry) -> RobotGeometry:
    """A robot geometry from a JSON file's path, a JSON text or a dict: the fields of
    :class:`~ftc_gym.config.RobotGeometry` (``L``, ``l``, ``r``, ``pods`` ...), or the
    terms of :meth:`~ftc_gym.config.RobotGeometry.from_drivetrain` (``track_width``,
    ``wheelbase``, ``wheel_diameter``, ``par0_y``, ``par1_y``, ``perp_x``, inches, with
    ``max_wheel_speed`` and the drawing's ``length`` / ``width``). ``ValueError`` names
    what is wrong."""
    import json

    from ftc_gym._validate import from_dict

    if isinstance(value, RobotGeometry):
        return value
    data: Any = value
    if isinstance(value, str):
        text = value.strip()
        if not text.startswith("{"):
            try:
                text = FsPath(value).read_text()
            except OSError as exc:
                raise ValueError(f"geometry {value!r}: cannot read it ({exc.strerror})") from None
        try:
            data = json.loads(text)
        except json.JSONDecodeError as exc:
            raise ValueError(f"geometry {value!r}: not JSON ({exc})") from None
    if not isinstance(data, dict):
        raise ValueError(f"geometry must be a JSON object of its fields, got {data!r}")
    if DRIVETRAIN_TERMS & set(data):
        try:
            return RobotGeometry.from_drivetrain(**data)
        except TypeError as exc:
            raise ValueError(f"geometry {data!r}: {exc}") from None
    return from_dict(RobotGeometry, data, "geometry")


def load_log(
    path: str | os.PathLike[str],
    *,
    geometry: RobotGeometry | dict[str, Any] | None = None,
    field: Any = None,
    index: int = 0,
) -> Log:
    """The log at ``path``: a Road Runner FlightRecorder file (``.log``; log ``index`` of
    those it holds, geometry from its parameter channels) or the format's CSV / Parquet
    file with its sidecar. ``geometry`` and ``field`` replace what the file says."""
    p = FsPath(path)
    if p.suffix.lower() == ".log":
        log = road_runner_log(p, index=index)
    else:
        log = read_log(p)
    return log.with_world(geometry, field, f"log {str(p)!r}")


def road_runner_log(source: str | os.PathLike[str] | bytes, index: int = 0) -> Log:
    """Log ``index`` of a Road Runner ``.log`` file as a :class:`Log`
    (:func:`~ftc_gym.replay.roadrunner.road_runner_data`: one row per dead-wheel
    reading after the first, Road Runner's own estimate in the ``ref_*`` columns, the
    wheel speeds when its feedforward is tuned). The geometry: the pods from
    ``THREE_DEAD_WHEEL_PARAMS``, ``L = l`` = half of ``trackWidthTicks x inPerTick``
    (Road Runner's track width is the L + l of eq. 24) or the paper's when untuned; the
    start pose Road Runner's first estimate, at rest; the nominal period the median loop
    time to the millisecond."""
    logs = read_road_runner(source)
    name = source if isinstance(source, bytes) else os.fspath(source)
    where = "Road Runner log" if isinstance(name, bytes) else f"Road Runner log {name!r}"
    if not 0 <= index < len(logs):
        raise LogError(f"{where}: has {len(logs)} log(s), index {index} asked for")
    rr = logs[index]
    try:
        data = road_runner_data(rr)
    except ValueError as exc:
        raise LogError(f"{where}: {exc}") from None
    geometry = _geometry(rr, data.pods, data.in_per_tick)
    t = data.columns["t"]
    period = _period(t)
    meta = LogMeta(
        geometry=geometry,
        period=period,
        dt=period,
        start=(*data.start, 0.0, 0.0, 0.0),
        source=f"{where} (version {rr.version}); read {list(data.read)}, "
        f"ignored {list(data.ignored)}",
    )
    return Log.from_columns(dict(data.columns), meta, where)


def _geometry(rr: Any, pods: tuple[float, float, float], in_per_tick: float) -> RobotGeometry:
    params = rr.messages.get(MECANUM_PARAMS) or [{}]
    ticks = params[0].get("trackWidthTicks", 0.0) if isinstance(params[0], dict) else 0.0
    width = abs(float(ticks) * in_per_tick)
    if math.isfinite(width) and width >= 0.2:
        return RobotGeometry(L=width / 2.0, l=width / 2.0, pods=pods)
    return RobotGeometry(pods=pods)


def _period(t: np.ndarray) -> float:
    """The median step (s) to the millisecond, within the format's [0.001, 10] s."""
    dt = np.diff(np.concatenate([[0.0], t]))
    return float(min(max(round(float(np.median(dt)), 3), 0.001), 10.0))
