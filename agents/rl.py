"""Stable-Baselines3 training and loading for ``FTCMecanum-v0`` (PPO, SAC and
sb3-contrib's RecurrentPPO, ``ppo_lstm``): the one place to import them from.

Policies act on the observation the env gives (any regime of :mod:`ftc_gym.regimes`: the
EKF estimate by default, the truth for an oracle, the raw packet, ...). The work is done
in modules with one job each, all re-exported here:

- :mod:`ftc_gym.agents.hyperparams`: the rl-baselines3-zoo files (``agents/zoo/<algo>.yml``,
  read by ``python -m rl_zoo3.train --conf-file ...`` too) as SB3 arguments;
- :mod:`ftc_gym.agents.settings`: env settings as JSON data;
- :mod:`ftc_gym.agents.training`: :func:`train` and the SB3 vector envs;
- :mod:`ftc_gym.agents.run_folder`: a run's folder (no silent overwrite, no leftovers);
- :mod:`ftc_gym.agents.policy_files`: the pickle-free policy format
  (:func:`save_policy`, :class:`LearnedPolicy`).
"""

from __future__ import annotations

import ftc_gym  # noqa: F401  (registers the env)
from ftc_gym.agents.hyperparams import (
    ALGOS,
    ENV_ID,
    HYPERPARAMS,
    ZOO_DIR,
    _algo_class,  # noqa: F401 - kept importable from here
    _Plan,  # noqa: F401 - kept importable from here
    _plan,  # noqa: F401 - kept importable from here
    conf_env_kwargs,
    conf_file_for,
    load_hyperparams,
    planned_timesteps,
)
from ftc_gym.agents.policy_files import (
    ACTIVATIONS,
    MAX_LAYER_WIDTH,
    MAX_LAYERS,
    POLICY_CLASSES,
    POLICY_FORMAT,
    POLICY_JSON,
    POLICY_WEIGHTS,
    SHIPPED_DIR,
    LearnedPolicy,
    _policy_registry,  # noqa: F401 - kept importable from here
    save_policy,
)
from ftc_gym.agents.run_folder import RUN_MARKERS, check_run_folder
from ftc_gym.agents.settings import (
    CURRICULUM,
    ENV_KWARGS_FORMAT,
    TRAINING_ONLY,
    _env_kwargs,  # noqa: F401 - kept importable from here
    _legacy_env_kwargs,  # noqa: F401 - kept importable from here
    _literal,  # noqa: F401 - kept importable from here
    evaluation_env_kwargs,
    merge_settings,
    settings_as_data,
)
from ftc_gym.agents.training import EVAL_SEED, VEC_KINDS, TrainResult, make_vec_env_for, train

__all__ = [
    "ALGOS",
    "load_hyperparams",
    "conf_file_for",
    "make_vec_env_for",
    "train",
    "TrainResult",
    "planned_timesteps",
    "LearnedPolicy",
    "SHIPPED_DIR",
    "ZOO_DIR",
    "save_policy",
    "POLICY_FORMAT",
    "settings_as_data",
    "merge_settings",
    "evaluation_env_kwargs",
    "TRAINING_ONLY",
    "EVAL_SEED",
    "conf_env_kwargs",
    "check_run_folder",
    "ENV_ID",
    "HYPERPARAMS",
    "ACTIVATIONS",
    "MAX_LAYER_WIDTH",
    "MAX_LAYERS",
    "POLICY_CLASSES",
    "POLICY_JSON",
    "POLICY_WEIGHTS",
    "RUN_MARKERS",
    "CURRICULUM",
    "ENV_KWARGS_FORMAT",
    "VEC_KINDS",
]
