"""The log format: one row per packet, columns by name, and a sidecar for the robot.

A log is a CSV file with a header row (or a Parquet file with the same columns), read by
:func:`read_log` and written by :func:`write_log`. Its rows are the packets a replay
feeds the estimator, in time order. The columns (units: inches, radians, seconds):

========================  ========  =================================================
column                    unit      meaning
========================  ========  =================================================
``t``                     s         the packet's time since the reset (increasing)
``u1`` .. ``u4``          rad/s     applied wheel speeds, the paper's m1..m4 (optional:
                                    without them the prediction holds the encoders'
                                    velocity of the previous row)
``enc_l, enc_r, enc_a``   in/s      dead-wheel velocities: the parallel pods at
                                    ``pods[0]`` and ``pods[1]``, the perpendicular pod
                                    (eq. 30); empty or ``nan``: no reading
``cam_valid``             0/1       1: the camera fix below is a reading (optional
                                    group with the four below: no camera)
``cam_x, cam_y``          in        the fix's position
``cam_theta``             rad       the fix's heading
``cam_image``             index     the image or tag seen, -1 for none
``cam_time``              s         the fix's capture time (optional, default ``t``)
``cam_sd_x, cam_sd_y,``   in, rad   the fix's standard deviations as the camera
``cam_sd_theta``                    reports them (optional; 0: the filter's R, eq. 32)
``x, y, theta``           in, rad   the true pose (optional, all six or none)
``xdot, ydot, thetadot``  in/s,     the true body velocity
                          rad/s
``ref_x, ref_y,``         in, rad   another estimator's pose to compare against (Road
``ref_theta``                       Runner's own; optional, ``nan`` where none)
========================  ========  =================================================

Other columns are kept in :attr:`Log.extra` and not used. The sidecar
(``<log>.json`` beside the log, :class:`LogMeta`) gives the robot's geometry
(:class:`~ftc_gym.config.RobotGeometry`, including each dead-wheel pod's signed
position), the camera (its mount and field of view), the field (a preset name or a
field), the filter's nominal period and the start state; without one, the paper's
robot on the accuracy-test field starting at the origin at rest.

Bad input raises :class:`LogError` naming the file, the row (the data row, 1 for the
first after the header) and the column.
"""

from __future__ import annotations

import codecs
import csv
import dataclasses
import json
import math
import os
from dataclasses import dataclass, field
from pathlib import Path as FsPath
from typing import Any

import numpy as np

from ftc_gym._validate import check_range, from_dict
from ftc_gym.config import Camera, RobotGeometry
from ftc_gym.field import Field, get_field

__all__ = [
    "COLUMNS",
    "OPTIONAL_GROUPS",
    "Log",
    "LogError",
    "LogMeta",
    "read_log",
    "write_log",
    "sidecar_path",
    "preset_name",
]

READINGS = ("enc_l", "enc_r", "enc_a")
WHEELS = ("u1", "u2", "u3", "u4")
CAMERA = ("cam_valid", "cam_x", "cam_y", "cam_theta", "cam_image")
CAMERA_SD = ("cam_sd_x", "cam_sd_y", "cam_sd_theta")
TRUTH = ("x", "y", "theta", "xdot", "ydot", "thetadot")
REFERENCE = ("ref_x", "ref_y", "ref_theta")
#: Every column the format names, in the order :func:`write_log` writes them.
COLUMNS = ("t", *WHEELS, *READINGS, *CAMERA, "cam_time", *CAMERA_SD, *TRUTH, *REFERENCE)
#: Columns that come all together or not at all.
OPTIONAL_GROUPS = {
    "wheel speeds": WHEELS,
    "camera": CAMERA,
    "camera sds": CAMERA_SD,
    "truth": TRUTH,
    "reference": REFERENCE,
}
INTEGER_COLUMNS = frozenset({"cam_valid", "cam_image"})


class LogError(ValueError):
    """A log that cannot be read as the format says: names the file, row and column."""


