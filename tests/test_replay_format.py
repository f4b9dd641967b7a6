"""The log format (``ftc_gym.replay.format``): reading, checking, writing, the sidecar, and
the robot geometry a log's sidecar carries (``RobotGeometry``, ``geometry_of``).

Every bad input is read twice, through pyarrow's CSV reader and through the csv module
(pyarrow hidden), and must give the same :class:`LogError` naming the file, the row (the
data row, 1 for the first after the header) and the column.
"""

from __future__ import annotations

import dataclasses
import json
import locale
import math
import os
import re
import sys
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
from conftest import bits

import ftc_gym  # noqa: F401 - registers FTCMecanum-v0
from ftc_gym.config import Camera, RobotGeometry, make_config
from ftc_gym.field import get_field
from ftc_gym.kinematics import encoder_matrix
from ftc_gym.observations import sensor_limits
from ftc_gym.replay import format as fmt
from ftc_gym.replay.format import (
    COLUMNS,
    OPTIONAL_GROUPS,
    Log,
    LogError,
    LogMeta,
    read_log,
    sidecar_path,
    write_log,
)
from ftc_gym.replay.sources import geometry_of

HEADER = "t,enc_l,enc_r,enc_a"
CAM = "cam_valid,cam_x,cam_y,cam_theta,cam_image"


def write_text(tmp_path: Path, text: str, name: str = "log.csv") -> Path:
    p = tmp_path / name
    p.write_text(text, newline="")
    return p


def hide_pyarrow(monkeypatch: pytest.MonkeyPatch) -> None:
    """Make ``import pyarrow`` and ``import pyarrow.csv`` fail (the csv-module reader)."""
    monkeypatch.setitem(sys.modules, "pyarrow", None)
    monkeypatch.setitem(sys.modules, "pyarrow.csv", None)


@pytest.fixture(params=["pyarrow", "csv module"])
def reader(request: pytest.FixtureRequest, monkeypatch: pytest.MonkeyPatch) -> str:
    """Each test that takes it runs with pyarrow's reader and with the csv module's."""
    if request.param == "pyarrow":
        pytest.importorskip("pyarrow.csv")
    else:
        hide_pyarrow(monkeypatch)
    return request.param


def assert_same(a: np.ndarray, b: np.ndarray, what: str) -> None:
    """Bit for bit (-0.0 is not 0.0), NaN where NaN."""
    a = np.asarray(a, dtype=np.float64)
    b = np.asarray(b, dtype=np.float64)
    assert a.shape == b.shape, what
    nan = np.isnan(a)
    assert np.array_equal(nan, np.isnan(b)), f"{what}: NaNs differ"
    assert np.array_equal(bits(a[~nan]), bits(b[~nan])), f"{what}: values differ"
    assert np.array_equal(a, b, equal_nan=True), what


# ----------------------------------------------------------------------------- reading


def test_minimum_columns_read_with_defaults(
    tmp_path: Path, reader: str, monkeypatch: pytest.MonkeyPatch
) -> None:
    p = write_text(tmp_path, f"{HEADER}\n0.01,1.5,-2,0.25\n0.02,,nan,3\n0.035,4,5,6\n")
    slow = []
    original = fmt._read_csv_slowly
    monkeypatch.setattr(fmt, "_read_csv_slowly", lambda path: slow.append(path) or original(path))
    log = read_log(p)
    # the reader asked for is the one that read it
    assert bool(slow) == (reader == "csv module")
    assert len(log) == 3
    assert_same(log.t, [0.01, 0.02, 0.035], "t")
    assert_same(log.encoders, [[1.5, -2.0, 0.25], [np.nan, np.nan, 3.0], [4, 5, 6]], "enc")
    assert log.camera_valid.dtype == np.int64 and log.camera_image.dtype == np.int64
    assert np.array_equal(log.camera_valid, [0, 0, 0])
    assert np.array_equal(log.camera_image, [-1, -1, -1])
    assert_same(log.camera, np.zeros((3, 3)), "camera")
    assert_same(log.camera_time, np.zeros(3), "camera_time")
    assert_same(log.camera_sd, np.zeros((3, 3)), "camera_sd")
    assert log.wheels is None and log.truth is None and log.reference is None
    assert log.meta == LogMeta()
    assert log.extra == {}


