"""Training that shows how it goes, settings stored as data, evaluation on the training
settings, the rl-baselines3-zoo files and ``evaluation.png``'s colours (issue 10).

Runs are tiny (a couple of thousand steps, small networks, 1 s episodes): they check the
plumbing, not learning.
"""

from __future__ import annotations

import csv
import json
import re
import sys
from pathlib import Path as FsPath
from typing import Any

import numpy as np
import pytest

pytest.importorskip("stable_baselines3")


import gymnasium
import pytest
import torch  # noqa: E402
import yaml  # noqa: E402
from stable_baselines3 import PPO  # noqa: E402
from stable_baselines3.common.vec_env import VecMonitor  # noqa: E402

import ftc_gym  # noqa: E402
from ftc_gym.agents import rl  # noqa: E402
from ftc_gym.agents.rl import LearnedPolicy, load_hyperparams, train  # noqa: E402
from ftc_gym.agents.sb3_vec import FTCSB3VecEnv  # noqa: E402
from ftc_gym.cli import build_parser, main, parse_env_kwargs  # noqa: E402
from ftc_gym.experiments.evaluation import (  # noqa: E402
    TRACE_COLOURS,
    evaluate,
    load_policy,
    plot_trajectories,
)

REPO = FsPath(__file__).resolve().parents[1]
TINY: dict[str, Any] = {
    "n_steps": 256,
    "batch_size": 256,
    "n_epochs": 1,
    "normalize": {"norm_obs": True, "norm_reward": True, "clip_obs": 10.0},
    "policy_kwargs": {"net_arch": [16]},
}
SHORT = {"timing": {"episode_time": 1.0}}  # 100 control steps: episodes end often


def tiny_ppo(out: FsPath, timesteps: int = 2000, **kw: Any) -> rl.TrainResult:
    """PPO on 4 robots, 1024 steps per rollout."""
    args: dict[str, Any] = {
        "seed": 0,
        "vec": "native",
        "n_envs": 4,
        "checkpoint_freq": 0,
        "progress_bar": False,
        "hyperparams": TINY,
        **kw,
    }
    return train("ppo", timesteps=timesteps, out=out, **args)


# -- item 9: the step count, the progress output, Monitor CSVs, TensorBoard -------------
def test_step_count_is_the_true_one_and_announced(
    tmp_path: FsPath, capsys: pytest.CaptureFixture[str]
) -> None:
    res = tiny_ppo(tmp_path, 2000, env_kwargs=SHORT, progress_bar=True)
    out, err = capsys.readouterr()
    # said before training: 4 robots x 256 steps per rollout, whole rollouts
    assert (
        "PPO collects whole rollouts of n_envs x n_steps = 4 x 256 = 1024 steps: "
        "2,000 steps asked, 2,048 will be done"
    ) in out
    model = PPO.load(tmp_path / "model.zip", device="cpu")
    assert res.timesteps == model.num_timesteps == 2048
    assert res.timesteps_requested == 2000
    assert res.fps == pytest.approx(2048 / res.wall_time_s)
    meta = json.loads((tmp_path / "training.json").read_text())
    assert (meta["timesteps"], meta["timesteps_requested"]) == (2048, 2000)
    assert "2048/2048" in err  # the bar's total is what will be done, and it ends there
    # the mean return and success rate of the training episodes, in the bar and at the end
    assert re.search(
        r"return -?\d+\.\d+, ?success \d+ %|return -?\d+\.\d+  success \d+ %", err + out
    )
    assert re.search(
        r"2,048 steps \(asked 2,000\); last 100 training episodes: return "
        r"-?\d+\.\d+  success \d+ %",
        out,
    )
    assert res.mean_return is not None and np.isfinite(res.mean_return)
    assert res.success_rate is not None and 0.0 <= res.success_rate <= 1.0
    assert meta["mean_return"] == pytest.approx(res.mean_return)


