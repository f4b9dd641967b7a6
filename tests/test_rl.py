"""Stable-Baselines3 training, saving/loading, the SB3 vector envs and ``ftc-gym evaluate``.

Training runs are tiny smoke runs (a few thousand steps, small networks): they check the
plumbing (files, normalisation statistics, determinism), not learning.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path as FsPath
from typing import Any

import numpy as np
import pytest

pytest.importorskip("stable_baselines3")

import torch  # noqa: E402
from stable_baselines3 import PPO, SAC  # noqa: E402
from stable_baselines3.common.vec_env import (  # noqa: E402
    DummyVecEnv,
    SubprocVecEnv,
    VecCheckNan,
    VecNormalize,
)

import ftc_gym  # noqa: E402
from ftc_gym.agents import rl, training  # noqa: E402
from ftc_gym.agents.rl import LearnedPolicy, load_hyperparams, make_vec_env_for, train  # noqa: E402
from ftc_gym.agents.sb3_vec import FTCSB3VecEnv  # noqa: E402
from ftc_gym.cli import main  # noqa: E402
from ftc_gym.experiments.evaluation import POLICY_NAMES, evaluate  # noqa: E402
from ftc_gym.vector import FTCMecanumVectorEnv  # noqa: E402

REPO = FsPath(__file__).resolve().parents[1]
OBS_SHAPE = (16,)
SHORT = ftc_gym.Timing(episode_time=1.0)  # 100 control steps: episodes end often

PPO_HP: dict[str, Any] = {
    "n_steps": 256,
    "batch_size": 256,
    "n_epochs": 1,
    "normalize": {"norm_obs": True, "norm_reward": True, "clip_obs": 10.0},
    "policy_kwargs": {"net_arch": [32, 32]},
}
SAC_HP: dict[str, Any] = {
    "learning_starts": 100,
    "batch_size": 64,
    "buffer_size": 1000,
    "train_freq": 8,
    "gradient_steps": 1,
    "normalize": {"norm_obs": True, "norm_reward": False, "clip_obs": 10.0},
    "policy_kwargs": {"net_arch": [32, 32]},
}
TRAINING_KEYS = {
    "algo",
    "timesteps",
    "timesteps_requested",
    "seed",
    "vec",
    "n_envs",
    "observation",
    "wall_time_s",
    "fps",
    "env_kwargs",
    "env_kwargs_format",
    "policy_period",
    "conf_file",
    "hyperparams",
    "mean_return",
    "success_rate",
}


def train_ppo(out: FsPath, seed: int = 0) -> tuple[rl.TrainResult, Any]:
    """The PPO smoke run, and the in-memory model ``train`` built (captured)."""
    made: list[Any] = []
    orig = training._algo_class

    def capture(algo: str) -> Any:
        cls = orig(algo)

        def build(*args: Any, **kwargs: Any) -> Any:
            model = cls(*args, **kwargs)
            made.append(model)
            return model

        return build

    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(training, "_algo_class", capture)
        res = train(
            "ppo",
            timesteps=2048,
            seed=seed,
            out=out,
            vec="native",
            n_envs=4,
            checkpoint_freq=0,
            progress_bar=False,
            hyperparams=PPO_HP,
        )
    assert len(made) == 1
    return res, made[0]


@pytest.fixture(scope="module")
def ppo_run(tmp_path_factory: pytest.TempPathFactory) -> tuple[FsPath, rl.TrainResult, Any]:
    out = tmp_path_factory.mktemp("ppo")
    res, model = train_ppo(out)
    return out, res, model


def sample_obs(n: int = 8, seed: int = 3, steps: int = 30) -> np.ndarray:
    """A batch of real estimate observations (after some random-action steps)."""
    env = FTCSB3VecEnv(n)
    env.seed(seed)
    obs = env.reset()
    rng = np.random.default_rng(seed)
    batch = [obs]
    for _ in range(steps):
        obs, *_ = env.step(rng.uniform(-1.0, 1.0, (n, 4)))
        batch.append(obs)
    return np.concatenate(batch[::10])


# -- training ----------------------------------------------------------------------------
def test_ppo_smoke_run_writes_model_stats_and_metadata(ppo_run: Any) -> None:
    out, res, _ = ppo_run
    for name in ("model.zip", "vecnormalize.pkl", "training.json"):
        assert (out / name).is_file(), name
    assert res.model_path == str(out / "model.zip")
    assert res.stats_path == str(out / "vecnormalize.pkl")
    assert res.timesteps == res.timesteps_requested == 2048
    assert res.wall_time_s > 0 and res.fps > 0
    meta = json.loads((out / "training.json").read_text())
    assert set(meta) == TRAINING_KEYS
    assert meta["env_kwargs_format"] == "data" and meta["conf_file"] is None
    assert meta["algo"] == "ppo"
    assert meta["timesteps"] == 2048
    assert meta["seed"] == 0
    assert meta["vec"] == "native"
    assert meta["n_envs"] == 4
    assert meta["observation"] == "estimate"
    assert meta["env_kwargs"] == {}
    assert meta["wall_time_s"] > 0 and meta["fps"] > 0
    model = PPO.load(out / "model.zip", device="cpu")
    assert model.num_timesteps == 2048
    assert model.observation_space.shape == OBS_SHAPE
    assert model.action_space.shape == (4,)
    vn = VecNormalize.load(str(out / "vecnormalize.pkl"), FTCSB3VecEnv(1))
    assert vn.norm_obs and vn.norm_reward
    assert vn.obs_rms.count > 2048  # statistics were updated during training
    assert not np.allclose(vn.obs_rms.var, 1.0)


def test_sac_smoke_run_on_dummy_vec_env(tmp_path: FsPath) -> None:
    res = train(
        "sac",
        timesteps=300,
        seed=0,
        out=tmp_path,
        vec="dummy",
        n_envs=1,
        checkpoint_freq=0,
        progress_bar=False,
        hyperparams=SAC_HP,
    )
    for name in ("model.zip", "vecnormalize.pkl", "training.json", "policy.json", "policy.pt"):
        assert (tmp_path / name).is_file(), name
    assert (res.timesteps, res.timesteps_requested) == (304, 300)  # whole train_freq chunks
    meta = json.loads((tmp_path / "training.json").read_text())
    assert set(meta) == TRAINING_KEYS
    assert (meta["algo"], meta["vec"], meta["n_envs"], meta["timesteps"]) == (
        "sac",
        "dummy",
        1,
        304,
    )
    sb3 = LearnedPolicy.load(tmp_path / "model.zip", trust_pickle=True)
    assert isinstance(sb3.model, SAC)
    assert sb3.model.num_timesteps == 304
    assert sb3.model._n_updates > 0  # gradient steps ran after learning_starts
    pol = LearnedPolicy.load(tmp_path)  # the project's format: no pickle
    obs = sample_obs(2)
    act, _ = pol.predict(obs)
    assert act.shape == (len(obs), 4)
    assert np.all(np.abs(act) <= 1.0)
    np.testing.assert_array_equal(act, sb3.predict(obs)[0])


def test_saved_policy_predicts_as_the_in_memory_model(ppo_run: Any) -> None:
    out, _, model = ppo_run
    obs = sample_obs()
    vn = VecNormalize.load(str(out / "vecnormalize.pkl"), FTCSB3VecEnv(1))
    norm = vn.normalize_obs(obs)
    assert norm.dtype == np.float32
    assert not np.allclose(norm, obs)  # the normalisation is not the identity
    expected, _ = model.predict(norm, deterministic=True)
    pol = LearnedPolicy.load(out)  # policy.json + policy.pt: loads without pickle
    assert type(pol.model).__name__ == "ActorCriticPolicy"
    assert pol.observation == "estimate"
    np.testing.assert_array_equal(pol.normalize(obs), norm)
    got, _ = pol.predict(obs)  # deterministic by default
    np.testing.assert_array_equal(got, expected)
    again = LearnedPolicy.load(out / "model.zip", trust_pickle=True)
    assert isinstance(again.model, PPO)
    np.testing.assert_array_equal(again.predict(obs, deterministic=True)[0], expected)
    # one observation at a time (as evaluate's single env) gives the same actions
    single, _ = pol.predict(obs[0])
    assert single.shape == (4,)
    np.testing.assert_allclose(single, expected[0], rtol=1e-5, atol=1e-7)  # batched BLAS


def test_load_policy_saved_without_obs_normalisation(tmp_path: FsPath) -> None:
    hp = {
        "n_steps": 64,
        "batch_size": 64,
        "n_epochs": 1,
        "normalize": {"norm_obs": False, "norm_reward": True},
    }
    train(
        "ppo",
        timesteps=64,
        seed=0,
        out=tmp_path,
        vec="native",
        n_envs=1,
        checkpoint_freq=0,
        progress_bar=False,
        hyperparams=hp,
    )
    pol = LearnedPolicy.load(tmp_path)
    assert pol.obs_rms is None
    obs = sample_obs(2)
    np.testing.assert_array_equal(pol.normalize(obs), obs)
    np.testing.assert_array_equal(
        pol.predict(obs)[0], pol.model.predict(obs, deterministic=True)[0]
    )


def test_training_with_a_fixed_seed_is_reproducible(ppo_run: Any, tmp_path: FsPath) -> None:
    out, _, model = ppo_run
    _, again = train_ppo(tmp_path, seed=0)
    a = model.policy.state_dict()
    b = again.policy.state_dict()
    assert a.keys() == b.keys()
    for k in a:
        assert torch.equal(a[k], b[k]), k
    saved = PPO.load(tmp_path / "model.zip", device="cpu").policy.state_dict()
    for k in a:
        assert torch.equal(a[k], saved[k]), k
    va = VecNormalize.load(str(out / "vecnormalize.pkl"), FTCSB3VecEnv(1))
    vb = VecNormalize.load(str(tmp_path / "vecnormalize.pkl"), FTCSB3VecEnv(1))
    np.testing.assert_array_equal(va.obs_rms.mean, vb.obs_rms.mean)
    np.testing.assert_array_equal(va.obs_rms.var, vb.obs_rms.var)


def test_load_hyperparams() -> None:
    for algo in rl.ALGOS:
        hp = load_hyperparams(algo)
        assert hp["n_timesteps"] > 0 and hp["n_envs"] >= 1
        assert hp["normalize"]["norm_obs"] is True
    with pytest.raises(ValueError, match="ppo"):
        load_hyperparams("bogus")


# -- SB3 vector envs ---------------------------------------------------------------------
def test_subproc_vec_env_matches_dummy_and_native() -> None:
    envs = {kind: make_vec_env_for(2, 0, kind) for kind in ("subproc", "dummy", "native")}
    try:
        assert isinstance(envs["subproc"], SubprocVecEnv)
        assert isinstance(envs["dummy"], DummyVecEnv)
        first = {k: e.reset() for k, e in envs.items()}
        for k, o in first.items():
            assert o.shape == (2, *OBS_SHAPE) and o.dtype == np.float32, k
        np.testing.assert_array_equal(first["subproc"], first["dummy"])
        np.testing.assert_array_equal(first["native"], first["dummy"])
        rng = np.random.default_rng(0)
        for t in range(20):
            a = rng.uniform(-1.0, 1.0, (2, 4)).astype(np.float32)
            res = {k: e.step(a) for k, e in envs.items()}
            for k in ("subproc", "native"):
                np.testing.assert_array_equal(res[k][0], res["dummy"][0], err_msg=f"{k} {t}")
                np.testing.assert_allclose(
                    res[k][1], res["dummy"][1], rtol=1e-6, err_msg=f"{k} {t}"
                )
                assert not res[k][2].any()
        assert not np.array_equal(res["dummy"][0][0], res["dummy"][0][1])  # seeds 0 and 1
        again = envs["subproc"].reset()
        assert again.shape == (2, *OBS_SHAPE) and np.isfinite(again).all()
    finally:
        for e in envs.values():
            e.close()


def test_native_sb3_vec_env_has_no_nans_and_sb3_infos() -> None:
    n = 4
    env = VecCheckNan(FTCSB3VecEnv(n, timing=SHORT), raise_exception=True)
    env.seed(0)
    obs = env.reset()
    assert obs.shape == (n, *OBS_SHAPE) and obs.dtype == np.float32
    rng = np.random.default_rng(0)
    ends = truncs = 0
    for _ in range(2000 // n):
        obs, rew, dones, infos = env.step(rng.uniform(-1.0, 1.0, (n, 4)).astype(np.float32))
        assert obs.shape == (n, *OBS_SHAPE) and obs.dtype == np.float32
        assert rew.shape == (n,) and rew.dtype == np.float32
        assert dones.shape == (n,) and dones.dtype == np.bool_
        assert len(infos) == n
        for i in range(n):
            if not dones[i]:
                assert infos[i] == {}
                continue
            ends += 1
            d = infos[i]
            term = d["terminal_observation"]
            assert isinstance(term, np.ndarray)
            assert term.shape == OBS_SHAPE and term.dtype == np.float32
            assert np.isfinite(term).all()
            assert not np.array_equal(term, obs[i])  # obs is the next episode's first
            assert isinstance(d["TimeLimit.truncated"], bool)
            truncs += d["TimeLimit.truncated"]
            assert isinstance(d["is_success"], bool)
            loc = d["localization"]
            assert isinstance(loc, dict) and loc
            assert isinstance(loc["rmse_xy"], float) and np.isfinite(loc["rmse_xy"])
            assert all(type(v) in (int, float) for v in loc.values()), loc  # plain numbers
    assert ends >= 2000 // 100  # 1 s episodes: at least one end per 100 steps
    assert truncs > 0


def test_native_sb3_vec_env_equals_native_vector_env() -> None:
    n, seed = 3, 7
    sb3 = FTCSB3VecEnv(n, timing=SHORT)
    native = FTCMecanumVectorEnv(n, autoreset_mode="SameStep", timing=SHORT)
    sb3.seed(seed)
    obs = sb3.reset()
    ref, _ = native.reset(seed=seed)
    np.testing.assert_array_equal(obs, ref)
    rng = np.random.default_rng(1)
    ended = 0
    for t in range(250):  # through autoresets
        a = rng.uniform(-1.0, 1.0, (n, 4))
        obs, rew, dones, infos = sb3.step(a)
        ref, r, term, trunc, info = native.step(a)
        np.testing.assert_array_equal(obs, ref, err_msg=str(t))
        np.testing.assert_array_equal(rew, r.astype(np.float32))
        np.testing.assert_array_equal(dones, term | trunc)
        for i in np.flatnonzero(dones):
            ended += 1
            np.testing.assert_array_equal(infos[i]["terminal_observation"], info["final_obs"][i])
            assert infos[i]["TimeLimit.truncated"] == bool(trunc[i] and not term[i])
    assert ended >= n * 2
    # a fresh seed gives the same first observations as the native env's reset
    sb3.seed(seed)
    np.testing.assert_array_equal(sb3.reset(), native.reset(seed=seed)[0])


# -- evaluation and the CLI --------------------------------------------------------------
def test_robust_policy_holds_up_where_the_shipped_one_fails() -> None:
    from ftc_gym.experiments.benchmark_rl import Condition, _evaluate_policy
    from ftc_gym.experiments.evaluation import load_policy

    conds = [
        Condition("noise 8", {"noise_scale": 8.0}),
        Condition("noise 16", {"noise_scale": 16.0}),
    ]
    got = {}
    for name in ("robust", "shipped"):
        pol, kw = load_policy(name)
        assert kw == {"observation": "estimate"}  # evaluated in the paper's world
        ev = _evaluate_policy(pol, kw, conds, 30, 100_000)
        got[name] = [ev[c.name]["success_rate"] for c in conds]
    # measured on seeds 100000..100029: robust 30 / 30 and 28 / 30, shipped 21 and 11
    assert got["robust"][0] == 1.0 and got["robust"][1] >= 0.9, got
    assert got["shipped"][1] < 0.5, got


def test_shipped_policy_succeeds_on_held_out_seeds(tmp_path: FsPath) -> None:
    for d in (
        rl.SHIPPED_DIR,
        rl.SHIPPED_DIR.with_name("shipped_truth"),
        rl.SHIPPED_DIR.with_name("shipped_robust"),
    ):
        assert (d / "policy.json").is_file() and (d / "policy.pt").is_file(), d
        assert not list(d.glob("*.pkl")) and not list(d.glob("*.zip")), d  # nothing pickled
    # measured: 100 / 100 on seeds 100000-100099 (README), so all of the first 5
    res = evaluate(["shipped"], episodes=5, seed=100_000, out=tmp_path, progress=False)
    assert res["shipped"]["success_rate"] == 1.0
    saved = json.loads((tmp_path / "evaluation.json").read_text())
    r = saved["shipped"]
    for k in ("success_rate", "mean_time_s", "mean_cross_track", "rmse_xy"):
        assert isinstance(r[k], float) and np.isfinite(r[k]), k
    assert r["success_rate"] == 1.0


def test_cli_evaluate_pure_pursuit(tmp_path: FsPath, capsys: pytest.CaptureFixture[str]) -> None:
    rc = main(
        [
            "evaluate",
            "--policy",
            "pure-pursuit",
            "--episodes",
            "2",
            "--out",
            str(tmp_path),
            "--no-progress",
        ]
    )
    assert rc == 0
    for name in ("evaluation.json", "evaluation.md", "evaluation.png"):
        assert (tmp_path / name).is_file() and (tmp_path / name).stat().st_size > 0, name
    assert (tmp_path / "evaluation.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    r = json.loads((tmp_path / "evaluation.json").read_text())["pure-pursuit"]
    assert r["episodes"] == 2.0
    # seeds 100000-1 (deterministic): both reach the end, in 12-13.5 s (measured 12.5, 12.8)
    assert r["success_rate"] == 1.0
    assert 12.0 <= r["mean_time_s"] <= 13.5
    assert "pure-pursuit" in (tmp_path / "evaluation.md").read_text()
    assert "pure-pursuit" in capsys.readouterr().out


def test_cli_evaluate_unknown_policy(tmp_path: FsPath, capsys: pytest.CaptureFixture[str]) -> None:
    rc = main(
        ["evaluate", "--policy", "nope", "--episodes", "1", "--out", str(tmp_path), "--no-progress"]
    )
    assert rc == 2
    err = capsys.readouterr().err
    assert "nope" in err
    for name in POLICY_NAMES:
        assert name in err
    assert not (tmp_path / "evaluation.json").exists()


@pytest.mark.parametrize("module", ["ftc_gym", "ftc_gym.agents.pure_pursuit"])
def test_import_stays_light(module: str) -> None:
    code = (
        f"import {module}, sys; "
        "heavy = [m for m in ('torch', 'stable_baselines3') if m in sys.modules]; "
        "assert not heavy, heavy"
    )
    proc = subprocess.run(
        [sys.executable, "-c", code], cwd=REPO, capture_output=True, text=True, timeout=60
    )
    assert proc.returncode == 0, proc.stderr


# -- loading cannot run code from the files (issue 13) ----------------------------------
class _Payload:
    """Unpickling this writes a marker file: proof that loading ran code."""

    def __init__(self, marker: FsPath) -> None:
        self.marker = str(marker)

    def __reduce__(self) -> tuple[Any, ...]:
        return (FsPath.write_text, (FsPath(self.marker), "ran"))


def test_pickled_files_are_refused_without_trust(
    ppo_run: Any, tmp_path: FsPath, capsys: pytest.CaptureFixture[str]
) -> None:
    import pickle
    import shutil

    out, _, _ = ppo_run
    marker = tmp_path / "pwned"
    bad = tmp_path / "crafted"
    bad.mkdir()
    shutil.copy(out / "model.zip", bad / "model.zip")
    (bad / "vecnormalize.pkl").write_bytes(pickle.dumps(_Payload(marker)))
    with pytest.raises(ValueError, match="trust_pickle"):
        LearnedPolicy.load(bad)
    with pytest.raises(ValueError, match="RUN CODE"):
        LearnedPolicy.load(bad / "model.zip")
    rc = main(
        [
            "evaluate",
            "--policy",
            str(bad),
            "--episodes",
            "1",
            "--out",
            str(tmp_path / "ev"),
            "--no-progress",
        ]
    )
    assert rc == 2 and "--trust-pickle" in capsys.readouterr().err
    assert not marker.exists()  # nothing ran
    # with explicit trust the file is loaded (and its payload runs: what the flag says)
    with pytest.raises(AttributeError):  # the payload is not a VecNormalize
        LearnedPolicy.load(bad, trust_pickle=True)
    assert marker.read_text() == "ran"


def test_project_format_rejects_code_in_its_files(ppo_run: Any, tmp_path: FsPath) -> None:
    import shutil

    out, _, _ = ppo_run
    marker = tmp_path / "pwned"
    d = tmp_path / "p"
    d.mkdir()
    shutil.copy(out / "policy.json", d / "policy.json")
    torch.save({"x": _Payload(marker)}, d / "policy.pt")  # a pickle where weights belong
    with pytest.raises(Exception, match="(?i)weights only|unsupported|global"):
        LearnedPolicy.load(d)
    assert not marker.exists()
    doc = json.loads((out / "policy.json").read_text())
    doc["policy_kwargs"]["activation_fn"] = {"class": "os.system"}
    (d / "policy.json").write_text(json.dumps(doc))
    shutil.copy(out / "policy.pt", d / "policy.pt")
    with pytest.raises(ValueError, match="unknown class"):
        LearnedPolicy.load(d)


def test_a_zip_path_loads_that_file(ppo_run: Any, tmp_path: FsPath) -> None:
    """``d/ppo_estimate.zip`` loads that file (not ``d/model.zip``); an SB3 checkpoint
    ``ppo_<N>_steps.zip`` loads with its own ``ppo_vecnormalize_<N>_steps.pkl``."""
    import shutil

    out, _, model = ppo_run
    obs = sample_obs(2)
    d = tmp_path / "d"
    d.mkdir()
    shutil.copy(out / "model.zip", d / "ppo_estimate.zip")
    shutil.copy(out / "vecnormalize.pkl", d / "vecnormalize.pkl")
    other = PPO(
        "MlpPolicy", FTCSB3VecEnv(1), seed=123, device="cpu", policy_kwargs={"net_arch": [8]}
    )
    other.save(d / "model.zip")  # a different model beside it
    want = LearnedPolicy.load(out / "model.zip", trust_pickle=True).predict(obs)[0]
    got = LearnedPolicy.load(d / "ppo_estimate.zip", trust_pickle=True).predict(obs)[0]
    np.testing.assert_array_equal(got, want)
    ck = tmp_path / "checkpoints"
    ck.mkdir()
    shutil.copy(out / "model.zip", ck / "ppo_100000_steps.zip")
    shutil.copy(out / "vecnormalize.pkl", ck / "ppo_vecnormalize_100000_steps.pkl")
    pol = LearnedPolicy.load(ck / "ppo_100000_steps.zip", trust_pickle=True)
    assert pol.obs_rms is not None
    np.testing.assert_array_equal(pol.predict(obs)[0], want)
    with pytest.raises(FileNotFoundError, match="no policy"):
        LearnedPolicy.load(ck / "ppo_200000_steps.zip", trust_pickle=True)
