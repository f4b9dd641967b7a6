"""Reading a policy folder's files with errors that name the file and what is wrong.

A truncated ``policy.pt``, a ``policy.json`` that is not JSON or lacks an entry, weights
that do not fit the network ``policy.json`` describes, or a network too large to be one
of this project's (the bounds below, checked before anything is allocated) each raise
``ValueError`` naming the file; a missing file raises ``FileNotFoundError``.
"""

from __future__ import annotations

import json
import pickle
from pathlib import Path as FsPath
from typing import Any

__all__ = ["MAX_LAYER_WIDTH", "MAX_LAYERS", "read_policy_json", "read_weights", "check_network"]

#: The widest hidden layer (units) and the most hidden layers a policy file may describe:
#: the shipped policies use 64 x 2; at the bounds one network holds 8 x 2048^2 weights
#: (134 MB of float32), so a corrupt file cannot make loading allocate gigabytes.
MAX_LAYER_WIDTH = 2048
MAX_LAYERS = 8
#: The entries every ``policy.json`` has.
REQUIRED = ("policy_class", "policy_kwargs", "observation_space", "action_space")


def read_policy_json(path: FsPath, policy_format: str) -> dict[str, Any]:
    """``policy.json`` as a dict, its format and required entries checked."""
    if not path.is_file():
        raise FileNotFoundError(f"{path} is missing")
    try:
        doc = json.loads(path.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise ValueError(f"{path} is not valid JSON: {exc}") from None
    if not isinstance(doc, dict):
        raise ValueError(f"{path} must hold a JSON object, got {type(doc).__name__}")
    if doc.get("format") != policy_format:
        raise ValueError(f"{path}: format must be {policy_format!r}, got {doc.get('format')!r}")
    missing = [k for k in REQUIRED if k not in doc]
    if missing:
        raise ValueError(f"{path} lacks {', '.join(missing)} (a damaged or foreign file)")
    for key in ("policy_kwargs", "training"):
        if not isinstance(doc.get(key, {}), dict):
            raise ValueError(f"{path}: {key} must be a JSON object")
    return doc


def _first_line(exc: BaseException) -> str:
    text = str(exc).strip()
    return text.splitlines()[0] if text else type(exc).__name__


def read_weights(path: FsPath) -> dict[str, Any]:
    """``policy.pt``'s tensors, read with ``weights_only`` (nothing in it can run)."""
    import torch

    if not path.is_file():
        raise FileNotFoundError(f"{path} is missing (the weights beside policy.json)")
    try:
        state = torch.load(path, map_location="cpu", weights_only=True)
    except pickle.UnpicklingError:
        raise ValueError(
            f"{path}: the weights only load refused it: it holds objects other than "
            "tensors, which could run code when read"
        ) from None
    except (RuntimeError, EOFError, OSError) as exc:
        raise ValueError(
            f"{path} cannot be read as weights (truncated or damaged?): {_first_line(exc)}"
        ) from None
    if not isinstance(state, dict) or not all(torch.is_tensor(v) for v in state.values()):
        raise ValueError(f"{path} must hold a dict of tensors, got {type(state).__name__}")
    return state


def _check_width(v: Any, where: str, path: FsPath, limit: int = MAX_LAYER_WIDTH) -> None:
    if isinstance(v, bool) or not isinstance(v, int) or not 1 <= v <= limit:
        raise ValueError(f"{path}: {where} must be an integer in 1..{limit}, got {v!r}")


def _check_arch(arch: Any, where: str, path: FsPath) -> None:
    """``net_arch``: a list of layer widths, a dict of them (``pi``, ``vf``, ``qf``) or
    SB3's older list with such a dict in it."""
    if isinstance(arch, dict):
        for k, v in arch.items():
            _check_arch(v, f"{where}.{k}", path)
        return
    if not isinstance(arch, list):
        raise ValueError(
            f"{path}: {where} must be a list of layer widths or a dict of them, got {arch!r}"
        )
    if len(arch) > MAX_LAYERS:
        raise ValueError(f"{path}: {where} has {len(arch)} layers, at most {MAX_LAYERS}")
    for i, w in enumerate(arch):
        if isinstance(w, dict):
            _check_arch(w, f"{where}[{i}]", path)
        else:
            _check_width(w, f"{where}[{i}] (a layer width, units)", path)


def check_network(kwargs: dict[str, Any], path: FsPath) -> None:
    """The network sizes of ``policy_kwargs`` within the bounds, before anything is built."""
    if kwargs.get("net_arch") is not None:
        _check_arch(kwargs["net_arch"], "policy_kwargs.net_arch", path)
    if "lstm_hidden_size" in kwargs:
        _check_width(kwargs["lstm_hidden_size"], "policy_kwargs.lstm_hidden_size", path)
    if "n_lstm_layers" in kwargs:
        _check_width(kwargs["n_lstm_layers"], "policy_kwargs.n_lstm_layers", path, MAX_LAYERS)