def test_no_rounding_message_when_the_count_is_whole(
    tmp_path: FsPath, capsys: pytest.CaptureFixture[str]
) -> None:
    res = tiny_ppo(tmp_path, 1024, env_kwargs=SHORT)
    out = capsys.readouterr().out
    assert "will be done" not in out
    assert res.timesteps == res.timesteps_requested == 1024
    # without the bar: a line per tenth of the run with the true count
    lines = [ln for ln in out.splitlines() if re.match(r"\s*[\d,]+ / 1,024 steps", ln)]
    assert len(lines) >= 3 and lines[-1].strip().startswith("1,024 / 1,024 steps")


def test_planned_timesteps_sac_and_defaults() -> None:
    assert rl.planned_timesteps("sac", 20_000, 2, {"train_freq": 8}) == (
        20_000,
        "SAC steps its 2 env(s) together, train_freq = 8 steps of each between "
        "updates: 16 steps at a time",
    )
    assert rl.planned_timesteps("sac", 300, 1, {"train_freq": [8, "step"]})[0] == 304
    assert rl.planned_timesteps("sac", 301, 3, {})[0] == 303  # SB3's default train_freq 1
    assert rl.planned_timesteps("ppo", 100_000, 8, {"n_steps": 512})[0] == 102_400
    assert rl.planned_timesteps("ppo", 1, 1, {})[0] == 2048  # SB3's default n_steps
    n, why = rl.planned_timesteps("sac", 500, 2, {"train_freq": (1, "episode")})
    assert n == 500 and "at least 500" in why


def test_monitor_csvs_in_the_run_folder(tmp_path: FsPath) -> None:
    native, dummy = tmp_path / "native", tmp_path / "dummy"
    tiny_ppo(native, 1024, env_kwargs=SHORT)
    train(
        "sac",
        timesteps=240,
        seed=0,
        out=dummy,
        vec="dummy",
        n_envs=2,
        checkpoint_freq=0,
        progress_bar=False,
        env_kwargs=SHORT,
        verbose=False,
        hyperparams={
            "learning_starts": 50,
            "batch_size": 32,
            "buffer_size": 500,
            "train_freq": 4,
            "policy_kwargs": {"net_arch": [16]},
        },
    )
    assert (native / "monitor.csv").is_file()  # one file for all robots of the native env
    assert sorted(p.name for p in dummy.glob("*monitor.csv")) == ["0.monitor.csv", "1.monitor.csv"]
    for folder, steps in ((native, 1024), (dummy, 240)):
        rows = []
        for f in sorted(folder.glob("*monitor.csv")):  # SB3's format: a JSON line, then CSV
            lines = f.read_text().splitlines()
            assert lines[0].startswith("#{") and json.loads(lines[0][1:])["t_start"] > 0
            rows += list(csv.DictReader(lines[1:]))
        assert rows and {"r", "l", "t", "is_success"} <= set(rows[0])
        lengths = [int(r["l"]) for r in rows]
        assert len(rows) >= 2 and max(lengths) <= 100  # 1 s episodes (100 steps) ended
        assert sum(lengths) <= steps
        assert {r["is_success"] for r in rows} <= {"True", "False"}


def test_tensorboard_logs(tmp_path: FsPath) -> None:
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    tiny_ppo(tmp_path / "run", 2048, env_kwargs=SHORT, tensorboard_log=tmp_path / "tb")
    runs = list((tmp_path / "tb").iterdir())
    assert [r.name for r in runs] == ["PPO_1"]
    acc = EventAccumulator(str(runs[0]))
    acc.Reload()
    tags = set(acc.Tags()["scalars"])
    assert {"rollout/ep_rew_mean", "rollout/success_rate", "train/loss"} <= tags, tags
    assert [e.step for e in acc.Scalars("rollout/ep_rew_mean")] == [1024, 2048]


