"""Road Runner 1.0 FlightRecorder ``.log`` files: a reader, and the quickstart channels as columns.

:func:`read_road_runner` decodes the byte format of road-runner-ftc's ``LogFile.kt`` (the
layout AdvantageScope's ``RRLOGDecoder.ts`` also reads): big-endian; ``"RR"`` and an int16
version (0 or 1); then entries, each an int32 type: 0 = schema entry (string channel name +
schema; channels are numbered 0, 1, 2... in order of appearance), 1 = message entry (int32
channel index + value). Schema tags: 0 struct (int32 count, then name + schema per field),
1 int32, 2 int64, 3 float64, 4 string (int32 byte length + UTF-8), 5 boolean (1 byte),
6 enum (int32 count + constant names; value an int32 ordinal), 7 array (element schema;
value int32 length + elements). A new ``"RR"`` header starts a new log (channels reset).

Version 0 (road-runner-ftc issue #22): ``ArraySchema.encodedSize()`` counts 4 bytes more
than ``encode()`` writes and the entry's buffer is written whole, so a v0 schema entry ends
with 4 zero bytes per array schema it contains (nested ones too), after the whole schema,
not after each array. Version 1 has no padding.

Decoded schemas (``RoadRunnerLog.schemas``): ``"int"``, ``"long"``, ``"double"``,
``"string"``, ``"boolean"``; a struct is a ``dict`` field name -> schema (file order, which
is sorted by name); an enum is ``("enum", (constant names...))``; an array is
``("array", element schema)``. Each channel gets a decoder compiled once from its schema:
a ``struct.Struct`` for everything of fixed size (a struct of numbers, booleans, enums and
such structs), closures for strings and arrays.

:func:`road_runner_data` turns the road-runner-quickstart channels into columns of our log
format. Sign and axis conventions that differ from ours (body frame x forward, y left,
heading counter-clockwise; a parallel pod at lateral position ``y`` reads
``xdot - y * thetadot``, the perpendicular pod at forward position ``x`` reads
``ydot + x * thetadot``, paper eq. 30):

- Dead-wheel positions. ``ThreeDeadWheelLocalizer.update()`` (quickstart) computes, with
  ``Y0, Y1, X = par0YTicks, par1YTicks, perpXTicks`` and tick deltas ``D0, D1, Dp``:
  ``dth = (D0 - D1) / (Y0 - Y1)``, ``dx = (Y0 D1 - Y1 D0) / (Y0 - Y1)``,
  ``dy = X (D1 - D0) / (Y0 - Y1) + Dp``. Solving for the deltas (two equations, two
  unknowns, ``Y0 != Y1``): ``Di = dx + Yi dth`` satisfies both (``D0 - D1 = (Y0 - Y1) dth``;
  ``Y0 (dx + Y1 dth) - Y1 (dx + Y0 dth) = (Y0 - Y1) dx``), and then ``D1 - D0 =
  -(Y0 - Y1) dth`` gives ``Dp = dy + X dth``. Road Runner's model is therefore: a parallel
  pod reads ``dx + Yi dth`` (ours: ``dx - y dth``) and the perpendicular pod reads
  ``dy + X dth`` (ours: ``dy + x dth``). So ``left_y = -par0YTicks * inPerTick``,
  ``right_y = -par1YTicks * inPerTick`` (Road Runner's "y position" has the opposite
  sign to our y) and ``perp_x = +perpXTicks * inPerTick`` (same sign).
- Wheels. Our ``m1..m4`` are ``(leftBack, rightBack, leftFront, rightFront)``. Road Runner's
  ``MecanumKinematics.forward`` gives ``x = (lf + lb + rb + rf) / 4``,
  ``y = (-lf + lb - rb + rf) / 4`` (lateral multiplier 1), ``th = (-lf - lb + rb + rf) /
  (4 trackWidth)``; with that order eq. 24 (``xdot = r/4 (m1 + m2 + m3 + m4)``,
  ``ydot = r/4 (m1 - m2 - m3 + m4)``, ``thetadot = r/(4(L+l)) (-m1 + m2 - m3 + m4)``) is
  the same map for an X-pattern robot with ``L + l`` = Road Runner's track width.
- Poses. ``ESTIMATED_POSE`` (``x``, ``y`` in, ``heading`` rad) is in Road Runner's field
  frame, the FTC field frame, the same axes as ours: no conversion.
"""

