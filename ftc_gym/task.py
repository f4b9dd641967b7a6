"""The path-following task's policy observation: its layout and its bounds.

The C core computes it every control step from an estimate and its covariance (or, for
the oracle, from the truth): ``ftc_gym/_core/task.c`` (``ftc_features_update``), run by
:class:`ftc_gym.estimation.localization.Localization`. The task's progress, reward terms
and termination are in ``task.c`` too (``ftc_task_update``, ``ftc_outcomes``: the
outcome of every control step, :data:`ftc_gym.core.OUTCOME_DTYPE`).
"""

from __future__ import annotations

import math

import numpy as np

from ftc_gym.config import EnvConfig

__all__ = ["OBS_NAMES", "OBS_DIM", "observation_bounds"]

#: Layout of the policy observation (estimate, or truth for the oracle).
OBS_NAMES = (
    "x",
    "y",
    "theta",
    "xdot",
    "ydot",
    "thetadot",
    "log_var_x",
    "log_var_y",
    "log_var_theta",
    "log_var_xdot",
    "log_var_ydot",
    "log_var_thetadot",
    "lookahead_x_body",
    "lookahead_y_body",
    "progress_fraction",
    "distance_to_goal",
)
OBS_DIM = len(OBS_NAMES)


def observation_bounds(env: EnvConfig) -> tuple[np.ndarray, np.ndarray]:
    """Low and high bounds of the policy observation (:data:`OBS_NAMES`); it saturates
    there, like the raw sensors (:func:`ftc_gym.simulator.sensor_limits`).

    Position: one field size beyond the walls (in); heading: [-pi, pi]; body velocity:
    ten times the fastest the drivetrain can go (in/s, rad/s); log-variances: [-710, 710]
    (the variances are floored at 1e-300); the look-ahead point and the distance to the
    end: three field diagonals (in); progress: [0, 1].
    """
    f = env.field
    g = env.geometry
    sx, sy = f.xmax - f.xmin, f.ymax - f.ymin
    v = 10.0 * g.r * g.max_wheel_speed
    far = 3.0 * math.hypot(sx, sy)
    hi = np.array(
        [
            f.xmax + sx,
            f.ymax + sy,
            math.pi,
            v,
            v,
            v / (g.L + g.l),
            *([710.0] * 6),
            far,
            far,
            1.0,
            far,
        ]
    )
    lo = np.array(
        [
            f.xmin - sx,
            f.ymin - sy,
            -math.pi,
            -v,
            -v,
            -v / (g.L + g.l),
            *([-710.0] * 6),
            -far,
            -far,
            0.0,
            0.0,
        ]
    )
    return lo, hi
