"""``ftc-gym benchmark-rl`` (issue 15): the recurrent baseline, batched evaluation of any
policy, the statistics and the benchmark's files."""

from __future__ import annotations

import json
from pathlib import Path as FsPath
from typing import Any

import gymnasium as gym
import numpy as np
import pytest
import yaml

pytest.importorskip("sb3_contrib")

import torch  # noqa: E402
from sb3_contrib.common.recurrent.policies import RecurrentActorCriticPolicy  # noqa: E402

from ftc_gym.agents import rl, training  # noqa: E402
from ftc_gym.agents.recurrent import SequenceLstmPolicy  # noqa: E402
from ftc_gym.agents.rl import LearnedPolicy, train  # noqa: E402
from ftc_gym.cli import main  # noqa: E402
from ftc_gym.experiments import benchmark_rl as benchmark_rl_module  # noqa: E402
from ftc_gym.experiments.benchmark_rl import (  # noqa: E402
    BenchmarkConfig,
    benchmark_rl,
    summarize,
    t_quantile_975,
)
from ftc_gym.experiments.runner import run_episode, run_episodes  # noqa: E402
from ftc_gym.vector import FTCMecanumVectorEnv  # noqa: E402

LSTM_HP: dict[str, Any] = {
    "policy": "MlpLstmPolicy",
    "n_steps": 64,
    "batch_size": 256,
    "n_epochs": 1,
    "normalize": {"norm_obs": True, "norm_reward": True, "clip_obs": 10.0},
    "policy_kwargs": {"net_arch": [16], "lstm_hidden_size": 8},
}


# -- the recurrent baseline --------------------------------------------------------------
def test_sequence_lstm_pass_equals_sb3_contribs_step_by_step_loop() -> None:
    torch.manual_seed(0)
    lstm = torch.nn.LSTM(5, 7)
    n_seq, length = 6, 9
    feats = torch.randn(n_seq * length, 5)
    states = (torch.randn(1, n_seq, 7), torch.randn(1, n_seq, 7))
    starts = torch.zeros(n_seq, length)
    starts[[0, 3, 4], 0] = 1.0  # new episodes at their sequences' first steps only
    fast = SequenceLstmPolicy._process_sequence(feats, states, starts.reshape(-1), lstm)
    loop = RecurrentActorCriticPolicy._process_sequence(feats, states, starts.reshape(-1), lstm)
    torch.testing.assert_close(fast[0], loop[0], rtol=1e-5, atol=1e-6)
    torch.testing.assert_close(fast[1][0], loop[1][0], rtol=1e-5, atol=1e-6)
    # the reset matters: without it the new episodes' outputs differ
    plain = RecurrentActorCriticPolicy._process_sequence(
        feats, states, torch.zeros(n_seq * length), lstm
    )
    assert not torch.allclose(plain[0], fast[0])
    # a start inside a sequence: sb3-contrib's loop, exactly
    starts[2, 4] = 1.0
    inner = SequenceLstmPolicy._process_sequence(feats, states, starts.reshape(-1), lstm)
    ref = RecurrentActorCriticPolicy._process_sequence(feats, states, starts.reshape(-1), lstm)
    torch.testing.assert_close(inner[0], ref[0], rtol=0, atol=0)


@pytest.fixture(scope="module")
def lstm_run(tmp_path_factory: pytest.TempPathFactory) -> tuple[FsPath, Any]:
    out = tmp_path_factory.mktemp("ppo_lstm")
    made: list[Any] = []
    orig = training._algo_class

    def capture(algo: str) -> Any:
        cls = orig(algo)

        def build(*args: Any, **kwargs: Any) -> Any:
            made.append(cls(*args, **kwargs))
            return made[-1]

        return build

    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(training, "_algo_class", capture)
        train(
            "ppo_lstm",
            timesteps=512,
            seed=0,
            out=out,
            n_envs=4,
            observation="raw",
            checkpoint_freq=0,
            progress_bar=False,
            hyperparams=LSTM_HP,
            verbose=False,
        )
    return out, made[0]