def test_optional_groups_and_extra_columns(tmp_path: Path, reader: str) -> None:
    header = (
        f"t,u1,u2,u3,u4,{HEADER[2:]},{CAM},cam_sd_x,cam_sd_y,cam_sd_theta,"
        "x,y,theta,xdot,ydot,thetadot,ref_x,ref_y,ref_theta,voltage"
    )
    rows = [
        "0.01,1,2,3,4,0.1,0.2,0.3,1,10,20,0.5,2,0.5,0.4,0.05,1,2,3,4,5,6,7,8,9,12.5",
        "0.02,5,6,7,8,0.4,0.5,0.6,0,nan,,,-1,0,0,0,2,3,4,5,6,7,,nan,NaN,12.25",
        "0.03,1,1,1,1,0.7,0.8,0.9,1,11,21,-0.5,0,0.5,0.6,0.07,3,4,5,6,7,8,1,2,3,12",
    ]
    log = read_log(write_text(tmp_path, header + "\n" + "\n".join(rows) + "\n"))
    assert_same(log.wheels, [[1, 2, 3, 4], [5, 6, 7, 8], [1, 1, 1, 1]], "wheels")
    assert np.array_equal(log.camera_valid, [1, 0, 1])
    assert np.array_equal(log.camera_image, [2, -1, 0])
    # a row without a fix: its (empty, nan) camera cells are 0, no reading
    assert_same(log.camera, [[10, 20, 0.5], [0, 0, 0], [11, 21, -0.5]], "camera")
    # without cam_time the capture time is the row's t
    assert_same(log.camera_time, [0.01, 0.0, 0.03], "camera_time")
    assert_same(log.camera_sd, [[0.5, 0.4, 0.05], [0, 0, 0], [0.5, 0.6, 0.07]], "camera_sd")
    assert_same(log.truth, [[1, 2, 3, 4, 5, 6], [2, 3, 4, 5, 6, 7], [3, 4, 5, 6, 7, 8]], "truth")
    assert_same(log.reference, [[7, 8, 9], [np.nan] * 3, [1, 2, 3]], "reference")
    assert list(log.extra) == ["voltage"]
    assert_same(log.extra["voltage"], [12.5, 12.25, 12.0], "voltage")


def test_cam_time_read_when_given(tmp_path: Path, reader: str) -> None:
    text = f"{HEADER},{CAM},cam_time\n0.01,1,2,3,1,1,2,3,0,0.004\n0.02,1,2,3,1,1,2,3,0,0.02\n"
    log = read_log(write_text(tmp_path, text))
    assert_same(log.camera_time, [0.004, 0.02], "camera_time")


# ------------------------------------------------------------------------ bad input

