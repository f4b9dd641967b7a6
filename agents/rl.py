"""Stable-Baselines3 training and loading for ``FTCMecanum-v0`` (PPO, SAC and
sb3-contrib's RecurrentPPO, ``ppo_lstm``).

Policies act on the observation the env gives (any regime of :mod:`ftc_gym.regimes`: the
EKF estimate by default, the truth for an oracle, the raw packet, ...). Training runs on
the native vector env (:mod:`ftc_gym.agents.sb3_vec`, default where it is faster) or on
SB3's ``SubprocVecEnv`` over the registered id
``ftc_gym:FTCMecanum-v0``; observations (and, for PPO, rewards) are normalised with
``VecNormalize``, whose statistics are saved beside the model.

The hyperparameters live in ``agents/zoo/<algo>.yml``, in rl-baselines3-zoo's own format
(one file per algorithm, keyed by env id): ``python -m rl_zoo3.train --conf-file
agents/zoo/ppo.yml ...`` and :func:`train` read the same files. A run's folder holds the
model, its Monitor CSVs, ``training.json`` (every setting as JSON data) and the policy in
the project's pickle-free format (:func:`save_policy`).
"""

from __future__ import annotations

import ast
import copy
import dataclasses
import inspect
import json
import math
import time
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path as FsPath
from typing import Any

import numpy as np

import ftc_gym  # noqa: F401  (registers the env)

__all__ = [
    "ALGOS",
    "load_hyperparams",
    "conf_file_for",
    "make_vec_env_for",
    "train",
    "TrainResult",
    "planned_timesteps",
    "LearnedPolicy",
    "SHIPPED_DIR",
    "ZOO_DIR",
    "save_policy",
    "POLICY_FORMAT",
    "settings_as_data",
    "merge_settings",
    "evaluation_env_kwargs",
    "TRAINING_ONLY",
    "EVAL_SEED",
    "conf_env_kwargs",
]

ZOO_DIR = FsPath(__file__).with_name("zoo")
#: The default ``path`` of :func:`load_hyperparams`: the folder of the zoo files (the old
#: single ``hyperparams.yml`` keyed by env id and algorithm is gone; such files still load).
HYPERPARAMS = ZOO_DIR
SHIPPED_DIR = FsPath(__file__).with_name("shipped")
ENV_ID = "FTCMecanum-v0"
#: ``ppo_lstm``: sb3-contrib's RecurrentPPO (an LSTM policy; rl-baselines3-zoo's name).
ALGOS = ("ppo", "sac", "ppo_lstm")
VEC_KINDS = ("native", "subproc", "dummy")
#: First seed of the periodic evaluation's episodes (episode k: ``EVAL_SEED + k``): held
#: out from training (seeds ``seed .. seed + n_envs - 1``) and from ``ftc-gym evaluate``'s
#: default 100000.., so picking the best model does not look at the test episodes.
EVAL_SEED = 200_000
#: Training-env settings that shape learning only: evaluation leaves them out (episodes
#: start at the path's start, in the configured world rather than a randomized one --
#: ``--noise-scale`` / ``--env`` set the evaluation's conditions; the metrics do not
#: depend on the reward weights).
CURRICULUM = ("random_start", "random_start_fraction", "randomization")
TRAINING_ONLY = (*CURRICULUM, "reward")
#: Marks ``training.json``'s ``env_kwargs`` as JSON data (older files hold repr strings).
ENV_KWARGS_FORMAT = "data"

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
#: rl-baselines3-zoo keys that :func:`train` refuses: the zoo imports them by name (code
#: from anywhere) and a policy saved here could not carry them to evaluation.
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


