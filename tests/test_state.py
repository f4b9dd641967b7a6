"""The state helpers (``ftc_gym/state.py``): the angle wrap, exact for every finite angle."""

from __future__ import annotations

import math

import numpy as np
import pytest

from ftc_gym.state import wrap_angle, wrap_angle_array


def _exact(a: float) -> float:
    r = math.remainder(a, 2.0 * math.pi)
    return math.pi if r == -math.pi else r


@pytest.mark.parametrize(
    "a",
    [
        0.0,
        1.0,
        -1.0,
        math.pi,
        -math.pi,
        3 * math.pi,
        1e3,
        -7e5,
        1e12,
        1e18,
        -1e18,
        1e20,
        1.5e300,
        -1e308,
        5e-324,
    ],
)
def test_wrap_angle_exact_for_every_finite_angle(a: float) -> None:
    w = wrap_angle(a)
    assert -math.pi < w <= math.pi
    assert w == pytest.approx(_exact(a), abs=1e-15)
    assert wrap_angle_array(np.array([a]))[0] == w