def test_ppo_lstm_trains_on_raw_and_loads_pickle_free_with_its_memory(lstm_run: Any) -> None:
    out, model = lstm_run
    assert type(model).__name__ == "RecurrentPPO"
    assert isinstance(model.policy, SequenceLstmPolicy)
    doc = json.loads((out / "policy.json").read_text())
    assert doc["policy_class"] == "RecurrentActorCriticPolicy"
    assert doc["policy_kwargs"]["lstm_hidden_size"] == 8
    pol = LearnedPolicy.load(out)
    assert isinstance(pol.model, SequenceLstmPolicy) and pol.observation == "raw"
    # a sequence of raw observations: the loaded policy carries its memory as the model does
    env = gym.make("FTCMecanum-v0", observation="raw")
    obs, _ = env.reset(seed=5)
    state_a = state_b = None
    start = np.ones(1, dtype=bool)
    for _ in range(30):
        a, state_a = pol.predict(obs[None], state=state_a, episode_start=start)
        b, state_b = model.predict(
            pol.normalize(obs[None]), state=state_b, episode_start=start, deterministic=True
        )
        np.testing.assert_array_equal(a, b)
        start[:] = False
        obs, *_ = env.step(a[0])
    assert not np.allclose(state_a[0], 0.0)  # the memory is used


def test_zoo_file_of_ppo_lstm_is_read() -> None:
    hp = rl.load_hyperparams("ppo_lstm")
    assert hp["policy"] == "MlpLstmPolicy"
    planned, why = rl.planned_timesteps("ppo_lstm", 10_000, hp["n_envs"], hp)
    assert planned % (hp["n_envs"] * hp["n_steps"]) == 0 and "RecurrentPPO" in why


# -- batched evaluation ------------------------------------------------------------------
class _MemoryPolicy:
    """A numpy policy with memory (a running sum of observations, reset at episode
    starts) that acts on each row alone: batched and single runs must agree exactly."""

    def predict(
        self,
        obs: np.ndarray,
        state: Any = None,
        episode_start: Any = None,
        deterministic: bool = True,
    ) -> tuple[np.ndarray, Any]:
        o = np.asarray(obs, dtype=np.float64)
        batch = o.reshape(-1, o.shape[-1])
        mem = np.zeros_like(batch) if state is None else state.copy()
        if episode_start is not None:
            mem[np.asarray(episode_start).reshape(-1)] = 0.0
        mem = 0.98 * mem + batch
        act = np.tanh(0.02 * mem[:, :4] + 0.5).astype(np.float32)
        act[:, 1] = 0.1 * np.sin(mem[:, 2])
        return (act[0] if o.ndim == 1 else act), mem


@pytest.mark.parametrize("observation", ["estimate", "raw"])
def test_run_episodes_equals_run_episode_per_seed(observation: str) -> None:
    seeds = [11, 12, 13]
    kw = {"observation": observation, "timing": {"episode_time": 3.0}}
    rows = run_episodes(FTCMecanumVectorEnv(len(seeds), **kw), _MemoryPolicy(), seeds)
    env = gym.make("FTCMecanum-v0", **kw)
    for s, row in zip(seeds, rows, strict=True):
        one = run_episode(env, _MemoryPolicy(), s)
        assert row.keys() == one.keys()
        for k, v in one.items():
            assert row[k] == v or (v != v and row[k] != row[k]), (s, k, row[k], v)
    if observation == "raw":  # no estimator: no localization metrics
        assert "rmse_xy" not in rows[0]
    else:
        assert rows[0]["rmse_xy"] > 0
    with pytest.raises(ValueError, match="num_envs=3"):
        run_episodes(FTCMecanumVectorEnv(3, **kw), _MemoryPolicy(), [1, 2])


# -- statistics and settings -------------------------------------------------------------
def test_student_t_confidence_intervals() -> None:
    assert t_quantile_975(4) == 2.776 and t_quantile_975(1) == 12.706
    assert abs(t_quantile_975(200) - 1.9719) < 0.0005
    assert abs(t_quantile_975(31) - 2.0395) < 0.0005
    v = [1.0, 0.8, 0.9, 1.0, 0.7]
    s = summarize(v)
    assert s["mean"] == pytest.approx(0.88)
    assert s["ci95"] == pytest.approx(2.776 * np.std(v, ddof=1) / np.sqrt(5))
    assert summarize([0.5])["ci95"] is None
    with pytest.raises(ValueError, match="dof"):
        t_quantile_975(0)


