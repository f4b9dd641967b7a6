"""``ftc-gym compare-estimators`` (ftc_gym.experiments.compare): same seeds for every
row, the truth identical across rows with the controller on the truth, the files."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from ftc_gym.cli import main
from ftc_gym.config import FilterConfig
from ftc_gym.experiments.compare import (
    ESTIMATORS,
    check_estimators,
    compare_estimators,
    truth_identical,
)

SMALL = {"trials": 2, "episode_time": 0.5, "progress": False}


@pytest.fixture(scope="module")
def small_run(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict]:
    out = tmp_path_factory.mktemp("cmp") / "out"
    res = compare_estimators(
        out,
        estimators="ekf,filterpy-ekf,filterpy-ukf,wpilib-mecanum",
        modes="model+odometry,model+odometry+camera",
        **SMALL,
    )
    return out, res


def test_a_small_run_writes_the_files(small_run: tuple[Path, dict]) -> None:
    out, res = small_run
    assert sorted(p.name for p in out.iterdir()) == ["error_bounds.png", "results.json", "table.md"]
    saved = json.loads((out / "results.json").read_text())
    assert len(saved["rows"]) == 2 * 2 * 4  # tables x modes x estimators
    text = (out / "table.md").read_text()
    for name in ("ekf", "filterpy-ekf", "filterpy-ukf", "wpilib-mecanum"):
        assert f"| model+odometry+camera | {name} |" in text
    assert "n/a (nominal covariance)" in text  # WPILib's ANEES is not reported as estimated
    band = saved["rows"][0]["anees_band"]
    assert band[0] < 6.0 < band[1]
    assert (out / "error_bounds.png").stat().st_size > 10_000


def test_table_a_drives_every_estimator_on_the_same_truth(small_run: tuple[Path, dict]) -> None:
    _, res = small_run
    assert res["truth_identical"] == {"model+odometry": True, "model+odometry+camera": True}
    rows = {(r["table"], r["mode"], r["estimator"]): r for r in res["rows"]}
    a = [r["truth_digests"] for (t, m, _), r in rows.items() if t == "A" and m.endswith("camera")]
    assert all(d == a[0] for d in a) and len(set(a[0])) == 2  # two seeds, two paths
    # the filterpy EKF is the paper's EKF: same numbers; on its estimate (table B) WPILib
    # drives elsewhere, so the digest sees a different path
    key = ("A", "model+odometry+camera")
    ekf, fp = rows[(*key, "ekf")], rows[(*key, "filterpy-ekf")]
    assert fp["rmse_xy"]["mean"] == pytest.approx(ekf["rmse_xy"]["mean"], rel=1e-6)
    b = ("B", "model+odometry+camera")
    assert rows[(*b, "wpilib-mecanum")]["truth_digests"] != rows[(*b, "ekf")]["truth_digests"]
    changed = [
        dict(r, truth_digests=r["truth_digests"][::-1]) if i == 1 else r
        for i, r in enumerate(res["rows"])
    ]
    assert not all(truth_identical(changed).values())


def test_bad_estimator_names_list_the_accepted() -> None:
    with pytest.raises(ValueError, match="--estimators .*ekf, ukf, pf, filterpy-ukf") as e:
        check_estimators("ekf,kalman")
    assert "'kalman' not accepted" in str(e.value)
    rows = check_estimators(["ekf", "wpilib-mecanum", "ukf:consistent"])
    assert [r.label for r in rows] == ["ekf", "wpilib-mecanum", "ukf:consistent"]
    assert [r.name for r in rows] == ["ekf", "wpilib-mecanum", "ukf"]
    assert rows[0].filter_config == FilterConfig()
    assert rows[2].filter_config == FilterConfig(prediction="substep")
    assert check_estimators(rows) == rows  # checked rows pass as they are
    assert set(ESTIMATORS) >= {"ekf", "ukf", "pf", "filterpy-ukf", "filterpy-ekf"}
    with pytest.raises(ValueError, match="'ekf:nope'.*neither a preset"):
        check_estimators("ekf:nope")
    with pytest.raises(ValueError, match="the peers run the paper's prediction"):
        check_estimators("filterpy-ekf:consistent")


def test_the_cli_refuses_a_bad_name_before_any_work(tmp_path: Path, capsys) -> None:
    rc = main(["compare-estimators", "--out", str(tmp_path / "o"), "--estimators", "ekf,nope"])
    err = capsys.readouterr().err
    assert rc == 2 and "ftc-gym compare-estimators: error: --estimators" in err
    assert "filterpy-ekf" in err and not (tmp_path / "o").exists()
    afile = tmp_path / "afile"
    afile.write_text("x")
    assert main(["compare-estimators", "--out", str(afile), "--no-progress"]) == 2
    assert "is a file, not a folder" in capsys.readouterr().err


def test_the_command_runs_from_its_arguments(tmp_path: Path) -> None:
    out = tmp_path / "cmp"
    argv = ["compare-estimators", "--out", str(out), "--trials", "2", "--estimators"]
    argv += ["ekf,ukf:consistent", "--modes", "model+odometry", "--no-figures", "--no-progress"]
    assert main(argv) == 0
    table = (out / "table.md").read_text()
    assert "ukf:consistent" in table and "ekf" in table