# -- item 9: periodic evaluation ---------------------------------------------------------
def test_periodic_evaluation_on_held_out_seeds_saves_the_best(
    tmp_path: FsPath, capsys: pytest.CaptureFixture[str]
) -> None:
    k = 3
    res = tiny_ppo(
        tmp_path, 2048, env_kwargs={**SHORT, "random_start": True}, eval_freq=1024, eval_episodes=k
    )
    out = capsys.readouterr().out
    assert (
        len(
            re.findall(
                r"eval at [\d,]+ steps: return -?\d+\.\d+, success \d+ % "
                r"\(3 episodes, seeds 200000\.\.200002\)",
                out,
            )
        )
        == 2
    ), out
    ev = np.load(tmp_path / "evaluations.npz")
    assert list(ev["timesteps"]) == [1024, 2048]
    assert ev["results"].shape == (2, k) and ev["successes"].shape == (2, k)
    best = FsPath(res.best_path)
    assert best == tmp_path / "best"
    for name in ("policy.json", "policy.pt", "training.json", "best_model.zip", "vecnormalize.pkl"):
        assert (best / name).is_file(), name
    meta = json.loads((best / "training.json").read_text())
    i = int(np.argmax(ev["results"].mean(axis=1)))  # the first of equal means is kept
    assert meta["timesteps"] == ev["timesteps"][i]
    assert meta["eval"]["mean_return"] == pytest.approx(ev["results"][i].mean())
    # rerun the best policy (pickle-free, with the normalisation it was evaluated with) on
    # episodes seeded 200000 + j from the path's start (no curriculum): the same returns
    pol = LearnedPolicy.load(best)
    assert pol.obs_rms is not None and not np.allclose(pol.obs_rms.var, 1.0)  # synced
    assert "random_start" not in meta["eval"]["env_kwargs"]
    env = VecMonitor(FTCSB3VecEnv(k, **meta["eval"]["env_kwargs"]))
    env.seed(rl.EVAL_SEED)
    obs = env.reset()
    returns: dict[int, float] = {}
    while len(returns) < k:
        obs, _, dones, infos = env.step(pol.predict(obs)[0])
        for j in np.flatnonzero(dones):
            returns.setdefault(int(j), infos[j]["episode"]["r"])
    np.testing.assert_allclose([returns[j] for j in range(k)], ev["results"][i], rtol=1e-5)


def test_eval_seed_must_not_overlap_training(tmp_path: FsPath) -> None:
    with pytest.raises(ValueError, match="eval_seed 2..3 overlaps the training seeds 0..3"):
        tiny_ppo(tmp_path, 1024, eval_freq=512, eval_episodes=2, eval_seed=2)
    with pytest.raises(ValueError, match="eval_episodes must be an integer >= 1"):
        tiny_ppo(tmp_path, 1024, eval_freq=512, eval_episodes=0)


# -- item 6: settings as data; evaluation on them ------------------------------------------
TRAINED_ON = {
    "field": "freight_frenzy",
    "path": "cycle",
    "timing": {"control_period": 0.02, "episode_time": 0.5},
    "off_field_ends_episode": False,  # every evaluation episode runs to its time limit
    "random_start": True,
    "reward": {"progress": 1.0, "goal": 100.0},
}


@pytest.fixture(scope="module")
def cycle_run(tmp_path_factory: pytest.TempPathFactory) -> FsPath:
    out = tmp_path_factory.mktemp("cycle")
    tiny_ppo(out, 1024, env_kwargs=TRAINED_ON, verbose=False)
    return out


def test_training_json_holds_env_settings_as_data(tmp_path: FsPath) -> None:
    cam = ftc_gym.Camera(fov_deg=90.0)
    tiny_ppo(
        tmp_path,
        1024,
        verbose=False,
        env_kwargs={
            "camera": cam,
            "timing": ftc_gym.Timing(episode_time=1.0),
            "noise_scale": np.float64(0.5),
        },
    )
    text = (tmp_path / "training.json").read_text()
    meta = json.loads(text)
    assert "Camera(" not in text and "Timing(" not in text  # no repr strings
    assert meta["env_kwargs_format"] == "data"
    kw = meta["env_kwargs"]
    assert kw["noise_scale"] == 0.5 and kw["timing"] == {
        "dt": 0.001,
        "control_period": 0.01,
        "episode_time": 1.0,
    }
    assert kw["camera"]["fov_deg"] == 90.0
    assert kw == json.loads(json.dumps(kw))  # plain JSON data
    pol_meta = json.loads((tmp_path / "policy.json").read_text())["training"]
    assert pol_meta == meta
    # the data makes the very env trained on
    env = ftc_gym.make_ftc_env(**kw)
    assert env.unwrapped.config.camera == cam
    assert meta["hyperparams"]["policy_kwargs"] == {"net_arch": [16]}
    with pytest.raises(ValueError, match=r"env_kwargs\.bad must be data"):
        tiny_ppo(tmp_path / "x", 1024, env_kwargs={"bad": object()})
    with pytest.raises(ValueError, match="must not set observation"):
        tiny_ppo(tmp_path / "x", 1024, env_kwargs={"observation": "truth"})