@pytest.mark.parametrize(
    "kw, msg",
    [
        ({"entries": ("ppo/nope",)}, "entries"),
        ({"entries": ("dqn/raw",)}, "entries"),
        ({"seeds": 0}, "seeds"),
        ({"eval_seed": 10}, "eval_seed"),
        ({"dropout": 1.0}, "dropout"),
        ({"noise_scales": (-1.0,)}, "noise_scales"),
        ({"references": ("nope",)}, "references"),
        ({"noise_scales": (), "dropout": None, "camera_off": False}, "no test condition"),
    ],
)
def test_benchmark_config_refuses_bad_settings(kw: dict[str, Any], msg: str) -> None:
    with pytest.raises(ValueError, match=msg):
        BenchmarkConfig(**kw)


def test_cli_benchmark_rl_refuses_bad_flags(
    capsys: pytest.CaptureFixture[str], tmp_path: FsPath
) -> None:
    assert main(["benchmark-rl", "--entries", "ppo/nope", "--out", str(tmp_path)]) == 2
    assert "entries" in capsys.readouterr().err
    assert not (tmp_path / "benchmark.json").exists()


# -- the benchmark's files ---------------------------------------------------------------
def test_benchmark_rl_writes_tables_figure_json_and_reuses_finished_runs(tmp_path: FsPath) -> None:
    conf = tmp_path / "zoo"  # the shipped PPO file with small rollouts
    conf.mkdir()
    hp = rl.load_hyperparams("ppo")
    hp.update(
        n_envs=2,
        n_steps=32,
        batch_size=32,
        env_kwargs={**hp["env_kwargs"], "timing": {"episode_time": 2.0}},
    )
    (conf / "ppo.yml").write_text(yaml.safe_dump({"FTCMecanum-v0": hp}))
    cfg = BenchmarkConfig(
        entries=("ppo/raw_features",),
        seeds=2,
        timesteps=64,
        episodes=3,
        noise_scales=(1.0, 4.0),
        dropout=None,
        camera_off=True,
        references=("pure-pursuit",),
        workers=1,
        conf_dir=conf,
    )
    doc = benchmark_rl(cfg, tmp_path, progress=False)
    for f in ("benchmark.json", "benchmark.md", "benchmark.png"):
        assert (tmp_path / f).stat().st_size > 0
    assert json.loads((tmp_path / "benchmark.json").read_text())["summary"] == doc["summary"]
    assert [r["seed"] for r in doc["runs"]] == [0, 1000]
    assert doc["runs"][0]["train"]["timesteps"] == 64  # whole rollouts: 2 x 32
    s = doc["summary"]["ppo/raw_features"]["noise 1"]["success"]
    runs = [r["eval"]["noise 1"]["success_rate"] for r in doc["runs"]]
    assert s["values"] == runs and s["ci95"] is not None
    pp = doc["summary"]["pure-pursuit"]
    assert set(pp) == {"noise 1", "noise 4", "camera off"}
    assert pp["noise 1"]["success"]["ci95"] is None
    md = (tmp_path / "benchmark.md").read_text()
    assert "| ppo/raw_features |" in md and "| pure-pursuit |" in md and "camera off" in md
    # the episodes are the held-out seeds, in the conditions named
    ev = doc["runs"][1]["eval"]["camera off"]
    assert ev["episodes"] == 3.0 and ev["env_kwargs"]["camera"] == {"enabled": False}
    assert ev["env_kwargs"]["observation"] == "raw_features"
    assert ev["mean_time_s"] <= 2.0  # the training env's settings (not its curriculum)
    assert "random_start" not in ev["env_kwargs"]
    # a second run with the same settings reuses both runs; new settings train anew
    again = benchmark_rl(cfg, tmp_path, progress=False)
    assert again["cost"]["reused_runs"] == 2 and again["runs"] == doc["runs"]
    job = benchmark_rl_module._Job(
        "ppo/raw_features", 0, tmp_path / "runs" / "ppo_raw_features" / "seed0"
    )
    assert benchmark_rl_module._load_done(job, benchmark_rl_module._run_key(cfg, job.entry, 0))
    for change in ({"episodes": 2}, {"conf_dir": None}):  # other episodes, hyperparameters
        other = BenchmarkConfig(**{**cfg.__dict__, **change})
        key = benchmark_rl_module._run_key(other, job.entry, 0)
        assert benchmark_rl_module._load_done(job, key) is None, change
