"""Stable-Baselines3 training and loading for ``FTCMecanum-v0`` (PPO and SAC).

Policies act on the observation the env gives (the EKF estimate by default, or the
truth for an oracle). Training runs on the native vector env (:mod:`agents.sb3_vec`,
default where it is faster) or on SB3's ``SubprocVecEnv`` over the registered id
``ftc_gym:FTCMecanum-v0``; observations (and, for PPO, rewards) are normalised with
``VecNormalize``, whose statistics are saved beside the model.
"""

from __future__ import annotations

import json
import time
from dataclasses import dataclass
from pathlib import Path as FsPath
from typing import Any

import numpy as np
import yaml

import ftc_gym  # noqa: F401  (registers the env)

__all__ = ["ALGOS", "load_hyperparams", "make_vec_env_for", "train", "LearnedPolicy",
           "SHIPPED_DIR"]  # fmt: skip

HYPERPARAMS = FsPath(__file__).with_name("hyperparams.yml")
SHIPPED_DIR = FsPath(__file__).with_name("shipped")
ENV_ID = "FTCMecanum-v0"
ALGOS = ("ppo", "sac")
VEC_KINDS = ("native", "subproc", "dummy")


def _algo_class(algo: str) -> Any:
    from stable_baselines3 import PPO, SAC

    classes = {"ppo": PPO, "sac": SAC}
    if algo not in classes:
        raise ValueError(f"algo must be one of {ALGOS}, got {algo!r}")
    return classes[algo]


def load_hyperparams(algo: str, path: str | FsPath = HYPERPARAMS, env_id: str = ENV_ID
                     ) -> dict[str, Any]:  # fmt: skip
    """The hyperparameters of ``algo`` for ``env_id`` from the YAML file."""
    _algo_class(algo)
    with open(path) as fh:
        table = yaml.safe_load(fh)
    try:
        return dict(table[env_id][algo])
    except KeyError:
        raise ValueError(f"{path} has no entry {env_id}/{algo}") from None


def make_vec_env_for(
    n_envs: int, seed: int, vec: str = "native", observation: str = "estimate",
    env_kwargs: dict[str, Any] | None = None,
) -> Any:  # fmt: skip
    """A monitored SB3 ``VecEnv`` of ``n_envs`` robots (``vec``: native, subproc, dummy)."""
    from stable_baselines3.common.env_util import make_vec_env
    from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv, VecMonitor

    if vec not in VEC_KINDS:
        raise ValueError(f"vec must be one of {VEC_KINDS}, got {vec!r}")
    kw = dict(env_kwargs or {})
    kw["observation"] = observation
    if vec == "native":
        from agents.sb3_vec import FTCSB3VecEnv

        env = VecMonitor(FTCSB3VecEnv(n_envs, **kw), info_keywords=("is_success",))
        env.seed(seed)
        return env
    cls = SubprocVecEnv if vec == "subproc" else DummyVecEnv
    vkw = {"start_method": "fork"} if vec == "subproc" else None
    return make_vec_env(f"ftc_gym:{ENV_ID}", n_envs=n_envs, seed=seed, env_kwargs=kw,
                        vec_env_cls=cls, vec_env_kwargs=vkw,
                        monitor_kwargs={"info_keywords": ()})  # fmt: skip


def _env_kwargs(kw: dict[str, Any]) -> dict[str, Any]:
    """YAML env overrides -> make keywords (``reward`` becomes :class:`RewardWeights`)."""
    from ftc_gym.config import RewardWeights

    out = dict(kw)
    if isinstance(out.get("reward"), dict):
        out["reward"] = RewardWeights(**out["reward"])
    return out


@dataclass(frozen=True)
class TrainResult:
    """Where a training run saved its files, and what it cost."""

    model_path: str
    stats_path: str
    wall_time_s: float
    timesteps: int
    fps: float