def test_evaluate_defaults_to_the_training_settings(cycle_run: FsPath, tmp_path: FsPath) -> None:
    pol, kw = load_policy(str(cycle_run))
    # the curriculum and the reward weights are left out; the rest is what it trained on
    assert kw == {
        "observation": "estimate",
        **{k: v for k, v in TRAINED_ON.items() if k not in ("random_start", "reward")},
    }
    res = evaluate([str(cycle_run)], episodes=2, seed=100_000, out=tmp_path, progress=False)
    r = res[str(cycle_run)]
    assert r["mean_time_s"] == pytest.approx(0.5)  # its own 0.5 s time limit, not 15 s
    assert r["env_kwargs"] == kw
    saved = json.loads((tmp_path / "evaluation.json").read_text())[str(cycle_run)]
    assert saved["env_kwargs"]["path"] == "cycle"
    assert "cycle" in (tmp_path / "evaluation.md").read_text()
    env = ftc_gym.make_ftc_env(**kw)
    assert env.unwrapped.config.path == ftc_gym.get_path("cycle")
    assert env.unwrapped.config.timing.control_period == 0.02
    assert env.unwrapped.config.random_start is False


def test_evaluate_override_on_top_of_the_training_settings(
    cycle_run: FsPath, tmp_path: FsPath
) -> None:
    res = evaluate(
        [str(cycle_run)],
        episodes=1,
        out=tmp_path,
        progress=False,
        env_kwargs={"timing": {"episode_time": 0.3}},
    )
    r = res[str(cycle_run)]
    assert r["mean_time_s"] == pytest.approx(0.3)
    assert r["env_kwargs"]["timing"] == {"control_period": 0.02, "episode_time": 0.3}  # merged
    assert r["env_kwargs"]["path"] == "cycle"
    # the CLI: rl-zoo style pairs, a dotted key, and the accuracy path back
    rc = main(
        [
            "evaluate",
            "--policy",
            str(cycle_run),
            "--episodes",
            "1",
            "--no-progress",
            "--out",
            str(tmp_path / "cli"),
            "--env-kwargs",
            "timing.episode_time=0.4",
            "path:accuracy",
            "field=accuracy",
        ]
    )
    assert rc == 0
    r = json.loads((tmp_path / "cli" / "evaluation.json").read_text())[str(cycle_run)]
    assert r["mean_time_s"] == pytest.approx(0.4)
    assert (r["env_kwargs"]["path"], r["env_kwargs"]["field"]) == ("accuracy", "accuracy")
    assert r["env_kwargs"]["timing"] == {"control_period": 0.02, "episode_time": 0.4}


def test_pure_pursuit_follows_an_overridden_path(tmp_path: FsPath) -> None:
    res = evaluate(
        ["pure-pursuit"],
        episodes=1,
        out=tmp_path,
        progress=False,
        env_kwargs={"field": "freight_frenzy", "path": "cycle", "timing": {"episode_time": 4.0}},
    )
    r = res["pure-pursuit"]
    assert r["mean_time_s"] == pytest.approx(4.0)
    assert r["mean_cross_track"] < 3.0  # it follows the cycle path, not the accuracy one