from __future__ import annotations

import math
import operator
import os
import struct
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

__all__ = ["RoadRunnerLog", "RoadRunnerData", "read_road_runner", "road_runner_data"]

INPUTS = "THREE_DEAD_WHEEL_INPUTS"
WHEEL_PARAMS = "THREE_DEAD_WHEEL_PARAMS"
MECANUM_PARAMS = "MECANUM_PARAMS"
COMMAND = "MECANUM_COMMAND"
POSE = "ESTIMATED_POSE"
#: Road Runner's wheel names for our m1..m4 (see the module docstring).
WHEELS = ("leftBack", "rightBack", "leftFront", "rightFront")

_I32 = struct.Struct(">i")
_VERSION = struct.Struct(">h")
_PRIMITIVES = {1: "int", 2: "long", 3: "double", 4: "string", 5: "boolean"}
_CODES = {"int": "i", "long": "q", "double": "d", "boolean": "?"}
_MIN_SIZE = {"int": 4, "long": 8, "double": 8, "string": 4, "boolean": 1}
_MAX_DEPTH = 64
_TAGS = "0 (struct), 1 (int), 2 (long), 3 (double), 4 (string), 5 (boolean), 6 (enum), 7 (array)"

Decoder = Callable[[bytes, int], tuple[Any, int]]


@dataclass(frozen=True)
class RoadRunnerLog:
    """One log (one ``"RR"`` header): its version and each channel's schema and values."""

    version: int
    schemas: dict[str, Any]
    messages: dict[str, list[Any]]


@dataclass(frozen=True)
class RoadRunnerData:
    """The quickstart's channels as our log's columns (float64 ``(T,)`` arrays).

    ``columns``: ``t`` (s since the first ``THREE_DEAD_WHEEL_INPUTS``), ``enc_l``, ``enc_r``,
    ``enc_a`` (in/s), ``u1``..``u4`` (rad/s, when commands and ``kV > 0`` exist),
    ``ref_x``, ``ref_y`` (in), ``ref_theta`` (rad; when ``ESTIMATED_POSE`` exists).
    ``pods``: ``(left_y, right_y, perp_x)`` in, our convention; ``in_per_tick``: in/tick;
    ``start``: the first ``ESTIMATED_POSE`` (in, in, rad) or zeros.
    """

    columns: dict[str, np.ndarray]
    pods: tuple[float, float, float]
    in_per_tick: float
    start: tuple[float, float, float]
    read: tuple[str, ...]
    ignored: tuple[str, ...]


class _Truncated(Exception):
    """The data ends before the item being read (turned into a ValueError with context)."""


# --------------------------------------------------------------------------- schemas


def _read_i32(data: bytes, off: int) -> int:
    if off + 4 > len(data):
        raise _Truncated
    return _I32.unpack_from(data, off)[0]


def _read_length(data: bytes, off: int, what: str) -> int:
    n = _read_i32(data, off)
    if n < 0:
        raise ValueError(f"negative length {n} at byte {off} (expected {what}, >= 0)")
    return n


def _read_string(data: bytes, off: int, what: str) -> tuple[str, int]:
    n = _read_length(data, off, f"the byte length of {what}")
    start, end = off + 4, off + 4 + n
    if end > len(data):
        raise _Truncated
    try:
        return data[start:end].decode("utf-8"), end
    except UnicodeDecodeError as e:
        raise ValueError(f"{what} at byte {start} is not UTF-8 ({e.reason})") from None


