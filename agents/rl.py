"""Stable-Baselines3 training and loading for ``FTCMecanum-v0`` (PPO and SAC).

Policies act on the observation the env gives (the EKF estimate by default, or the
truth for an oracle). Training runs on the native vector env (:mod:`ftc_gym.agents.sb3_vec`,
default where it is faster) or on SB3's ``SubprocVecEnv`` over the registered id
``ftc_gym:FTCMecanum-v0``; observations (and, for PPO, rewards) are normalised with
``VecNormalize``, whose statistics are saved beside the model.
"""

from __future__ import annotations

import json
import math
import time
from dataclasses import dataclass
from pathlib import Path as FsPath
from typing import Any

import numpy as np
import yaml

import ftc_gym  # noqa: F401  (registers the env)

__all__ = ["ALGOS", "load_hyperparams", "make_vec_env_for", "train", "LearnedPolicy",
           "SHIPPED_DIR", "save_policy", "POLICY_FORMAT"]  # fmt: skip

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
        from ftc_gym.agents.sb3_vec import FTCSB3VecEnv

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
    # the project's own format beside SB3's: what `ftc-gym evaluate` loads without pickle
    rms = env.obs_rms if norm and env.norm_obs else None
    save_policy(outdir, model.policy, rms, env.clip_obs if rms is not None else 10.0,
                env.epsilon if rms is not None else 1e-8, meta)  # fmt: skip
    env.close()
    return TrainResult(str(model_path), str(stats_path) if norm else "", wall, total,
                       total / wall)  # fmt: skip


#: The project's own policy format: weights and settings that loading cannot run code from.
POLICY_FORMAT = "ftc_gym.policy/1"
POLICY_JSON = "policy.json"
POLICY_WEIGHTS = "policy.pt"


def _policy_registry() -> dict[str, Any]:
    """The SB3 classes a policy file may name (loading never imports anything else)."""
    import torch.nn as nn
    from stable_baselines3.common.policies import ActorCriticPolicy
    from stable_baselines3.common.torch_layers import FlattenExtractor
    from stable_baselines3.sac.policies import SACPolicy
    from torch.optim import Adam

    return {
        "ActorCriticPolicy": ActorCriticPolicy, "SACPolicy": SACPolicy,
        "FlattenExtractor": FlattenExtractor, "Adam": Adam,
        "Tanh": nn.Tanh, "ReLU": nn.ReLU, "ELU": nn.ELU, "LeakyReLU": nn.LeakyReLU,
    }  # fmt: skip


def _box_json(space: Any) -> dict[str, Any]:
    """A Box as strict JSON (infinite bounds as the strings "inf" / "-inf")."""

    def vals(a: Any) -> list[Any]:
        return [float(x) if math.isfinite(x) else ("inf" if x > 0 else "-inf")
                for x in np.asarray(a, dtype=np.float64).ravel()]  # fmt: skip

    return {"low": vals(space.low), "high": vals(space.high), "shape": list(space.shape),
            "dtype": str(np.dtype(space.dtype))}  # fmt: skip


def _box_of(d: dict[str, Any]) -> Any:
    from gymnasium import spaces

    dt = np.dtype(d["dtype"])
    low = np.array([float(x) for x in d["low"]], dtype=dt).reshape(d["shape"])
    high = np.array([float(x) for x in d["high"]], dtype=dt).reshape(d["shape"])
    return spaces.Box(low, high, dtype=dt)