def test_legacy_repr_settings_still_load() -> None:
    """A ``training.json`` from before settings were data (the shipped files' old form)."""
    old = {
        "algo": "ppo",
        "observation": "truth",
        "policy_period": 0.05,
        "env_kwargs": {
            "random_start": "True",
            "policy_period": "0.05",
            "path": "'cycle'",
            "field": "'freight_frenzy'",
            "timing": "Timing(dt=0.001, control_period=0.01, episode_time=5.0)",
            "reward": "RewardWeights(progress=1.0, cross_track=0.05, time=0.0, "
            "goal=100.0, off_field=10.0)",
        },
    }
    pol = LearnedPolicy(None, meta=old)
    assert pol.env_kwargs["reward"] == {
        "progress": 1.0,
        "cross_track": 0.05,
        "time": 0.0,
        "goal": 100.0,
        "off_field": 10.0,
    }
    assert pol.make_kwargs == {
        "observation": "truth",
        "policy_period": 0.05,
        "path": "cycle",
        "field": "freight_frenzy",
        "timing": {"dt": 0.001, "control_period": 0.01, "episode_time": 5.0},
    }
    ftc_gym.make_ftc_env(**pol.make_kwargs)  # a valid env
    bad = LearnedPolicy(None, meta={"env_kwargs": {"path": "__import__('os').system('x')"}})
    with pytest.raises(ValueError, match="env_kwargs.path .*cannot be read|is not a literal"):
        bad.env_kwargs  # noqa: B018 - the property raises
    older = LearnedPolicy(None, meta={"env_kwargs": {}, "policy_period": 0.05})
    assert older.make_kwargs == {"observation": "estimate", "policy_period": 0.05}


def test_shipped_settings_are_data_and_evaluate_as_before() -> None:
    for d in (rl.SHIPPED_DIR, rl.SHIPPED_DIR.with_name("shipped_truth")):
        meta = json.loads((d / "training.json").read_text())
        assert meta == json.loads((d / "policy.json").read_text())["training"]
        assert meta["env_kwargs_format"] == "data"
        assert meta["env_kwargs"] == {
            "random_start": True,
            "reward": {
                "progress": 1.0,
                "cross_track": 0.05,
                "time": 0.0,
                "goal": 100.0,
                "off_field": 10.0,
            },
        }
        # evaluated as before: the default env (accuracy path, 15 s) on its observation
        pol = LearnedPolicy.load(d)
        assert pol.make_kwargs == {"observation": meta["observation"]}


# -- item 10: the zoo files -------------------------------------------------------------
def test_zoo_files_are_the_one_place_of_the_hyperparameters() -> None:
    assert not (REPO / "agents" / "hyperparams.yml").exists()
    for algo in rl.ALGOS:
        path = REPO / "agents" / "zoo" / f"{algo}.yml"
        table = yaml.safe_load(path.read_text())
        assert list(table) == ["FTCMecanum-v0"]  # keyed by env id, flat, as rl_zoo3 wants
        assert load_hyperparams(algo) == table["FTCMecanum-v0"]
        assert rl.conf_file_for(algo) == path
    assert load_hyperparams("sac")["env_kwargs"]["policy_period"] == 0.05
    assert load_hyperparams("ppo")["n_steps"] == 512


def test_load_hyperparams_reads_older_files_and_default_entries(tmp_path: FsPath) -> None:
    old = tmp_path / "hyperparams.yml"
    old.write_text(
        "FTCMecanum-v0:\n  ppo: {n_timesteps: 10, n_steps: 64}\n  sac: {n_timesteps: 20}\n"
    )
    assert load_hyperparams("sac", old) == {"n_timesteps": 20}
    assert load_hyperparams("ppo", old)["n_steps"] == 64
    zoo = tmp_path / "z.yml"
    zoo.write_text("default: {n_timesteps: 30, n_envs: 2}\n")
    assert load_hyperparams("ppo", zoo) == {"n_timesteps": 30, "n_envs": 2}
    assert load_hyperparams("ppo", REPO / "agents" / "zoo")["n_steps"] == 512  # a folder
    with pytest.raises(FileNotFoundError, match="no hyperparameter file"):
        load_hyperparams("ppo", tmp_path / "nope.yml")
    (tmp_path / "other.yml").write_text("CartPole-v1: {n_timesteps: 1}\n")
    with pytest.raises(ValueError, match=r"no zoo entry FTCMecanum-v0.*CartPole-v1"):
        load_hyperparams("ppo", tmp_path / "other.yml")


