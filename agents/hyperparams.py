"""rl-baselines3-zoo hyperparameter files (``agents/zoo/<algo>.yml``) read as SB3 arguments.

The files are rl_zoo3's own format (one per algorithm, keyed by env id): ``python -m
rl_zoo3.train --conf-file agents/zoo/ppo.yml ...`` and :func:`ftc_gym.agents.rl.train`
read the same files. Nothing in them is run: strings such as ``"dict(net_arch=[64])"``
are parsed as literals (:func:`ftc_gym.agents.settings._literal`).
"""

from __future__ import annotations

import copy
import inspect
import math
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path as FsPath
from typing import Any

import numpy as np

from ftc_gym.agents.settings import _env_kwargs, _literal

__all__ = [
    "ALGOS",
    "ENV_ID",
    "ZOO_DIR",
    "HYPERPARAMS",
    "conf_file_for",
    "load_hyperparams",
    "conf_env_kwargs",
    "planned_timesteps",
]

ZOO_DIR = FsPath(__file__).resolve().with_name("zoo")
#: The default ``path`` of :func:`load_hyperparams`: the folder of the zoo files (the old
#: single ``hyperparams.yml`` keyed by env id and algorithm is gone; such files still load).
HYPERPARAMS = ZOO_DIR
ENV_ID = "FTCMecanum-v0"
#: ``ppo_lstm``: sb3-contrib's RecurrentPPO (an LSTM policy; rl-baselines3-zoo's name).
ALGOS = ("ppo", "sac", "ppo_lstm")

#: rl-baselines3-zoo keys that are not SB3 constructor arguments.
_ZOO_KEYS = (
    "n_timesteps",
    "n_envs",
    "policy",
    "normalize",
    "env_kwargs",
    "noise_type",
    "noise_std",
)
#: rl-baselines3-zoo keys that :func:`~ftc_gym.agents.training.train` refuses: the zoo
#: imports them by name (code from anywhere) and a policy saved here could not carry them
#: to evaluation.
_ZOO_UNSUPPORTED = (
    "env_wrapper",
    "vec_env_wrapper",
    "callback",
    "frame_stack",
    "monitor_kwargs",
    "replay_buffer_class",
)
_SCHEDULED = ("learning_rate", "clip_range", "clip_range_vf")


def _algo_class(algo: str) -> Any:
    from stable_baselines3 import PPO, SAC

    if algo == "ppo_lstm":
        try:
            from sb3_contrib import RecurrentPPO
        except ImportError as exc:  # pragma: no cover - the rl extra installs it
            raise ImportError(
                "algo 'ppo_lstm' needs sb3-contrib: pip install 'ftc_gym[rl]'"
            ) from exc
        return RecurrentPPO
    classes = {"ppo": PPO, "sac": SAC}
    if algo not in classes:
        raise ValueError(f"algo must be one of {ALGOS}, got {algo!r}")
    return classes[algo]


def conf_file_for(algo: str) -> FsPath:
    """The zoo hyperparameter file of ``algo`` shipped with the project."""
    if algo not in ALGOS:
        raise ValueError(f"algo must be one of {ALGOS}, got {algo!r}")
    return ZOO_DIR / f"{algo}.yml"


def load_hyperparams(
    algo: str, path: str | FsPath | None = None, env_id: str = ENV_ID
) -> dict[str, Any]:
    """The hyperparameters of ``algo`` for ``env_id``, as the YAML file states them.

    ``path``: a zoo file (``{env_id: {...}}``, or its ``default`` entry, as rl_zoo3
    reads it), a folder of them (``<path>/<algo>.yml``; default ``agents/zoo``), or an
    older file keyed by env id and then algorithm (``{env_id: {algo: {...}}}``).
    """
    _algo_class(algo)
    p = FsPath(conf_file_for(algo) if path is None else path)
    if p.is_dir():
        p = p / f"{algo}.yml"
    return _read_entry(p, env_id, algo)


def conf_env_kwargs(path: str | FsPath, env_id: str = ENV_ID) -> dict[str, Any]:
    """The ``env_kwargs`` of a zoo file's ``env_id`` entry (``{}`` if it has none)."""
    kw = _read_entry(FsPath(path), env_id, None).get("env_kwargs") or {}
    return _env_kwargs(kw)


