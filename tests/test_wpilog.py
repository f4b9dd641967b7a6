"""ftc_gym.replay.wpilog: a localization run written as a .wpilog and read back with
wpiutil's DataLogReader (entry names and types, the Pose2d struct schema AdvantageScope
decodes with, record counts, µs timestamps, values), its input checks and atomic write."""

from __future__ import annotations

import json
import math
import struct
import subprocess
import sys
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pytest

wpilog_log = pytest.importorskip("wpiutil.log")
pytest.importorskip("wpimath.geometry")

from ftc_gym.replay import wpilog  # noqa: E402 - after the skips
from ftc_gym.replay.wpilog import wpilog_available, write_wpilog  # noqa: E402

M = 0.0254  # metres per inch
T = 50
P = "/ftc_gym"
POSES = ("Estimate", "Truth", "CameraFix", "Reference")


@dataclass
class Entry:
    """One entry read back: its type, metadata and (timestamp µs, payload bytes) records."""

    type: str
    metadata: str
    records: list[tuple[int, bytes]] = field(default_factory=list)

    @property
    def times(self) -> list[int]:
        return [ts for ts, _ in self.records]

    def doubles(self) -> np.ndarray:
        """The payloads as little-endian doubles, one row per record."""
        return np.array([struct.unpack(f"<{len(b) // 8}d", b) for _, b in self.records])


def read_log(path: Path) -> dict[str, Entry]:
    """Every entry of the data log at ``path`` by name (schema entries included)."""
    reader = wpilog_log.DataLogReader(str(path))
    assert reader.isValid()
    by_id: dict[int, Entry] = {}
    entries: dict[str, Entry] = {}
    for record in reader:
        if record.isStart():
            start = record.getStartData()
            entries[start.name] = by_id[start.entry] = Entry(start.type, start.metadata)
        elif not record.isControl():
            by_id[record.getEntry()].records.append((record.getTimestamp(), record.getRaw()))
    return entries


def circle_run() -> dict[str, np.ndarray]:
    """T rows of a robot driving a circle (radius 30 in about (10, -5) in, 0.8 rad/s) from
    t = 0.5 s; the estimate is the truth plus offsets (heading off by 2 pi + small on some
    rows, so the error must wrap); the camera reads every 5th row (NaN between); the
    reference has whole and partial NaN rows."""
    t = 0.5 + 0.02 * np.arange(T)
    w, r = 0.8, 30.0
    truth = np.column_stack(
        [
            10 + r * np.cos(w * t),
            -5 + r * np.sin(w * t),
            w * t + math.pi / 2,  # tangent heading, unwrapped (goes past pi)
            np.full(T, r * w),  # body frame: forward
            np.zeros(T),
            np.full(T, w),
        ]
    )
    rng = np.random.default_rng(7)
    estimate = truth + rng.normal(0, [0.5, 0.5, 0.02, 1.0, 1.0, 0.05], (T, 6))
    estimate[::7, 2] += 2 * math.pi  # same heading, one turn on
    cov = np.column_stack([np.linspace(0.5, 4.0, T) * (k + 1) for k in range(6)])
    valid = np.arange(T) % 5 == 0
    camera = np.where(valid[:, None], truth[:, :3] + rng.normal(0, 1.0, (T, 3)), np.nan)
    reference = truth[:, :3] + 0.3
    reference[[3, 10, 11, 12, 13, 14]] = np.nan
    reference[20, 2] = np.nan  # a partial NaN row is skipped too
    return {
        "t": t,
        "estimate": estimate,
        "covariance_diag": cov,
        "truth": truth,
        "camera": camera,
        "camera_valid": valid,
        "reference": reference,
    }


def us(t: np.ndarray) -> list[int]:
    return [int(round(v * 1e6)) for v in t]


