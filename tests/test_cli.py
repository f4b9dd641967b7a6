"""``ftc-gym`` in-process: clear errors for damaged policy files and bad ``--out`` paths, a
train that never silently replaces or half-writes a run, and help for every option
(issue 23). Runs are tiny (64 steps) or fail before any work."""

from __future__ import annotations

import argparse
import json
import os
import re
import shutil
import subprocess
from pathlib import Path as FsPath
from typing import Any

import pytest

from ftc_gym import cli
from ftc_gym.cli import build_parser, main

REPO = FsPath(__file__).resolve().parents[1]
SHIPPED = REPO / "agents" / "shipped"
#: The smallest training run that saves everything (64 PPO steps, one env, 16 units).
TINY_CONF = {
    "FTCMecanum-v0": {
        "n_timesteps": 64,
        "n_envs": 1,
        "n_steps": 64,
        "batch_size": 64,
        "n_epochs": 1,
        "normalize": True,
        "policy_kwargs": "dict(net_arch=[16])",
    }
}


def run(capsys: pytest.CaptureFixture[str], *argv: str) -> tuple[int, str]:
    """``main(argv)``'s exit status and its stderr."""
    rc = main(list(argv))
    return rc, capsys.readouterr().err


def evaluate_args(policy: FsPath | str, out: FsPath) -> list[str]:
    return ["evaluate", "--policy", str(policy), "--episodes", "1", "--out", str(out)]


@pytest.fixture
def policy_copy(tmp_path: FsPath) -> FsPath:
    """A copy of the shipped policy folder, to damage."""
    pytest.importorskip("stable_baselines3")
    d = tmp_path / "policy"
    shutil.copytree(SHIPPED, d)
    return d


