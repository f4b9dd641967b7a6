"""``--env-kwargs`` and ``--env`` tokens of ``ftc-gym train`` / ``evaluate`` as
``gymnasium.make`` keywords (rl-baselines3-zoo's ``KEY:VALUE`` form, read as YAML, never
run)."""

from __future__ import annotations

import json
from collections.abc import Sequence
from typing import Any

__all__ = ["ENV_KWARGS_FORMS", "parse_env_kwargs", "evaluation_overrides"]

ENV_KWARGS_FORMS = (
    "KEY=VALUE or KEY:VALUE pairs (rl-zoo style; VALUE read as YAML: 0.05, "
    "true, cycle, [1, 2], {fov_deg: 90}; a dotted KEY sets one nested field, "
    "timing.episode_time=30) or one YAML/JSON mapping"
)


def parse_env_kwargs(tokens: Sequence[str] | None, flag: str = "--env-kwargs") -> dict[str, Any]:
    """``--env-kwargs`` (or ``--env``: ``flag``, for the messages) tokens as a dict of
    ``gymnasium.make`` keywords.

    Each token is ``KEY=VALUE`` or ``KEY:VALUE`` (rl-baselines3-zoo's separator; the zoo
    evaluates VALUE as Python, here it is read as YAML, so JSON works too, and never run:
    ``None`` is None, a ``dict(a=1)`` string is read as a literal), or a whole mapping
    (``'{"path": "cycle"}'``). A dotted key sets a nested field (``timing.episode_time=30``
    gives ``{"timing": {"episode_time": 30}}``). Raises ``ValueError`` naming the token.
    """
    import re

    try:
        import yaml

        def load(text: str) -> Any:
            return yaml.safe_load(text)
    except ImportError:  # pyyaml comes with the rl extra; JSON without it

        def load(text: str) -> Any:
            try:
                return json.loads(text)
            except json.JSONDecodeError:
                return text

    out: dict[str, Any] = {}
    for tok in tokens or ():
        if tok.lstrip().startswith("{"):
            try:
                value = load(tok)
            except Exception as exc:  # noqa: BLE001 - yaml's and json's errors alike
                raise ValueError(f"{flag}: cannot read {tok!r} as a mapping: {exc}") from None
            if not isinstance(value, dict) or not all(isinstance(k, str) for k in value):
                raise ValueError(f"{flag}: {tok!r} is not a mapping of names")
            _set_all(out, value, flag)
            continue
        m = re.fullmatch(r"\s*([A-Za-z_]\w*(?:\.[A-Za-z_]\w*)*)\s*[=:](.*)", tok, re.S)
        if m is None:
            raise ValueError(f"{flag}: {tok!r} must be {ENV_KWARGS_FORMS}")
        key, text = m.group(1), m.group(2).strip()
        try:
            value = load(text) if text else None
        except Exception as exc:  # noqa: BLE001
            raise ValueError(f"{flag}: cannot read the value of {key} ({text!r}): {exc}") from None
        if value == "None":
            value = None
        elif isinstance(value, str) and value.replace(" ", "").startswith("dict("):
            from ftc_gym.agents.settings import _literal

            value = _literal(value, f"{flag} {key}")
        _set_all(out, {key: value}, flag)
    return out


def _set_all(out: dict[str, Any], items: dict[str, Any], flag: str = "--env-kwargs") -> None:
    """Set ``items`` in ``out``; a dotted key goes one dict deeper per dot."""
    for key, value in items.items():
        *parents, last = key.split(".")
        d = out
        for part in parents:
            nxt = d.setdefault(part, {})
            if not isinstance(nxt, dict):
                raise ValueError(f"{flag}: {key} sets a field of {part}, which is already {nxt!r}")
            d = nxt
        if isinstance(value, dict) and isinstance(d.get(last), dict):
            d[last].update(value)
        else:
            d[last] = value


def evaluation_overrides(
    env: Sequence[str] | None, noise_scale: float | None, env_kwargs: dict[str, Any] | None = None
) -> dict[str, Any]:
    """``ftc-gym evaluate``'s ``--env KEY=VALUE`` tokens (:func:`parse_env_kwargs`) and
    ``--noise-scale X`` as ``gymnasium.make`` keywords, which go on top of every policy's
    own settings and of ``--env-kwargs`` (``env_kwargs``). ``ValueError`` when two flags
    set the noise scale; the keywords themselves are validated by ``gymnasium.make``
    before any episode runs (:func:`ftc_gym.experiments.evaluation.evaluate`)."""
    out = parse_env_kwargs(env, flag="--env")
    if noise_scale is not None:
        for flag, given in (("--env", out), ("--env-kwargs", env_kwargs or {})):
            if "noise_scale" in given:
                raise ValueError(
                    f"--noise-scale {noise_scale:g} and {flag} noise_scale="
                    f"{given['noise_scale']!r} both set the noise scale: give one"
                )
        out["noise_scale"] = noise_scale
    return out
