"""The experiments layer: Monte Carlo runner, ``reproduce`` and the ``ftc-gym`` CLI."""

from __future__ import annotations

import csv
import json
import math
import shutil
from pathlib import Path

import gymnasium
import numpy as np
import pytest
from conftest import bad_out, listing

import ftc_gym  # noqa: F401  (registers FTCMecanum-v0)
from ftc_gym.cli import main
from ftc_gym.estimation.modes import MODES
from ftc_gym.experiments.reproduce import SUMMARY_METRICS, filter_periods, reproduce
from ftc_gym.experiments.runner import Trial, run_trials

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


def localization_metric_names() -> set[str]:
    """The metric names of ``info["localization"]`` at the end of an episode."""
    env = gymnasium.make("FTCMecanum-v0")
    env.reset(seed=0)
    while True:
        _, _, term, trunc, info = env.step(np.zeros(4, dtype=np.float32))
        if term or trunc:
            return set(info["localization"])


def test_run_trials_independent_of_workers() -> None:
    trials = [Trial(mode, 10 + i) for i, mode in enumerate([*MODES, *MODES[:2]])]
    one = run_trials(trials, workers=1)
    two = run_trials(trials, workers=2)
    assert len(one) == len(two) == 6
    for a, b, t in zip(one, two, trials, strict=True):
        assert a.keys() == b.keys()
        assert (a["mode"], a["seed"]) == (t.mode, t.seed)
        for k in a:  # exactly equal, floats included
            assert a[k] == b[k] or (
                isinstance(a[k], float) and math.isnan(a[k]) and math.isnan(b[k])
            ), k
    with pytest.raises(ValueError, match="workers"):
        run_trials(trials, workers=0)


@pytest.fixture(scope="module")
def reproduced(tmp_path_factory: pytest.TempPathFactory):  # noqa: ANN201
    out = tmp_path_factory.mktemp("reproduce")
    res = reproduce(out=out, trials=6, figures_on=False, progress=False, ablation=False)
    return out, res