def _json_value(v: Any, names: dict[type, str]) -> Any:
    """Constructor arguments as JSON: classes by registry name, the rest as data."""
    if isinstance(v, type):
        if v not in names:
            raise ValueError(f"cannot save a policy built with {v!r} (not in the registry)")
        return {"class": names[v]}
    if isinstance(v, dict):
        return {k: _json_value(x, names) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [_json_value(x, names) for x in v]
    if v is None or isinstance(v, (bool, int, float, str)):
        return v
    raise ValueError(f"cannot save a policy argument {v!r} as data")


def _from_json(v: Any, reg: dict[str, Any]) -> Any:
    if isinstance(v, dict) and set(v) == {"class"}:
        if v["class"] not in reg:
            raise ValueError(f"policy file names an unknown class {v['class']!r}")
        return reg[v["class"]]
    if isinstance(v, dict):
        return {k: _from_json(x, reg) for k, x in v.items()}
    if isinstance(v, list):
        return [_from_json(x, reg) for x in v]
    return v


def save_policy(folder: str | FsPath, policy: Any, obs_rms: Any = None, clip_obs: float = 10.0,
                epsilon: float = 1e-8, meta: dict[str, Any] | None = None) -> FsPath:  # fmt: skip
    """Save an SB3 policy (``model.policy``) in the project's format, which loading cannot
    execute code from: ``policy.pt`` (the weights, read back with ``torch.load(...,
    weights_only=True)``) and ``policy.json`` (the network's settings by name, the
    observation normalisation's statistics and the training settings, as data)."""
    import torch

    reg = _policy_registry()
    names = {cls: name for name, cls in reg.items()}
    params = dict(policy._get_constructor_parameters())  # noqa: SLF001 - SB3's own API
    obs_space, act_space = params.pop("observation_space"), params.pop("action_space")
    params.pop("lr_schedule", None)
    if type(policy) not in names:
        raise ValueError(f"cannot save a {type(policy).__name__} (not in the registry)")
    doc = {
        "format": POLICY_FORMAT,
        "policy_class": names[type(policy)],
        "policy_kwargs": _json_value(params, names),
        "observation_space": _box_json(obs_space),
        "action_space": _box_json(act_space),
        "normalization": None if obs_rms is None else {
            "mean": np.asarray(obs_rms.mean, dtype=np.float64).tolist(),
            "var": np.asarray(obs_rms.var, dtype=np.float64).tolist(),
            "clip_obs": float(clip_obs), "epsilon": float(epsilon)},
        "training": meta or {},
    }  # fmt: skip
    out = FsPath(folder)
    out.mkdir(parents=True, exist_ok=True)
    torch.save(policy.state_dict(), out / POLICY_WEIGHTS)
    (out / POLICY_JSON).write_text(json.dumps(doc, indent=2, allow_nan=False) + "\n")
    return out


class LearnedPolicy:
    """A trained policy plus its observation normalisation, with SB3's ``predict``.

    ``LearnedPolicy.load("agents/shipped")`` reads the project's own format
    (``policy.json`` + ``policy.pt``: nothing in them can run code). SB3's own files
    (``model.zip``, ``vecnormalize.pkl``, checkpoints) are pickles: loading one runs
    whatever code it holds, so it needs ``trust_pickle=True`` (``--trust-pickle``).
    """

    def __init__(self, model: Any, obs_rms: Any = None, clip_obs: float = 10.0,
                 epsilon: float = 1e-8, meta: dict[str, Any] | None = None) -> None:  # fmt: skip
        self.model = model
        self.obs_rms = obs_rms
        self.clip_obs = clip_obs
        self.epsilon = epsilon
        self.meta = meta or {}

    @classmethod
    def load(cls, path: str | FsPath, trust_pickle: bool = False) -> LearnedPolicy:
        """Load a policy: a folder in the project's format (``policy.json``), or, with
        ``trust_pickle``, an SB3 ``.zip`` file (that very file; its normalisation from a
        ``vecnormalize.pkl`` beside it or the checkpoint's ``*_vecnormalize_<N>_steps.pkl``)
        or a folder of ``model.zip`` (+ ``vecnormalize.pkl``)."""
        p = FsPath(path)
        if p.is_dir() and (p / POLICY_JSON).is_file():
            return cls._load_safe(p)
        if p.is_file() and p.suffix == ".zip":
            zip_path, folder = p, p.parent
        elif p.is_dir() and (p / "model.zip").is_file():
            zip_path, folder = p / "model.zip", p
        elif p.is_dir():
            raise FileNotFoundError(f"no {POLICY_JSON} (or model.zip) in {p}")
        else:
            raise FileNotFoundError(f"no policy at {p} (a folder or an SB3 .zip file)")
        if not trust_pickle:
            raise ValueError(
                f"{zip_path} is an SB3 zip: loading it unpickles and may RUN CODE from the "
                "file. Only if you trust it, pass trust_pickle=True (ftc-gym evaluate "
                "--trust-pickle); or convert it once with ftc_gym.agents.rl.save_policy"
            )
        return cls._load_pickled(zip_path, folder)

    @classmethod
    def _load_safe(cls, folder: FsPath) -> LearnedPolicy:
        import torch

        doc = json.loads((folder / POLICY_JSON).read_text())
        if doc.get("format") != POLICY_FORMAT:
            raise ValueError(f"{folder / POLICY_JSON}: format must be {POLICY_FORMAT!r}, "
                             f"got {doc.get('format')!r}")  # fmt: skip
        reg = _policy_registry()
        if doc["policy_class"] not in ("ActorCriticPolicy", "SACPolicy"):
            raise ValueError(f"unknown policy_class {doc['policy_class']!r}")
        policy_cls = reg[doc["policy_class"]]
        kwargs = _from_json(doc["policy_kwargs"], reg)
        policy = policy_cls(_box_of(doc["observation_space"]), _box_of(doc["action_space"]),
                            lambda _: 0.0, **kwargs)  # fmt: skip
        state = torch.load(folder / POLICY_WEIGHTS, map_location="cpu", weights_only=True)
        policy.load_state_dict(state)
        policy.set_training_mode(False)
        obs_rms, clip, eps = None, 10.0, 1e-8
        nz = doc.get("normalization")
        if nz:
            from stable_baselines3.common.running_mean_std import RunningMeanStd

            obs_rms = RunningMeanStd(shape=(len(nz["mean"]),))
            obs_rms.mean = np.array(nz["mean"], dtype=np.float64)
            obs_rms.var = np.array(nz["var"], dtype=np.float64)
            clip, eps = float(nz["clip_obs"]), float(nz["epsilon"])
        return cls(policy, obs_rms, clip, eps, meta=doc.get("training", {}))

    @classmethod
    def _load_pickled(cls, zip_path: FsPath, folder: FsPath) -> LearnedPolicy:
        import pickle
        import re

        tj = folder / "training.json"
        meta = json.loads(tj.read_text()) if tj.is_file() else {}
        algo = meta.get("algo", "ppo")
        m = re.match(r"(.*)_(\d+)_steps$", zip_path.stem)
        model = _algo_class(algo).load(zip_path, device="cpu")
        obs_rms, clip, eps = None, 10.0, 1e-8
        stats = folder / "vecnormalize.pkl"
        if m:  # an SB3 checkpoint: its own statistics
            stats = folder / f"{m.group(1)}_vecnormalize_{m.group(2)}_steps.pkl"
        if stats.is_file():
            with open(stats, "rb") as fh:
                vn = pickle.load(fh)
            if vn.norm_obs:  # without norm_obs VecNormalize has no obs_rms
                obs_rms, clip, eps = vn.obs_rms, vn.clip_obs, vn.epsilon
        return cls(model, obs_rms, clip, eps, meta=meta)

    def save(self, folder: str | FsPath) -> FsPath:
        """Save in the project's format (:func:`save_policy`)."""
        policy = getattr(self.model, "policy", self.model)
        return save_policy(folder, policy, self.obs_rms, self.clip_obs, self.epsilon, self.meta)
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