def _read_schema(data: bytes, off: int, depth: int = 0) -> tuple[Any, int]:
    """The schema at ``off`` (the representation of the module docstring) and its end."""
    if depth > _MAX_DEPTH:
        raise ValueError(f"schema nested more than {_MAX_DEPTH} deep at byte {off}")
    tag, at = _read_i32(data, off), off
    off += 4
    if tag in _PRIMITIVES:
        return _PRIMITIVES[tag], off
    if tag == 0:
        n = _read_length(data, off, "a struct field count")
        if n == 0:
            raise ValueError(f"empty struct schema at byte {at} (Road Runner writes none)")
        fields: dict[str, Any] = {}
        off += 4
        for _ in range(n):
            name, off = _read_string(data, off, "a struct field name")
            if name in fields:
                raise ValueError(f"struct schema at byte {at} has field {name!r} twice")
            fields[name], off = _read_schema(data, off, depth + 1)
        return fields, off
    if tag == 6:
        n = _read_length(data, off, "an enum constant count")
        off += 4
        names = []
        for _ in range(n):
            name, off = _read_string(data, off, "an enum constant name")
            names.append(name)
        return ("enum", tuple(names)), off
    if tag == 7:
        element, off = _read_schema(data, off, depth + 1)
        return ("array", element), off
    raise ValueError(f"unknown schema tag {tag} at byte {at}: expected {_TAGS}")


def _array_count(schema: Any) -> int:
    """How many array schemas ``schema`` contains (the v0 padding is 4 bytes each)."""
    if isinstance(schema, dict):
        return sum(_array_count(s) for s in schema.values())
    if isinstance(schema, tuple) and schema[0] == "array":
        return 1 + _array_count(schema[1])
    return 0


def _min_size(schema: Any) -> int:
    """The fewest bytes a value of ``schema`` takes."""
    if isinstance(schema, dict):
        return sum(_min_size(s) for s in schema.values())
    if isinstance(schema, tuple):
        return 4  # an enum ordinal or an array length
    return _MIN_SIZE[schema]


# --------------------------------------------------------------------------- decoders


def _flat(schema: Any, start: int) -> tuple[str, int, Callable[[tuple], Any]] | None:
    """``(struct format, item count, build)`` for a fixed-size schema, else None.

    ``build(items)`` makes the value from the unpacked tuple, reading items from ``start``.
    """
    if isinstance(schema, str):
        code = _CODES.get(schema)
        return None if code is None else (code, 1, operator.itemgetter(start))
    if isinstance(schema, tuple):
        if schema[0] != "enum":
            return None
        names, k = schema[1], start

        def enum(items: tuple) -> str:
            o = items[k]
            if 0 <= o < len(names):
                return names[o]
            raise ValueError(f"enum ordinal {o} out of range ({len(names)} constants)")

        return "i", 1, enum
    fmt, i, parts = "", start, []
    for name, sub in schema.items():
        flat = _flat(sub, i)
        if flat is None:
            return None
        fmt, i = fmt + flat[0], i + flat[1]
        parts.append((name, flat[2]))
    return fmt, i - start, lambda items: {name: build(items) for name, build in parts}


def _compile(schema: Any) -> Decoder:
    """A decoder ``(data, offset) -> (value, end)`` for ``schema``, built once."""
    flat = _flat(schema, 0)
    if flat is not None:
        st, build = struct.Struct(">" + flat[0]), flat[2]
        unpack, size = st.unpack_from, st.size
        return lambda data, off: (build(unpack(data, off)), off + size)
    if schema == "string":
        return lambda data, off: _read_string(data, off, "a string value")
    if isinstance(schema, dict):
        fields = [(name, _compile(sub)) for name, sub in schema.items()]

        def decode_struct(data: bytes, off: int) -> tuple[dict[str, Any], int]:
            out = {}
            for name, decode in fields:
                out[name], off = decode(data, off)
            return out, off

        return decode_struct
    return _array_decoder(schema[1])


