"""``ftc-gym reference-check``'s grouping of trials (the reference loop against the
compiled reference profile; :mod:`ftc_gym.experiments.reference_loop`)."""

from __future__ import annotations

from ftc_gym.experiments.reference_loop import _cases, _run_loop, _run_profile


def test_the_camera_mode_at_10_ms_is_two_groups_each_with_its_own_trials() -> None:
    """The camera mode at 10 ms is both a table entry and the sweep's first period: each
    group holds its own trials, once each, on both sides (they were merged into one list
    holding the shared seeds twice, which shrank the standard errors of both)."""
    cases = _cases(3, 2)
    assert cases[3] == ("model+odometry+camera", 0.01, 3)
    assert cases[4] == ("model+odometry+camera", 0.01, 2)
    two = [cases[3], cases[4]]
    port = _run_loop(two, seed=4, workers=1, progress=False)
    ours = _run_profile(two, seed=4, workers=1, progress=False)
    for rows in (port, ours):
        assert sorted(rows) == [0, 1]
        assert [len(rows[0]), len(rows[1])] == [3, 2]
    assert [r["seed"] for r in ours[0]] == [4, 5, 6]
    assert [r["seed"] for r in ours[1]] == [4, 5]
    # seeds 4 and 5 are the same trials in both groups, on either side
    assert port[1] == port[0][:2]
    assert [r["rmse_xy"] for r in ours[1]] == [r["rmse_xy"] for r in ours[0][:2]]
    assert len({r["rmse_xy"] for r in port[0]}) == 3  # three different trials