@dataclass(frozen=True)
class LogMeta:
    """What a log's rows do not say (the sidecar): the robot's ``geometry``, its
    ``camera`` (mount, field of view), the ``field`` (a preset name or a
    :class:`~ftc_gym.field.Field`), the filter's nominal ``period`` (s; the control period
    of a recording) and the truth step ``dt`` it was simulated at (s; the sub-steps of
    ``FilterConfig(prediction="substep")``, a whole fraction of ``period``), the ``start``
    state (x, y in; theta rad; xdot, ydot in/s; thetadot rad/s) at the reset, t = 0,
    and free-text ``source``."""

    geometry: RobotGeometry = field(default_factory=RobotGeometry)
    camera: Camera = field(default_factory=Camera)
    field: Field | str = "accuracy"
    period: float = 0.01
    dt: float = 0.001
    start: tuple[float, ...] = (0.0,) * 6
    source: str = ""

    def __post_init__(self) -> None:
        if isinstance(self.geometry, dict):
            object.__setattr__(
                self, "geometry", from_dict(RobotGeometry, self.geometry, "geometry")
            )
        if isinstance(self.camera, dict):
            object.__setattr__(self, "camera", from_dict(Camera, self.camera, "camera"))
        object.__setattr__(self, "field", get_field(self.field))
        p = check_range("LogMeta.period", self.period, 1e-4, 10.0, unit="s")
        object.__setattr__(self, "period", p)
        dt = check_range("LogMeta.dt", self.dt, 1e-4, p, unit="s")
        object.__setattr__(self, "dt", dt)
        k = round(p / dt)
        if abs(k * dt - p) > 1e-9 * p:
            raise LogError(f"LogMeta.period ({p!r} s) must be a whole multiple of dt ({dt!r} s)")
        start = tuple(float(v) for v in self.start)
        if len(start) != 6 or not all(math.isfinite(v) for v in start):
            what = "6 finite numbers (x, y, theta, xdot, ydot, thetadot)"
            raise LogError(f"LogMeta.start must be {what}, got {self.start!r}")
        object.__setattr__(self, "start", start)

    def to_json(self) -> dict[str, Any]:
        """The sidecar's JSON: the field as its preset name when it is one."""
        fld = self.field
        preset = preset_name(fld)
        return {
            "format": "ftc_gym log",
            "version": 1,
            "geometry": dataclasses.asdict(self.geometry),
            "camera": dataclasses.asdict(self.camera),
            "field": preset if preset is not None else dataclasses.asdict(fld),
            "period": self.period,
            "dt": self.dt,
            "start": list(self.start),
            "source": self.source,
        }

    @classmethod
    def from_json(cls, data: dict[str, Any], name: str = "sidecar") -> LogMeta:
        """The meta of a sidecar's JSON; ``LogError`` naming ``name`` and the key."""
        if not isinstance(data, dict):
            raise LogError(f"{name}: must be a JSON object, got {type(data).__name__}")
        if data.get("format", "ftc_gym log") != "ftc_gym log" or data.get("version", 1) != 1:
            raise LogError(
                f"{name}: format {data.get('format')!r} version {data.get('version')!r}; "
                "this reads 'ftc_gym log' version 1"
            )
        known = {f.name for f in dataclasses.fields(cls)}
        rest = {k: v for k, v in data.items() if k not in ("format", "version")}
        unknown = sorted(set(rest) - known)
        if unknown:
            raise LogError(f"{name}: unknown key(s) {unknown}; accepted: {sorted(known)}")
        try:
            return cls(**rest)
        except (TypeError, ValueError) as exc:
            raise LogError(f"{name}: {exc}") from None


def preset_name(fld: Field) -> str | None:
    """The name of the field preset ``fld`` is, or None (a field of its own)."""
    try:
        return fld.name if get_field(fld.name) == fld else None
    except (ValueError, KeyError):
        return None


