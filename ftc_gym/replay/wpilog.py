"""Export a localization run as a WPILib data log (``.wpilog``) that AdvantageScope opens.

:func:`write_wpilog` writes, under ``prefix`` (default ``/ftc_gym``):

============================  =================  =========================================
entry                         type               value
============================  =================  =========================================
``Estimate``                  ``struct:Pose2d``  the estimate's pose (m, rad), every row
``Truth``                     ``struct:Pose2d``  the true pose, when ``truth`` is given
``CameraFix``                 ``struct:Pose2d``  the camera's fix, rows where it is a reading
``Reference``                 ``struct:Pose2d``  another estimator's pose, rows where finite
``EstimateVelocity``          ``double[]``       xdot, ydot (in/s, body frame), thetadot (rad/s)
``Covariance``                ``double[]``       the covariance's diagonal (state units²)
``PositionSigma``             ``double``         sqrt(P_xx + P_yy) (in)
``Error``                     ``double[]``       estimate - truth: x, y (in), theta (rad,
                                                 wrapped to (-pi, pi]), when ``truth`` given
``meta/<key>``                ``string``         ``metadata[key]``, once at ``t[0]``
============================  =================  =========================================

Units: poses are in WPILib's units, metres and radians (our inches x 0.0254 m/in, the
international inch, i.e. inches / 39.3701; the same constant as
``ftc_gym.estimation.peers.METRES_PER_INCH``); the ``double`` entries keep ours (inches,
radians, seconds) and say so in their entry metadata (a JSON string). Timestamps are
integer microseconds, ``int(round(t * 1e6))``, passed explicitly to every append (a 0 is
written as 1 µs: WPILib's ``DataLog`` reads a 0 timestamp as "now").

What AdvantageScope expects (its docs, ``docs/docs/tab-reference/2d-field.md`` "Data
Format" and ``docs/docs/overview/legacy-formats.md`` in Mechanical-Advantage/AdvantageScope,
https://docs.advantagescope.org): geometry "should be published as a byte-encoded struct or
protobuf" (``Pose2d`` among the types); the ``double[]`` ``[x, y, rotation]`` form is
deprecated (2025, 2026) and removed in 2027; for a raw ``DataLog`` it shows a
``StructLogEntry`` of ``Pose2d``. A struct entry has the type string ``struct:Pose2d`` and
is decoded from the schemas the log carries (``/.schema/struct:Pose2d``,
``struct:Translation2d``, ``struct:Rotation2d``, type ``structschema``), which
``DataLog.addStructSchema`` writes. On FTC fields AdvantageScope's default coordinate
system is "Center/Rotated" (origin at the field's centre; ``more-features/
coordinate-systems.md``): shift our poses there first if their origin is elsewhere.

The log is written by robotpy-wpiutil's ``wpiutil.DataLogWriter`` (a file ``DataLog``;
``wpiutil.log.DataLog`` itself has no constructor in 2026.2.2), flushed every few rows: the
writer deadlocks once its buffer fills (~1 MiB; allwpilib PR 9258). Poses go through
``wpiutil.log.StructLogEntry``; in robotpy-wpiutil 2026.2.2 its constructor raises
``ValueError: Object is closed`` for Python struct types (it reuses moved-from type info,
allwpilib PR 9106), and then the same records are written with ``addStructSchema``, a
``RawLogEntry`` of type ``struct:Pose2d`` and ``wpiutil.wpistruct.pack`` (what
``StructLogEntry`` does). robotpy-wpiutil and robotpy-wpimath are optional:
``pip install robotpy-wpiutil robotpy-wpimath``.
"""

from __future__ import annotations

import contextlib
import json
import os
import uuid
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from types import SimpleNamespace
from typing import Any

import numpy as np

from ftc_gym.state import wrap_angle_array

__all__ = ["write_wpilog", "wpilog_available", "WPILOG_INSTALL_HINT", "METRES_PER_INCH"]