def _array_decoder(element: Any) -> Decoder:
    """A decoder for an array of ``element``s: int32 length, then the elements."""
    flat = _flat(element, 0)
    if flat is not None:
        code, st, build = flat[0], struct.Struct(">" + flat[0]), flat[2]
        primitive = isinstance(element, str)

        def decode_fixed(data: bytes, off: int) -> tuple[list[Any], int]:
            n = _read_length(data, off, "an array length")
            off += 4
            end = off + n * st.size
            if end > len(data):
                raise _Truncated
            if primitive:
                return list(struct.unpack_from(f">{n}{code}", data, off)), end
            return [build(items) for items in st.iter_unpack(data[off:end])], end

        return decode_fixed
    decode, least = _compile(element), _min_size(element)

    def decode_array(data: bytes, off: int) -> tuple[list[Any], int]:
        n = _read_length(data, off, "an array length")
        off += 4
        if off + n * least > len(data):
            raise _Truncated
        out = []
        for _ in range(n):
            value, off = decode(data, off)
            out.append(value)
        return out, off

    return decode_array


# --------------------------------------------------------------------------- the file


def _load(source: str | os.PathLike | bytes) -> bytes:
    if isinstance(source, (bytes, bytearray, memoryview)):
        return bytes(source)
    with open(os.fspath(source), "rb") as f:
        return f.read()


def _read_header(data: bytes, off: int) -> int:
    """The version of the ``"RR"`` header at ``off``."""
    if data[off : off + 2] != b"RR":
        raise ValueError(
            f"bad magic at byte {off}: expected 'RR' (0x52 0x52), got {data[off : off + 2]!r}"
        )
    if off + 4 > len(data):
        raise ValueError(f"file ends inside the header at byte {off}: expected an int16 version")
    version = _VERSION.unpack_from(data, off + 2)[0]
    if version not in (0, 1):
        raise ValueError(
            f"unsupported Road Runner log version {version} at byte {off + 2}: expected 0 or 1"
        )
    return version


def _schema_entry(data: bytes, off: int, version: int) -> tuple[str, Any, int]:
    """The channel name and schema of the schema entry at ``off``, and the entry's end."""
    try:
        name, end = _read_string(data, off + 4, "a channel name")
        schema, end = _read_schema(data, end)
        pad = 4 * _array_count(schema) if version == 0 else 0
        if end + pad > len(data):
            raise _Truncated
    except _Truncated:
        raise ValueError(f"file ends inside the schema entry at byte {off}") from None
    if any(data[end : end + pad]):
        raise ValueError(
            f"schema entry of channel {name!r} at byte {off}: expected {pad} zero padding bytes "
            f"at byte {end} (version 0, road-runner-ftc issue #22)"
        )
    return name, schema, end + pad


def _read_log(data: bytes, off: int) -> tuple[RoadRunnerLog, int]:
    """The log whose header is at ``off``, and where it ends (EOF or the next header)."""
    version = _read_header(data, off)
    names: list[str] = []
    decoders: list[Decoder] = []
    values: list[list[Any]] = []
    schemas: dict[str, Any] = {}
    messages: dict[str, list[Any]] = {}
    off, n, unpack = off + 4, len(data), _I32.unpack_from
    while off < n:
        if off + 8 > n:
            if data[off : off + 2] == b"RR":
                break
            raise ValueError(f"file ends inside an entry at byte {off} (the file has {n} bytes)")
        kind, index = unpack(data, off)[0], unpack(data, off + 4)[0]
        if kind == 1:
            if not 0 <= index < len(decoders):
                raise ValueError(
                    f"message entry at byte {off} names channel index {index}, but only "
                    f"{len(decoders)} channels are declared"
                )
            try:
                value, end = decoders[index](data, off + 8)
            except (_Truncated, struct.error):
                raise ValueError(
                    f"file ends inside a message of channel {names[index]!r} at byte {off}"
                ) from None
            except ValueError as e:
                raise ValueError(
                    f"message of channel {names[index]!r} at byte {off}: {e}"
                ) from None
            values[index].append(value)
            off = end
        elif kind == 0:
            name, schema, end = _schema_entry(data, off, version)
            if name in schemas:
                raise ValueError(f"channel {name!r} declared a second time at byte {off}")
            names.append(name)
            decoders.append(_compile(schema))
            schemas[name] = schema
            values.append(messages.setdefault(name, []))
            off = end
        elif data[off : off + 2] == b"RR":
            break
        else:
            raise ValueError(
                f"unknown entry type {kind} at byte {off}: expected 0 (schema), 1 (message) "
                "or a new 'RR' header"
            )
    return RoadRunnerLog(version, schemas, messages), off


