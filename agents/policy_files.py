"""The project's pickle-free policy files (``policy.json`` + ``policy.pt``) and loading.

``policy.pt`` holds the weights (read with ``torch.load(..., weights_only=True)``),
``policy.json`` the network's settings by name, the observation normalisation and the
training settings, as data: nothing in them can run code. SB3's own files (``model.zip``,
``vecnormalize.pkl``) are pickles and load only on request (``trust_pickle``).
"""

from __future__ import annotations

import copy
import json
import math
from pathlib import Path as FsPath
from typing import Any

import numpy as np

from ftc_gym.agents.policy_checks import (
    MAX_LAYER_WIDTH,
    MAX_LAYERS,
    check_network,
    read_policy_json,
    read_weights,
)
from ftc_gym.agents.settings import ENV_KWARGS_FORMAT, _legacy_env_kwargs, evaluation_env_kwargs

__all__ = [
    "SHIPPED_DIR",
    "POLICY_FORMAT",
    "POLICY_JSON",
    "POLICY_WEIGHTS",
    "POLICY_CLASSES",
    "save_policy",
    "LearnedPolicy",
    "ACTIVATIONS",
    "MAX_LAYER_WIDTH",
    "MAX_LAYERS",
]

SHIPPED_DIR = FsPath(__file__).resolve().with_name("shipped")

#: The project's own policy format: weights and settings that loading cannot run code from.
POLICY_FORMAT = "ftc_gym.policy/1"
POLICY_JSON = "policy.json"
POLICY_WEIGHTS = "policy.pt"
#: The activation classes a policy file (and a zoo entry's ``policy_kwargs``) may name.
ACTIVATIONS = ("Tanh", "ReLU", "ELU", "LeakyReLU")


def _policy_registry() -> dict[str, Any]:
    """The SB3 classes a policy file may name (loading never imports anything else)."""
    import torch.nn as nn
    from stable_baselines3.common.policies import ActorCriticPolicy
    from stable_baselines3.common.torch_layers import FlattenExtractor
    from stable_baselines3.sac.policies import SACPolicy
    from torch.optim import Adam

    reg = {
        "ActorCriticPolicy": ActorCriticPolicy,
        "SACPolicy": SACPolicy,
        "FlattenExtractor": FlattenExtractor,
        "Adam": Adam,
        "Tanh": nn.Tanh,
        "ReLU": nn.ReLU,
        "ELU": nn.ELU,
        "LeakyReLU": nn.LeakyReLU,
    }
    try:
        from ftc_gym.agents.recurrent import SequenceLstmPolicy
    except ImportError:  # pragma: no cover - the rl extra installs sb3-contrib
        return reg
    # sb3-contrib's class by name; built as its one-call-per-sequence subclass
    reg["RecurrentActorCriticPolicy"] = SequenceLstmPolicy
    return reg


#: The policy classes a policy file may hold.
POLICY_CLASSES = ("ActorCriticPolicy", "SACPolicy", "RecurrentActorCriticPolicy")


def _recurrent_parameters(policy: Any) -> dict[str, Any]:
    """The LSTM settings of a RecurrentActorCriticPolicy (sb3-contrib does not report them
    in ``_get_constructor_parameters``, so they are read off the policy)."""
    return {
        "lstm_hidden_size": int(policy.lstm_actor.hidden_size),
        "n_lstm_layers": int(policy.lstm_actor.num_layers),
        "shared_lstm": bool(policy.shared_lstm),
        "enable_critic_lstm": bool(policy.enable_critic_lstm),
        "lstm_kwargs": dict(policy.lstm_kwargs) or None,
    }


def _box_json(space: Any) -> dict[str, Any]:
    """A Box as strict JSON (infinite bounds as the strings "inf" / "-inf")."""

    def vals(a: Any) -> list[Any]:
        return [
            float(x) if math.isfinite(x) else ("inf" if x > 0 else "-inf")
            for x in np.asarray(a, dtype=np.float64).ravel()
        ]

    return {
        "low": vals(space.low),
        "high": vals(space.high),
        "shape": list(space.shape),
        "dtype": str(np.dtype(space.dtype)),
    }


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