#: How to install what :func:`write_wpilog` needs.
WPILOG_INSTALL_HINT = (
    "pip install robotpy-wpiutil robotpy-wpimath (or the extra: pip install 'ftc_gym[replay]')"
)
METRES_PER_INCH = 0.0254
_FLUSH_ROWS = 64  # rows between flushes: ~20 kB buffered, far below DataLogWriter's ~1 MiB
_MAX_STRING_BYTES = 256 * 1024  # one metadata value (UTF-8): a record must fit the buffer
_UNITS = {  # entry metadata (JSON) of the double entries: their fields and units
    "EstimateVelocity": {"fields": ["xdot", "ydot", "thetadot"], "units": "in/s, rad/s"},
    "Covariance": {
        "fields": ["var x", "var y", "var theta", "var xdot", "var ydot", "var thetadot"],
        "units": "in^2, in^2, rad^2, (in/s)^2, (in/s)^2, (rad/s)^2",
    },
    "PositionSigma": {"fields": ["sqrt(P_xx + P_yy)"], "units": "in"},
    "Error": {"fields": ["x", "y", "theta"], "units": "in, rad (wrapped to (-pi, pi])"},
}


def wpilog_available() -> bool:
    """Whether robotpy-wpiutil and robotpy-wpimath import (what :func:`write_wpilog` needs)."""
    try:
        _require()
    except ImportError:
        return False
    return True


def _require() -> SimpleNamespace:
    """The wpiutil and wpimath pieces used here; ``ImportError`` with the pip command."""
    try:
        import wpiutil
        import wpiutil.log
        import wpiutil.wpistruct
        from wpimath.geometry import Pose2d, Rotation2d
    except ImportError as exc:
        raise ImportError(
            f"writing a .wpilog needs robotpy-wpiutil and robotpy-wpimath: {WPILOG_INSTALL_HINT}"
        ) from exc
    if not hasattr(wpiutil, "DataLogWriter"):  # before 2025 DataLog itself wrote the file
        raise ImportError(
            f"robotpy-wpiutil has no DataLogWriter (need >= 2025): {WPILOG_INSTALL_HINT}"
        )
    return SimpleNamespace(
        Writer=wpiutil.DataLogWriter,
        log=wpiutil.log,
        struct=wpiutil.wpistruct,
        Pose2d=Pose2d,
        Rotation2d=Rotation2d,
    )


@dataclass(frozen=True)
class _Run:
    """Validated inputs: timestamps (µs) and float64 arrays, with the rows each pose has."""

    us: list[int]
    estimate: np.ndarray  # (T, 6)
    cov: np.ndarray  # (T, 6)
    truth: np.ndarray | None  # (T, 6)
    camera: np.ndarray | None  # (T, 3)
    camera_rows: np.ndarray | None  # (T,) bool
    reference: np.ndarray | None  # (T, 3)
    reference_rows: np.ndarray | None  # (T,) bool
    metadata: dict[str, str]


@dataclass(frozen=True)
class _Channel:
    """One entry: its name, the rows it records, and how to append row i at a timestamp."""

    name: str
    rows: list[bool]
    write: Callable[[int, int], None]


def _shaped(name: str, a: Any, shape: tuple[int, ...]) -> np.ndarray:
    """``a`` as a float64 array of ``shape``, or a ``ValueError`` naming ``name``."""
    arr = np.asarray(a, dtype=np.float64)
    if arr.shape != shape:
        raise ValueError(f"{name} must have shape {shape}, got {arr.shape}")
    return arr


def _first(mask: np.ndarray) -> int | None:
    """The first True row of ``mask`` (a bool array over rows), None if none."""
    return int(np.argmax(mask)) if mask.any() else None


def _all_finite(name: str, a: np.ndarray) -> None:
    """``ValueError`` naming the first row of ``a`` with a NaN or infinity."""
    i = _first(~np.isfinite(a).all(axis=1))
    if i is not None:
        raise ValueError(f"{name}[{i}] is not finite: {a[i].tolist()}")