def _read_entry(p: FsPath, env_id: str, algo: str | None) -> dict[str, Any]:
    import yaml

    if not p.is_file():
        raise FileNotFoundError(f"conf_file: no hyperparameter file {p}")
    with open(p) as fh:
        table = yaml.safe_load(fh)
    if not isinstance(table, dict):
        raise ValueError(f"{p}: expected a mapping of env ids to hyperparameters")
    entry = table.get(env_id, table.get("default"))
    if algo is not None and isinstance(entry, dict) and isinstance(entry.get(algo), dict):
        entry = entry[algo]  # the older layout: env id -> algorithm -> hyperparameters
    if not isinstance(entry, dict) or any(
        k in ALGOS and isinstance(v, dict) for k, v in entry.items()
    ):
        raise ValueError(
            f"{p} has no zoo entry {env_id} (nor 'default')"
            + (f" for {algo}" if algo else "")
            + f"; it has {sorted(table)}"
        )
    return copy.deepcopy(entry)


@dataclass(frozen=True)
class _Plan:
    """A zoo entry sorted out: the zoo's own keys and the SB3 constructor's."""

    n_timesteps: int | None
    n_envs: int | None
    policy: str
    normalize: dict[str, Any] | None
    env_kwargs: dict[str, Any]
    algo_kwargs: dict[str, Any]


def _count(hp: Mapping[str, Any], key: str, where: str) -> int | None:
    v = hp.get(key)
    if v is None:
        return None
    if isinstance(v, float) and v.is_integer():
        v = int(v)  # YAML's 1e6 is a float
    if isinstance(v, bool) or not isinstance(v, int) or v < 1:
        raise ValueError(f"{where}{key} must be an integer >= 1, got {v!r}")
    return v


def _plan(algo: str, hp: Mapping[str, Any], where: str = "") -> _Plan:
    """Read a zoo entry as rl_zoo3 2.9 does (``normalize`` as a bool, a dict or a string
    such as ``"dict(norm_obs=True, norm_reward=False)"``; ``policy_kwargs`` as a dict or
    a string; ``lin_<x>`` schedules; ``train_freq`` lists; ``noise_type``/``noise_std``),
    without running any of it."""
    bad = [k for k in _ZOO_UNSUPPORTED if k in hp]
    if bad:
        raise ValueError(
            f"{where}ftc-gym train does not support the zoo key(s) {bad}: rl_zoo3 "
            "imports them by name and a saved policy could not carry them to "
            "evaluation; remove them or run python -m rl_zoo3.train"
        )
    policy = hp.get("policy", "MlpPolicy")
    if not isinstance(policy, str) or "." in policy:
        raise ValueError(
            f"{where}policy must be an SB3 policy name such as 'MlpPolicy' "
            f"(no import paths), got {policy!r}"
        )
    norm = _normalize(hp, where)
    env_kwargs = hp.get("env_kwargs") or {}
    if not isinstance(env_kwargs, dict):
        raise ValueError(f"{where}env_kwargs must be a mapping, got {env_kwargs!r}")
    return _Plan(
        _count(hp, "n_timesteps", where),
        _count(hp, "n_envs", where),
        policy,
        norm,
        dict(env_kwargs),
        _algo_kwargs(hp, where),
    )


def _normalize(hp: Mapping[str, Any], where: str) -> dict[str, Any] | None:
    """The entry's ``normalize`` as VecNormalize keywords (None: no normalisation)."""
    norm = hp.get("normalize", False)
    if isinstance(norm, str):
        norm = _literal(norm, f"{where}normalize")
    if norm is True:
        norm = {}
    if norm is not False and not isinstance(norm, dict):
        raise ValueError(
            f"{where}normalize must be a bool, a dict or a 'dict(...)' string, "
            f"got {hp.get('normalize')!r}"
        )
    return None if norm is False else dict(norm)


