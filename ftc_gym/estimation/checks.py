"""Checks of a user estimator's outputs and of a reset's ``estimator_start`` option.

What a :class:`~ftc_gym.estimation.base.Estimator` hands back is read through
:func:`read_outputs` (shapes and kinds: ``ValueError`` naming the attribute) and
:func:`first_fault` (values: the first robot whose estimate is not finite or is
degenerate). The paper's EKF in C is not checked here: it runs in the one-call path.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from ftc_gym.env import STATE_LIMITS, check_state
from ftc_gym.estimation.base import DegenerateEstimate, NonFiniteEstimate
from ftc_gym.state import STATE_DIM

__all__ = ["OPTIONAL", "read_outputs", "first_fault", "parse_estimator_start"]

#: The optional ``(N,)`` attributes an estimator may carry (the ``ftc_ekf`` fields they
#: fill), each with its integer kind.
OPTIONAL = {"nis": False, "rows": True, "fused": True, "rejected": True}

_UNITS = ("in", "in", "rad", "in/s", "in/s", "rad/s")
_NAMES = ("x", "y", "theta", "xdot", "ydot", "thetadot")
_LIMITS = np.array([np.inf if v is None else v for v in STATE_LIMITS])
_RANGES = {  # the optional attributes' accepted values
    "nis": (lambda v: np.isfinite(v) & (v >= 0), "finite and >= 0"),
    "rows": (lambda v: (v >= 0) & (v <= 6), "a count in [0, 6]"),
    "fused": (lambda v: (v == 0) | (v == 1), "0 or 1"),
    "rejected": (lambda v: v >= 0, "a count >= 0"),
}


def _numbers(name: str, value: Any, want: str, integer: bool = False) -> np.ndarray:
    """``value`` as a float64 array (integers: int64), else ``ValueError`` naming it."""
    a = np.asarray(value)
    if a.dtype.kind not in "biuf":
        raise ValueError(f"{name} must be {want} of numbers, got dtype {a.dtype}")
    if integer and a.dtype.kind == "f" and not (np.mod(a, 1.0) == 0.0).all():
        raise ValueError(f"{name} must be {want} of integers, got {value!r}")
    return a.astype(np.int64 if integer else np.float64)


def read_outputs(est: Any, n: int) -> tuple[np.ndarray, np.ndarray, dict[str, np.ndarray]]:
    """``est``'s ``mean`` ``(n, 6)``, ``covariance`` ``(n, 6, 6)`` and its optional
    attributes present (each ``(n,)``: ``nis``, ``rows``, ``fused``, ``rejected``).
    ``ValueError`` naming the attribute for a wrong shape or a non-numeric value."""
    mean = _numbers("estimator.mean", est.mean, f"a ({n}, 6) array")
    cov = _numbers("estimator.covariance", est.covariance, f"a ({n}, 6, 6) array")
    if mean.shape != (n, STATE_DIM) or cov.shape != (n, STATE_DIM, STATE_DIM):
        raise ValueError(
            f"estimator.mean must have shape ({n}, 6) and estimator.covariance "
            f"({n}, 6, 6), got {mean.shape} and {cov.shape}"
        )
    optional = {}
    for name, integer in OPTIONAL.items():
        v = getattr(est, name, None)
        if v is None:
            continue
        a = _numbers(f"estimator.{name}", v, f"a ({n},) array", integer)
        if a.size != n:
            raise ValueError(f"estimator.{name} must be a ({n},) array, got shape {a.shape}")
        optional[name] = a.reshape(n)
    return mean, cov, optional


def _faults(
    mean: np.ndarray, cov: np.ndarray, optional: dict[str, np.ndarray], stepped: bool
) -> list[tuple[np.ndarray, str, str]]:
    """Per check of finite outputs: the robots failing it, the attribute, what it must be."""
    diag = np.diagonal(cov, axis1=-2, axis2=-1)
    positive = (diag > 0).all(axis=-1) if stepped else (diag >= 0).all(axis=-1)
    low = "> 0 after a step" if stepped else ">= 0"
    checks = [(~positive, "covariance", f"a matrix with a diagonal {low}")]
    for j in np.flatnonzero(np.isfinite(_LIMITS)):
        want = f"in [-{_LIMITS[j]:g}, {_LIMITS[j]:g}] ({_UNITS[j]}) in {_NAMES[j]}"
        checks.append((np.abs(mean[:, j]) > _LIMITS[j], "mean", want))
    for name, v in optional.items():
        good, want = _RANGES[name]
        checks.append((~good(v), name, want))
    return checks


def first_fault(
    est: Any,
    outputs: tuple[np.ndarray, np.ndarray, dict[str, np.ndarray]],
    robots: np.ndarray,
    stepped: bool,
) -> tuple[np.ndarray, NonFiniteEstimate | None]:
    """Of ``robots`` (int indices ``(k,)``), those whose ``outputs`` (:func:`read_outputs`)
    fail a check (``(k,)`` bool), and the error naming the first robot of the first check
    failed: :class:`NonFiniteEstimate` for a NaN or inf mean or covariance, else
    :class:`DegenerateEstimate` naming the attribute (None: all pass)."""
    mean, cov, optional = outputs
    values = {"mean": mean, "covariance": cov, **optional}
    m, c = mean[robots], cov[robots]
    finite = np.isfinite(m).all(axis=-1) & np.isfinite(c).all(axis=(-2, -1))
    bad = ~finite
    error = None
    if bad.any():
        robot = int(robots[np.flatnonzero(bad)[0]])
        message = f"the estimate of robot {robot} ({type(est).__name__}) is not finite"
        error = NonFiniteEstimate(f"{message}: mean {mean[robot]!r}", robot)
    for failed, name, want in _faults(m, c, {k: v[robots] for k, v in optional.items()}, stepped):
        failed &= finite
        bad |= failed
        if error is None and failed.any():
            robot = int(robots[np.flatnonzero(failed)[0]])
            error = DegenerateEstimate(
                f"estimator.{name} of robot {robot} ({type(est).__name__}) must be {want}, "
                f"got {values[name][robot]!r}",
                robot,
            )
    return bad, error


def parse_estimator_start(value: Any, n: int | None = None) -> np.ndarray | None:
    """``reset(options={"estimator_start": value})``: ``"truth"`` (or None; the default:
    the estimator starts at the true start state) gives None; a finite mean
    ``[x, y, theta, xdot, ydot, thetadot]`` (in, rad, in/s, rad/s; ``(6,)``, or ``(n, 6)``
    for a vector env of ``n``) inside :data:`ftc_gym.env.STATE_LIMITS` gives it as
    ``(n or 1, 6)``; anything else ``ValueError`` naming the option."""
    if value is None or (isinstance(value, str) and value == "truth"):
        return None
    name = "options['estimator_start']"
    a = np.asarray(None if isinstance(value, str) else value)
    if a.dtype.kind not in "iuf":
        raise ValueError(f"{name} must be 'truth' or a finite mean of real numbers, got {value!r}")
    a = check_state(name, a, n, alternative="'truth' or ")
    out = np.empty((n or 1, STATE_DIM))
    out[:] = a
    return out
