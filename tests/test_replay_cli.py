"""``ftc-gym record`` and ``ftc-gym replay``, run in-process through ``ftc_gym.cli.main``:
the folders they write, their errors (exit 2, the problem on stderr, no output left
behind) and the options that change a replay (``--estimator``, ``--filter-config``,
``--geometry``)."""

from __future__ import annotations

import csv
import json
import os
import shutil
from pathlib import Path

import numpy as np
import pytest

from ftc_gym.cli import main, parse_env_kwargs
from ftc_gym.estimation.metrics import METRIC_NAMES
from ftc_gym.replay.format import TRUTH, read_log, sidecar_path
from ftc_gym.replay.run import replay

SHORT = "timing.episode_time=2"
STATE = ("x", "y", "theta", "xdot", "ydot", "thetadot")
ESTIMATES_HEADER = ",".join(["t", *STATE, *(f"var_{s}" for s in STATE)])
PNG = b"\x89PNG\r\n\x1a\n"
PODS = [3.0, -2.5, 1.5]


def run(*argv: object) -> int:
    return main([str(a) for a in argv])


def estimates(folder: Path) -> np.ndarray:
    """estimates.csv's values (17 digits: the doubles themselves)."""
    with (folder / "estimates.csv").open(newline="") as f:
        rows = list(csv.reader(f))
    assert ",".join(rows[0]) == ESTIMATES_HEADER
    return np.array([[float(v) for v in r] for r in rows[1:]], dtype=np.float64)


def snapshot(folder: Path) -> dict[str, bytes]:
    return {p.name: p.read_bytes() for p in sorted(folder.iterdir())}