# -- settings as data ---------------------------------------------------------------------
def settings_as_data(value: Any, name: str = "env_kwargs") -> Any:
    """``value`` as JSON data: numbers, strings, bools, None, lists and dicts.

    Dataclasses (``Camera(...)``, ``Timing(...)``, a custom ``Path``) become dicts of
    their constructor fields (what :func:`dataclasses.asdict` gives, without the cached
    fields), tuples and arrays become lists. Anything else raises ``ValueError`` naming
    ``name`` (the setting's place, e.g. ``env_kwargs.camera``).
    """
    if value is None or isinstance(value, (bool, str)):
        return value
    if isinstance(value, (int, np.integer)):
        return int(value)
    if isinstance(value, (float, np.floating)):
        v = float(value)
        if not math.isfinite(v):
            raise ValueError(f"{name} must be finite to be stored as JSON, got {v!r}")
        return v
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        return {
            f.name: settings_as_data(getattr(value, f.name), f"{name}.{f.name}")
            for f in dataclasses.fields(value)
            if f.init
        }
    if isinstance(value, Mapping):
        out = {}
        for k, v in value.items():
            if not isinstance(k, str):
                raise ValueError(f"{name} keys must be strings, got {k!r}")
            out[k] = settings_as_data(v, f"{name}.{k}")
        return out
    if isinstance(value, (list, tuple, np.ndarray)):
        return [settings_as_data(v, f"{name}[{i}]") for i, v in enumerate(list(value))]
    raise ValueError(
        f"{name} must be data (numbers, strings, bools, lists, dicts or settings "
        f"dataclasses), got {type(value).__name__} {value!r}"
    )