def save_policy(
    folder: str | FsPath,
    policy: Any,
    obs_rms: Any = None,
    clip_obs: float = 10.0,
    epsilon: float = 1e-8,
    meta: dict[str, Any] | None = None,
) -> FsPath:
    """Save an SB3 policy (``model.policy``) in the project's format, which loading cannot
    execute code from: ``policy.pt`` (the weights, read back with ``torch.load(...,
    weights_only=True)``) and ``policy.json`` (the network's settings by name, the
    observation normalisation's statistics and the training settings, as data)."""
    import torch

    reg = _policy_registry()
    names = {cls: name for name, cls in reg.items()}
    if "RecurrentActorCriticPolicy" in reg:  # sb3-contrib's own class saves the same way
        from sb3_contrib.common.recurrent.policies import RecurrentActorCriticPolicy

        names[RecurrentActorCriticPolicy] = "RecurrentActorCriticPolicy"
    params = dict(policy._get_constructor_parameters())  # noqa: SLF001 - SB3's own API
    obs_space, act_space = params.pop("observation_space"), params.pop("action_space")
    params.pop("lr_schedule", None)
    if names.get(type(policy)) == "RecurrentActorCriticPolicy":
        params.update(_recurrent_parameters(policy))
    if type(policy) not in names:
        raise ValueError(f"cannot save a {type(policy).__name__} (not in the registry)")
    out = FsPath(folder)
    check_network(params, out / POLICY_JSON)  # never save what loading would refuse
    doc = {
        "format": POLICY_FORMAT,
        "policy_class": names[type(policy)],
        "policy_kwargs": _json_value(params, names),
        "observation_space": _box_json(obs_space),
        "action_space": _box_json(act_space),
        "normalization": None
        if obs_rms is None
        else {
            "mean": np.asarray(obs_rms.mean, dtype=np.float64).tolist(),
            "var": np.asarray(obs_rms.var, dtype=np.float64).tolist(),
            "clip_obs": float(clip_obs),
            "epsilon": float(epsilon),
        },
        "training": meta or {},
    }
    out.mkdir(parents=True, exist_ok=True)
    torch.save(policy.state_dict(), out / POLICY_WEIGHTS)
    (out / POLICY_JSON).write_text(json.dumps(doc, indent=2, allow_nan=False) + "\n")
    return out


def _build_policy(doc: dict[str, Any], path: FsPath) -> Any:
    """The (untrained) network ``policy.json`` describes, its sizes checked first."""
    reg = _policy_registry()
    name = doc["policy_class"]
    if name not in POLICY_CLASSES or name not in reg:
        raise ValueError(
            f"{path}: unknown policy_class {name!r} (one of {POLICY_CLASSES}; "
            "RecurrentActorCriticPolicy needs sb3-contrib)"
        )
    kwargs = _from_json(doc["policy_kwargs"], reg)
    check_network(kwargs, path)
    try:
        spaces = [_box_of(doc[k]) for k in ("observation_space", "action_space")]
    except (KeyError, TypeError, ValueError) as exc:
        raise ValueError(f"{path}: a damaged observation or action space: {exc!r}") from None
    try:
        return reg[name](*spaces, lambda _: 0.0, **kwargs)
    except (TypeError, ValueError, KeyError, AssertionError) as exc:
        raise ValueError(f"{path}: cannot build a {name} from its policy_kwargs: {exc}") from None


def _normalization(nz: Any, policy: Any, path: FsPath) -> tuple[Any, float, float]:
    """``(obs_rms or None, clip_obs, epsilon)`` of ``policy.json``'s normalisation."""
    if not nz:
        return None, 10.0, 1e-8
    from stable_baselines3.common.running_mean_std import RunningMeanStd

    shape = tuple(policy.observation_space.shape)
    try:
        mean = np.array(nz["mean"], dtype=np.float64)
        var = np.array(nz["var"], dtype=np.float64)
        clip, eps = float(nz["clip_obs"]), float(nz["epsilon"])
    except (KeyError, TypeError, ValueError) as exc:
        raise ValueError(f"{path}: a damaged normalization entry: {exc!r}") from None
    if mean.shape != shape or var.shape != shape:
        raise ValueError(
            f"{path}: the normalization's mean {mean.shape} and var {var.shape} must have "
            f"the observation's shape {shape}"
        )
    obs_rms = RunningMeanStd(shape=shape)
    obs_rms.mean, obs_rms.var = mean, var
    return obs_rms, clip, eps