def train(
    algo: str = "ppo",
    timesteps: int | None = None,
    seed: int = 0,
    out: str | FsPath = "runs/ppo",
    vec: str = "native",
    observation: str = "estimate",
    n_envs: int | None = None,
    checkpoint_freq: int = 100_000,
    progress_bar: bool = True,
    hyperparams: dict[str, Any] | None = None,
    env_kwargs: dict[str, Any] | None = None,
) -> TrainResult:
    """Train ``algo`` on ``FTCMecanum-v0`` and save ``model.zip`` + ``vecnormalize.pkl``."""
    import torch
    from stable_baselines3.common.callbacks import CheckpointCallback
    from stable_baselines3.common.vec_env import VecNormalize

    torch.set_num_threads(1)  # measured faster here; avoids OpenMP contention with numba
    hp = load_hyperparams(algo) if hyperparams is None else dict(hyperparams)
    total = int(timesteps if timesteps is not None else hp.pop("n_timesteps", 100_000))
    hp.pop("n_timesteps", None)
    if total < 1:
        raise ValueError(f"timesteps must be >= 1, got {total}")
    n = int(n_envs if n_envs is not None else hp.pop("n_envs", 8))
    hp.pop("n_envs", None)
    norm = hp.pop("normalize", None)
    policy = hp.pop("policy", "MlpPolicy")
    env_kwargs = _env_kwargs({**hp.pop("env_kwargs", {}), **(env_kwargs or {})})
    outdir = FsPath(out)
    outdir.mkdir(parents=True, exist_ok=True)
    env = make_vec_env_for(n, seed, vec, observation, env_kwargs)
    if norm:
        env = VecNormalize(env, gamma=hp.get("gamma", 0.99), **norm)
    model = _algo_class(algo)(policy, env, seed=seed, device="cpu", verbose=0, **hp)
    callbacks = []
    if checkpoint_freq:
        callbacks.append(CheckpointCallback(max(checkpoint_freq // n, 1),
                                            str(outdir / "checkpoints"), name_prefix=algo,
                                            save_vecnormalize=bool(norm)))  # fmt: skip
    t0 = time.perf_counter()
    model.learn(total, callback=callbacks or None, progress_bar=progress_bar)
    wall = time.perf_counter() - t0
    model_path = outdir / "model.zip"
    stats_path = outdir / "vecnormalize.pkl"
    model.save(model_path)
    if norm:
        env.save(str(stats_path))
    meta = {"algo": algo, "timesteps": total, "seed": seed, "vec": vec, "n_envs": n,
            "observation": observation, "wall_time_s": wall, "fps": total / wall,
            "policy_period": (env_kwargs or {}).get("policy_period"),
            "env_kwargs": {k: repr(v) for k, v in (env_kwargs or {}).items()}}  # fmt: skip
    (outdir / "training.json").write_text(json.dumps(meta, indent=2))
    env.close()
    return TrainResult(str(model_path), str(stats_path) if norm else "", wall, total,
                       total / wall)  # fmt: skip


class LearnedPolicy:
    """A saved SB3 model plus its ``VecNormalize`` statistics, with SB3's ``predict``.

    ``LearnedPolicy.load("agents/shipped")`` reads ``model.zip``, ``vecnormalize.pkl``
    (if present) and ``training.json`` from a folder.
    """

    def __init__(self, model: Any, obs_rms: Any = None, clip_obs: float = 10.0,
                 epsilon: float = 1e-8, meta: dict[str, Any] | None = None) -> None:  # fmt: skip
        self.model = model
        self.obs_rms = obs_rms
        self.clip_obs = clip_obs
        self.epsilon = epsilon
        self.meta = meta or {}

    @classmethod
    def load(cls, folder: str | FsPath) -> LearnedPolicy:
        """Load a policy saved by :func:`train` (a folder, or a path to ``model.zip``)."""
        import pickle

        p = FsPath(folder)
        if p.suffix == ".zip":
            p = p.parent
        if not (p / "model.zip").is_file():
            raise FileNotFoundError(f"no model.zip in {p}")
        tj = p / "training.json"
        meta = json.loads(tj.read_text()) if tj.is_file() else {}
        algo = meta.get("algo", "ppo")
        model = _algo_class(algo).load(p / "model.zip", device="cpu")
        obs_rms, clip, eps = None, 10.0, 1e-8
        if (p / "vecnormalize.pkl").is_file():
            with open(p / "vecnormalize.pkl", "rb") as fh:
                vn = pickle.load(fh)
            if vn.norm_obs:  # without norm_obs VecNormalize has no obs_rms
                obs_rms, clip, eps = vn.obs_rms, vn.clip_obs, vn.epsilon
        return cls(model, obs_rms, clip, eps, meta=meta)

    @property
    def observation(self) -> str:
        """The observation mode the policy was trained on."""
        return str(self.meta.get("observation", "estimate"))

    @property
    def make_kwargs(self) -> dict[str, Any]:
        """``gymnasium.make`` keywords that evaluation needs to match training."""
        kw: dict[str, Any] = {"observation": self.observation}
        if self.meta.get("policy_period") is not None:
            kw["policy_period"] = float(self.meta["policy_period"])
        return kw

    def normalize(self, obs: np.ndarray) -> np.ndarray:
        """Observations as the policy saw them in training (VecNormalize's transform)."""
        if self.obs_rms is None:
            return obs
        o = (obs - self.obs_rms.mean) / np.sqrt(self.obs_rms.var + self.epsilon)
        return np.clip(o, -self.clip_obs, self.clip_obs).astype(np.float32)

    def predict(
        self, observation: np.ndarray, state: Any = None, episode_start: Any = None,
        deterministic: bool = True,
    ) -> tuple[np.ndarray, Any]:  # fmt: skip
        """SB3's ``predict`` on raw env observations (normalised here)."""
        return self.model.predict(
            self.normalize(np.asarray(observation)),
            state=state,
            episode_start=episode_start,
            deterministic=deterministic,
        )
