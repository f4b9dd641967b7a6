"""``ftc-gym tune``: the costs, the scaled configs, the config file, a tiny run."""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import sys
from pathlib import Path as FsPath

import pytest

from ftc_gym import cli
from ftc_gym.config import FilterConfig
from ftc_gym.estimation.consistency import Consistency, nees_band
from ftc_gym.experiments.tune import (
    OUTPUT_FILES,
    Evaluation,
    TuneSettings,
    load_filter_config,
    monte_carlo,
    nees_cost,
    nis_cost,
    scaled,
    tune,
)

pytest.importorskip("optuna")

TINY = {"robots": 3, "episode_time": 0.5}


def mis_scaled() -> FilterConfig:
    """The paper's filter with Q and R both 10x."""
    return scaled(FilterConfig(), {"q": 10.0, "r": 10.0})


def test_costs_on_known_inputs() -> None:
    assert nees_cost(6.0) == 0.0
    assert nees_cost(6.0 * math.e) == pytest.approx(1.0)
    assert nees_cost(6.0 / math.e**2) == pytest.approx(2.0)
    assert nis_cost(4.5, 4.5) == 0.0
    assert nis_cost(3.0, 3.0 * math.e) == pytest.approx(1.0)
    with pytest.raises(ValueError, match="anees must be in"):
        nees_cost(0.0)
    with pytest.raises(ValueError, match="dof must be in"):
        nis_cost(3.0, 0.0)


def test_evaluation_cost_of_each_kind() -> None:
    c = Consistency(10, 6.0 * math.e, (5.0, 7.0), False, 1.5, 3.0, (2.9, 3.1), False, 0.5, 0.95)
    ev = Evaluation(c, 3.0)
    assert ev.cost("nees") == pytest.approx(1.0)
    assert ev.cost("nis") == pytest.approx(math.log(2.0))
    assert ev.cost("nees+nis") == pytest.approx(1.0 + math.log(2.0))
    none = Evaluation(dataclasses.replace(c, anis=None, nis_dof=None), 3.0)
    with pytest.raises(ValueError, match="needs measurement updates"):
        none.cost("nis")


def test_scaled_multiplies_its_fields_and_keeps_the_rest() -> None:
    start = FilterConfig(jacobian_at="predicted", period=0.02, lookahead=10.0)
    out = scaled(start, {"q_position": 2.0, "q_velocity": 3.0, "r_camera": 0.5})
    assert out.position_var_rate == 2.0 * start.position_var_rate
    assert out.velocity_var == 3.0 * start.velocity_var
    assert out.camera_slope == 0.5 * start.camera_slope
    assert out.camera_floor == 0.5 * start.camera_floor
    assert out.encoder_slope == start.encoder_slope and out.encoder_floor == start.encoder_floor
    assert (out.jacobian_at, out.period, out.lookahead) == ("predicted", 0.02, 10.0)
    assert out.initial_variance == start.initial_variance


def test_load_filter_config_round_trip(tmp_path: FsPath) -> None:
    cfg = FilterConfig(position_var_rate=0.03, camera_gating="predicted", period=0.02)
    path = tmp_path / "f.json"
    path.write_text(json.dumps(dataclasses.asdict(cfg)))
    assert load_filter_config(path) == cfg


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("{not json", "is not JSON"),
        ("[1, 2]", "must hold a JSON object of FilterConfig's fields, got list"),
        ('{"velocity_vr": 1.0}', "did you mean 'velocity_var'"),
        ('{"velocity_var": -1.0}', "FilterConfig.velocity_var must be in"),
    ],
)
def test_a_bad_filter_config_file_is_named(tmp_path: FsPath, text: str, message: str) -> None:
    path = tmp_path / "bad.json"
    path.write_text(text)
    with pytest.raises(ValueError, match="filter config file") as exc:
        load_filter_config(path)
    assert message in str(exc.value) and str(path) in str(exc.value)


def test_a_missing_filter_config_file(tmp_path: FsPath) -> None:
    with pytest.raises(FileNotFoundError, match="does not exist"):
        load_filter_config(tmp_path / "none.json")


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"trials": 0}, "trials must be an integer >= 1"),
        ({"robots": 2.0}, "robots must be an integer >= 1"),
        ({"cost": "rmse"}, "cost must be one of"),
        ({"mode": "camera"}, "mode must be one of"),
        ({"cost": "nis", "mode": "model"}, "cost 'nis' needs a mode with updates"),
        ({"scales": ("q", "q_position")}, "both scale position_var_rate"),
        ({"scales": ("s",)}, "unknown scale 's'"),
        ({"scale_range": (2.0, 10.0)}, "scale_range[0] must be in (0, 1]"),
        ({"scale_range": 5}, "scale_range must be a pair"),
        ({"episode_time": 0.015}, "Timing.episode_time must be a whole multiple"),
    ],
)
def test_bad_settings_are_named(kwargs: dict, message: str) -> None:
    with pytest.raises(ValueError) as exc:
        TuneSettings(**kwargs)
    assert message in str(exc.value)


