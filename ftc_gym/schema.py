"""The return schema of a control step: every output declared once.

The table is the C core's (``core.h``, ``enum ftc_output``; :data:`OUTPUTS` here): each
output's name, group, dtype and width per robot. From it the binding allocates the arrays
a step writes (:class:`ftc_gym._ftc_core.Outputs`), builds the vector env's ``info``
(every key an ``(N, ...)`` array with its ``"_key"`` mask) and the single env's (the
N = 1 view: Python scalars, ``(width,)`` arrays). Groups:

- ``outcome``: the step's ``reward``, ``reward_terms`` (``info["reward_terms"]``, by
  :data:`REWARD_TERMS`), ``end`` (why the episode ended, :data:`END_NAMES`),
  ``terminated``, ``truncated``;
- ``raw``: the raw env's ``info`` entries (``state`` .. ``distance_to_goal``);
- ``estimate``: the estimate's ``info`` entries (``estimate`` .. ``rejected_readings``);
- ``features``: the policy features (:data:`ftc_gym.observations.OBS_NAMES`, float32).

A new output (a camera's latency, a replay's index) is one row of the C table and one
write in ``ftc_write_outputs``; both envs' returns follow.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ftc_gym import _ftc_core

__all__ = ["REWARD_TERMS", "END_NAMES", "GROUPS", "Output", "OUTPUTS", "SCHEMA"]

#: The reward terms of ``info["reward_terms"]``, in ``enum ftc_term``'s order.
REWARD_TERMS: tuple[str, ...] = ("progress", "cross_track", "time", "goal", "off_field")
#: ``info["episode_end"]`` by ``enum ftc_end`` ("": the episode runs on).
END_NAMES: tuple[str, ...] = ("", "goal", "off_field", "time_limit")
#: The output groups, in ``enum ftc_output_group``'s order.
GROUPS: tuple[str, ...] = ("outcome", "raw", "estimate", "features")

_DTYPES = {"f": np.float64, "i": np.int64, "b": np.bool_, "g": np.float32}


@dataclass(frozen=True)
class Output:
    """One output of a step: its ``name`` (the ``info`` key), ``group`` (:data:`GROUPS`),
    ``dtype``, and ``width`` (entries per robot; 0: a scalar)."""

    name: str
    group: str
    dtype: np.dtype
    width: int


#: Every output, in ``enum ftc_output``'s order (the C core's table).
OUTPUTS: tuple[Output, ...] = tuple(
    Output(name, GROUPS[group], np.dtype(_DTYPES[kind]), width)
    for name, group, kind, width in _ftc_core.output_table()
)

#: The binding's view of the schema with the names the C enums index.
SCHEMA = _ftc_core.Schema(REWARD_TERMS, END_NAMES)