def test_zoo_entries_read_as_rl_zoo3_reads_them() -> None:
    import torch.nn as nn
    from stable_baselines3.common.utils import LinearSchedule

    plan = rl._plan(
        "ppo",
        {
            "n_timesteps": 1e4,
            "n_envs": 2,
            "normalize": True,
            "learning_rate": "lin_3e-4",
            "policy_kwargs": "dict(net_arch=dict(pi=[64], vf=[64]), activation_fn=nn.ReLU)",
            "env_kwargs": {"path": "cycle"},
            "n_steps": 64,
        },
    )
    assert (plan.n_timesteps, plan.n_envs, plan.normalize) == (10_000, 2, {})
    assert plan.algo_kwargs["policy_kwargs"] == {
        "net_arch": {"pi": [64], "vf": [64]},
        "activation_fn": nn.ReLU,
    }
    lr = plan.algo_kwargs["learning_rate"]
    assert isinstance(lr, LinearSchedule) and lr(1.0) == 3e-4 and lr(0.5) == 1.5e-4
    assert plan.env_kwargs == {"path": "cycle"} and "env_kwargs" not in plan.algo_kwargs
    s = rl._plan(
        "sac",
        {
            "normalize": "dict(norm_obs=True, norm_reward=False)",
            "train_freq": [4, "step"],
            "noise_type": "normal",
            "noise_std": 0.1,
        },
    )
    assert s.normalize == {"norm_obs": True, "norm_reward": False}
    assert s.algo_kwargs["train_freq"] == (4, "step")
    np.testing.assert_array_equal(s.algo_kwargs["action_noise"]._sigma, np.full(4, 0.1))
    assert rl._plan("ppo", {"normalize": False}).normalize is None
    with pytest.raises(ValueError, match=r"\['env_wrapper', 'frame_stack'\].*rl_zoo3"):
        rl._plan("ppo", {"env_wrapper": "gymnasium.wrappers.TimeLimit", "frame_stack": 4})
    with pytest.raises(ValueError, match="is not a literal"):
        rl._plan("ppo", {"normalize": "__import__('os').getcwd()"})
    with pytest.raises(ValueError, match="policy must be an SB3 policy name"):
        rl._plan("ppo", {"policy": "mypkg.MyPolicy"})
    with pytest.raises(ValueError, match="learning_rate must be a number or 'lin_<number>'"):
        rl._plan("ppo", {"learning_rate": "exp_0.1"})
    with pytest.raises(ValueError, match="n_envs must be an integer >= 1"):
        rl._plan("ppo", {"n_envs": 0})


def test_cli_train_reads_a_conf_file_and_env_kwargs(
    tmp_path: FsPath, capsys: pytest.CaptureFixture[str]
) -> None:
    conf = tmp_path / "ppo.yml"
    conf.write_text(
        yaml.safe_dump(
            {
                "FTCMecanum-v0": {
                    "n_timesteps": 512,
                    "n_envs": 2,
                    "policy": "MlpPolicy",
                    "n_steps": 128,
                    "batch_size": 128,
                    "n_epochs": 1,
                    "normalize": "dict(norm_obs=True, norm_reward=False)",
                    "policy_kwargs": "dict(net_arch=[16])",
                    "env_kwargs": {"random_start": True, "timing": {"episode_time": 2.0}},
                }
            }
        )
    )
    out = tmp_path / "run"
    rc = main(
        [
            "train",
            "--conf-file",
            str(conf),
            "--out",
            str(out),
            "--no-progress",
            "--checkpoint-freq",
            "0",
            "--env-kwargs",
            "timing.episode_time=1.0",
            "camera={fov_deg: 80}",
        ]
    )
    assert rc == 0, capsys.readouterr().err
    assert "saved" in capsys.readouterr().out
    meta = json.loads((out / "training.json").read_text())
    assert meta["conf_file"] == str(conf)
    assert (meta["timesteps"], meta["n_envs"]) == (512, 2)
    assert meta["env_kwargs"] == {
        "random_start": True,
        "timing": {"episode_time": 1.0},
        "camera": {"fov_deg": 80},
    }
    assert meta["hyperparams"]["policy_kwargs"] == "dict(net_arch=[16])"
    pol = LearnedPolicy.load(out)
    assert pol.model.net_arch == [16]
    rc = main(["train", "--conf-file", str(tmp_path / "none.yml"), "--out", str(out)])
    assert rc == 2 and "no hyperparameter file" in capsys.readouterr().err
    rc = main(
        [
            "train",
            "--timesteps",
            "100",
            "--out",
            str(tmp_path / "bad"),
            "--env-kwargs",
            "fov_deg=80",
        ]
    )
    out_err = capsys.readouterr()
    assert rc == 2 and "fov_deg is a field of Camera" in out_err.err
    assert "will be done" not in out_err.out  # nothing announced for settings that fail