def test_a_scale_range_outside_the_config_is_refused_before_any_trial(tmp_path: FsPath) -> None:
    start = FilterConfig(encoder_slope=10.0)
    out = tmp_path / "out"
    with pytest.raises(ValueError, match="encoder_slope must be in") as exc:
        tune(out, TuneSettings(trials=1, **TINY), start=start, progress=False)
    assert "narrow the range" in str(exc.value)
    assert not out.exists()


def test_missing_optuna_says_how_to_install(
    tmp_path: FsPath, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setitem(sys.modules, "optuna", None)
    with pytest.raises(ImportError, match=r"pip install 'ftc_gym\[tune\]'"):
        tune(tmp_path / "out", TuneSettings(trials=1, **TINY), progress=False)
    assert not (tmp_path / "out").exists()


def test_monte_carlo_reads_each_modes_update_rows() -> None:
    odo = monte_carlo(FilterConfig(), mode="model+odometry", **TINY).consistency
    assert odo.nis_dof == 3.0  # the three encoder rows at every step
    cam = monte_carlo(FilterConfig(), **TINY).consistency
    assert 3.0 < cam.nis_dof <= 6.0  # plus the camera's rows on steps with a fix
    assert cam.runs == 3 and cam.nees_band == nees_band(3)
    assert 0.0 <= cam.step_fraction <= 1.0
    model = monte_carlo(FilterConfig(), mode="model", **TINY).consistency
    assert model.anis is None and model.anees > 0


def test_a_tiny_run_writes_its_files_and_keeps_the_best(tmp_path: FsPath) -> None:
    start = mis_scaled()
    out = tmp_path / "tuned"
    doc = tune(out, TuneSettings(trials=5, seed=3, **TINY), start=start, progress=False)
    assert sorted(p.name for p in out.iterdir()) == sorted(OUTPUT_FILES)
    rows = json.loads((out / "trials.json").read_text())["trials"]
    assert len(rows) == 5 and rows[0]["params"] == dict.fromkeys(doc["settings"]["scales"], 1.0)
    costs = [r["cost"] for r in rows]
    assert doc["best"]["cost"] == min(costs) <= costs[0]
    assert len(set(costs)) > 1  # the trials tried different filters
    tuned = load_filter_config(out / "filter_config.json")
    assert tuned == scaled(start, doc["best"]["params"])
    # the same robots in every trial: the tuned filter re-run gives the best trial's ANEES
    again = monte_carlo(tuned, seed=3, **TINY)
    assert again.consistency.anees == doc["best"]["anees"]
    assert (out / "cost.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    text = (out / "report.md").read_text()
    assert "|log(ANEES / 6)|" in text and f"{doc['best']['anees']:.3f}" in text


def parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="ftc-gym")
    cli.add_tune(p.add_subparsers(dest="command", required=True))
    return p


def test_cli_tune_from_a_start_file(tmp_path: FsPath, capsys: pytest.CaptureFixture[str]) -> None:
    start = tmp_path / "start.json"
    start.write_text(json.dumps(dataclasses.asdict(mis_scaled())))
    out = tmp_path / "out"
    argv = ["tune", "--out", str(out), "--trials", "2", "--robots", "2", "--episode-time"]
    args = parser().parse_args([*argv, "0.5", "--start", str(start), "--no-progress"])
    assert args.run(args) == 0
    assert "wrote" in capsys.readouterr().out
    doc = json.loads((out / "trials.json").read_text())
    assert doc["start"] == json.loads(start.read_text())


def test_cli_tune_refuses_a_bad_start_file(
    tmp_path: FsPath, capsys: pytest.CaptureFixture[str]
) -> None:
    start = tmp_path / "start.json"
    start.write_text("[]")
    args = parser().parse_args(["tune", "--out", str(tmp_path / "o"), "--start", str(start)])
    assert args.run(args) == 2
    err = capsys.readouterr().err
    assert "ftc-gym tune: error: filter config file" in err
    assert not (tmp_path / "o").exists()