def write(path: Path, run: dict, **kwargs) -> dict[str, int]:
    run = {**run, **kwargs}
    return write_wpilog(
        path,
        run.pop("t"),
        run.pop("estimate"),
        run.pop("covariance_diag"),
        **run,
    )


@pytest.fixture()
def run() -> dict[str, np.ndarray]:
    return circle_run()


@pytest.fixture()
def log(tmp_path: Path, run: dict) -> tuple[dict[str, int], dict[str, Entry]]:
    """The circle run written with metadata: what write_wpilog returned, and what reads back."""
    path = tmp_path / "run.wpilog"
    counts = write(path, run, metadata={"estimator": "ekf", "seed": "7"})
    return counts, read_log(path)


def test_available() -> None:
    assert wpilog_available()


def test_entries_and_types(log: tuple) -> None:
    counts, entries = log
    types = {
        **{f"{P}/{k}": "struct:Pose2d" for k in POSES},
        f"{P}/EstimateVelocity": "double[]",
        f"{P}/Covariance": "double[]",
        f"{P}/PositionSigma": "double",
        f"{P}/Error": "double[]",
        f"{P}/meta/estimator": "string",
        f"{P}/meta/seed": "string",
    }
    data = {name: e.type for name, e in entries.items() if not name.startswith("/.schema/")}
    assert data == types
    assert set(counts) == set(types)
    assert counts == {name: len(entries[name].records) for name in types}


def test_pose2d_schema_published(log: tuple) -> None:
    """AdvantageScope decodes struct:Pose2d from the schemas in the log (nested included)."""
    _, entries = log
    schemas = {
        "struct:Pose2d": b"Translation2d translation;Rotation2d rotation",
        "struct:Translation2d": b"double x;double y",
        "struct:Rotation2d": b"double value",
    }
    for type_string, schema in schemas.items():
        entry = entries[f"/.schema/{type_string}"]
        assert entry.type == "structschema"
        assert [b for _, b in entry.records] == [schema]


def test_counts_and_timestamps(log: tuple, run: dict) -> None:
    counts, entries = log
    t = run["t"]
    every = us(t)
    for name in ("Estimate", "Truth", "EstimateVelocity", "Covariance", "PositionSigma", "Error"):
        assert entries[f"{P}/{name}"].times == every, name
    valid = run["camera_valid"]
    assert entries[f"{P}/CameraFix"].times == us(t[valid])
    assert counts[f"{P}/CameraFix"] == int(valid.sum()) == 10
    finite = np.isfinite(run["reference"]).all(axis=1)
    assert entries[f"{P}/Reference"].times == us(t[finite])
    assert counts[f"{P}/Reference"] == T - 7
    for key in ("estimator", "seed"):
        assert entries[f"{P}/meta/{key}"].times == [every[0]]


def test_poses_in_metres(log: tuple, run: dict) -> None:
    """Pose2d = Translation2d(x, y) + Rotation2d(value): 3 little-endian doubles (m, m, rad)."""
    _, entries = log
    valid = run["camera_valid"]
    finite = np.isfinite(run["reference"]).all(axis=1)
    expected = {
        "Estimate": run["estimate"][:, :3],
        "Truth": run["truth"][:, :3],
        "CameraFix": run["camera"][valid],
        "Reference": run["reference"][finite],
    }
    for name, pose in expected.items():
        got = entries[f"{P}/{name}"].doubles()
        assert got.shape == (len(pose), 3), name
        np.testing.assert_allclose(got[:, :2], pose[:, :2] * M, rtol=1e-14, err_msg=name)
        np.testing.assert_array_equal(got[:, 2], pose[:, 2], err_msg=name)  # rad, as given


def test_pose_records_unpack_with_wpimath(log: tuple, run: dict) -> None:
    from wpimath.geometry import Pose2d
    from wpiutil import wpistruct

    _, entries = log
    ts, raw = entries[f"{P}/Estimate"].records[3]
    pose = wpistruct.unpack(Pose2d, raw)
    x, y, theta = run["estimate"][3, :3]
    assert (pose.X(), pose.Y(), pose.rotation().radians()) == pytest.approx((x * M, y * M, theta))
    assert ts == us(run["t"])[3]