def read_road_runner(source: str | os.PathLike | bytes) -> list[RoadRunnerLog]:
    """One RoadRunnerLog per "RR" header in the file.

    ``source``: a path or the file's bytes. Values: int/long -> int, double -> float,
    string -> str, boolean -> bool, struct -> dict, enum -> the constant's name, array ->
    list. Raises ValueError naming the byte offset for a malformed or truncated file.
    """
    data = _load(source)
    logs, off = [], 0
    while True:
        log, off = _read_log(data, off)
        logs.append(log)
        if off >= len(data):
            return logs


# --------------------------------------------------------------------------- columns


def _channel(log: RoadRunnerLog, name: str) -> list[Any]:
    """The messages of a required channel, or a ValueError listing the channels present."""
    found = log.messages.get(name)
    if not found:
        present = ", ".join(log.schemas) or "none"
        what = "no messages in" if name in log.schemas else "no"
        raise ValueError(f"the log has {what} channel {name}; channels present: {present}")
    return found


def _field(messages: list[Any], channel: str, *path: str, dtype: Any = np.float64) -> np.ndarray:
    """``message[path[0]][path[1]]...`` of every message, as an array."""
    try:
        values = []
        for m in messages:
            for key in path:
                m = m[key]
            values.append(m)
        return np.asarray(values, dtype=dtype)
    except (KeyError, TypeError, IndexError):
        raise ValueError(f"{channel} has no field {'.'.join(path)}") from None


def _timestamps(messages: list[Any], channel: str, *, strict: bool) -> np.ndarray:
    """The ``timestamp`` (ns) of each message, checked increasing (non-decreasing if not strict)."""
    ts = _field(messages, channel, "timestamp", dtype=np.int64)
    step = np.diff(ts)
    bad = np.flatnonzero(step <= 0 if strict else step < 0)
    if bad.size:
        k = int(bad[0]) + 1
        raise ValueError(
            f"{channel} message {k} has timestamp {ts[k]} ns, not after message {k - 1}'s "
            f"{ts[k - 1]} ns"
        )
    return ts


def _pods(params: Any, in_per_tick: float) -> tuple[float, float, float]:
    """``(left_y, right_y, perp_x)`` (in, ours) of THREE_DEAD_WHEEL_PARAMS (module docstring)."""
    y0, y1, x = (
        float(_field([params], WHEEL_PARAMS, name)[0])
        for name in ("par0YTicks", "par1YTicks", "perpXTicks")
    )
    return (-y0 * in_per_tick, -y1 * in_per_tick, x * in_per_tick)


def _encoders(inputs: list[Any], ts: np.ndarray, in_per_tick: float) -> dict[str, np.ndarray]:
    """Mean dead-wheel speed (in/s) over each interval between INPUTS messages.

    Position deltas, not the logged ``velocity``: an integrator over the interval needs
    the interval's mean speed, which the delta gives exactly; the hub's velocity is an
    instantaneous, quantized estimate at one instant.
    """
    dt = np.diff(ts) / 1e9
    out = {}
    for column, pod in (("enc_l", "par0"), ("enc_r", "par1"), ("enc_a", "perp")):
        position = _field(inputs, INPUTS, pod, "position", dtype=np.int64)
        out[column] = np.diff(position) * in_per_tick / dt
    return out