def test_cli_defaults_match_the_library() -> None:
    args = build_parser().parse_args(["train"])
    assert args.eval_seed == rl.EVAL_SEED and args.conf_file is None
    assert (args.eval_freq, args.tensorboard, args.env_kwargs) == (0, None, None)
    # every observation regime and every algorithm the library trains
    from ftc_gym.regimes import OBSERVATIONS

    for obs in OBSERVATIONS:
        assert build_parser().parse_args(["train", "--observation", obs]).observation == obs
    for algo in rl.ALGOS:
        assert build_parser().parse_args(["train", "--algo", algo]).algo == algo
    b = build_parser().parse_args(["benchmark-rl"])
    assert (b.quick, b.seeds, b.timesteps, b.out) == (False, None, None, "results/benchmark_rl")


def test_parse_env_kwargs() -> None:
    got = parse_env_kwargs(
        [
            "path=cycle",
            "policy_period:0.05",
            "timing.episode_time=30",
            "timing.control_period=0.02",
            "camera={fov_deg: 90}",
            "reward:dict(goal=50.0)",
            "random_start=true",
            "x=None",
            '{"noise_scale": 0}',
        ]
    )
    assert got == {
        "path": "cycle",
        "policy_period": 0.05,
        "timing": {"episode_time": 30, "control_period": 0.02},
        "camera": {"fov_deg": 90},
        "reward": {"goal": 50.0},
        "random_start": True,
        "x": None,
        "noise_scale": 0,
    }
    assert parse_env_kwargs(None) == {}
    for bad, msg in (
        ("novalue", "must be KEY=VALUE"),
        ("{a: 1", "cannot read"),
        ("[1, 2]", "must be KEY=VALUE"),
        ("r=dict(a=os.x)", "is not a literal"),
    ):
        with pytest.raises(ValueError, match=msg):
            parse_env_kwargs([bad])
    with pytest.raises(ValueError, match="already 1"):
        parse_env_kwargs(["timing=1", "timing.dt=0.001"])


#: rl_zoo3 overrides for a fast smoke run: sb3-contrib's own LSTM policy (which rl_zoo3
#: builds) steps its sequences one step at a time, ~2 min for the file's 4 096-step rollout
SMALL_ROLLOUTS = {"ppo_lstm": {"n_envs": 2, "n_steps": 256, "batch_size": 128}}


@pytest.mark.parametrize("algo", rl.ALGOS)
def test_rl_zoo3_trains_on_the_shipped_files(
    algo: str, tmp_path: FsPath, monkeypatch: pytest.MonkeyPatch
) -> None:
    pytest.importorskip("rl_zoo3")
    from rl_zoo3.train import train as zoo_train

    argv = [
        "rl_zoo3.train",
        "--algo",
        algo,
        "--env",
        "FTCMecanum-v0",
        "--gym-packages",
        "ftc_gym",
        "--conf-file",
        str(REPO / "agents" / "zoo" / f"{algo}.yml"),
        "-n",
        "512",
        "-f",
        str(tmp_path),
        "--seed",
        "0",
        "--device",
        "cpu",
        "--eval-freq",
        "-1",
    ]
    small = SMALL_ROLLOUTS.get(algo, {})
    if small:  # the zoo's command-line overrides: a rollout of seconds, not minutes
        argv += ["--hyperparams", *(f"{k}:{v}" for k, v in small.items())]
    # `python -m rl_zoo3.train ...` run in this process (its start-up is most of the time)
    monkeypatch.chdir(tmp_path)
    monkeypatch.setattr(sys, "argv", argv)
    monkeypatch.setenv("CUDA_VISIBLE_DEVICES", "")
    threads = torch.get_num_threads()
    try:
        zoo_train()
    finally:
        torch.set_num_threads(threads)
    run = tmp_path / algo / "FTCMecanum-v0_1"
    model = rl._algo_class(algo).load(run / "FTCMecanum-v0.zip", device="cpu")
    assert model.num_timesteps >= 512
    assert (run / "FTCMecanum-v0" / "vecnormalize.pkl").is_file()  # normalize was read
    # the hyperparameters the zoo used (its config.yml, an OrderedDict) are the file's
    loader = type("ZooLoader", (yaml.SafeLoader,), {})
    loader.add_constructor(
        "tag:yaml.org,2002:python/object/apply:collections.OrderedDict",
        lambda ld, node: dict(ld.construct_sequence(node, deep=True)[0]),
    )
    used = yaml.load((run / "FTCMecanum-v0" / "config.yml").read_text(), Loader=loader)  # noqa: S506
    want = {**load_hyperparams(algo), **small}
    assert set(used) == set(want)
    for k, v in want.items():  # the zoo adds gamma to normalize, SB3 use_sde to policy_kwargs
        assert used[k] == v or (isinstance(v, dict) and v.items() <= used[k].items()), k


