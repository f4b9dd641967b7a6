"""Evaluation (``ftc_gym/experiments/evaluation.py``): a policy's seeded episodes and the
places a policy is read from."""

from __future__ import annotations

import pytest


def test_evaluate_seed_and_policy_path(tmp_path) -> None:  # noqa: ANN001
    pytest.importorskip("stable_baselines3")
    from ftc_gym.agents.rl import SHIPPED_DIR
    from ftc_gym.experiments.evaluation import evaluate

    a = evaluate(["pure-pursuit"], episodes=2, seed=5, out=tmp_path / "a", progress=False)
    b = evaluate(["pure-pursuit"], episodes=2, seed=6, out=tmp_path / "b", progress=False)
    assert a["pure-pursuit"]["mean_cross_track"] != b["pure-pursuit"]["mean_cross_track"]
    by_name = evaluate(["shipped"], episodes=2, seed=5, out=tmp_path / "c", progress=False)
    by_path = evaluate([str(SHIPPED_DIR)], episodes=2, seed=5, out=tmp_path / "d", progress=False)
    assert by_name["shipped"] == by_path[str(SHIPPED_DIR)]