def test_double_entries(log: tuple, run: dict) -> None:
    _, entries = log
    est, cov, truth = run["estimate"], run["covariance_diag"], run["truth"]
    np.testing.assert_array_equal(entries[f"{P}/EstimateVelocity"].doubles(), est[:, 3:6])
    np.testing.assert_array_equal(entries[f"{P}/Covariance"].doubles(), cov)
    sigma = entries[f"{P}/PositionSigma"].doubles()[:, 0]
    np.testing.assert_allclose(sigma, np.sqrt(cov[:, 0] + cov[:, 1]), rtol=1e-15)
    error = entries[f"{P}/Error"].doubles()
    np.testing.assert_allclose(error[:, :2], est[:, :2] - truth[:, :2], rtol=1e-15)
    dtheta = est[:, 2] - truth[:, 2]
    wrapped = np.arctan2(np.sin(dtheta), np.cos(dtheta))
    np.testing.assert_allclose(error[:, 2], wrapped, atol=1e-12)
    assert np.all(np.abs(error[:, 2]) < 0.2)  # the rows a turn on wrapped back
    assert np.abs(dtheta).max() > 6  # (which they needed)


def test_metadata(log: tuple) -> None:
    _, entries = log
    assert [b for _, b in entries[f"{P}/meta/estimator"].records] == [b"ekf"]
    assert [b for _, b in entries[f"{P}/meta/seed"].records] == [b"7"]
    units = json.loads(entries[f"{P}/PositionSigma"].metadata)
    assert units["units"] == "in"
    assert len(json.loads(entries[f"{P}/Covariance"].metadata)["fields"]) == 6


def test_optional_entries_absent(tmp_path: Path, run: dict) -> None:
    path = tmp_path / "bare.wpilog"
    counts = write_wpilog(path, run["t"], run["estimate"], run["covariance_diag"], prefix="/r7/")
    names = {n for n in read_log(path) if not n.startswith("/.schema/")}
    expected = {"/r7/Estimate", "/r7/EstimateVelocity", "/r7/Covariance", "/r7/PositionSigma"}
    assert names == set(counts) == expected
    assert counts["/r7/Estimate"] == T


def test_camera_valid_not_finiteness(tmp_path: Path, run: dict) -> None:
    """A finite camera row is written only when camera_valid says it is a reading."""
    path = tmp_path / "cam.wpilog"
    camera = run["truth"][:, :3].copy()  # finite everywhere
    valid = np.zeros(T, dtype=bool)
    valid[[2, 30, 31]] = True
    counts = write(path, run, camera=camera, camera_valid=valid)
    entry = read_log(path)[f"{P}/CameraFix"]
    assert counts[f"{P}/CameraFix"] == 3
    assert entry.times == us(run["t"][[2, 30, 31]])
    np.testing.assert_allclose(entry.doubles()[:, 0], camera[[2, 30, 31], 0] * M, rtol=1e-14)


def test_zero_time_written_as_one_microsecond(tmp_path: Path, run: dict) -> None:
    """DataLog reads a 0 timestamp as "now" (wall clock): t = 0 is written at 1 µs."""
    path = tmp_path / "zero.wpilog"
    t = run["t"] - run["t"][0]
    write(path, run, t=t)
    times = read_log(path)[f"{P}/Estimate"].times
    assert times == [1] + us(t)[1:]