def _wheels(
    log: RoadRunnerLog, params: Any, rows: np.ndarray, in_per_tick: float, radius: float
) -> dict[str, np.ndarray]:
    """``u1..u4`` (rad/s): MECANUM_COMMAND powers inverted through the feedforward, held.

    ``power * voltage = kS sign(v) + (kV / inPerTick) v (+ kA term, ignored)`` for a wheel
    surface speed ``v`` (in/s), so ``v = (P - kS sign(P)) inPerTick / kV`` (0 when
    ``|P| <= kS``); the last command at or before each row's timestamp (0 before the first).
    """
    commands = log.messages.get(COMMAND) or []
    if not commands:
        return {}
    k_v = float(_field([params], MECANUM_PARAMS, "kV")[0])
    if not k_v > 0:
        return {}
    k_s = float(_field([params], MECANUM_PARAMS, "kS")[0])
    held = np.searchsorted(_timestamps(commands, COMMAND, strict=False), rows, side="right") - 1
    voltage = _field(commands, COMMAND, "voltage")
    out = {}
    for i, wheel in enumerate(WHEELS, start=1):
        p = _field(commands, COMMAND, f"{wheel}Power") * voltage
        v = np.where(np.abs(p) <= k_s, 0.0, (p - k_s * np.sign(p)) * in_per_tick / k_v)
        out[f"u{i}"] = np.where(held >= 0, v[np.maximum(held, 0)] / radius, 0.0)
    return out


def _reference(
    log: RoadRunnerLog, rows: np.ndarray
) -> tuple[dict[str, np.ndarray], tuple[float, float, float]]:
    """``ref_*`` columns of ESTIMATED_POSE and the start pose (in, in, rad).

    Each pose goes to the row of the last reading at or before its own timestamp: the
    quickstart's ``updatePoseEstimate`` writes the pose just after the INPUTS message it
    integrated, so that is the reading it came from (the latest pose wins if several land
    on one row; one before the first row, the start, goes to none); rows without one are
    NaN.
    """
    poses = log.messages.get(POSE) or []
    if not poses:
        return {}, (0.0, 0.0, 0.0)
    at = np.searchsorted(rows, _timestamps(poses, POSE, strict=False), side="right") - 1
    keep = (at >= 0) & np.append(at[1:] != at[:-1], True)
    out, start = {}, []
    for column, name in (("ref_x", "x"), ("ref_y", "y"), ("ref_theta", "heading")):
        values = _field(poses, POSE, name)
        out[column] = np.full(rows.size, np.nan)
        out[column][at[keep]] = values[keep]
        start.append(float(values[0]))
    return out, (start[0], start[1], start[2])


def road_runner_data(log: RoadRunnerLog, *, wheel_radius: float = 1.0) -> RoadRunnerData:
    """The quickstart's three-dead-wheel channels of ``log`` as our log's columns.

    One row per THREE_DEAD_WHEEL_INPUTS message after the first (the first is t = 0, the
    reset). ``wheel_radius`` (in) turns wheel surface speeds into ``u1..u4`` (rad/s).
    Raises ValueError for a missing channel or field, or INPUTS timestamps not increasing.
    """
    if not (math.isfinite(wheel_radius) and wheel_radius > 0):
        raise ValueError(f"wheel_radius must be a positive number of inches, not {wheel_radius}")
    inputs = _channel(log, INPUTS)
    wheel_params = _channel(log, WHEEL_PARAMS)[0]
    mecanum = _channel(log, MECANUM_PARAMS)[0]
    in_per_tick = float(_field([mecanum], MECANUM_PARAMS, "inPerTick")[0])
    if not (math.isfinite(in_per_tick) and in_per_tick != 0):
        raise ValueError(f"{MECANUM_PARAMS}.inPerTick must be finite and nonzero: {in_per_tick}")
    ts = _timestamps(inputs, INPUTS, strict=True)
    rows = ts[1:]
    columns = {"t": (rows - ts[0]) / 1e9, **_encoders(inputs, ts, in_per_tick)}
    used = {INPUTS, WHEEL_PARAMS, MECANUM_PARAMS}
    wheels = _wheels(log, mecanum, rows, in_per_tick, wheel_radius)
    if wheels:
        columns.update(wheels)
        used.add(COMMAND)
    reference, start = _reference(log, rows)
    if reference:
        columns.update(reference)
        used.add(POSE)
    return RoadRunnerData(
        columns=columns,
        pods=_pods(wheel_params, in_per_tick),
        in_per_tick=in_per_tick,
        start=start,
        read=tuple(name for name in log.schemas if name in used),
        ignored=tuple(name for name in log.schemas if name not in used),
    )
