"""The errors a step raises for what it cannot take, shared by the C binding and the envs.

(:class:`ftc_gym.estimation.base.NonFiniteEstimate`, an estimate that became NaN or
infinite, lives with the estimator protocol.)
"""

from __future__ import annotations

import gymnasium as gym

__all__ = ["ResetNeeded", "NonFiniteAction"]


class ResetNeeded(gym.error.ResetNeeded, RuntimeError):
    """``step()`` before ``reset()`` or after the episode ended: Gymnasium's
    ``ResetNeeded``, and a ``RuntimeError`` (what earlier versions raised)."""


class NonFiniteAction(ValueError):
    """An action with a NaN or infinite wheel command; ``robot``: the first robot whose
    action has one. Nothing changed."""

    def __init__(self, message: str, robot: int) -> None:
        super().__init__(message)
        self.robot = robot
