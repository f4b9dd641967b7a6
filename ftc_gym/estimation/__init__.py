"""State estimation: the estimator seam (:mod:`.base`), the paper's EKF in C
(:mod:`.paper_ekf`), scoring and features around any estimator (:mod:`.localization`),
the Gymnasium wrapper, and readable numpy statements of the filter's equations
(:mod:`.ekf`, :mod:`.models`, :mod:`.metrics`, :mod:`.modes`)."""

from __future__ import annotations

from typing import Any

__all__ = [
    "Estimator",
    "EstimatorFactory",
    "NonFiniteEstimate",
    "DegenerateEstimate",
    "PaperEKF",
    "LocalizationWrapper",
    "wrap_angle",
    "wrap_angle_array",
]

_WHERE = {
    "Estimator": "base",
    "EstimatorFactory": "base",
    "NonFiniteEstimate": "base",
    "DegenerateEstimate": "base",
    "PaperEKF": "paper_ekf",
    "LocalizationWrapper": "wrapper",
}
#: the angle-wrap helpers (:mod:`ftc_gym.state`): headings to (-pi, pi], radians
_STATE = ("wrap_angle", "wrap_angle_array")


def __getattr__(name: str) -> Any:
    # imported on first use: ftc_gym.core imports this package's metrics, and the names
    # here import ftc_gym.core
    if name in _STATE:
        from ftc_gym import state

        return getattr(state, name)
    if name in _WHERE:
        import importlib

        return getattr(importlib.import_module(f"{__name__}.{_WHERE[name]}"), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