@dataclass(frozen=True)
class Log:
    """A log's rows as arrays (T rows) and its :class:`LogMeta`.

    ``t`` (T,) s; ``encoders`` (T, 3) in/s; ``wheels`` (T, 4) rad/s or None;
    ``camera_valid`` (T,) int64 0/1; ``camera`` (T, 3) in, in, rad; ``camera_image``
    (T,) int64; ``camera_time`` (T,) s; ``camera_sd`` (T, 3) (0: none); ``truth``
    (T, 6) or None; ``reference`` (T, 3) or None; ``extra``: other columns by name."""

    t: np.ndarray
    encoders: np.ndarray
    camera_valid: np.ndarray
    camera: np.ndarray
    camera_image: np.ndarray
    camera_time: np.ndarray
    camera_sd: np.ndarray
    wheels: np.ndarray | None = None
    truth: np.ndarray | None = None
    reference: np.ndarray | None = None
    meta: LogMeta = field(default_factory=LogMeta)
    extra: dict[str, np.ndarray] = field(default_factory=dict)

    def __len__(self) -> int:
        return int(self.t.shape[0])

    def with_world(self, geometry: Any = None, field: Any = None, name: str = "log") -> Log:
        """This log with its sidecar's ``geometry`` and ``field`` replaced where given
        (a robot of other dimensions, the field its camera saw); ``LogError`` naming
        ``name`` and what is wrong with them."""
        changes = {k: v for k, v in (("geometry", geometry), ("field", field)) if v is not None}
        if not changes:
            return self
        try:
            return dataclasses.replace(self, meta=dataclasses.replace(self.meta, **changes))
        except (TypeError, ValueError) as exc:
            raise LogError(f"{name}: {exc}") from None

    @classmethod
    def from_columns(
        cls, columns: dict[str, np.ndarray], meta: LogMeta | None = None, name: str = "log"
    ) -> Log:
        """A log from named column arrays (the format's names), checked."""
        return _from_columns(columns, meta or LogMeta(), name)

    def columns(self) -> dict[str, np.ndarray]:
        """The log as named columns (the format's names; optional groups when present)."""
        out: dict[str, np.ndarray] = {"t": self.t}
        if self.wheels is not None:
            out.update(zip(WHEELS, self.wheels.T, strict=True))
        out.update(zip(READINGS, self.encoders.T, strict=True))
        out["cam_valid"] = self.camera_valid
        out.update(zip(("cam_x", "cam_y", "cam_theta"), self.camera.T, strict=True))
        out["cam_image"] = self.camera_image
        out["cam_time"] = self.camera_time
        if np.any(self.camera_sd != 0.0):
            out.update(zip(CAMERA_SD, self.camera_sd.T, strict=True))
        if self.truth is not None:
            out.update(zip(TRUTH, self.truth.T, strict=True))
        if self.reference is not None:
            out.update(zip(REFERENCE, self.reference.T, strict=True))
        out.update(self.extra)
        return out


def sidecar_path(path: str | os.PathLike[str]) -> FsPath:
    """The sidecar of log ``path``: the same name with ``.json``."""
    return FsPath(path).with_suffix(".json")


# --- reading --------------------------------------------------------------------------


def read_log(path: str | os.PathLike[str], meta: LogMeta | None = None) -> Log:
    """The log at ``path`` (``.csv``, or ``.parquet`` through pyarrow), with ``meta``, else
    its sidecar's (:func:`sidecar_path`), else the defaults. ``LogError`` names the
    file, the row and the column of anything the format does not allow."""
    p = FsPath(path)
    if not p.is_file():
        raise LogError(f"log {str(p)!r}: no such file")
    if meta is None:
        side = sidecar_path(p)
        if side.is_file():
            try:
                data = json.loads(side.read_text())
            except (OSError, json.JSONDecodeError) as exc:
                raise LogError(f"sidecar {str(side)!r}: cannot be read as JSON: {exc}") from None
            meta = LogMeta.from_json(data, f"sidecar {str(side)!r}")
    if p.suffix.lower() == ".parquet":
        columns = _read_parquet(p)
    else:
        columns = _read_csv(p)
    return _from_columns(columns, meta or LogMeta(), f"log {str(p)!r}")


