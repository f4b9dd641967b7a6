"""A PID controller (paper eq. 34-37), as a step function on a state array and a small class.

The pure pursuit runs its three PIDs in C (``ftc_gym/_core/pursuit.c``), the same update.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ftc_gym._validate import check_real

__all__ = ["PIDGains", "pid_step", "PID"]

# Layout of one PID's state: [integral, previous error, has previous (0/1)]
PID_STATE = 3


@dataclass(frozen=True)
class PIDGains:
    """Gains of eq. 34: ``u = P p + I i + D d`` (units: output per unit of error)."""

    P: float = 0.0
    I: float = 0.0  # noqa: E741 - the paper's name
    D: float = 0.0

    def __post_init__(self) -> None:
        for k in ("P", "I", "D"):
            object.__setattr__(self, k, check_real(f"PIDGains.{k}", getattr(self, k)))


def pid_step(state: np.ndarray, error: float, kp: float, ki: float, kd: float) -> float:
    """One update of eq. 34-37 on ``state`` (``[i, p_prev, has_prev]``), returns ``u``.

    ``p = error``, ``i += p``, ``d = p - p_prev`` (0 on the first update); per update,
    not normalised by time, as the paper writes it.
    """
    state[0] += error
    d = error - state[1] if state[2] > 0.0 else 0.0
    state[1] = error
    state[2] = 1.0
    return kp * error + ki * state[0] + kd * d


class PID:
    """A scalar PID controller (eq. 34-37)."""

    def __init__(self, gains: PIDGains) -> None:
        self.gains = gains
        self._state = np.zeros(PID_STATE)

    def reset(self) -> None:
        """Clear the integral and the previous error."""
        self._state[:] = 0.0

    def __call__(self, error: float) -> float:
        """The control output for ``error`` (target minus current)."""
        g = self.gains
        return float(pid_step(self._state, float(error), g.P, g.I, g.D))