class LearnedPolicy:
    """A trained policy plus its observation normalisation, with SB3's ``predict``.

    ``LearnedPolicy.load("agents/shipped")`` reads the project's own format
    (``policy.json`` + ``policy.pt``: nothing in them can run code). SB3's own files
    (``model.zip``, ``vecnormalize.pkl``, checkpoints) are pickles: loading one runs
    whatever code it holds, so it needs ``trust_pickle=True`` (``--trust-pickle``).
    """

    def __init__(
        self,
        model: Any,
        obs_rms: Any = None,
        clip_obs: float = 10.0,
        epsilon: float = 1e-8,
        meta: dict[str, Any] | None = None,
    ) -> None:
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
        json_path, weights = folder / POLICY_JSON, folder / POLICY_WEIGHTS
        doc = read_policy_json(json_path, POLICY_FORMAT)
        policy = _build_policy(doc, json_path)
        state = read_weights(weights)
        try:
            policy.load_state_dict(state)
        except RuntimeError as exc:  # missing, unexpected or differently sized tensors
            detail = " ".join(str(exc).split())
            raise ValueError(
                f"{weights} does not fit the network {json_path} describes: {detail}"
            ) from None
        policy.set_training_mode(False)
        obs_rms, clip, eps = _normalization(doc.get("normalization"), policy, json_path)
        return cls(policy, obs_rms, clip, eps, meta=doc.get("training", {}))

    @classmethod
    def _load_pickled(cls, zip_path: FsPath, folder: FsPath) -> LearnedPolicy:
        import pickle
        import re

        from ftc_gym.agents.hyperparams import _algo_class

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
    def env_kwargs(self) -> dict[str, Any]:
        """The training env's settings (``gymnasium.make`` keywords besides ``observation``)
        as data; an older ``training.json``'s repr strings (``"RewardWeights(goal=100.0,
        ...)"``) are read back as data without running them."""
        raw = self.meta.get("env_kwargs") or {}
        if self.meta.get("env_kwargs_format") == ENV_KWARGS_FORMAT:
            kw = copy.deepcopy(dict(raw))
        else:
            kw = _legacy_env_kwargs(raw)
            if self.meta.get("policy_period") is not None:
                kw.setdefault("policy_period", float(self.meta["policy_period"]))
        return kw

    @property
    def make_kwargs(self) -> dict[str, Any]:
        """``gymnasium.make`` keywords to evaluate on what the policy was trained on: the
        observation and the training env's settings (path, field, timing, camera, policy
        period, ...) without the curriculum and the reward weights
        (:func:`~ftc_gym.agents.settings.evaluation_env_kwargs`)."""
        return {"observation": self.observation, **evaluation_env_kwargs(self.env_kwargs)}

    def normalize(self, obs: np.ndarray) -> np.ndarray:
        """Observations as the policy saw them in training (VecNormalize's transform)."""
        if self.obs_rms is None:
            return obs
        o = (obs - self.obs_rms.mean) / np.sqrt(self.obs_rms.var + self.epsilon)
        return np.clip(o, -self.clip_obs, self.clip_obs).astype(np.float32)

    def predict(
        self,
        observation: np.ndarray,
        state: Any = None,
        episode_start: Any = None,
        deterministic: bool = True,
    ) -> tuple[np.ndarray, Any]:
        """SB3's ``predict`` on raw env observations (normalised here)."""
        return self.model.predict(
            self.normalize(np.asarray(observation)),
            state=state,
            episode_start=episode_start,
            deterministic=deterministic,
        )
