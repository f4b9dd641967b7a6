"""``ftc-gym camera-study`` (ftc_gym.experiments.camera_study): its sweeps, on the same
seeded trials throughout, its report and figures, and the command line."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from ftc_gym.cli import main
from ftc_gym.experiments.camera_study import OUTPUT_FILES, camera_study, sweeps


@pytest.fixture(scope="module")
def study(tmp_path_factory: pytest.TempPathFactory) -> dict:
    out = tmp_path_factory.mktemp("study") / "cs"
    return camera_study(out=out, trials=3, seed=5, paths=("decode",), progress=False)


def cell(res: dict, sweep: str, value: object, variant: str) -> dict:
    (row,) = [
        r
        for r in res["rows"]
        if r["sweep"] == sweep and r["value"] == value and r["variant"] == variant
    ]
    return row


def test_the_same_camera_in_two_sweeps_is_the_same_run(study: dict) -> None:
    """30 Hz with no latency, no outliers, naive or compensated, gate off: one world, one
    set of seeded trials, so one number."""
    ref = cell(study, "rate", 30, "EKF")["rmse_xy"]
    assert cell(study, "latency", 0, "naive")["rmse_xy"] == ref
    assert cell(study, "latency", 0, "compensated")["rmse_xy"] == ref
    assert cell(study, "outliers", 0.0, "no gate")["rmse_xy"] == ref


def test_the_study_says_what_today_s_camera_does(study: dict) -> None:
    late = cell(study, "latency", 150, "naive")
    comp = cell(study, "latency", 150, "compensated")
    assert late["late_fixes"] == 0 and comp["late_fixes"] > 100
    assert comp["rmse_xy"]["mean"] < late["rmse_xy"]["mean"]
    wild, gated = (
        cell(study, "outliers", 0.2, "no gate"),
        cell(study, "outliers", 0.2, "gate 0.999"),
    )
    assert gated["gated_fixes"] > 50 and gated["rmse_xy"]["mean"] < wild["rmse_xy"]["mean"]
    assert len(study["rows"]) == len(sweeps())


def test_it_writes_the_report_the_results_and_the_figures(study: dict) -> None:
    out = Path(study["out"])
    for name in OUTPUT_FILES:
        assert (out / name).is_file() and (out / name).stat().st_size > 0, name
    report = (out / "report.md").read_text()
    for head in (
        "## Path `decode`",
        "| latency | naive | compensated |",
        "| 150 ms |",
        "| outlier rate | no gate | gate 0.999 |",
        "| `limelight3a` |",
    ):
        assert head in report, head
    saved = json.loads((out / "results.json").read_text())
    assert saved["rows"][0]["rmse_xy"] == study["rows"][0]["rmse_xy"]


def test_bad_arguments_are_refused(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match=r"trials must be an int >= 2"):
        camera_study(out=tmp_path / "x", trials=1)
    with pytest.raises(ValueError, match=r"paths must be among \('accuracy', 'decode'\)"):
        camera_study(out=tmp_path / "x", trials=2, paths=("cycle",))


def test_the_command_line(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "cs"
    argv = ["camera-study", "--out", str(out), "--trials", "2", "--paths", "decode"]
    assert main([*argv, "--no-figures", "--no-progress"]) == 0
    assert (out / "report.md").is_file() and not (out / "latency.png").exists()
    assert "report.md" in capsys.readouterr().out
    assert main(["camera-study", "--out", str(out), "--paths", "cycle", "--no-progress"]) != 0
    assert "paths must be among" in capsys.readouterr().err