#: name -> (the file's text, what the message must contain besides the file's name)
BAD = {
    "missing column": ("t,enc_l,enc_r\n0.01,1,2\n", ["missing column(s) ['enc_a']"]),
    "missing t": ("enc_l,enc_r,enc_a\n1,2,3\n", ["missing column(s) ['t']"]),
    "partial wheels": (
        f"t,u1,u2,u3,{HEADER[2:]}\n0.01,1,2,3,1,2,3\n",
        ["wheel speeds", "missing ['u4']"],
    ),
    "partial camera": (
        f"{HEADER},cam_valid,cam_x,cam_y,cam_theta\n0.01,1,2,3,0,0,0,0\n",
        ["camera columns", "missing ['cam_image']"],
    ),
    "partial sds": (
        f"{HEADER},{CAM},cam_sd_x,cam_sd_y\n0.01,1,2,3,0,0,0,0,-1,0,0\n",
        ["camera sds", "missing ['cam_sd_theta']"],
    ),
    "partial truth": (
        f"{HEADER},x,y,theta\n0.01,1,2,3,0,0,0\n",
        ["truth", "missing ['xdot', 'ydot', 'thetadot']"],
    ),
    "partial reference": (
        f"{HEADER},ref_x,ref_y\n0.01,1,2,3,0,0\n",
        ["reference", "missing ['ref_theta']"],
    ),
    "cam_time alone": (f"{HEADER},cam_time\n0.01,1,2,3,0.01\n", ["'cam_time'", "cam_valid"]),
    "not a number": (
        f"{HEADER}\n0.01,1,2,3\n0.02,1,2,3\n0.03,1,abc,3\n0.04,1,2,3\n",
        ["row 3", "'enc_r'", "'abc'", "not a number"],
    ),
    "time backwards": (
        f"{HEADER}\n0.01,1,2,3\n0.03,1,2,3\n0.02,1,2,3\n",
        ["row 3", "'t'", "backwards", "0.02", "0.03", "row 2"],
    ),
    "time repeated": (
        f"{HEADER}\n0.01,1,2,3\n0.02,1,2,3\n0.02,1,2,3\n",
        ["row 3", "'t'", "stands still", "0.02"],
    ),
    "time missing": (f"{HEADER}\n0.01,1,2,3\n,1,2,3\n", ["row 2", "'t'"]),
    "first t zero": (f"{HEADER}\n0,1,2,3\n0.01,1,2,3\n", ["row 1", "'t'", "> 0"]),
    "first t negative": (f"{HEADER}\n-0.5,1,2,3\n0.01,1,2,3\n", ["row 1", "'t'", "-0.5"]),
    "cam_valid 2": (
        f"{HEADER},{CAM}\n0.01,1,2,3,0,0,0,0,-1\n0.02,1,2,3,2,1,1,0,0\n",
        ["row 2", "'cam_valid'", "0 or 1"],
    ),
    "cam_valid 0.5": (
        f"{HEADER},{CAM}\n0.01,1,2,3,0.5,0,0,0,-1\n",
        ["row 1", "'cam_valid'", "0 or 1"],
    ),
    "cam_valid empty": (
        f"{HEADER},{CAM}\n0.01,1,2,3,0,0,0,0,-1\n0.02,1,2,3,,0,0,0,-1\n",
        ["row 2", "'cam_valid'", "0 or 1"],
    ),
    "cam_image fraction": (
        f"{HEADER},{CAM}\n0.01,1,2,3,0,0,0,0,-1\n0.02,1,2,3,1,1,1,0,1.5\n",
        ["row 2", "'cam_image'", "-1"],
    ),
    "cam_image -2": (
        f"{HEADER},{CAM}\n0.01,1,2,3,0,0,0,0,-1\n0.02,1,2,3,0,0,0,0,-2\n",
        ["row 2", "'cam_image'", "-1"],
    ),
    "cam_image empty": (f"{HEADER},{CAM}\n0.01,1,2,3,0,0,0,0,\n", ["row 1", "'cam_image'"]),
    "valid fix nan cam_x": (
        f"{HEADER},{CAM}\n0.01,1,2,3,0,nan,0,0,-1\n0.02,1,2,3,1,nan,1,0,0\n",
        ["row 2", "'cam_x'", "valid fix"],
    ),
    "valid fix empty cam_theta": (
        f"{HEADER},{CAM}\n0.01,1,2,3,1,1,1,,0\n",
        ["row 1", "'cam_theta'", "valid fix"],
    ),
    "cam_time after t": (
        f"{HEADER},{CAM},cam_time\n0.01,1,2,3,1,1,1,0,0,0.01\n0.02,1,2,3,1,1,1,0,0,0.03\n",
        ["row 2", "'cam_time'", "0.02", "0.03"],
    ),
    "valid fix nan sd": (
        f"{HEADER},{CAM},cam_sd_x,cam_sd_y,cam_sd_theta\n"
        "0.01,1,2,3,0,0,0,0,-1,nan,nan,nan\n0.02,1,2,3,1,1,1,0,0,1,nan,1\n",
        ["row 2", "'cam_sd_y'"],
    ),
    "truth nan": (
        f"{HEADER},x,y,theta,xdot,ydot,thetadot\n0.01,1,2,3,0,0,0,0,0,0\n"
        "0.02,1,2,3,0,0,0,0,nan,0\n",
        ["row 2", "'ydot'"],
    ),
    "wheels empty": (
        f"t,u1,u2,u3,u4,{HEADER[2:]}\n0.01,1,2,3,4,1,2,3\n0.02,1,2,,4,1,2,3\n",
        ["row 2", "'u3'"],
    ),
    "too few values": (
        f"{HEADER}\n0.01,1,2,3\n0.02,1,2,3\n0.03,1,2\n",
        ["row 3", "3 values", "header has 4"],
    ),
    "too many values": (
        f"{HEADER}\n0.01,1,2,3\n0.02,1,2,3,4\n",
        ["row 2", "5 values", "header has 4"],
    ),
    "duplicate header": (
        "t,enc_l,enc_r,enc_a,enc_l\n0.01,1,2,3,4\n",
        ["['enc_l']", "more than once"],
    ),
    "empty file": ("", ["empty file"]),
    "header only": (f"{HEADER}\n", ["no rows"]),
}


def _message(p: Path) -> str:
    with pytest.raises(LogError) as info:
        read_log(p)
    return str(info.value)


@pytest.mark.parametrize("case", list(BAD))
def test_bad_input_names_file_row_and_column(tmp_path: Path, reader: str, case: str) -> None:
    text, wanted = BAD[case]
    p = write_text(tmp_path, text)
    msg = _message(p)
    assert str(p) in msg, msg
    for part in wanted:
        assert part in msg, f"{case}: {part!r} not in {msg!r}"


@pytest.mark.parametrize("case", list(BAD))
def test_bad_input_same_message_without_pyarrow(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, case: str
) -> None:
    pytest.importorskip("pyarrow.csv")
    p = write_text(tmp_path, BAD[case][0])
    with_pyarrow = _message(p)
    hide_pyarrow(monkeypatch)
    assert _message(p) == with_pyarrow


def test_missing_file(tmp_path: Path, reader: str) -> None:
    p = tmp_path / "nope.csv"
    with pytest.raises(LogError, match="no such file") as info:
        read_log(p)
    assert str(p) in str(info.value)
    with pytest.raises(LogError, match="no such file"):
        read_log(tmp_path)  # a folder is not a log


def test_error_is_a_value_error() -> None:
    assert issubclass(LogError, ValueError)


def test_messages_show_plain_numbers(tmp_path: Path) -> None:
    msg = _message(write_text(tmp_path, BAD["time backwards"][0]))
    assert "np.float64" not in msg, msg