# -- item 14: evaluation.png's colours ----------------------------------------------------
def test_trajectory_colours_differ_from_the_wall_images(tmp_path: FsPath) -> None:
    from matplotlib.colors import to_rgba

    cfg = ftc_gym.EnvConfig()
    t = np.linspace(0.0, 1.0, 5)
    log = {"state": np.stack([t * 10, t * 20, t, t, t, t], axis=1)}
    names = ["shipped", "shipped-truth", "pure-pursuit", "a", "b"]
    fig = plot_trajectories(
        tmp_path / "e.png", dict.fromkeys(names, log), dict.fromkeys(names, cfg)
    )
    ax = fig.axes[0]
    images = {to_rgba(ln.get_color()) for ln in ax.lines if ln.get_linewidth() >= 4}
    assert len(images) == 1 and len(cfg.field.images) > 0
    traces = {
        ln.get_label(): to_rgba(ln.get_color())
        for ln in ax.lines
        if ln.get_label().endswith("(true)")
    }
    assert len(traces) == len(names)
    assert len(set(traces.values())) == len(names)  # one colour per policy
    assert not images & set(traces.values())  # none is the wall images' colour
    path_line = [ln for ln in ax.lines if ln.get_label() == "path"][0]
    assert to_rgba(path_line.get_color()) not in traces.values()
    assert traces["pure-pursuit (true)"] == to_rgba(TRACE_COLOURS[2])
    assert (tmp_path / "e.png").read_bytes()[:4] == b"\x89PNG"


def test_cli_evaluate_on_a_conf_files_settings(tmp_path: FsPath) -> None:
    """``--conf-file``: every policy on that file's env_kwargs (not its curriculum or reward
    weights), ``--env-kwargs`` on top."""
    rc = main(
        [
            "evaluate",
            "--policy",
            "pure-pursuit",
            "--episodes",
            "1",
            "--no-progress",
            "--out",
            str(tmp_path),
            "--conf-file",
            str(REPO / "agents" / "zoo" / "sac.yml"),
            "--env-kwargs",
            "timing.episode_time=2.0",
        ]
    )
    assert rc == 0
    r = json.loads((tmp_path / "evaluation.json").read_text())["pure-pursuit"]
    assert r["env_kwargs"] == {
        "observation": "estimate",
        "policy_period": 0.05,
        "timing": {"episode_time": 2.0},
    }
    assert r["mean_time_s"] == pytest.approx(2.0)


def test_hyperparams_env_kwargs_reach_the_training_env() -> None:
    pytest.importorskip("stable_baselines3")
    from ftc_gym.agents.rl import _env_kwargs, load_hyperparams

    kw = _env_kwargs(load_hyperparams("ppo")["env_kwargs"])
    env = gymnasium.make("FTCMecanum-v0", **kw)
    cfg = env.unwrapped.config
    assert cfg.random_start is True
    assert (cfg.reward.progress, cfg.reward.goal, cfg.reward.time) == (1.0, 100.0, 0.0)
