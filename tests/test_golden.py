"""Pinned numbers: seeded rollouts (single env in all four modes, the vector env through
autoresets), a small reproduction summary and whole returns (every ``info`` entry and its
type; ``returns/...``: the raw and EKF single env, paid-once ends, randomization and
dropout, the vector env in both autoreset modes and with a policy period) are
bit-identical to ``tests/golden``.

Regenerate only when a change is meant to alter results:
``.venv/bin/python tests/golden_rollouts.py --write`` (see that module).
"""

from __future__ import annotations

import json

import pytest
from golden_rollouts import CASES, GOLDEN, compare


@pytest.fixture(scope="module")
def golden() -> dict:
    return json.loads(GOLDEN.read_text())


@pytest.mark.parametrize("name", list(CASES))
def test_golden(name: str, golden: dict) -> None:
    got = CASES[name]()
    msg = compare(name, got, golden[name])
    assert msg is None, msg


def test_compare_reports_a_change(golden: dict) -> None:
    """The comparison itself can fail: a perturbed sample and digest are reported."""
    want = golden["single/model"]
    bad = {
        "sha256": "0" * 64,
        "sample": {k: [x + 1e-3 for x in v] for k, v in want["sample"].items()},
    }
    msg = compare("single/model", bad, want)
    assert msg is not None and "digest differs" in msg and "--write" in msg
    assert compare("single/model", want, want) is None
