"""The paper's figures (:mod:`ftc_gym.experiments.figures`): what each one draws."""

from __future__ import annotations

import numpy as np
from matplotlib.colors import to_rgba
from matplotlib.figure import Figure

from ftc_gym.experiments import figures


def _log(n: int = 50) -> dict[str, np.ndarray]:
    state = np.zeros((n, 6))
    state[:, 0] = np.linspace(10.0, 40.0, n)
    state[:, 1] = np.linspace(20.0, 100.0, n)
    return {"state": state, "estimate": state + 0.1}


def test_the_truth_is_drawn_over_the_estimate_and_named_first() -> None:
    """Fig. 7/10 and 11: the estimate lies within an inch of the truth; a wide pale band
    under a thin dark line keeps both visible (before, the estimate hid the truth)."""
    ax = Figure().add_subplot()
    figures._truth_and_estimate(ax, _log(), "estimate (camera)")
    true, est = ax.get_lines()
    assert (true.get_label(), est.get_label()) == ("true", "estimate (camera)")
    assert true.get_zorder() > est.get_zorder()  # drawn on top
    assert true.get_linewidth() < est.get_linewidth()  # the band shows on both sides
    assert to_rgba(true.get_color())[:3] != to_rgba(est.get_color())[:3]
    assert est.get_alpha() < 1.0 and true.get_alpha() in (None, 1.0)
    np.testing.assert_array_equal(true.get_xydata(), _log()["state"][:, :2])
    np.testing.assert_array_equal(est.get_xydata(), _log()["estimate"][:, :2])
    labels = [t.get_text() for t in ax.legend().get_texts()]
    assert labels == ["true", "estimate (camera)"]