def _algo_kwargs(hp: Mapping[str, Any], where: str) -> dict[str, Any]:
    """The entry's SB3 constructor arguments, strings read as literals and schedules."""
    from ftc_gym.agents.policy_files import ACTIVATIONS, _policy_registry

    kw = {k: copy.deepcopy(v) for k, v in hp.items() if k not in _ZOO_KEYS}
    acts = {k: v for k, v in _policy_registry().items() if k in ACTIVATIONS}
    for key in ("policy_kwargs", "replay_buffer_kwargs"):
        if isinstance(kw.get(key), str):
            kw[key] = _literal(kw[key], f"{where}{key}", classes=acts)
    for key in _SCHEDULED:
        if isinstance(kw.get(key), str):
            kw[key] = _schedule(kw[key], f"{where}{key}")
    if isinstance(kw.get("train_freq"), list):
        kw["train_freq"] = tuple(kw["train_freq"])
    if hp.get("noise_type") is not None:
        kw["action_noise"] = _action_noise(hp, where)
    return kw


def _schedule(text: str, what: str) -> Any:
    """``lin_<x>``: a linear schedule from x to 0 (rl_zoo3's notation)."""
    from stable_baselines3.common.utils import LinearSchedule

    kind, _, start = text.partition("_")
    try:
        x = float(start)
    except ValueError:
        x = math.nan
    if kind != "lin" or not math.isfinite(x):
        raise ValueError(
            f"{what} must be a number or 'lin_<number>' (a linear schedule to 0), got {text!r}"
        )
    return LinearSchedule(x, 0.0, 1.0)


def _action_noise(hp: Mapping[str, Any], where: str) -> Any:
    """SB3 action noise of the entry's ``noise_type`` / ``noise_std`` (4 wheel commands)."""
    from stable_baselines3.common.noise import NormalActionNoise, OrnsteinUhlenbeckActionNoise

    kinds = {"normal": NormalActionNoise, "ornstein-uhlenbeck": OrnsteinUhlenbeckActionNoise}
    kind = str(hp["noise_type"]).strip()
    std = hp.get("noise_std")
    if kind not in kinds or isinstance(std, bool) or not isinstance(std, (int, float)):
        raise ValueError(
            f"{where}noise_type must be one of {sorted(kinds)} with a number "
            f"noise_std, got {hp['noise_type']!r} / {std!r}"
        )
    return kinds[kind](mean=np.zeros(4), sigma=float(std) * np.ones(4))


def planned_timesteps(
    algo: str, requested: int, n_envs: int, algo_kwargs: Mapping[str, Any]
) -> tuple[int, str]:
    """The env steps a run of ``requested`` steps really does, and why.

    SB3 stops only between collections: PPO collects whole rollouts of ``n_envs x n_steps``
    steps and trains on each; SAC steps all envs together, ``train_freq`` steps of each
    between gradient updates. A run does whole collections (every collected step is
    learnt from), so it ends at the next multiple at or above ``requested``.
    """
    if algo not in ALGOS:
        raise ValueError(f"algo must be one of {ALGOS}, got {algo!r}")
    from stable_baselines3 import PPO, SAC

    cls = SAC if algo == "sac" else PPO
    if algo == "ppo_lstm":
        from sb3_contrib import RecurrentPPO as cls  # noqa: N813
    defaults = inspect.signature(cls.__init__).parameters
    if algo in ("ppo", "ppo_lstm"):
        n_steps = int(algo_kwargs.get("n_steps", defaults["n_steps"].default))
        chunk = n_envs * n_steps
        name = "PPO" if algo == "ppo" else "RecurrentPPO"
        why = (
            f"{name} collects whole rollouts of n_envs x n_steps = {n_envs} x {n_steps} "
            f"= {chunk} steps"
        )
    else:
        tf = algo_kwargs.get("train_freq", defaults["train_freq"].default)
        freq, unit = (tf, "step") if isinstance(tf, int) else (int(tf[0]), str(tf[1]))
        if unit != "step":
            return requested, (
                f"SAC collects {freq} whole episode(s) between updates: a "
                f"run does at least {requested} steps"
            )
        chunk = n_envs * freq
        why = (
            f"SAC steps its {n_envs} env(s) together, train_freq = {freq} steps of each "
            f"between updates: {chunk} steps at a time"
        )
    planned = -(-requested // chunk) * chunk
    return planned, why