def test_spaces_in_header_same_with_and_without_pyarrow(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    pytest.importorskip("pyarrow.csv")
    p = write_text(tmp_path, "t, enc_l, enc_r, enc_a\n0.01, 1, 2, 3\n")
    hide_pyarrow(monkeypatch)
    slow = read_log(p)  # reads
    monkeypatch.undo()
    fast = read_log(p)  # raises LogError "missing column(s) ['enc_l', 'enc_r', 'enc_a']"
    assert_same(fast.encoders, slow.encoders, "encoders")


def test_byte_order_mark_without_pyarrow(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    p = tmp_path / "log.csv"
    p.write_bytes(b"\xef\xbb\xbf" + f"{HEADER}\n0.01,1,2,3\n".encode())
    hide_pyarrow(monkeypatch)
    assert_same(read_log(p).encoders, [[1, 2, 3]], "encoders")


def test_row_numbers_agree_after_a_blank_line(tmp_path: Path, reader: str) -> None:
    head = f"{HEADER}\n0.01,1,2,3\n\n0.02,1,2,3\n"
    cell = _message(write_text(tmp_path, head + "0.03,1,abc,3\n", "a.csv"))
    time = _message(write_text(tmp_path, head + "0.015,1,2,3\n", "b.csv"))
    assert re.search(r"row (\d+)", cell).group(1) == re.search(r"row (\d+)", time).group(1), (
        cell,
        time,
    )


def test_non_utf8_cell_is_a_log_error(tmp_path: Path, reader: str) -> None:
    if locale.getpreferredencoding(False).lower().replace("-", "") != "utf8":
        pytest.skip("the csv module's reader decodes with the locale's encoding")
    p = tmp_path / "log.csv"
    p.write_bytes(f"{HEADER}\n0.01,1,2,3\n0.02,1,".encode() + b"\xb52,3\n")
    with pytest.raises(LogError, match=r"row 2, column 'enc_r'"):
        read_log(p)


# ------------------------------------------------------------------------ round trip

SPECIAL = np.array(
    [
        0.1,
        1.0 / 3.0,
        1e-300,
        -0.0,
        0.0,
        5e-324,
        2.2250738585072014e-308,
        1.7976931348623157e308,
        -1e300,
        math.pi,
        -2.0 / 3.0,
        123456789.12345679,
        2.0**53 + 2.0,
        0.30000000000000004,
    ]
)


def sample_log(meta: LogMeta | None = None, n: int = 14) -> Log:
    """A log of every group whose values are awkward doubles."""
    rng = np.random.default_rng(7)

    def awkward(*shape: int) -> np.ndarray:
        v = rng.standard_normal(shape) * 10.0 ** rng.integers(-300, 300, shape)
        flat = v.reshape(-1)
        flat[: min(flat.size, SPECIAL.size)] = SPECIAL[: flat.size]
        return rng.permutation(flat).reshape(shape)

    t = np.cumsum(np.abs(awkward(n)) % 0.05 + 1.0 / 3.0)
    valid = (np.arange(n) % 3 != 1).astype(np.int64)
    on = valid[:, None] == 1
    enc = awkward(n, 3)
    enc[4, 1] = np.nan  # no reading
    ref = awkward(n, 3)
    ref[2] = np.nan
    cols = {"t": t}
    cols.update(zip(fmt.WHEELS, awkward(n, 4).T, strict=True))
    cols.update(zip(fmt.READINGS, enc.T, strict=True))
    cols["cam_valid"] = valid
    cols.update(
        zip(("cam_x", "cam_y", "cam_theta"), np.where(on, awkward(n, 3), 0.0).T, strict=True)
    )
    cols["cam_image"] = np.where(valid == 1, np.arange(n) % 5, -1)
    cols["cam_time"] = np.where(valid == 1, t - np.abs(awkward(n)) % 0.01, 0.0)
    cols.update(zip(fmt.CAMERA_SD, np.abs(awkward(n, 3)).T, strict=True))
    cols.update(zip(fmt.TRUTH, awkward(n, 6).T, strict=True))
    cols.update(zip(fmt.REFERENCE, ref.T, strict=True))
    cols["battery"] = awkward(n)
    return Log.from_columns(cols, meta)


def assert_logs_equal(a: Log, b: Log) -> None:
    assert len(a) == len(b)
    for f in ("t", "encoders", "camera", "camera_time", "camera_sd", "wheels", "truth"):
        assert_same(getattr(a, f), getattr(b, f), f)
    assert_same(a.reference, b.reference, "reference")
    assert np.array_equal(a.camera_valid, b.camera_valid)
    assert np.array_equal(a.camera_image, b.camera_image)
    assert a.extra.keys() == b.extra.keys()
    for k in a.extra:
        assert_same(a.extra[k], b.extra[k], k)


def test_csv_round_trip_is_bit_identical(tmp_path: Path, reader: str) -> None:
    log = sample_log()
    assert any(np.any((a == 0.0) & np.signbit(a)) for a in (log.encoders, log.truth))
    p = tmp_path / "log.csv"
    write_log(log, p)
    back = read_log(p)
    assert_logs_equal(back, log)
    assert back.meta == log.meta
    # the columns in the format's order, then the others
    header = p.read_text().splitlines()[0].split(",")
    assert header == [*COLUMNS, "battery"]


def test_parquet_round_trip_is_bit_identical(tmp_path: Path) -> None:
    pytest.importorskip("pyarrow.parquet")
    log = sample_log()
    p = tmp_path / "log.parquet"
    write_log(log, p)
    assert sidecar_path(p) == tmp_path / "log.json" and sidecar_path(p).is_file()
    back = read_log(p)
    assert_logs_equal(back, log)
    # and the CSV of the Parquet's log is the CSV of the log
    write_log(back, tmp_path / "a.csv")
    write_log(log, tmp_path / "b.csv")
    assert (tmp_path / "a.csv").read_bytes() == (tmp_path / "b.csv").read_bytes()


def test_minimal_log_round_trip_keeps_groups_absent(tmp_path: Path, reader: str) -> None:
    p = write_text(tmp_path, f"{HEADER}\n0.1,0.1,-0,1e-300\n0.2,,1,2\n")
    log = read_log(p)
    write_log(log, tmp_path / "again.csv")
    back = read_log(tmp_path / "again.csv")
    assert_logs_equal(back, log)
    assert back.wheels is None and back.truth is None and back.reference is None
    assert np.signbit(back.encoders[0, 1])


def rich_meta() -> LogMeta:
    return LogMeta(
        geometry=RobotGeometry(L=6.0, l=7.25, r=1.5, max_wheel_speed=40.0, pods=(3.0, -2.5, 1.5)),
        camera=Camera(mount=(4.0, -1.5, 0.25), fov_deg=55.0),
        field="decode",
        period=0.02,
        dt=0.002,
        start=(1.0, -2.0, 0.5, 0.25, -0.125, 1.0 / 3.0),
        source="a test",
    )


def test_sidecar_round_trips_meta(tmp_path: Path) -> None:
    meta = rich_meta()
    p = tmp_path / "log.csv"
    write_log(sample_log(meta), p)
    side = json.loads(sidecar_path(p).read_text())
    assert side["field"] == "decode"  # a preset by its name
    assert side["geometry"]["pods"] == [3.0, -2.5, 1.5]
    assert side["camera"]["mount"] == [4.0, -1.5, 0.25]
    assert (side["period"], side["dt"]) == (0.02, 0.002)
    back = read_log(p).meta
    assert back == meta
    assert back.geometry.pod_positions == (3.0, -2.5, 1.5)
    assert back.camera.mount == (4.0, -1.5, 0.25)
    assert back.field == get_field("decode")
    assert back.start == meta.start and back.source == "a test"
    # a meta given replaces the sidecar's
    assert read_log(p, meta=LogMeta()).meta == LogMeta()


def test_sidecar_round_trips_a_custom_field(tmp_path: Path) -> None:
    fld = dataclasses.replace(get_field("accuracy"), name="garage", xmax=150.0)
    meta = LogMeta(field=fld)
    p = tmp_path / "log.csv"
    write_log(sample_log(meta), p)
    assert isinstance(json.loads(sidecar_path(p).read_text())["field"], dict)
    assert read_log(p).meta.field == fld


def test_sidecar_false_writes_none(tmp_path: Path) -> None:
    p = tmp_path / "log.csv"
    write_log(sample_log(rich_meta()), p, sidecar=False)
    assert sorted(os.listdir(tmp_path)) == ["log.csv"]
    assert read_log(p).meta == LogMeta()


# ----------------------------------------------------------------- nothing written half


def small_log(n: int = 3, meta: LogMeta | None = None) -> Log:
    t = 0.01 * np.arange(1, n + 1)
    return Log.from_columns(
        {"t": t, "enc_l": t * 2, "enc_r": t * 3, "enc_a": -t}, meta or LogMeta()
    )


def listing(folder: Path) -> dict[str, bytes]:
    return {p.name: p.read_bytes() for p in sorted(folder.iterdir()) if p.is_file()} | {
        p.name + "/": b"" for p in folder.iterdir() if p.is_dir()
    }


def test_write_to_unwritable_folder_raises(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="cannot be written"):
        write_log(small_log(), "/proc/ftc_gym_out/log.csv")
    # under a file: no folder can be made there
    (tmp_path / "a_file").write_text("x")
    with pytest.raises(ValueError, match="a file"):
        write_log(small_log(), tmp_path / "a_file" / "log.csv")
    assert listing(tmp_path) == {"a_file": b"x"}


@pytest.mark.skipif(
    not hasattr(os, "geteuid") or os.geteuid() == 0, reason="root writes read-only folders"
)
def test_write_to_read_only_folder_leaves_nothing(tmp_path: Path) -> None:
    folder = tmp_path / "ro"
    folder.mkdir()
    folder.chmod(0o500)
    try:
        with pytest.raises((ValueError, OSError)):
            write_log(small_log(), folder / "log.csv")
        assert list(folder.iterdir()) == []
    finally:
        folder.chmod(0o700)


def test_write_to_existing_folder_raises(tmp_path: Path) -> None:
    (tmp_path / "logdir").mkdir()
    (tmp_path / "logdir" / "x.txt").write_text("keep")
    before = listing(tmp_path)
    with pytest.raises(ValueError, match="existing folder"):
        write_log(small_log(), tmp_path / "logdir")
    assert listing(tmp_path) == before
    assert (tmp_path / "logdir" / "x.txt").read_text() == "keep"


def test_failed_write_keeps_the_previous_log_whole(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    p = tmp_path / "log.csv"
    write_log(small_log(3, rich_meta()), p)
    before = listing(tmp_path)

    def half(cols: dict[str, np.ndarray], path: Path) -> None:
        path.write_text("t,enc_l\n0.01,")
        raise OSError("disk full")

    monkeypatch.setattr(fmt, "_write_csv", half)
    with pytest.raises(OSError, match="disk full"):
        write_log(small_log(5), p)
    assert listing(tmp_path) == before  # no partial file beside it either
    monkeypatch.undo()
    # a column that is not numbers fails inside the write as well
    bad = dataclasses.replace(small_log(3), extra={"note": np.array(["a", "b", "c"])})
    with pytest.raises(ValueError):
        write_log(bad, p)
    assert listing(tmp_path) == before


def test_existing_log_is_replaced_whole(tmp_path: Path) -> None:
    p = tmp_path / "log.csv"
    write_log(sample_log(rich_meta()), p)
    new = small_log(2)
    write_log(new, p)
    assert sorted(os.listdir(tmp_path)) == ["log.csv", "log.json"]
    back = read_log(p)
    assert_logs_equal(back, new)
    assert back.truth is None and back.wheels is None and back.extra == {}
    assert back.meta == LogMeta()
    assert p.read_text().splitlines()[0] == ",".join(["t", *fmt.READINGS, *fmt.CAMERA, "cam_time"])


def test_failed_sidecar_leaves_no_log(tmp_path: Path) -> None:
    (tmp_path / "log.json").mkdir()
    with pytest.raises(ValueError, match="log.json"):
        write_log(small_log(), tmp_path / "log.csv")
    assert sorted(os.listdir(tmp_path)) == ["log.json"]


# ------------------------------------------------------------------- LogMeta checks


def log_with_sidecar(tmp_path: Path, sidecar: str) -> Path:
    p = write_text(tmp_path, f"{HEADER}\n0.01,1,2,3\n")
    sidecar_path(p).write_text(sidecar)
    return p


@pytest.mark.parametrize(
    "sidecar, wanted",
    [
        ({"period": 0.01, "dt": 0.003}, ["LogMeta.period", "whole multiple of dt", "0.003"]),
        ({"period": 20.0}, ["LogMeta.period", "[0.0001, 10] s", "20"]),
        ({"period": 0.0}, ["LogMeta.period"]),
        ({"period": 0.01, "dt": 0.02}, ["LogMeta.dt", "0.02"]),
        ({"period": "fast"}, ["LogMeta.period", "'fast'"]),
        ({"start": [1, 2, 3]}, ["LogMeta.start", "6 finite numbers", "[1, 2, 3]"]),
        ({"start": [0, 0, 0, 0, 0, 0, 0]}, ["LogMeta.start"]),
        ({"perod": 0.01}, ["unknown key(s) ['perod']", "'period'"]),
        ({"geometry": {"Lx": 5}}, ["geometry", "'Lx'", "did you mean 'L'"]),
        ({"geometry": {"track_width": 13}}, ["'track_width'", "2 l"]),
        ({"geometry": {"pods": [1, 1.05, 0]}}, ["RobotGeometry.pods", "0.1 in"]),
        ({"camera": {"mount": [0, 0]}}, ["mount"]),
        ({"field": "nowhere"}, ["field", "'nowhere'"]),
        ([1, 2], ["must be a JSON object", "list"]),
    ],
)
def test_bad_sidecar_is_a_log_error(tmp_path: Path, sidecar: object, wanted: list[str]) -> None:
    p = log_with_sidecar(tmp_path, json.dumps(sidecar))
    msg = _message(p)
    assert str(sidecar_path(p)) in msg and "sidecar" in msg, msg
    for part in wanted:
        assert part in msg, f"{part!r} not in {msg!r}"


def test_sidecar_not_json(tmp_path: Path) -> None:
    p = log_with_sidecar(tmp_path, '{"period": 0.01,')
    msg = _message(p)
    assert f"sidecar {str(sidecar_path(p))!r}" in msg and "JSON" in msg, msg


def test_meta_checks_directly() -> None:
    with pytest.raises(LogError, match=r"whole multiple of dt \(0\.003 s\)"):
        LogMeta(period=0.01, dt=0.003)
    with pytest.raises(LogError, match="LogMeta.start"):
        LogMeta(start=(0.0, 0.0, 0.0))
    with pytest.raises(LogError, match="LogMeta.start"):
        LogMeta(start=(0.0, 0.0, 0.0, 0.0, 0.0, math.inf))
    with pytest.raises(ValueError, match=re.escape("LogMeta.period must be in [0.0001, 10] s")):
        LogMeta(period=-1.0)
    with pytest.raises(ValueError, match="field"):
        LogMeta(field="nowhere")
    # whole multiples pass, and dicts become the dataclasses
    m = LogMeta(period=0.03, dt=0.001, geometry={"L": 6.0}, camera={"fov_deg": 60.0})
    assert m.geometry == RobotGeometry(L=6.0) and m.camera == Camera(fov_deg=60.0)
    assert LogMeta.from_json(rich_meta().to_json()) == rich_meta()


# ------------------------------------------------------------------- RobotGeometry


def test_geometry_tiny_dimensions_name_the_range() -> None:
    with pytest.raises(ValueError, match=re.escape("RobotGeometry.L must be in [0.1, 1000] in")):
        RobotGeometry(L=1e-300, l=1e-300)
    with pytest.raises(ValueError, match=re.escape("RobotGeometry.l must be in [0.1, 1000] in")):
        RobotGeometry(l=0.0999)
    with pytest.raises(ValueError, match=re.escape("RobotGeometry.r must be in [0.1, 1000] in")):
        RobotGeometry(r=1001.0)
    with pytest.raises(ValueError, match="RobotGeometry.max_wheel_speed"):
        RobotGeometry(max_wheel_speed=1.5e4)
    with pytest.raises(ValueError, match="RobotGeometry.L"):
        RobotGeometry(L=math.nan)


@pytest.mark.parametrize(
    "pods, wanted",
    [
        ((101.0, -2.0, -1.0), "RobotGeometry.pods[0] must be in [-100, 100] in"),
        ((2.0, -100.5, -1.0), "RobotGeometry.pods[1] must be in [-100, 100] in"),
        ((2.0, -2.0, 1e300), "RobotGeometry.pods[2] must be in [-100, 100] in"),
        ((2.0, -2.0, math.nan), "RobotGeometry.pods[2]"),
        ((2.0, -2.0), "RobotGeometry.pods must be (left_y in, right_y in, perp_x in)"),
        ((1.0, 0.95, 0.0), "at least 0.1 in apart"),
        ((-3.0, -3.0, 0.0), "at least 0.1 in apart"),
    ],
)
def test_geometry_bad_pods(pods: tuple, wanted: str) -> None:
    with pytest.raises(ValueError, match=re.escape(wanted)):
        RobotGeometry(pods=pods)


def test_geometry_pods_with_changed_w_or_d() -> None:
    for kw in ({"W": 3.0}, {"D": 0.5}):
        with pytest.raises(ValueError, match="either as W and D .* or as pods, not both"):
            RobotGeometry(pods=(3.0, -2.5, 1.5), **kw)
    # the edges that are allowed
    assert RobotGeometry(pods=(0.05, -0.05, 100.0)).pod_positions == (0.05, -0.05, 100.0)
    assert RobotGeometry(pods=[-100, 100, -100]).pods == (-100.0, 100.0, -100.0)
    assert RobotGeometry(W=3.0, D=0.5).pod_positions == (3.0, -3.0, -0.5)
    assert RobotGeometry().pod_positions == (2.0, -2.0, -1.0)


def test_team_terms_explain_themselves() -> None:
    with pytest.raises(ValueError) as info:
        make_config(geometry={"track_width": 13})
    msg = str(info.value)
    assert "'track_width'" in msg and "2 l" in msg and "l = track_width / 2" in msg, msg
    assert "did you mean" not in msg, msg
    with pytest.raises(ValueError, match="2 L"):
        make_config(geometry={"wheelbase": 10})
    assert set(RobotGeometry.TEAM_TERMS) >= {"track_width", "wheelbase", "wheel_diameter"}


def test_from_drivetrain() -> None:
    g = RobotGeometry.from_drivetrain(track_width=14, wheelbase=12, par0_y=5.5, par1_y=-5, perp_x=3)
    assert (g.L, g.l, g.r) == (6.0, 7.0, 1.0)
    assert g.pods == (-5.5, 5.0, 3.0)
    assert g == RobotGeometry(L=6.0, l=7.0, pods=(-5.5, 5.0, 3.0))
    assert RobotGeometry.from_drivetrain(wheel_diameter=4.0, max_wheel_speed=20.0).r == 2.0
    with pytest.raises(ValueError, match="track_width"):
        RobotGeometry.from_drivetrain(track_width=0.1)


def test_from_drivetrain_defaults_are_the_papers_robot() -> None:
    g = RobotGeometry.from_drivetrain()
    assert np.array_equal(encoder_matrix(g), encoder_matrix(RobotGeometry()))


def test_encoder_matrix() -> None:
    e = encoder_matrix(RobotGeometry())
    assert np.array_equal(e, [[1.0, 0.0, -2.0], [1.0, 0.0, 2.0], [0.0, 1.0, -1.0]])
    assert e.dtype == np.float64
    e = encoder_matrix(RobotGeometry(pods=(3.0, -2.5, 1.5)))
    assert np.array_equal(e, [[1.0, 0.0, -3.0], [1.0, 0.0, 2.5], [0.0, 1.0, 1.5]])


EXTREMES = {
    "small": RobotGeometry(L=0.1, l=0.1),
    "small fast": RobotGeometry(L=0.1, l=0.1, r=1000.0, max_wheel_speed=1e4),
    "large fast": RobotGeometry(
        L=1000.0, l=1000.0, r=1000.0, max_wheel_speed=1e4, pods=(100.0, -100.0, 100.0)
    ),
    "close pods": RobotGeometry(L=0.1, l=0.1, r=0.1, pods=(0.05, -0.05, -100.0)),
    "lopsided": RobotGeometry(
        L=0.1, l=1000.0, r=1000.0, max_wheel_speed=1e4, pods=(-100.0, 100.0, -100.0)
    ),
    "far paper pods": RobotGeometry(r=1000.0, max_wheel_speed=1e4, W=1000.0, D=1000.0),
    "slow": RobotGeometry(L=1000.0, l=0.1, r=0.1, max_wheel_speed=1e-9, pods=(100, 99.8, 0)),
}


@pytest.mark.parametrize("name", list(EXTREMES))
def test_extreme_geometry_stays_finite(name: str) -> None:
    g = EXTREMES[name]
    lo, hi = sensor_limits(make_config(geometry=g))
    assert np.all(np.isfinite(lo)) and np.all(np.isfinite(hi)) and np.all(lo <= hi)
    env = gym.make("FTCMecanum-v0", geometry=g)
    try:
        obs, info = env.reset(seed=0)
        assert np.all(np.isfinite(obs))
        for _ in range(5):
            obs, reward, terminated, truncated, info = env.step(np.ones(4, dtype=np.float32))
            assert np.all(np.isfinite(obs)), obs
            assert np.all(np.isfinite(info["estimate"])), info["estimate"]
            assert np.all(np.isfinite(info["covariance_diag"]))
            assert math.isfinite(float(reward))
            if terminated or truncated:
                break
    finally:
        env.close()


# --------------------------------------------------------------------- geometry_of


def test_geometry_of_json_text_file_and_dict(tmp_path: Path) -> None:
    want = RobotGeometry(L=6.0, pods=(3.0, -2.5, 1.5))
    text = '{"L": 6, "pods": [3.0, -2.5, 1.5]}'
    assert geometry_of(text) == want
    assert geometry_of("  " + text) == want
    f = tmp_path / "robot.json"
    f.write_text(text)
    assert geometry_of(str(f)) == want
    assert geometry_of({"L": 6, "pods": [3.0, -2.5, 1.5]}) == want
    assert geometry_of(want) is want
    team = {"track_width": 14, "wheelbase": 12, "par0_y": 5.5, "par1_y": -5, "perp_x": 3}
    expect = RobotGeometry.from_drivetrain(**team)
    assert geometry_of(team) == expect == RobotGeometry(L=6.0, l=7.0, pods=(-5.5, 5.0, 3.0))
    assert geometry_of(json.dumps(team)) == expect
    assert geometry_of({"track_width": 14, "max_wheel_speed": 20}).max_wheel_speed == 20.0


@pytest.mark.parametrize(
    "value, wanted",
    [
        ({"Lx": 6}, "'Lx'"),
        ('{"Lx": 6}', "'Lx'"),
        ({"track_width": 14, "wheel_base": 12}, "'wheel_base'"),
        ({"track_width": 14, "L": 5}, "'L'"),
        ({"L": -1}, "RobotGeometry.L"),
        ('{"L": 6,', "not JSON"),
        ("[1, 2]", "cannot read it"),
        ("/no/such/robot.json", "cannot read it"),
    ],
)
def test_geometry_of_bad(value: object, wanted: str) -> None:
    with pytest.raises(ValueError, match=re.escape(wanted)):
        geometry_of(value)


def test_geometry_of_not_an_object(tmp_path: Path) -> None:
    f = tmp_path / "robot.json"
    f.write_text("[1, 2]")
    with pytest.raises(ValueError, match="JSON object"):
        geometry_of(str(f))


def test_groups_are_the_format_columns() -> None:
    grouped = {c for names in OPTIONAL_GROUPS.values() for c in names}
    assert grouped | {"t", "cam_time", *fmt.READINGS} == set(COLUMNS)
    assert len(COLUMNS) == len(set(COLUMNS))