def _timestamps(t: Any) -> list[int]:
    """Integer microseconds of ``t`` (s): finite, >= 0, strictly increasing, distinct."""
    t = np.asarray(t, dtype=np.float64)
    if t.ndim != 1 or t.shape[0] < 1:
        raise ValueError(f"t must have shape (T,) with T >= 1, got {t.shape}")
    v = t.tolist()  # floats (their repr in the messages)
    i = _first(~np.isfinite(t))
    if i is not None:
        raise ValueError(f"t[{i}] is not finite: {v[i]!r}")
    i = _first(t < 0.0)
    if i is not None:
        raise ValueError(f"t[{i}] = {v[i]!r} s is negative: log timestamps count from 0 µs")
    i = _first(np.diff(t) <= 0.0)
    if i is not None:
        raise ValueError(
            f"t must be strictly increasing: t[{i + 1}] = {v[i + 1]!r} s is not after "
            f"t[{i}] = {v[i]!r} s"
        )
    us = [int(round(s * 1e6)) for s in v]
    i = _first(np.diff(us) <= 0)
    if i is not None:
        raise ValueError(
            f"t[{i}] = {v[i]!r} s and t[{i + 1}] = {v[i + 1]!r} s round to the same "
            f"microsecond ({us[i]} µs): the log's timestamps are integer microseconds"
        )
    return [max(u, 1) for u in us]  # DataLog writes a 0 timestamp as "now"


def _camera(camera: Any, camera_valid: Any, n: int) -> tuple[np.ndarray | None, Any]:
    """The camera's fixes (T, 3) and the rows they are readings (T,) bool, checked."""
    if camera is None:
        if camera_valid is not None:
            raise ValueError("camera_valid is given without camera")
        return None, None
    cam = _shaped("camera", camera, (n, 3))
    if camera_valid is None:
        return cam, np.isfinite(cam).all(axis=1)
    valid = np.asarray(camera_valid)
    if valid.shape != (n,):
        raise ValueError(f"camera_valid must have shape {(n,)}, got {valid.shape}")
    if valid.dtype != np.bool_:
        if valid.dtype.kind not in "biu" or not np.isin(valid, (0, 1)).all():
            raise ValueError(f"camera_valid must be bool (or 0/1), got dtype {valid.dtype}")
        valid = valid.astype(bool)
    i = _first(valid & ~np.isfinite(cam).all(axis=1))
    if i is not None:
        raise ValueError(f"camera[{i}] is marked valid but not finite: {cam[i].tolist()}")
    return cam, valid


def _strings(metadata: Mapping[str, str] | None) -> dict[str, str]:
    """``metadata`` checked: str keys (non-empty) and str values that fit one log record."""
    out: dict[str, str] = {}
    for key, value in (metadata or {}).items():
        if not isinstance(key, str) or not key:
            raise TypeError(f"metadata keys must be non-empty str, got {key!r}")
        if not isinstance(value, str):
            raise TypeError(f"metadata[{key!r}] must be a str, got {type(value).__name__}")
        if len(value.encode("utf-8")) > _MAX_STRING_BYTES:
            raise ValueError(f"metadata[{key!r}] is over {_MAX_STRING_BYTES} bytes (UTF-8)")
        out[key] = value
    return out


def _validate(
    t: Any,
    estimate: Any,
    covariance_diag: Any,
    truth: Any,
    camera: Any,
    camera_valid: Any,
    reference: Any,
    metadata: Mapping[str, str] | None,
) -> _Run:
    """Every input checked (``ValueError`` naming the parameter and the row) and converted."""
    us = _timestamps(t)
    n = len(us)
    est = _shaped("estimate", estimate, (n, 6))
    _all_finite("estimate", est)
    cov = _shaped("covariance_diag", covariance_diag, (n, 6))
    _all_finite("covariance_diag", cov)
    i = _first((cov < 0.0).any(axis=1))
    if i is not None:
        raise ValueError(f"covariance_diag[{i}] has a negative variance: {cov[i].tolist()}")
    tru = None if truth is None else _shaped("truth", truth, (n, 6))
    if tru is not None:
        _all_finite("truth", tru)
    cam, cam_rows = _camera(camera, camera_valid, n)
    ref = None if reference is None else _shaped("reference", reference, (n, 3))
    ref_rows = None if ref is None else np.isfinite(ref).all(axis=1)
    return _Run(us, est, cov, tru, cam, cam_rows, ref, ref_rows, _strings(metadata))