# -- evaluate: damaged or missing policy files --------------------------------------------
def test_evaluate_a_truncated_policy_pt(
    policy_copy: FsPath, tmp_path: FsPath, capsys: pytest.CaptureFixture[str]
) -> None:
    pt = policy_copy / "policy.pt"
    pt.write_bytes(pt.read_bytes()[: pt.stat().st_size // 2])
    rc, err = run(capsys, *evaluate_args(policy_copy, tmp_path / "ev"))
    assert rc == 2
    assert str(pt) in err and "cannot be read as weights (truncated or damaged?)" in err
    assert "Traceback" not in err
    assert not (tmp_path / "ev").exists()  # nothing written


def test_evaluate_a_broken_policy_json(
    policy_copy: FsPath, tmp_path: FsPath, capsys: pytest.CaptureFixture[str]
) -> None:
    js = policy_copy / "policy.json"
    js.write_text(js.read_text()[:100])
    rc, err = run(capsys, *evaluate_args(policy_copy, tmp_path / "ev"))
    assert rc == 2 and f"{js} is not valid JSON" in err
    js.write_text(json.dumps({"format": "ftc_gym.policy/1", "policy_class": "ActorCriticPolicy"}))
    rc, err = run(capsys, *evaluate_args(policy_copy, tmp_path / "ev"))
    assert rc == 2 and f"{js} lacks policy_kwargs, observation_space, action_space" in err
    doc = json.loads((SHIPPED / "policy.json").read_text())
    js.write_text(json.dumps({**doc, "training": ["not", "settings"]}))
    rc, err = run(capsys, *evaluate_args(policy_copy, tmp_path / "ev"))
    assert rc == 2 and f"{js}: training must be a JSON object" in err


def test_evaluate_a_missing_folder(tmp_path: FsPath, capsys: pytest.CaptureFixture[str]) -> None:
    gone = tmp_path / "no_such_run"
    rc, err = run(capsys, *evaluate_args(gone, tmp_path / "ev"))
    assert rc == 2 and f"there is no folder or file {gone}" in err
    (tmp_path / "notes.txt").write_text("x")
    rc, err = run(capsys, *evaluate_args(tmp_path / "notes.txt", tmp_path / "ev"))
    assert rc == 2 and "is a file but not an SB3 .zip" in err


def test_weights_that_do_not_fit_the_architecture(
    policy_copy: FsPath, capsys: pytest.CaptureFixture[str]
) -> None:
    from ftc_gym.agents.rl import LearnedPolicy

    js = policy_copy / "policy.json"
    doc = json.loads(js.read_text())
    doc["policy_kwargs"]["net_arch"] = [32, 32]  # the weights are 64 x 2
    js.write_text(json.dumps(doc))
    with pytest.raises(ValueError, match="does not fit the network") as info:
        LearnedPolicy.load(policy_copy)
    assert str(policy_copy / "policy.pt") in str(info.value)
    assert "size mismatch" in str(info.value)
    doc["policy_kwargs"]["net_arch"] = [64, 64]
    doc["normalization"]["mean"] = doc["normalization"]["mean"][:3]
    js.write_text(json.dumps(doc))
    with pytest.raises(ValueError, match=r"mean \(3,\) and var \(16,\) must have"):
        LearnedPolicy.load(policy_copy)


def test_evaluate_a_policy_whose_settings_name_another_observation(
    policy_copy: FsPath, tmp_path: FsPath, capsys: pytest.CaptureFixture[str]
) -> None:
    js = policy_copy / "policy.json"
    doc = json.loads(js.read_text())
    doc["training"]["observation"] = "estimate_no_var"  # 10 values; the network takes 16
    js.write_text(json.dumps(doc))
    rc, err = run(capsys, *evaluate_args(policy_copy, tmp_path / "ev"))
    assert rc == 2 and "takes observations of shape (16,)" in err
    assert "'estimate_no_var' observation its training.json names has shape (10,)" in err


@pytest.mark.parametrize(
    ("net_arch", "message"),
    [
        ([10**9], r"net_arch\[0\] \(a layer width, units\) must be an integer in 1..2048"),
        ({"pi": [64], "vf": [0]}, r"net_arch\.vf\[0\] .* in 1..2048, got 0"),
        ([64] * 9, "has 9 layers, at most 8"),
        ("big", "must be a list of layer widths"),
    ],
)
def test_network_sizes_are_checked_before_building(
    policy_copy: FsPath, net_arch: Any, message: str
) -> None:
    from ftc_gym.agents.rl import MAX_LAYER_WIDTH, MAX_LAYERS, LearnedPolicy

    assert (MAX_LAYER_WIDTH, MAX_LAYERS) == (2048, 8)
    js = policy_copy / "policy.json"
    doc = json.loads(js.read_text())
    doc["policy_kwargs"]["net_arch"] = net_arch
    js.write_text(json.dumps(doc))
    with pytest.raises(ValueError, match=message) as info:
        LearnedPolicy.load(policy_copy)
    assert str(js) in str(info.value)


def test_save_refuses_a_network_loading_would_refuse(tmp_path: FsPath) -> None:
    pytest.importorskip("stable_baselines3")
    from ftc_gym.agents.rl import LearnedPolicy, save_policy

    pol = LearnedPolicy.load(SHIPPED)
    pol.model.net_arch = [64] * 9  # what _get_constructor_parameters reports
    with pytest.raises(ValueError, match="has 9 layers, at most 8"):
        save_policy(tmp_path / "p", pol.model)
    assert not (tmp_path / "p").exists()


# -- train: existing runs, failures, --overwrite ------------------------------------------
def tiny_conf(tmp_path: FsPath) -> FsPath:
    import yaml

    conf = tmp_path / "tiny.yml"
    conf.write_text(yaml.safe_dump(TINY_CONF))
    return conf


def train_args(conf: FsPath, out: FsPath, *more: str) -> list[str]:
    quiet = "train --no-progress --checkpoint-freq 0".split()
    return [*quiet, "--conf-file", str(conf), "--out", str(out), *more]


def fake_old_run(out: FsPath) -> None:
    """A previous run's files, the ones a new run does not write."""
    (out / "best").mkdir(parents=True)
    (out / "best" / "policy.json").write_text("{}")
    (out / "checkpoints").mkdir()
    (out / "checkpoints" / "ppo_100_steps.zip").write_text("old")
    (out / "evaluations.npz").write_text("old")
    (out / "training.json").write_text('{"old": true}')


@pytest.fixture
def old_run(tmp_path: FsPath) -> FsPath:
    """A folder of a previous run (see :func:`fake_old_run`)."""
    pytest.importorskip("stable_baselines3")
    fake_old_run(tmp_path / "run")
    return tmp_path / "run"


def test_train_refuses_an_existing_run(
    old_run: FsPath, tmp_path: FsPath, capsys: pytest.CaptureFixture[str]
) -> None:
    out = old_run
    rc, err = run(capsys, *train_args(tiny_conf(tmp_path), out))
    assert rc == 2 and f"{out} already holds a training run" in err and "--overwrite" in err
    assert json.loads((out / "training.json").read_text()) == {"old": True}  # untouched
    other = tmp_path / "other"
    other.mkdir()
    (other / "thesis.tex").write_text("mine")
    rc, err = run(capsys, *train_args(tiny_conf(tmp_path), other, "--overwrite"))
    assert rc == 2 and "holds other files (thesis.tex) and no training run" in err
    assert (other / "thesis.tex").read_text() == "mine"


def test_train_overwrite_replaces_the_whole_run(
    old_run: FsPath, tmp_path: FsPath, capsys: pytest.CaptureFixture[str]
) -> None:
    out = old_run
    rc = main(train_args(tiny_conf(tmp_path), out, "--overwrite"))
    assert rc == 0, capsys.readouterr().err
    assert f"saved {out / 'model.zip'}" in capsys.readouterr().out
    names = {p.name for p in out.iterdir()}
    assert {"model.zip", "policy.json", "policy.pt", "training.json"} <= names
    assert not names & {"best", "checkpoints", "evaluations.npz"}  # none of the old run
    assert json.loads((out / "training.json").read_text())["timesteps"] == 64
    assert [p.name for p in tmp_path.iterdir() if p.name.startswith(".")] == []  # no temp


def test_a_failed_train_leaves_nothing(
    tmp_path: FsPath, capsys: pytest.CaptureFixture[str]
) -> None:
    pytest.importorskip("stable_baselines3")
    conf = tiny_conf(tmp_path)
    bad = ("--env-kwargs", "fov_deg=80")  # refused when the env is built
    new = tmp_path / "a" / "b" / "run"
    rc, err = run(capsys, *train_args(conf, new, *bad))
    assert rc == 2 and "fov_deg is a field of Camera" in err
    assert not (tmp_path / "a").exists()  # the folders it made are gone
    empty = tmp_path / "empty"
    empty.mkdir()
    rc, _ = run(capsys, *train_args(conf, empty, *bad))
    assert rc == 2 and empty.is_dir() and list(empty.iterdir()) == []
    old = tmp_path / "old"
    fake_old_run(old)
    before = sorted(str(p.relative_to(old)) for p in old.rglob("*"))
    rc, _ = run(capsys, *train_args(conf, old, "--overwrite", *bad))
    assert rc == 2 and sorted(str(p.relative_to(old)) for p in old.rglob("*")) == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["empty", "old", "tiny.yml"]


# -- --out checked up front, by every command ---------------------------------------------
FOLDER_COMMANDS = {
    "reproduce": ["reproduce", "--quick", "--no-progress"],
    "train": ["train", "--timesteps", "64", "--no-progress"],
    "evaluate": ["evaluate", "--policy", "pure-pursuit", "--episodes", "1", "--no-progress"],
    "benchmark-rl": ["benchmark-rl", "--quick", "--no-progress"],
    "compare-estimators": ["compare-estimators", "--trials", "2", "--no-progress"],
    "tune": ["tune", "--trials", "2", "--robots", "2", "--no-progress"],
}


@pytest.fixture
def no_work(monkeypatch: pytest.MonkeyPatch) -> None:
    """Every command's work fails the test if it starts."""

    def never(*args: Any, **kwargs: Any) -> Any:
        raise AssertionError("the command started its work before checking --out")

    from ftc_gym.experiments import (
        benchmark_rl,
        compare,
        evaluation,
        reference_loop,
        reproduce,
        tune,
    )

    monkeypatch.setattr(reproduce, "reproduce", never)
    monkeypatch.setattr(compare, "compare_estimators", never)
    monkeypatch.setattr(tune, "tune", never)
    monkeypatch.setattr(reference_loop, "reference_check", never)
    monkeypatch.setattr(evaluation, "evaluate", never)
    monkeypatch.setattr(benchmark_rl, "benchmark_rl", never)
    try:
        from ftc_gym.agents import rl

        monkeypatch.setattr(rl, "train", never)
    except ImportError:  # pragma: no cover - without the rl extra train is not reached
        pass


def bad_outs(tmp_path: FsPath) -> dict[str, tuple[str, str]]:
    """``--out`` values that cannot work -> the message that says why."""
    afile = tmp_path / "afile"
    afile.write_text("x")
    return {
        "empty": ("", "--out must be a path, got an empty string"),
        "file": (str(afile), f"--out {afile} is a file, not a folder"),
        "under a file": (str(afile / "sub"), f"{afile} is a file, so no folder can be made"),
    }


@pytest.mark.parametrize("command", sorted(FOLDER_COMMANDS))
def test_bad_out_folder_refused_before_any_work(
    command: str, tmp_path: FsPath, no_work: None, capsys: pytest.CaptureFixture[str]
) -> None:
    for case, (out, message) in bad_outs(tmp_path).items():
        rc, err = run(capsys, *FOLDER_COMMANDS[command], "--out", out)
        assert rc == 2, (command, case)
        assert f"ftc-gym {command}: error: " in err and message in err, (command, case, err)


def test_reference_check_out_refused_before_the_run(
    tmp_path: FsPath, no_work: None, capsys: pytest.CaptureFixture[str]
) -> None:
    args = ["reference-check", "--trials", "2", "--sweep-trials", "2", "--no-progress"]
    afile = tmp_path / "afile"
    afile.write_text("x")
    for out, message in (
        ("", "--out must be a path, got an empty string"),
        (str(tmp_path), f"--out {tmp_path} is a folder, not a file"),
        (str(afile / "report.md"), f"{afile} is a file, so no folder can be made"),
    ):
        rc, err = run(capsys, *args, "--out", out)
        assert rc == 2 and message in err, (out, err)


def test_an_unwritable_out_folder(
    tmp_path: FsPath, no_work: None, capsys: pytest.CaptureFixture[str]
) -> None:
    locked = tmp_path / "locked"
    locked.mkdir()
    locked.chmod(0o500)
    try:
        if os.access(locked, os.W_OK):
            pytest.skip("running as root: chmod does not stop writes")
        rc, err = run(capsys, *FOLDER_COMMANDS["evaluate"], "--out", str(locked))
        assert rc == 2 and f"--out {locked}: the folder is not writable" in err
        rc, err = run(capsys, *FOLDER_COMMANDS["train"], "--out", str(locked / "run"))
        assert rc == 2 and f"the folder {locked} is not writable" in err
    finally:
        locked.chmod(0o700)


# -- help, documentation, .gitignore ------------------------------------------------------
def subparsers() -> dict[str, argparse.ArgumentParser]:
    p = build_parser()
    sub = next(a for a in p._actions if isinstance(a, argparse._SubParsersAction))
    return dict(sub.choices)


def test_every_option_has_help() -> None:
    parsers = subparsers()
    assert set(parsers) == {
        "reproduce",
        "reference-check",
        "train",
        "evaluate",
        "benchmark-rl",
        "compare-estimators",
        "tune",
        "camera-study",
        "replay",
        "record",
    }
    for name, p in parsers.items():
        for action in p._actions:
            if action.option_strings and action.dest != "help":
                assert action.help and action.help.strip(), (name, action.option_strings)
    helps = {a.dest: a.help for a in parsers["evaluate"]._actions}
    assert "./eval" in helps["out"] and "100" in helps["episodes"]


def test_benchmark_time_agrees_with_the_docs() -> None:
    readme = (REPO / "docs" / "rl.md").read_text()
    said = re.search(r"ftc-gym benchmark-rl +# the full run: (\d+) min", readme)
    assert said is not None
    p = build_parser()
    sub = next(a for a in p._actions if isinstance(a, argparse._SubParsersAction))
    help_text = next(a.help for a in sub._choices_actions if a.dest == "benchmark-rl")
    assert f"{said.group(1)} min by default" in help_text
    assert "hour" not in help_text


def test_evaluate_default_out_is_ignored_by_git() -> None:
    out = build_parser().parse_args(["evaluate", "--policy", "pure-pursuit"]).out
    if shutil.which("git") is None or not (REPO / ".git").exists():
        pytest.skip("not a git checkout")
    proc = subprocess.run(
        ["git", "check-ignore", "-q", f"{out}/evaluation.json"], cwd=REPO, check=False
    )
    assert proc.returncode == 0, f"{out}/ is not in .gitignore"


def test_one_add_and_run_pair_per_command() -> None:
    for add in cli.COMMANDS:
        name = add.__name__.removeprefix("add_")
        assert callable(getattr(cli, f"run_{name}")), name
    for name, p in subparsers().items():
        run_fn = p.get_default("run")
        assert run_fn is getattr(cli, "run_" + name.replace("-", "_")), name


def test_an_interrupted_train_says_what_is_left(
    tmp_path: FsPath, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    pytest.importorskip("stable_baselines3")
    from ftc_gym.agents import rl

    def stopped(*args: Any, **kwargs: Any) -> Any:
        raise KeyboardInterrupt

    monkeypatch.setattr(rl, "train", stopped)
    rc, err = run(capsys, "train", "--out", str(tmp_path / "run"), "--no-progress")
    assert rc == 130 and "interrupted; the run's files are removed, except its checkpoints" in err


def test_cli_reproduce_into_an_existing_file(tmp_path, capsys) -> None:  # noqa: ANN001
    from ftc_gym.cli import main

    f = tmp_path / "taken"
    f.write_text("x")
    assert main(["reproduce", "--quick", "--no-figures", "--no-progress", "--out", str(f)]) == 2
    err = capsys.readouterr().err
    assert "error" in err and "Traceback" not in err and err.count("\n") == 1