def test_pose_fallback_matches(tmp_path: Path, run: dict, monkeypatch) -> None:
    """The RawLogEntry path (robotpy-wpiutil 2026.2.2's StructLogEntry raises) writes what
    the StructLogEntry path does: the same entries, types, schemas and records."""
    write(tmp_path / "a.wpilog", run)

    def broken(*args, **kwargs):
        raise ValueError("Object is closed")

    monkeypatch.setattr(wpilog_log, "StructLogEntry", broken)
    write(tmp_path / "b.wpilog", run)
    a, b = read_log(tmp_path / "a.wpilog"), read_log(tmp_path / "b.wpilog")
    assert a.keys() == b.keys()
    for name in a:
        assert (a[name].type, a[name].records) == (b[name].type, b[name].records), name


def test_long_run_does_not_hang(tmp_path: Path) -> None:
    """Over 1 MiB of records: DataLogWriter deadlocks if its buffer fills (hence a subprocess
    with a timeout), so the writer must flush as it goes."""
    path = tmp_path / "long.wpilog"
    code = (
        "import numpy as np; from ftc_gym.replay.wpilog import write_wpilog; n = 20000; "
        "t = np.arange(n) * 0.005; e = np.ones((n, 6)); "
        f"c = write_wpilog({str(path)!r}, t, e, e, truth=e, reference=e[:, :3]); "
        "print(c['/ftc_gym/Estimate'])"
    )
    root = Path(__file__).resolve().parents[1]
    done = subprocess.run(
        [sys.executable, "-c", code], cwd=root, capture_output=True, text=True, timeout=60
    )
    assert done.returncode == 0, done.stderr
    assert done.stdout.split() == ["20000"]
    assert path.stat().st_size > 2**21
    assert len(read_log(path)["/ftc_gym/Reference"].records) == 20000


@pytest.mark.parametrize(
    ("param", "bad", "expected"),
    [
        ("estimate", np.zeros((T, 5)), (T, 6)),
        ("estimate", np.zeros((T - 1, 6)), (T, 6)),
        ("covariance_diag", np.zeros(T), (T, 6)),
        ("truth", np.zeros((T, 3)), (T, 6)),
        ("camera", np.zeros((T, 6)), (T, 3)),
        ("camera_valid", np.ones((T, 1), dtype=bool), (T,)),
        ("reference", np.zeros((T + 1, 3)), (T, 3)),
    ],
)
def test_bad_shape_names_parameter(tmp_path: Path, run: dict, param, bad, expected) -> None:
    path = tmp_path / "bad.wpilog"
    with pytest.raises(ValueError) as err:
        write(path, run, **{param: bad})
    message = str(err.value)
    assert message.startswith(f"{param} must have shape {expected}")
    assert f"got {bad.shape}" in message
    assert list(tmp_path.iterdir()) == []


def test_bad_t_shape(tmp_path: Path, run: dict) -> None:
    with pytest.raises(ValueError, match=r"^t must have shape \(T,\).*got \(50, 1\)"):
        write(tmp_path / "x.wpilog", run, t=run["t"][:, None])


@pytest.mark.parametrize(
    ("row", "value", "message"),
    [
        (17, lambda t: t[16], r"strictly increasing: t\[17\] = .* not after t\[16\]"),
        (30, lambda t: 0.0, r"strictly increasing: t\[30\] = 0.0 s"),
        (4, lambda t: np.nan, r"^t\[4\] is not finite"),
        (0, lambda t: -0.25, r"^t\[0\] = -0.25 s is negative"),
        (9, lambda t: t[8] + 1e-7, r"t\[8\] = .* and t\[9\] = .* same microsecond"),
    ],
)
def test_bad_time_names_row(tmp_path: Path, run: dict, row, value, message) -> None:
    t = run["t"].copy()
    t[row] = value(t)
    with pytest.raises(ValueError, match=message):
        write(tmp_path / "x.wpilog", run, t=t)
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize(
    ("param", "row", "col", "message"),
    [
        ("estimate", 23, 4, r"^estimate\[23\] is not finite"),
        ("truth", 5, 0, r"^truth\[5\] is not finite"),
        ("covariance_diag", 40, 2, r"^covariance_diag\[40\] is not finite"),
    ],
)
def test_non_finite_names_row(tmp_path: Path, run: dict, param, row, col, message) -> None:
    bad = run[param].copy()
    bad[row, col] = np.inf if col % 2 else np.nan
    with pytest.raises(ValueError, match=message):
        write(tmp_path / "x.wpilog", run, **{param: bad})