def _pose_appender(wpi: SimpleNamespace, log: Any, name: str, ts: int) -> Callable:
    """``append(pose, timestamp)`` onto a new ``struct:Pose2d`` entry ``name``."""
    try:
        return wpi.log.StructLogEntry(log, name, wpi.Pose2d, ts).append
    except ValueError:  # robotpy-wpiutil 2026.2.2 (allwpilib PR 9106): the same, by hand
        log.addStructSchema(wpi.Pose2d, ts)
        type_string = "struct:" + wpi.struct.getTypeName(wpi.Pose2d)
        raw = wpi.log.RawLogEntry(log, name, "", type_string, ts)
        pack = wpi.struct.pack
        return lambda pose, timestamp: raw.append(pack(pose), timestamp)


def _pose_channel(
    wpi: SimpleNamespace, log: Any, name: str, poses: np.ndarray, rows: Any, ts: int
) -> _Channel:
    """A Pose2d entry of ``poses`` (x, y in, theta rad; metres in the log) at ``rows``."""
    append = _pose_appender(wpi, log, name, ts)
    x = (poses[:, 0] * METRES_PER_INCH).tolist()
    y = (poses[:, 1] * METRES_PER_INCH).tolist()
    theta = poses[:, 2].tolist()
    pose, rotation = wpi.Pose2d, wpi.Rotation2d

    def write(i: int, timestamp: int) -> None:
        append(pose(x[i], y[i], rotation(theta[i])), timestamp)

    return _Channel(name, np.asarray(rows, dtype=bool).tolist(), write)


def _double_channel(
    wpi: SimpleNamespace, log: Any, prefix: str, key: str, values: np.ndarray, ts: int
) -> _Channel:
    """A ``double`` (values (T,)) or ``double[]`` (values (T, k)) entry, every row."""
    name = f"{prefix}/{key}"
    kind = wpi.log.DoubleLogEntry if values.ndim == 1 else wpi.log.DoubleArrayLogEntry
    entry = kind(log, name, json.dumps(_UNITS[key]), ts)
    data = values.tolist()
    return _Channel(name, [True] * len(data), lambda i, timestamp: entry.append(data[i], timestamp))


def _channels(wpi: SimpleNamespace, log: Any, run: _Run, prefix: str) -> list[_Channel]:
    """Start every entry of ``run`` (at its first timestamp) and say how to write a row."""
    ts = run.us[0]
    every = np.ones(len(run.us), dtype=bool)
    out = [_pose_channel(wpi, log, f"{prefix}/Estimate", run.estimate, every, ts)]
    if run.truth is not None:
        out.append(_pose_channel(wpi, log, f"{prefix}/Truth", run.truth, every, ts))
    if run.camera is not None:
        out.append(_pose_channel(wpi, log, f"{prefix}/CameraFix", run.camera, run.camera_rows, ts))
    if run.reference is not None:
        ref, rows = run.reference, run.reference_rows
        out.append(_pose_channel(wpi, log, f"{prefix}/Reference", ref, rows, ts))
    out.append(_double_channel(wpi, log, prefix, "EstimateVelocity", run.estimate[:, 3:6], ts))
    out.append(_double_channel(wpi, log, prefix, "Covariance", run.cov, ts))
    sigma = np.sqrt(run.cov[:, 0] + run.cov[:, 1])
    out.append(_double_channel(wpi, log, prefix, "PositionSigma", sigma, ts))
    if run.truth is not None:
        error = run.estimate[:, :3] - run.truth[:, :3]
        error[:, 2] = wrap_angle_array(error[:, 2])
        out.append(_double_channel(wpi, log, prefix, "Error", error, ts))
    return out


