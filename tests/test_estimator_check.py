"""``check_estimator``'s refusal of an estimator sized for another number of robots."""

from __future__ import annotations

import pytest

from ftc_gym.config import EnvConfig
from ftc_gym.estimation.base import check_estimator
from ftc_gym.estimation.paper_ekf import PaperEKF


@pytest.mark.parametrize(
    ("tracks", "needs", "message"),
    [
        (1, 2, "the estimator tracks 1 robot, this env needs 2 robots"),
        (2, 1, "the estimator tracks 2 robots, this env needs 1 robot"),
        (3, 4, "the estimator tracks 3 robots, this env needs 4 robots"),
    ],
)
def test_robot_count_mismatch_says_robot_or_robots(tracks: int, needs: int, message: str) -> None:
    config = EnvConfig()
    with pytest.raises(ValueError) as exc:
        check_estimator(PaperEKF(config, tracks), config, needs, "FTCMecanum-v0")
    assert str(exc.value) == (f"FTCMecanum-v0: {message} (estimator.num_robots must be {needs})")