def _description(value: Any) -> Any:
    """Hyperparameters as JSON for ``training.json`` (a record, not read back): data as it
    is, classes by name (``nn.ReLU``), other objects (schedules, noise) by their repr."""
    if isinstance(value, Mapping):
        return {str(k): _description(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_description(v) for v in value]
    if isinstance(value, type):
        mod = value.__module__
        return f"nn.{value.__name__}" if mod.startswith("torch.nn") else f"{mod}.{value.__name__}"
    try:
        return settings_as_data(value, "hyperparams")
    except ValueError:
        return repr(value)


def merge_settings(base: Mapping[str, Any], override: Mapping[str, Any] | None) -> dict[str, Any]:
    """``base`` with ``override`` on top; nested dicts merge key by key (``{"timing":
    {"episode_time": 30}}`` keeps the base's ``timing.control_period``)."""
    out = copy.deepcopy(dict(base))
    for k, v in (override or {}).items():
        if isinstance(v, Mapping) and isinstance(out.get(k), Mapping):
            out[k] = merge_settings(out[k], v)
        else:
            out[k] = copy.deepcopy(v)
    return out


def evaluation_env_kwargs(
    train_kwargs: Mapping[str, Any], keep_reward: bool = False
) -> dict[str, Any]:
    """The training env's settings without its curriculum (``random_start``,
    ``random_start_fraction``, ``randomization``) and, unless ``keep_reward``, its reward
    weights: what a policy is evaluated on (path, field, timing, camera, noise, policy
    period, ...)."""
    drop = CURRICULUM if keep_reward else TRAINING_ONLY
    return {k: copy.deepcopy(v) for k, v in train_kwargs.items() if k not in drop}


#: Constructors an older ``training.json`` may name in its repr strings (read as data).
_LEGACY_CALLS = (
    "RewardWeights",
    "Camera",
    "Timing",
    "RobotGeometry",
    "ProcessNoise",
    "EncoderNoise",
    "FilterConfig",
    "EnvConfig",
    "Path",
    "Waypoint",
    "Field",
    "Image",
    "CircleObstacle",
    "RectObstacle",
)


def _literal(
    text: str,
    what: str,
    calls: tuple[str, ...] = ("dict",),
    classes: Mapping[str, Any] | None = None,
) -> Any:
    """A Python literal parsed WITHOUT eval: constants, lists, tuples, dicts, ``dict(a=1)``
    and calls of the names in ``calls`` with keyword arguments only (read as dicts), and
    ``nn.<Name>`` for the classes in ``classes``. Raises ``ValueError`` naming ``what``."""
    try:
        tree = ast.parse(text.strip(), mode="eval").body
    except SyntaxError:
        raise ValueError(f"{what}: cannot parse {text!r}") from None

    def conv(n: ast.AST) -> Any:
        if isinstance(n, ast.Constant):
            return n.value
        if isinstance(n, ast.UnaryOp) and isinstance(n.op, (ast.USub, ast.UAdd)):
            v = conv(n.operand)
            if isinstance(v, (int, float)) and not isinstance(v, bool):
                return -v if isinstance(n.op, ast.USub) else v
        if isinstance(n, ast.List):
            return [conv(e) for e in n.elts]
        if isinstance(n, ast.Tuple):
            return tuple(conv(e) for e in n.elts)
        if isinstance(n, ast.Dict) and all(k is not None for k in n.keys):
            return {conv(k): conv(v) for k, v in zip(n.keys, n.values, strict=True)}
        if (
            isinstance(n, ast.Call)
            and isinstance(n.func, ast.Name)
            and n.func.id in calls
            and not n.args
            and all(k.arg is not None for k in n.keywords)
        ):
            return {k.arg: conv(k.value) for k in n.keywords}
        if (
            classes
            and isinstance(n, ast.Attribute)
            and isinstance(n.value, ast.Name)
            and n.value.id == "nn"
            and n.attr in classes
        ):
            return classes[n.attr]
        raise ValueError(
            f"{what}: {text!r} is not a literal that can be read without running "
            f"it (numbers, strings, lists, dicts, {', '.join(calls)}(...) with "
            "keyword arguments" + (", nn." + "/".join(classes) if classes else "") + ")"
        )

    return conv(tree)


def _legacy_env_kwargs(raw: Mapping[str, Any]) -> dict[str, Any]:
    """An older ``training.json``'s ``env_kwargs`` (each value a repr string) as data."""
    out = {}
    for k, v in raw.items():
        out[k] = settings_as_data(
            _literal(v, f"training.json env_kwargs.{k} (an older repr string)", _LEGACY_CALLS)
            if isinstance(v, str)
            else v,
            f"env_kwargs.{k}",
        )
    return out


# -- zoo hyperparameters -> SB3 ----------------------------------------------------------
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
    from stable_baselines3.common.utils import LinearSchedule

    bad = [k for k in _ZOO_UNSUPPORTED if k in hp]
    if bad:
        raise ValueError(
            f"{where}ftc-gym train does not support the zoo key(s) {bad}: rl_zoo3 "
            "imports them by name and a saved policy could not carry them to "
            "evaluation; remove them or run python -m rl_zoo3.train"
        )
    kw = {k: copy.deepcopy(v) for k, v in hp.items() if k not in _ZOO_KEYS}
    policy = hp.get("policy", "MlpPolicy")
    if not isinstance(policy, str) or "." in policy:
        raise ValueError(
            f"{where}policy must be an SB3 policy name such as 'MlpPolicy' "
            f"(no import paths), got {policy!r}"
        )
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
    env_kwargs = hp.get("env_kwargs") or {}
    if not isinstance(env_kwargs, dict):
        raise ValueError(f"{where}env_kwargs must be a mapping, got {env_kwargs!r}")
    acts = {
        k: v for k, v in _policy_registry().items() if k in ("Tanh", "ReLU", "ELU", "LeakyReLU")
    }
    for key in ("policy_kwargs", "replay_buffer_kwargs"):
        if isinstance(kw.get(key), str):
            kw[key] = _literal(kw[key], f"{where}{key}", classes=acts)
    for key in _SCHEDULED:
        v = kw.get(key)
        if isinstance(v, str):
            kind, _, start = v.partition("_")
            try:
                x = float(start)
            except ValueError:
                x = math.nan
            if kind != "lin" or not math.isfinite(x):
                raise ValueError(
                    f"{where}{key} must be a number or 'lin_<number>' (a linear "
                    f"schedule to 0), got {v!r}"
                )
            kw[key] = LinearSchedule(x, 0.0, 1.0)
    if isinstance(kw.get("train_freq"), list):
        kw["train_freq"] = tuple(kw["train_freq"])
    if hp.get("noise_type") is not None:
        from stable_baselines3.common.noise import NormalActionNoise, OrnsteinUhlenbeckActionNoise

        kinds = {"normal": NormalActionNoise, "ornstein-uhlenbeck": OrnsteinUhlenbeckActionNoise}
        kind = str(hp["noise_type"]).strip()
        std = hp.get("noise_std")
        if kind not in kinds or isinstance(std, bool) or not isinstance(std, (int, float)):
            raise ValueError(
                f"{where}noise_type must be one of {sorted(kinds)} with a number "
                f"noise_std, got {hp['noise_type']!r} / {std!r}"
            )
        kw["action_noise"] = kinds[kind](mean=np.zeros(4), sigma=float(std) * np.ones(4))
    return _Plan(
        _count(hp, "n_timesteps", where),
        _count(hp, "n_envs", where),
        policy,
        None if norm is False else dict(norm),
        dict(env_kwargs),
        kw,
    )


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


# -- envs ----------------------------------------------------------------------------------
def make_vec_env_for(
    n_envs: int,
    seed: int,
    vec: str = "native",
    observation: str = "estimate",
    env_kwargs: dict[str, Any] | None = None,
    monitor_dir: str | FsPath | None = None,
) -> Any:
    """A monitored SB3 ``VecEnv`` of ``n_envs`` robots (``vec``: native, subproc, dummy),
    sub-env i seeded ``seed + i``. With ``monitor_dir`` the episodes (return, length,
    time, ``is_success``) go to Monitor CSVs there: ``monitor.csv`` (native: all robots)
    or ``<i>.monitor.csv`` (one per env); SB3's ``load_results`` reads both."""
    from stable_baselines3.common.env_util import make_vec_env
    from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv, VecMonitor

    if vec not in VEC_KINDS:
        raise ValueError(f"vec must be one of {VEC_KINDS}, got {vec!r}")
    kw = dict(env_kwargs or {})
    kw["observation"] = observation
    if vec == "native":
        from ftc_gym.agents.sb3_vec import FTCSB3VecEnv

        fn = None if monitor_dir is None else str(FsPath(monitor_dir) / "monitor.csv")
        env = VecMonitor(FTCSB3VecEnv(n_envs, **kw), filename=fn, info_keywords=("is_success",))
        env.seed(seed)
        return env
    cls = SubprocVecEnv if vec == "subproc" else DummyVecEnv
    vkw = {"start_method": "fork"} if vec == "subproc" else None
    return make_vec_env(
        f"ftc_gym:{ENV_ID}",
        n_envs=n_envs,
        seed=seed,
        env_kwargs=kw,
        vec_env_cls=cls,
        vec_env_kwargs=vkw,
        monitor_dir=None if monitor_dir is None else str(monitor_dir),
        monitor_kwargs={"info_keywords": ("is_success",)},
    )


def _env_kwargs(kw: Mapping[str, Any]) -> dict[str, Any]:
    """A zoo entry's ``env_kwargs`` -> ``gymnasium.make`` keywords: the same data (nested
    settings as plain dicts go to ``make`` as they are)."""
    if not isinstance(kw, Mapping):
        raise ValueError(f"env_kwargs must be a mapping, got {kw!r}")
    return settings_as_data(dict(kw))


# -- training ------------------------------------------------------------------------------
@dataclass(frozen=True)
class TrainResult:
    """Where a training run saved its files, and what it cost.

    ``timesteps`` is the true count (``model.num_timesteps``), ``timesteps_requested``
    the count asked for (see :func:`planned_timesteps`); ``mean_return`` and
    ``success_rate`` are over the last (up to) 100 training episodes (None if none ended);
    ``best_path`` is the best evaluated policy's folder ("" without periodic evaluation).
    """

    model_path: str
    stats_path: str
    wall_time_s: float
    timesteps: int
    fps: float
    timesteps_requested: int
    mean_return: float | None
    success_rate: float | None
    best_path: str


def _episode_stats(model: Any) -> tuple[float | None, float | None]:
    """Mean return and success rate of the model's last (up to) 100 training episodes."""
    eps = list(model.ep_info_buffer or [])
    ret = float(np.mean([e["r"] for e in eps])) if eps else None
    succ = list(model.ep_success_buffer or [])
    if not succ:  # VecMonitor's own record of info["is_success"]
        succ = [e["is_success"] for e in eps if "is_success" in e]
    return ret, (float(np.mean(succ)) if succ else None)


def _callbacks(planned: int, show_bar: bool, verbose: bool, eval_info: dict[str, Any]) -> Any:
    """The progress callback (SB3 imported here, not at module import)."""
    from stable_baselines3.common.callbacks import BaseCallback

    class TrainingProgress(BaseCallback):
        """A progress bar (or, without one, a line per tenth of the run) with the true step
        count, the mean return and success rate of the last 100 training episodes and the
        last periodic evaluation."""

        def __init__(self) -> None:
            super().__init__()
            self.bar: Any = None
            self._next_line = planned / 10
            self._last_refresh = 0.0

        def summary(self) -> str:
            ret, succ = _episode_stats(self.model)
            if ret is None:
                parts = ["no episode ended yet"]
            else:
                parts = [
                    f"return {ret:.2f}",
                    f"success {100 * succ:.0f} %" if succ is not None else "success -",
                ]
            if eval_info.get("mean_return") is not None:
                s = eval_info.get("success_rate")
                parts.append(
                    f"eval return {eval_info['mean_return']:.2f}"
                    + (f", success {100 * s:.0f} %" if s is not None else "")
                )
            return "  ".join(parts)

        def write(self, text: str) -> None:
            if self.bar is not None:
                self.bar.write(text)
            elif verbose:
                print(text, flush=True)

        def _on_training_start(self) -> None:
            if show_bar:
                from ftc_gym.progress import progress_bar

                self.bar = progress_bar(total=planned, unit="step", dynamic_ncols=True)

        def _on_step(self) -> bool:
            n = self.model.num_timesteps
            if self.bar is not None:
                self.bar.update(n - self.bar.n)
                now = time.perf_counter()
                if now - self._last_refresh > 0.5:
                    self._last_refresh = now
                    self.bar.set_postfix_str(self.summary(), refresh=False)
            elif verbose and n >= self._next_line:
                while self._next_line <= n:
                    self._next_line += planned / 10
                print(f"{n:>10,d} / {planned:,d} steps  {self.summary()}", flush=True)
            return True

        def _on_training_end(self) -> None:
            if self.bar is not None:
                self.bar.update(self.model.num_timesteps - self.bar.n)
                self.bar.set_postfix_str(self.summary())
                self.bar.close()
                self.bar = None

    return TrainingProgress()


def _eval_callback(
    eval_env: Any,
    n_envs: int,
    freq: int,
    episodes: int,
    seed: int,
    outdir: FsPath,
    save_best: Any,
    progress: Any,
    eval_info: dict[str, Any],
) -> Any:
    """SB3's ``EvalCallback`` on ``eval_env``, re-seeded before every evaluation so that
    each one runs the same held-out episodes (seeds ``seed .. seed + episodes - 1``)."""
    from stable_baselines3.common.callbacks import BaseCallback, EvalCallback

    class NewBest(BaseCallback):
        def _on_step(self) -> bool:
            save_best(self.model, self.parent)
            return True

    class SeededEval(EvalCallback):
        def _on_step(self) -> bool:
            if self.eval_freq > 0 and self.n_calls % self.eval_freq == 0:
                self.eval_env.seed(seed)
                ok = super()._on_step()
                succ = self.evaluations_successes[-1] if self.evaluations_successes else []
                eval_info.update(
                    mean_return=self.last_mean_reward,
                    success_rate=float(np.mean(succ)) if succ else None,
                    best_mean_return=self.best_mean_reward,
                    evaluations=len(self.evaluations_timesteps),
                )
                s = eval_info["success_rate"]
                progress.write(
                    f"eval at {self.num_timesteps:,d} steps: return {self.last_mean_reward:.2f}"
                    + (f", success {100 * s:.0f} %" if s is not None else "")
                    + f" ({episodes} episodes, seeds {seed}..{seed + episodes - 1}); best "
                    f"{self.best_mean_reward:.2f}"
                )
                return ok
            return True

    return SeededEval(
        eval_env,
        callback_on_new_best=NewBest(),
        n_eval_episodes=episodes,
        eval_freq=max(freq // n_envs, 1),
        log_path=str(outdir),
        best_model_save_path=str(outdir / "best"),
        deterministic=True,
        verbose=0,
    )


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
    conf_file: str | FsPath | None = None,
    tensorboard_log: str | FsPath | None = None,
    eval_freq: int = 0,
    eval_episodes: int = 10,
    eval_seed: int = EVAL_SEED,
    verbose: bool = True,
) -> TrainResult:
    """Train ``algo`` on ``FTCMecanum-v0``; save ``model.zip`` + ``vecnormalize.pkl`` (SB3),
    ``policy.json`` + ``policy.pt`` (pickle-free), ``training.json`` and Monitor CSVs in
    ``out``.

    Hyperparameters: ``hyperparams`` (a zoo entry as a dict) or the zoo file
    ``conf_file`` (default ``agents/zoo/<algo>.yml``). ``env_kwargs`` merge on top of its
    ``env_kwargs`` (nested dicts key by key). ``timesteps`` (env steps; default the
    entry's ``n_timesteps``) is rounded up to whole collections (:func:`planned_timesteps`,
    announced before training when it differs). ``tensorboard_log``: a folder for SB3's
    TensorBoard logs (``<folder>/<ALGO>_<k>``). ``eval_freq`` (env steps, 0 = off):
    every so often the deterministic policy runs ``eval_episodes`` episodes seeded
    ``eval_seed + k`` on a separate env (the training settings without the curriculum,
    normalisation synced from training); the best so far is saved in ``out/best``
    (``policy.json`` + ``policy.pt``, and SB3's ``best_model.zip`` + ``vecnormalize.pkl``),
    the results in ``out/evaluations.npz``. ``verbose``: print the plan and, without the
    progress bar, a line per tenth of the run.
    """
    import torch
    from stable_baselines3.common.callbacks import CheckpointCallback
    from stable_baselines3.common.vec_env import VecNormalize

    _algo_class(algo)
    for name, v, low in (
        ("eval_freq", eval_freq, 0),
        ("eval_episodes", eval_episodes, 1),
        ("checkpoint_freq", checkpoint_freq, 0),
        ("seed", seed, 0),
        ("eval_seed", eval_seed, 0),
    ):
        if isinstance(v, bool) or not isinstance(v, int) or v < low:
            raise ValueError(f"{name} must be an integer >= {low}, got {v!r}")
    torch.set_num_threads(1)  # measured faster here (4 756 vs 751 steps/s), no thread contention
    if hyperparams is None:
        conf = FsPath(conf_file) if conf_file is not None else conf_file_for(algo)
        raw_hp = load_hyperparams(algo, conf)
        where = f"{conf}: "
    else:
        conf, raw_hp, where = None, copy.deepcopy(dict(hyperparams)), "hyperparams: "
    plan = _plan(algo, raw_hp, where)
    total = timesteps if timesteps is not None else plan.n_timesteps
    if total is None:
        raise ValueError(f"{where}no n_timesteps: pass timesteps (--timesteps)")
    if isinstance(total, bool) or not isinstance(total, int) or total < 1:
        raise ValueError(f"timesteps must be an integer >= 1, got {total!r}")
    n = n_envs if n_envs is not None else (plan.n_envs or 1)  # the zoo's default: 1
    if isinstance(n, bool) or not isinstance(n, int) or n < 1:
        raise ValueError(f"n_envs must be an integer >= 1, got {n!r}")
    if eval_freq and eval_seed < seed + n and seed < eval_seed + eval_episodes:
        raise ValueError(
            f"eval_seed {eval_seed}..{eval_seed + eval_episodes - 1} overlaps "
            f"the training seeds {seed}..{seed + n - 1}: choose another"
        )
    kw = merge_settings(_env_kwargs(plan.env_kwargs), settings_as_data(env_kwargs or {}))
    if "observation" in kw:
        raise ValueError(
            "env_kwargs must not set observation: pass observation= (ftc-gym train --observation)"
        )
    planned, why = planned_timesteps(algo, total, n, plan.algo_kwargs)
    outdir = FsPath(out)
    outdir.mkdir(parents=True, exist_ok=True)
    meta: dict[str, Any] = {
        "algo": algo,
        "timesteps": None,
        "timesteps_requested": total,
        "seed": seed,
        "vec": vec,
        "n_envs": n,
        "observation": observation,
        "wall_time_s": None,
        "fps": None,
        "policy_period": kw.get("policy_period"),
        "env_kwargs": kw,
        "env_kwargs_format": ENV_KWARGS_FORMAT,
        "conf_file": None if conf is None else str(conf),
        "hyperparams": _description(raw_hp),
    }
    env = make_vec_env_for(n, seed, vec, observation, kw, monitor_dir=outdir)
    if verbose and planned != total:  # the settings are valid: the env was built
        print(f"{why}: {total:,d} steps asked, {planned:,d} will be done", flush=True)
    gamma = plan.algo_kwargs.get("gamma", 0.99)
    if plan.normalize is not None:
        env = VecNormalize(env, **{"gamma": gamma, **plan.normalize})
    policy: Any = plan.policy
    if algo == "ppo_lstm" and policy == "MlpLstmPolicy":  # the same policy, 10x faster
        from ftc_gym.agents.recurrent import SequenceLstmPolicy

        policy = SequenceLstmPolicy
    model = _algo_class(algo)(
        policy,
        env,
        seed=seed,
        device="cpu",
        verbose=0,
        tensorboard_log=None if tensorboard_log is None else str(tensorboard_log),
        **plan.algo_kwargs,
    )
    eval_info: dict[str, Any] = {}
    progress = _callbacks(planned, progress_bar, verbose, eval_info)
    callbacks: list[Any] = [progress]
    if checkpoint_freq:
        callbacks.append(
            CheckpointCallback(
                max(checkpoint_freq // n, 1),
                str(outdir / "checkpoints"),
                name_prefix=algo,
                save_vecnormalize=plan.normalize is not None,
            )
        )
    eval_env = None
    if eval_freq:
        ekw = evaluation_env_kwargs(kw, keep_reward=True)
        eval_env = make_vec_env_for(
            eval_episodes, eval_seed, "dummy" if vec == "subproc" else vec, observation, ekw
        )
        if plan.normalize is not None:
            eval_env = VecNormalize(
                eval_env, training=False, **{"gamma": gamma, **plan.normalize, "norm_reward": False}
            )

        def save_best(m: Any, parent: Any) -> None:
            best = outdir / "best"
            venv = m.get_vec_normalize_env()
            bmeta = {
                **meta,
                "timesteps": int(m.num_timesteps),
                "eval": {
                    "mean_return": float(parent.best_mean_reward),
                    "episodes": eval_episodes,
                    "seed": eval_seed,
                    "env_kwargs": ekw,
                },
            }
            _save_run(best, m.policy, venv, bmeta)
            if venv is not None:
                venv.save(str(best / "vecnormalize.pkl"))
            eval_info["best_path"] = str(best)

        callbacks.append(
            _eval_callback(
                eval_env,
                n,
                eval_freq,
                eval_episodes,
                eval_seed,
                outdir,
                save_best,
                progress,
                eval_info,
            )
        )
    t0 = time.perf_counter()
    model.learn(total, callback=callbacks, progress_bar=False, tb_log_name=algo.upper())
    wall = time.perf_counter() - t0
    done = int(model.num_timesteps)
    ret, succ = _episode_stats(model)
    model_path = outdir / "model.zip"
    stats_path = outdir / "vecnormalize.pkl"
    model.save(model_path)
    if plan.normalize is not None:
        env.save(str(stats_path))
    meta.update(
        timesteps=done, wall_time_s=wall, fps=done / wall, mean_return=ret, success_rate=succ
    )
    if eval_freq:
        meta["eval"] = {
            "freq": eval_freq,
            "episodes": eval_episodes,
            "seed": eval_seed,
            "env_kwargs": evaluation_env_kwargs(kw, keep_reward=True),
            "best_mean_return": eval_info.get("best_mean_return"),
            "evaluations": eval_info.get("evaluations", 0),
        }
    _save_run(outdir, model.policy, model.get_vec_normalize_env(), meta)
    env.close()
    if eval_env is not None:
        eval_env.close()
    if verbose:
        print(
            f"{done:,d} steps (asked {total:,d}); last 100 training episodes: "
            + progress.summary(),
            flush=True,
        )
    return TrainResult(
        str(model_path),
        str(stats_path) if plan.normalize is not None else "",
        wall,
        done,
        done / wall,
        total,
        ret,
        succ,
        eval_info.get("best_path", ""),
    )


def _save_run(folder: FsPath, policy: Any, venv: Any, meta: dict[str, Any]) -> None:
    """``policy.json`` + ``policy.pt`` (and ``training.json``) for a policy trained with
    the VecNormalize ``venv`` (None: no normalisation)."""
    rms = venv.obs_rms if venv is not None and venv.norm_obs else None
    save_policy(
        folder,
        policy,
        rms,
        venv.clip_obs if rms is not None else 10.0,
        venv.epsilon if rms is not None else 1e-8,
        meta,
    )
    (folder / "training.json").write_text(json.dumps(meta, indent=2, allow_nan=False) + "\n")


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
        import torch

        doc = json.loads((folder / POLICY_JSON).read_text())
        if doc.get("format") != POLICY_FORMAT:
            raise ValueError(
                f"{folder / POLICY_JSON}: format must be {POLICY_FORMAT!r}, "
                f"got {doc.get('format')!r}"
            )
        reg = _policy_registry()
        if doc["policy_class"] not in POLICY_CLASSES or doc["policy_class"] not in reg:
            raise ValueError(
                f"unknown policy_class {doc['policy_class']!r} (one of "
                f"{POLICY_CLASSES}; RecurrentActorCriticPolicy needs "
                "sb3-contrib)"
            )
        policy_cls = reg[doc["policy_class"]]
        kwargs = _from_json(doc["policy_kwargs"], reg)
        policy = policy_cls(
            _box_of(doc["observation_space"]), _box_of(doc["action_space"]), lambda _: 0.0, **kwargs
        )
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
        (:func:`evaluation_env_kwargs`)."""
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