def _write_log(wpi: SimpleNamespace, file: str, run: _Run, prefix: str) -> dict[str, int]:
    """Write ``run`` to ``file`` with a ``DataLogWriter``; records written per entry."""
    try:
        log = wpi.Writer(file)
    except RuntimeError as exc:  # e.g. "No such file or directory"
        raise OSError(f"cannot create {file!r}: {exc}") from exc
    try:
        channels = _channels(wpi, log, run, prefix)
        counts = {c.name: sum(c.rows) for c in channels}
        ts = run.us[0]
        strings = []  # keep the entries alive until the log stops
        for key, value in run.metadata.items():
            strings.append(wpi.log.StringLogEntry(log, f"{prefix}/meta/{key}", ts))
            strings[-1].append(value, ts)
            counts[f"{prefix}/meta/{key}"] = 1
            log.flush()
        for i, timestamp in enumerate(run.us):
            for channel in channels:
                if channel.rows[i]:
                    channel.write(i, timestamp)
            if i % _FLUSH_ROWS == _FLUSH_ROWS - 1:
                log.flush()  # DataLogWriter deadlocks if its buffer fills (~1 MiB)
        log.flush()
    finally:
        log.stop()  # closes the file
    return counts


def _check_readable(wpi: SimpleNamespace, file: str) -> None:
    """``OSError`` unless ``file`` reads back as a data log (the reader is closed after)."""
    if not wpi.log.DataLogReader(file).isValid():
        raise OSError(f"{file!r} was written but does not read back as a WPILib data log")


def write_wpilog(
    path: str | os.PathLike,
    t: np.ndarray,
    estimate: np.ndarray,
    covariance_diag: np.ndarray,
    *,
    truth: np.ndarray | None = None,
    camera: np.ndarray | None = None,
    camera_valid: np.ndarray | None = None,
    reference: np.ndarray | None = None,
    metadata: dict[str, str] | None = None,
    prefix: str = "/ftc_gym",
) -> dict[str, int]:
    """Write a localization run to ``path`` as a ``.wpilog``; returns entry name -> records.

    ``t`` (T,) s, >= 0 and strictly increasing (distinct in whole µs); ``estimate`` and
    ``truth`` (T, 6): x, y (in), theta (rad), xdot, ydot (in/s, body frame), thetadot
    (rad/s); ``covariance_diag`` (T, 6) the covariance's diagonal (state units squared);
    ``camera`` (T, 3) the camera's fix x, y (in), theta (rad), recorded at rows where
    ``camera_valid`` (T,) bool (default: where finite); ``reference`` (T, 3) another
    estimator's pose, rows with a NaN skipped; ``metadata`` strings written once at
    ``t[0]`` under ``<prefix>/meta/<key>``. Poses are written in metres and radians (see
    the module docstring for the entries and units). Bad input raises ``ValueError``
    naming the parameter (and the shape or row) before any file is made. The log is
    written to a temporary file beside ``path`` and moved onto it (``os.replace``), so an
    error leaves no partial file and any previous ``path`` as it was. ``ImportError`` (with
    the pip command) without robotpy-wpiutil / robotpy-wpimath.
    """
    wpi = _require()
    if not isinstance(prefix, str):
        raise TypeError(f"prefix must be a str, got {type(prefix).__name__}")
    run = _validate(t, estimate, covariance_diag, truth, camera, camera_valid, reference, metadata)
    target = os.path.abspath(os.fsdecode(path))
    directory = os.path.dirname(target)
    if not os.path.isdir(directory):
        raise FileNotFoundError(f"no directory {directory!r} to write {target!r} in")
    tmp = os.path.join(directory, f".{os.path.basename(target)}.{uuid.uuid4().hex[:12]}.tmp")
    try:
        counts = _write_log(wpi, tmp, run, prefix.rstrip("/"))
        _check_readable(wpi, tmp)
        os.replace(tmp, target)
    except BaseException:
        with contextlib.suppress(OSError):
            os.remove(tmp)
        raise
    return counts
