"""Env settings as JSON data: what ``training.json`` stores, what evaluation runs on.

Settings (``gymnasium.make`` keywords such as ``camera``, ``timing``, ``path``) are kept as
plain data (numbers, strings, bools, lists, dicts) so that a run's files hold no code;
older files' repr strings are read back without running them (:func:`_literal`).
"""

from __future__ import annotations

import ast
import copy
import dataclasses
import math
from collections.abc import Mapping
from typing import Any

import numpy as np

__all__ = [
    "settings_as_data",
    "merge_settings",
    "evaluation_env_kwargs",
    "CURRICULUM",
    "TRAINING_ONLY",
    "ENV_KWARGS_FORMAT",
]

#: Training-env settings that shape learning only: evaluation leaves them out (episodes
#: start at the path's start, in the configured world rather than a randomized one --
#: ``--noise-scale`` / ``--env`` set the evaluation's conditions; the metrics do not
#: depend on the reward weights).
CURRICULUM = ("random_start", "random_start_fraction", "randomization")
TRAINING_ONLY = (*CURRICULUM, "reward")
#: Marks ``training.json``'s ``env_kwargs`` as JSON data (older files hold repr strings).
ENV_KWARGS_FORMAT = "data"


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


def _env_kwargs(kw: Mapping[str, Any]) -> dict[str, Any]:
    """A zoo entry's ``env_kwargs`` -> ``gymnasium.make`` keywords: the same data (nested
    settings as plain dicts go to ``make`` as they are)."""
    if not isinstance(kw, Mapping):
        raise ValueError(f"env_kwargs must be a mapping, got {kw!r}")
    return settings_as_data(dict(kw))
