"""ftc_gym: a Gymnasium environment and EKF localization stack for an FTC mecanum robot.

``gymnasium.make("FTCMecanum-v0")`` (after ``import ftc_gym``) or
``gymnasium.make("ftc_gym:FTCMecanum-v0")``. This module stays light: it never imports
torch or stable-baselines3.
"""

from __future__ import annotations

import os as _os

# The C core's opt-in OpenMP threads (threads=True) sleep at their barriers instead of
# spinning: on a shared 2-core machine a spinning thread waits for a descheduled one, and
# a threaded step took 20x longer than one thread's (measured). The variable is set only
# while the core's libgomp initialises (when the extension loads), so no other OpenMP
# runtime loaded later (torch's own copy) sees it; a user's own OMP_WAIT_POLICY is kept.
_passive = "OMP_WAIT_POLICY" not in _os.environ
if _passive:
    _os.environ["OMP_WAIT_POLICY"] = "PASSIVE"
try:
    from ftc_gym import _ftc_core  # noqa: F401
finally:
    if _passive:
        _os.environ.pop("OMP_WAIT_POLICY", None)
del _passive

from gymnasium.envs.registration import register, registry

from ftc_gym.config import (
    Camera,
    EncoderNoise,
    EnvConfig,
    ProcessNoise,
    Randomization,
    RewardWeights,
    RobotGeometry,
    Timing,
    make_config,
)
from ftc_gym.env import FTCMecanumEnv
from ftc_gym.field import CircleObstacle, Field, Image, RectObstacle, get_field
from ftc_gym.paths import Path, Waypoint, get_path
from ftc_gym.registration import make_ftc_env
from ftc_gym.state import S, Z, wrap_angle

__version__ = "0.1.0"

__all__ = [
    "FTCMecanumEnv",
    "EnvConfig",
    "RobotGeometry",
    "ProcessNoise",
    "EncoderNoise",
    "Camera",
    "Timing",
    "RewardWeights",
    "Randomization",
    "make_config",
    "Field",
    "Image",
    "CircleObstacle",
    "RectObstacle",
    "get_field",
    "Path",
    "Waypoint",
    "get_path",
    "make_ftc_env",
    "S",
    "Z",
    "wrap_angle",
]

if "FTCMecanum-v0" not in registry:
    register(
        id="FTCMecanum-v0",
        entry_point="ftc_gym.registration:make_ftc_env",
        vector_entry_point="ftc_gym.vector:FTCMecanumVectorEnv",
    )