def test_other_input_errors(tmp_path: Path, run: dict) -> None:
    path = tmp_path / "x.wpilog"
    cov = run["covariance_diag"].copy()
    cov[12, 1] = -1.0
    with pytest.raises(ValueError, match=r"^covariance_diag\[12\] has a negative variance"):
        write(path, run, covariance_diag=cov)
    camera = run["camera"].copy()
    camera[10, 1] = np.nan  # row 10 is valid
    with pytest.raises(ValueError, match=r"^camera\[10\] is marked valid but not finite"):
        write(path, run, camera=camera)
    with pytest.raises(ValueError, match="camera_valid is given without camera"):
        write(path, run, camera=None)
    with pytest.raises(ValueError, match="camera_valid must be bool"):
        write(path, run, camera_valid=np.full(T, 2))
    with pytest.raises(TypeError, match=r"metadata\['seed'\] must be a str"):
        write(path, run, metadata={"seed": 7})
    with pytest.raises(FileNotFoundError, match="no directory"):
        write(tmp_path / "missing" / "x.wpilog", run)
    assert list(tmp_path.iterdir()) == []


def test_error_leaves_existing_file_unchanged(tmp_path: Path, run: dict) -> None:
    path = tmp_path / "run.wpilog"
    write(path, run)
    before = path.read_bytes()
    t = run["t"].copy()
    t[5] = t[4]
    with pytest.raises(ValueError, match=r"t\[5\]"):
        write(path, run, t=t, metadata={"a": "b"})
    assert path.read_bytes() == before
    assert list(tmp_path.iterdir()) == [path]


def test_error_while_writing_removes_temporary(tmp_path: Path, run: dict, monkeypatch) -> None:
    """A failure after the temporary file exists: it is removed, the old file is kept."""
    path = tmp_path / "run.wpilog"
    path.write_bytes(b"previous")
    seen: list[list[Path]] = []
    channel = wpilog._double_channel

    def failing(*args, **kwargs):
        if args[3] == "Covariance":
            seen.append(sorted(tmp_path.iterdir()))
            raise RuntimeError("disk on fire")
        return channel(*args, **kwargs)

    monkeypatch.setattr(wpilog, "_double_channel", failing)
    with pytest.raises(RuntimeError, match="disk on fire"):
        write(path, run)
    assert len(seen) == 1 and len(seen[0]) == 2  # the temporary was beside path
    tmp = next(p for p in seen[0] if p != path)
    assert tmp.name.startswith(".run.wpilog.") and tmp.suffix == ".tmp"
    assert sorted(tmp_path.iterdir()) == [path]
    assert path.read_bytes() == b"previous"


def test_replaces_existing_file(tmp_path: Path, run: dict) -> None:
    path = tmp_path / "run.wpilog"
    path.write_bytes(b"previous")
    write(path, run)
    assert f"{P}/Estimate" in read_log(path)
    assert sorted(tmp_path.iterdir()) == [path]


def test_missing_wpiutil(tmp_path: Path, run: dict, monkeypatch) -> None:
    for name in ("wpiutil", "wpiutil.log", "wpiutil.wpistruct"):
        monkeypatch.setitem(sys.modules, name, None)  # import raises ImportError
    assert not wpilog_available()
    with pytest.raises(ImportError, match=r"pip install robotpy-wpiutil robotpy-wpimath"):
        write(tmp_path / "x.wpilog", run)
    assert list(tmp_path.iterdir()) == []


def test_missing_wpimath(monkeypatch) -> None:
    monkeypatch.setitem(sys.modules, "wpimath.geometry", None)
    assert not wpilog_available()
