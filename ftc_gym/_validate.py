"""Small validation helpers shared by the frozen config dataclasses.

Every check raises :class:`ValueError` naming the parameter and the accepted range.
"""

from __future__ import annotations

import dataclasses
import math
import numbers
from typing import Any

import numpy as np


def check_real(name: str, value: Any) -> float:
    """Return ``value`` as a finite float or raise ``ValueError`` naming ``name``."""
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        raise ValueError(f"{name} must be a real number, got {value!r}")
    v = float(value)
    if not math.isfinite(v):
        raise ValueError(f"{name} must be finite, got {value!r}")
    return v


def check_range(
    name: str,
    value: Any,
    low: float | None = None,
    high: float | None = None,
    *,
    low_open: bool = False,
    high_open: bool = False,
    unit: str = "",
) -> float:
    """Return ``value`` as a float inside the interval or raise a ``ValueError``.

    The message names the parameter and the accepted interval, e.g.
    ``"camera.fov_deg must be in (0, 180) degrees, got 200.0"``.
    """
    lo = "-inf" if low is None else f"{low:g}"
    hi = "inf" if high is None else f"{high:g}"
    lb = "(" if (low_open or low is None) else "["
    hb = ")" if (high_open or high is None) else "]"
    where = f"{lb}{lo}, {hi}{hb}" + (f" {unit}" if unit else "")
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        raise ValueError(f"{name} must be a real number in {where}, got {value!r}")
    v = float(value)
    ok = math.isfinite(v)
    if not ok:
        raise ValueError(f"{name} must be finite and in {where}, got {value!r}")
    if low is not None:
        ok &= v > low if low_open else v >= low
    if high is not None:
        ok &= v < high if high_open else v <= high
    if not ok:
        raise ValueError(f"{name} must be in {where}, got {value!r}")
    return v


def check_int(name: str, value: Any, low: int, high: int, what: str) -> int:
    """Return ``value`` as an int in [low, high] or raise a ``ValueError`` naming ``name``,
    the range and ``what`` it counts (a bool is refused)."""
    if (
        isinstance(value, bool)
        or not isinstance(value, (int, np.integer))
        or not low <= value <= high
    ):
        raise ValueError(f"{name} must be an int in [{low}, {high}] ({what}), got {value!r}")
    return int(value)


def check_parts(
    name: str, value: Any, parts: tuple[tuple[str, float, float, str], ...], low_open: bool = False
) -> tuple[float, ...]:
    """Return ``value`` as a tuple of floats, entry i inside parts[i] = (what, low, high,
    unit); a ``ValueError`` names ``name`` and the parts for another length, and
    ``name[i]``, the range and the unit for an entry outside it."""
    try:
        items = tuple(value)
    except TypeError:
        items = ()
    if len(items) != len(parts):
        desc = ", ".join(f"{what} {unit}" for what, _, _, unit in parts)
        raise ValueError(f"{name} must be ({desc}), got {value!r}")
    return tuple(
        check_range(f"{name}[{i}]", v, lo, hi, low_open=low_open, unit=unit)
        for i, (v, (_, lo, hi, unit)) in enumerate(zip(items, parts, strict=True))
    )


#: Largest accepted coordinate of a field, image, obstacle or waypoint (inches).
COORD_LIMIT = 1e6


def check_coord(name: str, value: Any) -> float:
    """Return ``value`` as a float coordinate in [-COORD_LIMIT, COORD_LIMIT] inches."""
    return check_range(name, value, -COORD_LIMIT, COORD_LIMIT, unit="in")


def check_point(name: str, value: Any) -> tuple[float, float]:
    """Return ``value`` as a finite ``(x, y)`` pair of coordinates (inches)."""
    try:
        x, y = value
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a pair (x, y) in inches, got {value!r}") from None
    return (check_coord(f"{name}[0]", x), check_coord(f"{name}[1]", y))


def ticks_of(
    name: str, period: float, dt: float, tol: float = 1e-9, step: str = "truth step"
) -> int:
    """Whole number of ``dt`` steps in ``period`` (seconds), or ``ValueError``.

    Rounds, then checks the tolerance (never ``int(period / dt)``).
    """
    n = round(period / dt)
    if n < 1 or abs(n * dt - period) > tol * max(1.0, abs(period)):
        raise ValueError(
            f"{name} must be a positive whole multiple of the {dt:g} s {step}, got {period!r}"
        )
    return int(n)


def from_dict(cls: type, value: dict[str, Any], name: str) -> Any:
    """``cls(**value)`` for a plain dict of a dataclass's fields (e.g. from JSON or YAML);
    unknown keys raise ``ValueError`` naming ``name`` and the closest accepted key."""
    import difflib

    known = [f.name for f in dataclasses.fields(cls) if f.init]
    unknown = [k for k in value if k not in known]
    if unknown:
        hints = []
        terms = getattr(cls, "TEAM_TERMS", {})
        for k in unknown:
            if k in terms:
                hints.append(f"{k!r} ({terms[k]})")
                continue
            close = difflib.get_close_matches(str(k), known, n=1)
            hints.append(f"{k!r}" + (f" (did you mean {close[0]!r}?)" if close else ""))
        raise ValueError(f"{name}: unknown key(s) {', '.join(hints)}; accepted: {known}")
    return cls(**value)
