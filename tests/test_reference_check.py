"""``ftc-gym reference-check``'s grouping of trials (the reference loop against the
compiled reference profile; :mod:`ftc_gym.experiments.reference_loop`)."""

from __future__ import annotations

import os
from pathlib import Path

import pytest
from conftest import bad_out, listing

from ftc_gym.experiments import reference_loop
from ftc_gym.experiments.reference_loop import _cases, _run_loop, _run_profile, reference_check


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


def test_reference_check_writes_out_whole_or_not_at_all(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """The report goes to a file beside ``out``, renamed onto it at the end: an
    interrupted check leaves the previous report, a finished one replaces it."""
    out = tmp_path / "check.md"
    out.write_text("previous check")

    def interrupted(*args: object) -> str:
        raise KeyboardInterrupt

    monkeypatch.setattr(reference_loop, "_check", interrupted)
    with pytest.raises(KeyboardInterrupt):
        reference_check(trials=2, sweep_trials=2, out=out, progress=False)
    assert out.read_text() == "previous check" and os.listdir(tmp_path) == ["check.md"]

    def report(cases: list, seed: int, workers: int, progress: bool) -> str:
        return f"{len(cases)} groups from seed {seed}"

    monkeypatch.setattr(reference_loop, "_check", report)
    text = reference_check(trials=2, sweep_trials=2, seed=3, out=out, progress=False)
    assert text == "16 groups from seed 3" == out.read_text()  # 4 modes + 12 periods
    assert os.listdir(tmp_path) == ["check.md"]


@pytest.mark.parametrize("kind", ["empty", "folder", "under a file", "unwritable"])
def test_reference_check_refuses_a_bad_out_before_any_trial(
    kind: str, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    def no_trials(*args: object) -> str:
        raise AssertionError("a trial ran")

    monkeypatch.setattr(reference_loop, "_check", no_trials)
    out, needle = bad_out(kind, tmp_path)
    before = listing(tmp_path)
    with pytest.raises(ValueError, match=needle):
        reference_check(trials=2, sweep_trials=2, out=out, progress=False)
    assert listing(tmp_path) == before