def _read_csv(p: FsPath) -> dict[str, np.ndarray]:
    """The CSV's columns as float64 arrays (empty cells and ``nan`` as NaN): pyarrow's
    reader when it is there, else the csv module; a cell that is not a number raises
    :class:`LogError` naming its row and column."""
    try:
        import pyarrow as pa
        import pyarrow.csv as pacsv
    except ImportError:
        return _read_csv_slowly(p)
    header = _header(p)
    try:
        opts = pacsv.ConvertOptions(
            column_types={c: pa.float64() for c in header},
            null_values=["", "nan", "NaN", "NAN"],
            strings_can_be_null=True,
        )
        read = pacsv.ReadOptions(column_names=header, skip_rows=1)
        table = pacsv.read_csv(p, read_options=read, convert_options=opts)
    except (pa.ArrowInvalid, UnicodeDecodeError):
        return _read_csv_slowly(p)  # finds the cell and names it
    return {
        name: table.column(name).to_numpy(zero_copy_only=False).astype(np.float64, copy=False)
        for name in table.column_names
    }


def _lines(p: FsPath) -> list[bytes]:
    """The file's lines as bytes, a UTF-8 byte-order mark (a spreadsheet's "CSV UTF-8")
    skipped."""
    data = p.read_bytes()
    if data.startswith(codecs.BOM_UTF8):
        data = data[len(codecs.BOM_UTF8) :]
    return data.splitlines()


def _cells(line: bytes, p: FsPath, row: int, names: list[str]) -> list[str]:
    """A line's cells; ``LogError`` naming the row (0: the header) and the column of a
    cell that is not UTF-8."""
    try:
        return next(csv.reader([line.decode("utf-8")]), [])
    except UnicodeDecodeError:
        for j, cell in enumerate(line.split(b",")):
            try:
                cell.decode("utf-8")
            except UnicodeDecodeError:
                where = "the header" if row == 0 else f"row {row}"
                col = f", column {names[j]!r}" if j < len(names) else f", value {j + 1}"
                raise LogError(f"log {str(p)!r} {where}{col}: not UTF-8 text") from None
        raise


def _header(p: FsPath) -> list[str]:
    with p.open("rb") as f:
        first = f.readline()
    if first.startswith(codecs.BOM_UTF8):
        first = first[len(codecs.BOM_UTF8) :]
    row = _cells(first.rstrip(b"\r\n"), p, 0, []) if first.strip() else []
    if not row:
        raise LogError(f"log {str(p)!r}: empty file (a header row is needed)")
    names = [c.strip() for c in row]
    dup = sorted({c for c in names if names.count(c) > 1})
    if dup:
        raise LogError(f"log {str(p)!r}: column(s) {dup} appear more than once in the header")
    return names


def _read_csv_slowly(p: FsPath) -> dict[str, np.ndarray]:
    """The csv module's reading; rows counted as pyarrow counts them (blank lines
    skipped), so a message names the same row either way."""
    names = _header(p)
    rows: list[list[float]] = []
    i = 0
    for line in _lines(p)[1:]:
        if not line.strip():
            continue
        i += 1
        row = _cells(line, p, i, names)
        if len(row) != len(names):
            raise LogError(
                f"log {str(p)!r} row {i}: {len(row)} values, the header has {len(names)}"
            )
        rows.append([_number(v, p, i, names[j]) for j, v in enumerate(row)])
    data = np.array(rows, dtype=np.float64).reshape(len(rows), len(names))
    return {n: data[:, j].copy() for j, n in enumerate(names)}


def _number(text: str, p: FsPath, row: int, column: str) -> float:
    s = text.strip()
    if s == "":
        return math.nan
    try:
        if "_" in s:  # Python's float() takes 1_0; a CSV number does not
            raise ValueError(s)
        return float(s)
    except ValueError:
        raise LogError(
            f"log {str(p)!r} row {row}, column {column!r}: {text!r} is not a number"
        ) from None