@pytest.fixture(scope="module")
def recording(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Two 2 s episodes (seeds 3 and 4) recorded by ``ftc-gym record``."""
    out = tmp_path_factory.mktemp("record") / "rec"
    rc = run("record", "--episodes", 2, "--seed", 3, "--out", out, "--no-progress", "--env", SHORT)
    assert rc == 0
    return out


@pytest.fixture
def log0(recording: Path, tmp_path: Path) -> Path:
    """A copy of episode 0 (log and sidecar) that a test may change."""
    dst = tmp_path / "logs"
    dst.mkdir()
    for name in ("episode_000.csv", "episode_000.json"):
        shutil.copy(recording / name, dst / name)
    return dst / "episode_000.csv"


# ----------------------------------------------------------------------------- record


def test_record_writes_the_episodes(recording: Path) -> None:
    names = ["episode_000.csv", "episode_000.json", "episode_001.csv", "episode_001.json"]
    assert sorted(os.listdir(recording)) == names
    logs = [read_log(recording / f"episode_{k:03d}.csv") for k in range(2)]
    for k, log in enumerate(logs):
        assert len(log) == 200  # 2 s at the 10 ms period
        assert np.allclose(log.t, 0.01 * np.arange(1, 201), rtol=0, atol=1e-12)
        assert log.truth is not None and log.wheels is not None
        assert np.any(log.camera_valid == 1)
        assert f"seed {3 + k}" in log.meta.source
        assert log.meta.period == 0.01 and log.meta.dt == 0.001
    assert not np.array_equal(logs[0].encoders, logs[1].encoders)  # seeds 3 and 4


def test_record_error_returns_2_and_leaves_nothing(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "rec"
    rc = run("record", "--out", out, "--no-progress", "--env", SHORT, "geometry.pods=[1,1.05,0]")
    assert rc == 2
    err = capsys.readouterr().err
    assert err.startswith("ftc-gym record: error:") and "pods" in err and "0.1 in" in err, err
    assert not out.exists()
    assert os.listdir(tmp_path) == []


# ----------------------------------------------------------------------------- replay


def test_replay_writes_its_folder(
    log0: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "rp"
    assert run("replay", log0, "--out", out) == 0
    assert "replayed 200 packets" in capsys.readouterr().out
    assert sorted(os.listdir(out)) == ["estimates.csv", "metrics.json", "replay.json", "replay.png"]
    lines = (out / "estimates.csv").read_text().splitlines()
    assert lines[0] == ESTIMATES_HEADER
    log = read_log(log0)
    got = estimates(out)
    assert got.shape == (len(log), 13)
    # the rows are the log's, the values the library's replay's, bit for bit
    res = replay(log)
    assert np.array_equal(got[:, 0], log.t)
    assert np.array_equal(got[:, 1:7], res.mean)
    assert np.array_equal(got[:, 7:], np.diagonal(res.covariance, axis1=1, axis2=2))
    metrics = json.loads((out / "metrics.json").read_text())
    assert list(metrics) == list(METRIC_NAMES)
    assert metrics == res.metrics
    assert metrics["steps"] == 200 and metrics["rmse_xy"] < 5.0
    summary = json.loads((out / "replay.json").read_text())
    assert summary["rows"] == 200 and summary["gaps"] == [] and summary["estimator"] == "ekf"
    assert summary["truth"] is True and summary["wheel_speeds"] is True
    assert summary["camera_fixes"] == int(log.camera_valid.sum())
    assert (out / "replay.png").read_bytes()[:8] == PNG


def test_replay_of_the_sidecar_is_the_online_filter(log0: Path, tmp_path: Path) -> None:
    """The recording's sidecar gives the online filter's world: its estimates, bit for bit."""
    from ftc_gym.agents.pure_pursuit import PurePursuit
    from ftc_gym.experiments.runner import make_env

    env = make_env("model+odometry+camera", parse_env_kwargs([SHORT], "--env"))
    pp = PurePursuit.for_env(env)
    obs, _ = env.reset(seed=3)
    online = []
    while True:
        obs, _, terminated, truncated, info = env.step(pp.predict(obs)[0])
        online.append(info["estimate"])
        if terminated or truncated:
            break
    env.close()
    assert run("replay", log0, "--out", tmp_path / "rp", "--no-figure") == 0
    assert np.array_equal(estimates(tmp_path / "rp")[:, 1:7], np.array(online))


def test_replay_estimator_and_filter_config(log0: Path, tmp_path: Path) -> None:
    assert run("replay", log0, "--out", tmp_path / "ekf", "--no-figure") == 0
    ekf = estimates(tmp_path / "ekf")
    assert run("replay", log0, "--out", tmp_path / "ukf", "--estimator", "ukf") == 0
    assert json.loads((tmp_path / "ukf" / "replay.json").read_text())["estimator"] == "ukf"
    ukf = estimates(tmp_path / "ukf")
    assert ukf.shape == ekf.shape and np.all(np.isfinite(ukf))
    assert not np.array_equal(ukf[:, 1:], ekf[:, 1:])
    assert np.array_equal(ukf[:, 1:7], replay(read_log(log0), "ukf").mean)
    out = tmp_path / "consistent"
    assert run("replay", log0, "--out", out, "--filter-config", "consistent", "--no-figure") == 0
    cons = estimates(out)
    assert not np.array_equal(cons[:, 7:], ekf[:, 7:])
    assert np.array_equal(cons[:, 1:7], replay(read_log(log0), filter_config="consistent").mean)


def test_replay_no_figure(log0: Path, tmp_path: Path) -> None:
    out = tmp_path / "rp"
    assert run("replay", log0, "--out", out, "--no-figure") == 0
    assert sorted(os.listdir(out)) == ["estimates.csv", "metrics.json", "replay.json"]


def drop_columns(src: Path, dst: Path, drop: tuple[str, ...]) -> None:
    with src.open(newline="") as f:
        rows = list(csv.reader(f))
    keep = [j for j, name in enumerate(rows[0]) if name not in drop]
    assert len(keep) == len(rows[0]) - len(drop)
    with dst.open("w", newline="") as f:
        csv.writer(f, lineterminator="\n").writerows([[r[j] for j in keep] for r in rows])


def test_replay_without_truth(log0: Path, tmp_path: Path) -> None:
    bare = tmp_path / "bare.csv"
    drop_columns(log0, bare, TRUTH)
    shutil.copy(sidecar_path(log0), sidecar_path(bare))
    assert run("replay", bare, "--out", tmp_path / "rp", "--no-figure") == 0
    assert sorted(os.listdir(tmp_path / "rp")) == ["estimates.csv", "replay.json"]
    summary = json.loads((tmp_path / "rp" / "replay.json").read_text())
    assert summary["truth"] is False and summary["rows"] == 200
    # the truth is only scored: the estimates are those of the full log
    assert run("replay", log0, "--out", tmp_path / "full", "--no-figure") == 0
    same = (tmp_path / "rp" / "estimates.csv").read_bytes()
    assert same == (tmp_path / "full" / "estimates.csv").read_bytes()


def test_replay_hand_written_log_reports_its_gap(tmp_path: Path) -> None:
    t = [0.01 * k for k in range(1, 31) if k != 12]  # the packet of 0.12 s is lost
    rows = [f"{v!r},1.0,1.0,0.5,7.0" for v in t]
    log = tmp_path / "hand.csv"
    log.write_text("t,enc_l,enc_r,enc_a,battery\n" + "\n".join(rows) + "\n")
    assert run("replay", log, "--out", tmp_path / "rp") == 0
    out = tmp_path / "rp"
    assert sorted(os.listdir(out)) == ["estimates.csv", "replay.json", "replay.png"]
    summary = json.loads((out / "replay.json").read_text())
    assert summary["rows"] == 29 and summary["truth"] is False
    assert summary["wheel_speeds"] is False and summary["unused_columns"] == ["battery"]
    assert [(g["row"], g["t"]) for g in summary["gaps"]] == [(12, t[11])]
    assert summary["gaps"][0]["dt"] == pytest.approx(0.02)
    got = estimates(out)
    assert got.shape == (29, 13) and np.array_equal(got[:, 0], t)
    assert got[-1, 1] > 0.1  # the encoders' forward speed moved it forward


# ----------------------------------------------------------------------------- errors


def bad_row_log(log0: Path, row: int, column: str, value: str) -> Path:
    with log0.open(newline="") as f:
        rows = list(csv.reader(f))
    rows[row][rows[0].index(column)] = value
    with log0.open("w", newline="") as f:
        csv.writer(f, lineterminator="\n").writerows(rows)
    return log0


def bad_sidecar(log0: Path) -> Path:
    sidecar_path(log0).write_text('{"perod": 1}')
    return log0


ERRORS = {
    "missing log": (lambda log, tmp: [tmp / "nope.csv"], ["nope.csv", "no such file"]),
    "bad row": (
        lambda log, tmp: [bad_row_log(log, 3, "enc_r", "abc")],
        ["row 3", "'enc_r'", "'abc'"],
    ),
    "bad cam_valid": (
        lambda log, tmp: [bad_row_log(log, 7, "cam_valid", "2")],
        ["row 7", "'cam_valid'", "0 or 1"],
    ),
    "bad geometry json": (lambda log, tmp: [log, "--geometry", '{"L": 6,'], ["geometry", "JSON"]),
    "bad geometry key": (lambda log, tmp: [log, "--geometry", '{"Lx": 6}'], ["'Lx'"]),
    "bad geometry value": (
        lambda log, tmp: [log, "--geometry", '{"pods": [1, 1, 0]}'],
        ["RobotGeometry.pods", "0.1 in"],
    ),
    "missing geometry file": (
        lambda log, tmp: [log, "--geometry", tmp / "robot.json"],
        ["robot.json", "cannot read"],
    ),
    "bad field": (lambda log, tmp: [log, "--field", "nowhere"], ["field", "'nowhere'"]),
    "bad filter config": (
        lambda log, tmp: [log, "--filter-config", "bogus"],
        ["filter_config", "'bogus'"],
    ),
    "bad sidecar": (
        lambda log, tmp: [bad_sidecar(log)],
        ["sidecar", "'perod'"],
    ),
}


@pytest.mark.parametrize("case", list(ERRORS))
def test_replay_error_returns_2_and_writes_nothing(
    log0: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str], case: str
) -> None:
    make_args, wanted = ERRORS[case]
    parent = tmp_path / "results"
    parent.mkdir()
    args = make_args(log0, tmp_path)
    capsys.readouterr()
    assert run("replay", *args, "--out", parent / "rp") == 2
    err = capsys.readouterr().err
    assert err.startswith("ftc-gym replay: error: "), err
    for part in wanted:
        assert part in err, f"{part!r} not in {err!r}"
    assert os.listdir(parent) == []  # no folder, no staging folder


@pytest.mark.parametrize("case", ["bad row", "bad geometry json", "bad field", "bad sidecar"])
def test_replay_error_leaves_an_existing_folder_unchanged(
    log0: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str], case: str
) -> None:
    out = tmp_path / "results" / "rp"
    out.mkdir(parents=True)
    (out / "keep.txt").write_text("notes")
    (out / "estimates.csv").write_text("t,x\n0.01,1\n")
    before = snapshot(out)
    args = ERRORS[case][0](log0, tmp_path)
    assert run("replay", *args, "--out", out) == 2
    assert snapshot(out) == before
    assert os.listdir(out.parent) == ["rp"]


def test_replay_failing_while_writing_leaves_the_folder_unchanged(
    log0: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    """The figure is written last, into the staging folder: its failure publishes nothing."""
    import ftc_gym.replay.figure as figure

    out = tmp_path / "results" / "rp"
    out.mkdir(parents=True)
    (out / "keep.txt").write_text("notes")
    (out / "estimates.csv").write_text("t,x\n0.01,1\n")
    before = snapshot(out)

    def broken(res: object, path: Path) -> None:
        path.write_bytes(b"half a png")
        raise ValueError("the figure broke")

    monkeypatch.setattr(figure, "fig_replay", broken)
    assert run("replay", log0, "--out", out) == 2
    assert "the figure broke" in capsys.readouterr().err
    assert snapshot(out) == before
    assert os.listdir(out.parent) == ["rp"]
    new = tmp_path / "results" / "new"
    assert run("replay", log0, "--out", new) == 2
    assert os.listdir(out.parent) == ["rp"]


def test_replay_out_is_a_file(
    log0: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    f = tmp_path / "taken"
    f.write_text("x")
    assert run("replay", log0, "--out", f) == 2
    assert "--out" in capsys.readouterr().err
    assert f.read_text() == "x"


def test_replay_missing_filter_config_file_returns_2(
    log0: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    rc = run("replay", log0, "--out", tmp_path / "rp", "--filter-config", tmp_path / "fc.json")
    assert rc == 2
    assert "fc.json" in capsys.readouterr().err
    assert not (tmp_path / "rp").exists()


# ----------------------------------------------------------------------------- re-runs


def test_replay_again_replaces_its_files_and_keeps_others(log0: Path, tmp_path: Path) -> None:
    out = tmp_path / "rp"
    out.mkdir()
    (out / "keep.txt").write_text("notes")
    (out / "other").mkdir()
    assert run("replay", log0, "--out", out) == 0
    first = (out / "estimates.csv").read_bytes()
    assert run("replay", log0, "--out", out, "--estimator", "ukf") == 0
    second = (out / "estimates.csv").read_bytes()
    assert second != first
    assert run("replay", log0, "--out", tmp_path / "fresh", "--estimator", "ukf") == 0
    assert second == (tmp_path / "fresh" / "estimates.csv").read_bytes()
    assert json.loads((out / "replay.json").read_text())["estimator"] == "ukf"
    assert (out / "keep.txt").read_text() == "notes" and (out / "other").is_dir()
    # a run without a figure or truth leaves none of the previous run's behind
    bare = tmp_path / "bare.csv"
    drop_columns(log0, bare, TRUTH)
    assert run("replay", bare, "--out", out, "--no-figure") == 0
    assert sorted(os.listdir(out)) == ["estimates.csv", "keep.txt", "other", "replay.json"]
    assert sorted(os.listdir(tmp_path)) == ["bare.csv", "fresh", "logs", "rp"]


# ----------------------------------------------------------------------------- geometry


def test_geometry_option_replaces_the_sidecar(tmp_path: Path) -> None:
    token = f"geometry.pods={json.dumps(PODS)}".replace(" ", "")
    assert parse_env_kwargs([token], "--env") == {"geometry": {"pods": PODS}}
    rec = tmp_path / "rec"
    args = ("record", "--seed", 5, "--out", rec, "--no-progress", "--env", token, SHORT)
    assert run(*args) == 0
    log = rec / "episode_000.csv"
    assert read_log(log).meta.geometry.pods == tuple(PODS)
    assert run("replay", log, "--out", tmp_path / "sidecar", "--no-figure") == 0
    with_sidecar = tmp_path / "sidecar" / "estimates.csv"
    sidecar_path(log).unlink()
    assert run("replay", log, "--out", tmp_path / "default", "--no-figure") == 0
    geometry = json.dumps({"pods": PODS})
    out = tmp_path / "given"
    assert run("replay", log, "--out", out, "--no-figure", "--geometry", geometry) == 0
    # the paper's pods read the readings wrong; the pods given read them as recorded
    assert not np.array_equal(estimates(tmp_path / "default"), estimates(tmp_path / "sidecar"))
    assert (out / "estimates.csv").read_bytes() == with_sidecar.read_bytes()
    assert np.array_equal(estimates(out), estimates(tmp_path / "sidecar"))
    summary = json.loads((out / "replay.json").read_text())
    assert summary["sidecar"]["geometry"]["pods"] == PODS
    # the same robot in the teams' terms (Road Runner's signs)
    team = json.dumps(
        {"track_width": 13, "wheelbase": 10, "par0_y": -3.0, "par1_y": 2.5, "perp_x": 1.5}
    )
    out = tmp_path / "team"
    assert run("replay", log, "--out", out, "--no-figure", "--geometry", team) == 0
    assert (out / "estimates.csv").read_bytes() == with_sidecar.read_bytes()


def _wpilog_entries(path: Path) -> dict[str, tuple[str, int]]:
    """Entry name -> (type, records) of a .wpilog, read back with DataLogReader."""
    from wpiutil.log import DataLogReader

    reader = DataLogReader(str(path))
    assert reader.isValid()
    starts: dict[int, tuple[str, str]] = {}
    counts: dict[int, int] = {}
    for rec in reader:
        if rec.isStart():
            d = rec.getStartData()
            starts[d.entry] = (d.name, d.type)
        elif not rec.isControl():
            counts[rec.getEntry()] = counts.get(rec.getEntry(), 0) + 1
    return {name: (kind, counts.get(e, 0)) for e, (name, kind) in starts.items()}


def test_replay_and_record_write_a_wpilog_read_back(log0: Path, tmp_path: Path) -> None:
    pytest.importorskip("wpiutil")
    out = tmp_path / "rp"
    assert run("replay", log0, "--out", out, "--wpilog", "--no-figure") == 0
    rows = len(read_log(log0))
    valid = int(read_log(log0).camera_valid.sum())
    entries = _wpilog_entries(out / "replay.wpilog")
    assert entries["/ftc_gym/Estimate"] == ("struct:Pose2d", rows)
    assert entries["/ftc_gym/Truth"] == ("struct:Pose2d", rows)
    assert entries["/ftc_gym/CameraFix"] == ("struct:Pose2d", valid)
    assert entries["/ftc_gym/Covariance"] == ("double[]", rows)
    assert "/.schema/struct:Pose2d" in entries
    rec = tmp_path / "rec"
    argv = ("record", "--out", rec, "--wpilog", "--no-progress", "--env", "timing.episode_time=1")
    assert run(*argv) == 0
    entries = _wpilog_entries(rec / "episode_000.wpilog")
    assert entries["/ftc_gym/Estimate"] == ("struct:Pose2d", len(read_log(rec / "episode_000.csv")))