def test_reproduce_files_and_layout(reproduced) -> None:  # noqa: ANN001
    out, res = reproduced
    summary = json.loads((out / "summary.json").read_text())
    assert list(summary) == [*MODES, "run"]
    run = summary.pop("run")
    assert run["estimator"] == "ekf" and run["filter_config"]["prediction"] == "paper"
    names = localization_metric_names()
    for mode in MODES:
        assert set(summary[mode]) == set(SUMMARY_METRICS)
        assert set(summary[mode]) <= names
        for metric, stats in summary[mode].items():
            assert set(stats) == {"mean", "sem"}, metric
            assert all(isinstance(v, float) and math.isfinite(v) for v in stats.values())
    assert summary == res["summary"]
    with open(out / "trials.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    assert len(rows) == 4 * 6
    assert all(r["experiment"] == "accuracy" for r in rows)
    for mode in MODES:
        assert sorted(int(r["seed"]) for r in rows if r["mode"] == mode) == list(range(6))
    report = (out / "report.md").read_text()
    assert "Localization without camera" in report and "Localization with camera" in report
    for paper_value in ("2.2432", "2.9770", "2.8704", "0.6692", "1.2140", "6.4336", "0.0956"):
        assert paper_value in report
    assert not list(out.glob("*.png"))  # figures off


def test_reproduce_qualitative_results(reproduced) -> None:  # noqa: ANN001
    """The paper's qualitative findings hold with 6 trials (fixed seeds 0-5)."""
    summary = json.loads((reproduced[0] / "summary.json").read_text())

    def mean(mode: str, metric: str) -> float:
        return summary[mode][metric]["mean"]

    # fusing model and odometry beats either alone on every velocity (measured, 6 trials:
    # xdot 0.364 vs 0.667 / 0.467, ydot 0.316 vs 0.669 / 0.416, thetadot 0.203 vs 0.676 /
    # 0.233)
    for v in ("rmse_xdot", "rmse_ydot", "rmse_thetadot"):
        assert mean("model+odometry", v) < mean("model", v), v
        assert mean("model+odometry", v) < mean("odometry", v), v
    # the camera bounds the position error (measured 3.89x with these 6 trials; bound 3.5x)
    assert mean("model+odometry", "rmse_xy") >= 3.5 * mean("model+odometry+camera", "rmse_xy")
    assert mean("model+odometry+camera", "camera_fixes") > 0
    assert all(mean(m, "camera_fixes") == 0 for m in MODES if "camera" not in m)


@pytest.fixture(scope="module")
def quick_figures(tmp_path_factory: pytest.TempPathFactory):  # noqa: ANN201
    out = tmp_path_factory.mktemp("quick") / "res"
    return out, reproduce(out=out, quick=True, figures_on=True, progress=False)


def test_reproduce_quick_with_figures(quick_figures) -> None:  # noqa: ANN001
    tmp_path, res = quick_figures
    report = (tmp_path / "report.md").read_text()
    pngs = sorted(tmp_path.glob("*.png"))
    assert len(pngs) == 5
    for f in pngs:
        data = f.read_bytes()
        assert data[:8] == PNG_MAGIC and data[12:16] == b"IHDR", f.name
        width, height = int.from_bytes(data[16:20], "big"), int.from_bytes(data[20:24], "big")
        assert width > 100 and height > 100, f.name
        assert f"]({f.name})" in report, f.name
    for title in ("Fig. 7/10", "Fig. 8", "Fig. 9", "Fig. 11/12", "Fig. 13"):
        assert title in report
    assert res["extra"]["period"]["periods_s"] == filter_periods()
    assert "How our numbers compare with the paper's" in report
    with open(tmp_path / "trials.csv", newline="") as fh:
        kinds = [r["experiment"] for r in csv.DictReader(fh)]
    # quick: 5 trials x 4 modes, 2 x 2 cycle runs, 3 per filter period
    assert kinds.count("accuracy") == 20 and kinds.count("cycles") == 4
    assert kinds.count("period") == 3 * len(filter_periods())


def _files(folder: Path) -> dict[str, bytes]:
    return {p.name: p.read_bytes() for p in sorted(folder.iterdir()) if p.is_file()}


def test_an_interrupted_reproduce_leaves_the_previous_run_whole(
    quick_figures,  # noqa: ANN001
    tmp_path: Path,
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """Interrupted in the writer of its last file, a run into a previous run's folder
    leaves that run's files as they were (no new figure beside the old report, nothing
    left beside the folder); a finished run replaces them all."""
    from ftc_gym.experiments import reproduce as reproduce_module

    out = tmp_path / "res"
    shutil.copytree(quick_figures[0], out)
    before = _files(out)
    assert len(before) == 8  # 5 figures, report.md, trials.csv, summary.json
    # another command's results beside them (make benchmark-rl-quick writes
    # results/benchmark_rl_quick) stay through both runs
    (out / "benchmark_rl_quick").mkdir()
    (out / "benchmark_rl_quick" / "report.md").write_text("theirs")

    def interrupted(path: Path, text: str) -> None:
        path.write_text(text[: len(text) // 2])
        raise KeyboardInterrupt

    monkeypatch.setattr(reproduce_module, "_write_report", interrupted)
    with pytest.raises(KeyboardInterrupt):
        reproduce(out=out, quick=True, seed=7, progress=False)
    assert _files(out) == before
    assert [p.name for p in tmp_path.iterdir()] == ["res"]
    monkeypatch.undo()
    res = reproduce(out=out, quick=True, seed=7, figures_on=False, progress=False)
    after = _files(out)
    assert set(after) == {"report.md", "trials.csv", "summary.json"}  # old figures gone
    assert (out / "benchmark_rl_quick" / "report.md").read_text() == "theirs"
    assert after["summary.json"] != before["summary.json"]
    written = json.loads(after["summary.json"])
    assert written.pop("run")["trials"] == res["extra"]["consistency"]["model"]["runs"]
    assert written == res["summary"]
    assert [p.name for p in tmp_path.iterdir()] == ["res"]


@pytest.mark.parametrize("kind", ["empty", "file", "under a file", "unwritable"])
def test_reproduce_refuses_a_bad_out_before_any_trial(
    kind: str, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    from ftc_gym.experiments import reproduce as reproduce_module

    def no_trials(*args: object, **kwargs: object) -> None:
        raise AssertionError("a trial ran")

    monkeypatch.setattr(reproduce_module, "run_trials", no_trials)
    out, needle = bad_out(kind, tmp_path)
    before = listing(tmp_path)
    with pytest.raises(ValueError, match=needle):
        reproduce(out=out, quick=True, progress=False)
    assert listing(tmp_path) == before


@pytest.mark.parametrize(
    ("kwargs", "needle"),
    [
        ({"trials": "x", "quick": True}, r"trials must be an int >= 2 .*got 'x'"),
        ({"trials": 1, "quick": True}, r"trials must be an int >= 2"),
        ({"seed": -1}, r"seed must be an int >= 0"),
        ({"workers": 0}, r"workers must be an int >= 1"),
        ({"profile": "reference"}, r"profile must be a Profile"),
    ],
)
def test_reproduce_names_a_bad_argument(kwargs: dict, needle: str, tmp_path: Path) -> None:
    with pytest.raises(ValueError, match=needle):
        reproduce(out=tmp_path / "res", progress=False, **kwargs)
    assert not (tmp_path / "res").exists()


def test_filter_periods_are_the_authors_sweep() -> None:
    # 0.01, then +0.001, +0.0017, +0.00289, ... (increment x 1.7), as the reference computes
    np.testing.assert_allclose(
        filter_periods(count=5), [0.01, 0.011, 0.0127, 0.01559, 0.020503], rtol=1e-12
    )
    assert len(filter_periods()) == 12


@pytest.mark.parametrize(
    ("argv", "needle"),
    [
        (["reproduce", "--trials", "0"], "--trials"),
        (["reproduce", "--trials", "x"], "--trials"),
        (["reproduce", "--workers", "0"], "--workers"),
        (["reproduce", "--seed", "-1"], "--seed"),
        (["reproduce", "--bogus"], "--bogus"),
        (["reproduce", "--trials", "1"], "--trials"),
        ([], "command"),
    ],
)
def test_cli_rejects_bad_options(argv, needle, capsys) -> None:  # noqa: ANN001
    with pytest.raises(SystemExit) as exc:
        main(argv)
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert "usage: ftc-gym" in err and needle in err, err


def test_cli_reproduce_quick(tmp_path, capsys) -> None:  # noqa: ANN001
    out = tmp_path / "res"
    argv = ["reproduce", "--quick", "--no-figures", "--out", str(out), "--no-progress"]
    assert main(argv) == 0
    assert {p.name for p in out.iterdir()} == {"report.md", "trials.csv", "summary.json"}
    printed = capsys.readouterr()
    assert "report.md" in printed.out and "model+odometry+camera" in printed.out
    assert printed.err == ""  # --no-progress: no bar
    with open(out / "trials.csv", newline="") as fh:
        assert len(list(csv.DictReader(fh))) == 4 * 5


def _paper_summary(sem: float = 0.1) -> dict:
    from ftc_gym.experiments.paper import PAPER_CAMERA, PAPER_NO_CAMERA

    summary: dict = {}
    for table in (PAPER_NO_CAMERA, PAPER_CAMERA):
        for mode, row in table.items():
            for k, v in row.items():
                summary.setdefault(mode, {})[k] = {"mean": v, "sem": sem}
    for mode in summary:
        for k in ("camera_fixes", "rmse_xy"):
            summary[mode].setdefault(k, {"mean": 1.0, "sem": sem})
    return summary


def test_differences_report_this_runs_z_values_and_the_ablation() -> None:
    from ftc_gym.experiments.profiles import Profile
    from ftc_gym.experiments.report import differences

    summary = _paper_summary()
    text = differences(summary, Profile(), {})
    assert "Largest |z| over all 21 entries of both tables: 0.0" in text
    assert "Every entry lies within 3 standard errors" in text
    # odometry xdot 0.5 above the paper's: z = 0.5 / (sqrt(2) 0.1) = +3.5
    summary["odometry"]["rmse_xdot"]["mean"] += 0.5
    fixed = _paper_summary()
    worse = _paper_summary()
    worse["odometry"]["rmse_xdot"]["mean"] += 1.0
    text = differences(summary, Profile(), {"ablation": {"wrap_heading": fixed, "no_walls": worse}})
    assert "odometry xdot: z = +3.5; within 3 with `wrap_heading` (z +0.0)" in text
    assert "`no_walls` | odometry xdot +3.5 -> +7.1" in text
    # the reference profile compares odometry ydot with the reference implementation's
    ref = _paper_summary()
    ref["odometry"]["rmse_ydot"]["mean"] = 0.421
    text = differences(ref, Profile.reference_code(), {})
    assert "Every entry lies within 3" in text and "0.421" in text
    summary["model"]["rmse_theta"]["sem"] = 0.0  # no spread: no claim at all
    assert "too few trials" in differences(summary, Profile(), {})


def test_reproduce_seed_and_profile_options_change_the_trials(tmp_path) -> None:  # noqa: ANN001
    from ftc_gym.experiments.profiles import Profile
    from ftc_gym.experiments.reproduce import reproduce

    kw = dict(trials=3, figures_on=False, progress=False, ablation=False)
    a = reproduce(out=tmp_path / "a", seed=0, **kw)["summary"]
    b = reproduce(out=tmp_path / "b", seed=10, **kw)["summary"]
    c = reproduce(out=tmp_path / "c", seed=0, wrap_heading=False, **kw)["summary"]
    d = reproduce(out=tmp_path / "d", seed=0, profile=Profile(wrap_heading=False), **kw)
    key = ("model+odometry", "rmse_xdot")
    assert a[key[0]][key[1]] != b[key[0]][key[1]]  # other seeds, other trials
    assert a[key[0]][key[1]] != c[key[0]][key[1]]  # the long turn changes the velocities
    assert c == d["summary"]  # the flag and the profile option are the same thing
    with open(tmp_path / "b" / "trials.csv", newline="") as fh:
        assert sorted({int(r["seed"]) for r in csv.DictReader(fh)}) == [10, 11, 12]


def test_summary_json_is_recomputed_from_trials_csv(tmp_path) -> None:  # noqa: ANN001
    from ftc_gym.experiments.reproduce import SUMMARY_METRICS, reproduce

    reproduce(out=tmp_path, trials=4, figures_on=False, progress=False, ablation=False)
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary.pop("run")["seed"] == 0
    with open(tmp_path / "trials.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    for mode, metrics in summary.items():
        for k in SUMMARY_METRICS:
            v = np.array([float(r[k]) for r in rows if r["mode"] == mode])
            assert metrics[k]["mean"] == pytest.approx(v.mean(), rel=1e-12, abs=1e-12), k
            assert metrics[k]["sem"] == pytest.approx(
                v.std(ddof=1) / math.sqrt(len(v)), rel=1e-9, abs=1e-12
            ), k