def _read_parquet(p: FsPath) -> dict[str, np.ndarray]:
    try:
        import pyarrow.parquet as pq
    except ImportError as exc:
        raise ImportError("Parquet logs need pyarrow: pip install pyarrow (or a CSV log)") from exc
    table = pq.read_table(p)
    out = {}
    for name in table.column_names:
        col = table.column(name).to_numpy(zero_copy_only=False)
        try:
            out[name] = np.asarray(col, dtype=np.float64)
        except (TypeError, ValueError):
            raise LogError(f"log {str(p)!r}, column {name!r}: not numeric") from None
    return out


# --- checking -------------------------------------------------------------------------


def _from_columns(columns: dict[str, np.ndarray], meta: LogMeta, name: str) -> Log:
    cols = {k: np.asarray(v, dtype=np.float64) for k, v in columns.items()}
    _check_groups(cols, name)
    t = cols["t"]
    n = t.shape[0]
    for k, v in cols.items():
        if v.shape != (n,):
            raise LogError(f"{name}: column {k!r} has shape {v.shape}, expected ({n},)")
    if n == 0:
        raise LogError(f"{name}: no rows")
    _check_time(t, name)
    has_cam = "cam_valid" in cols
    valid = _flags(cols, "cam_valid", name) if has_cam else np.zeros(n, np.int64)
    image = _indices(cols, name) if has_cam else np.full(n, -1, np.int64)
    camera = _stack(cols, ("cam_x", "cam_y", "cam_theta"), n)
    camera_time = cols.get("cam_time", t).copy()
    _check_camera(valid, camera, camera_time, t, name)
    camera_sd = _stack(cols, CAMERA_SD, n)
    _check_finite(cols, CAMERA_SD, name, rows=valid.astype(bool))
    wheels = _stack(cols, WHEELS, n) if "u1" in cols else None
    if wheels is not None:
        _check_finite(cols, WHEELS, name)
    truth = _stack(cols, TRUTH, n) if "x" in cols else None
    if truth is not None:
        _check_finite(cols, TRUTH, name)
    known = set(COLUMNS)
    return Log(
        t=t,
        encoders=_stack(cols, READINGS, n),
        camera_valid=valid,
        camera=camera,
        camera_image=image,
        camera_time=camera_time,
        camera_sd=camera_sd,
        wheels=wheels,
        truth=truth,
        reference=_stack(cols, REFERENCE, n) if "ref_x" in cols else None,
        meta=meta,
        extra={k: v for k, v in cols.items() if k not in known},
    )


def _check_groups(cols: dict[str, np.ndarray], name: str) -> None:
    missing = [c for c in ("t", *READINGS) if c not in cols]
    if missing:
        raise LogError(
            f"{name}: missing column(s) {missing} (the format needs t, enc_l, enc_r, "
            f"enc_a); has {sorted(cols)}"
        )
    for group, names in OPTIONAL_GROUPS.items():
        have = [c for c in names if c in cols]
        if have and len(have) != len(names):
            lack = [c for c in names if c not in cols]
            raise LogError(f"{name}: the {group} columns come together: has {have}, missing {lack}")
    if "cam_time" in cols and "cam_valid" not in cols:
        raise LogError(f"{name}: column 'cam_time' without the camera columns {list(CAMERA)}")


def _check_time(t: np.ndarray, name: str) -> None:
    bad = np.flatnonzero(~np.isfinite(t))
    if bad.size:
        raise LogError(f"{name} row {bad[0] + 1}, column 't': {float(t[bad[0]])!r} is not a number")
    if t[0] <= 0.0:
        raise LogError(
            f"{name} row 1, column 't': {float(t[0])!r} s; times are seconds since the reset "
            "(t = 0, the start state), so the first row's must be > 0"
        )
    back = np.flatnonzero(np.diff(t) <= 0.0)
    if back.size:
        k = int(back[0])
        raise LogError(
            f"{name} row {k + 2}, column 't': time goes backwards or stands still "
            f"({float(t[k + 1])!r} s after {float(t[k])!r} s in row {k + 1})"
        )


def _flags(cols: dict[str, np.ndarray], column: str, name: str) -> np.ndarray:
    v = cols[column]
    bad = np.flatnonzero((v != 0.0) & (v != 1.0))
    if bad.size:
        raise LogError(
            f"{name} row {bad[0] + 1}, column {column!r}: must be 0 or 1, got {float(v[bad[0]])!r}"
        )
    return v.astype(np.int64)


def _indices(cols: dict[str, np.ndarray], name: str) -> np.ndarray:
    v = cols["cam_image"]
    bad = np.flatnonzero(~np.isfinite(v) | (v < -1.0) | (v != np.round(v)))
    if bad.size:
        raise LogError(
            f"{name} row {bad[0] + 1}, column 'cam_image': must be an index >= 0 or -1 "
            f"(none), got {float(v[bad[0]])!r}"
        )
    return v.astype(np.int64)


def _check_camera(
    valid: np.ndarray, camera: np.ndarray, camera_time: np.ndarray, t: np.ndarray, name: str
) -> None:
    on = valid.astype(bool)
    for j, c in enumerate(("cam_x", "cam_y", "cam_theta")):
        bad = np.flatnonzero(on & ~np.isfinite(camera[:, j]))
        if bad.size:
            raise LogError(f"{name} row {bad[0] + 1}, column {c!r}: a valid fix needs a number")
    bad = np.flatnonzero(on & ~(np.isfinite(camera_time) & (camera_time <= t + 1e-9)))
    if bad.size:
        k = int(bad[0])
        raise LogError(
            f"{name} row {k + 1}, column 'cam_time': a fix's capture time must be a number "
            f"at or before the row's t ({float(t[k])!r} s), got {float(camera_time[k])!r}"
        )
    camera[~on] = 0.0
    camera_time[~on] = 0.0


def _check_finite(
    cols: dict[str, np.ndarray], names: tuple[str, ...], name: str, rows: np.ndarray | None = None
) -> None:
    for c in names:
        if c not in cols:
            continue
        ok = np.isfinite(cols[c])
        if rows is not None:
            ok |= ~rows
        bad = np.flatnonzero(~ok)
        if bad.size:
            got = float(cols[c][bad[0]])
            raise LogError(f"{name} row {bad[0] + 1}, column {c!r}: needs a number, got {got!r}")


def _stack(cols: dict[str, np.ndarray], names: tuple[str, ...], n: int) -> np.ndarray:
    if names[0] not in cols:
        return np.zeros((n, len(names)))
    return np.column_stack([cols[c] for c in names]).astype(np.float64)


# --- writing --------------------------------------------------------------------------


def write_log(log: Log, path: str | os.PathLike[str], sidecar: bool = True) -> None:
    """Write ``log`` to ``path`` (``.csv`` with every float to 17 significant digits, so
    a read gives the same doubles; or ``.parquet``) and its sidecar beside it, each
    through a file beside it renamed into place (nothing is left half written)."""
    from ftc_gym.output import check_out_file, staged_file

    out = check_out_file(path)
    side = check_out_file(sidecar_path(out)) if sidecar else None
    cols = log.columns()
    with staged_file(out) as stage:
        if out.suffix.lower() == ".parquet":
            _write_parquet(cols, stage)
        else:
            _write_csv(cols, stage)
        if side is not None:  # written, then renamed just before the log
            with staged_file(side) as side_stage:
                side_stage.write_text(json.dumps(log.meta.to_json(), indent=2) + "\n")


def _write_csv(cols: dict[str, np.ndarray], path: FsPath) -> None:
    names = list(cols)
    data = np.column_stack([np.asarray(cols[c], dtype=np.float64) for c in names])
    fmt = ["%d" if c in INTEGER_COLUMNS else "%.17g" for c in names]
    with path.open("w", newline="") as f:
        f.write(",".join(names) + "\n")
        np.savetxt(f, data, fmt=fmt, delimiter=",")


def _write_parquet(cols: dict[str, np.ndarray], path: FsPath) -> None:
    try:
        import pyarrow as pa
        import pyarrow.parquet as pq
    except ImportError as exc:
        raise ImportError("Parquet logs need pyarrow: pip install pyarrow") from exc
    table = pa.table({k: np.asarray(v) for k, v in cols.items()})
    pq.write_table(table, path)
