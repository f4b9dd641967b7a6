"""The chi-square quantile and the NEES / NIS bands against scipy, and their summary."""

from __future__ import annotations

import math
import re
import subprocess
import sys

import numpy as np
import pytest

from ftc_gym.estimation.consistency import (
    Consistency,
    chi2_quantile,
    consistency,
    nees_band,
    nis_band,
    per_step_band,
)

stats = pytest.importorskip("scipy.stats")

DOFS = np.concatenate([np.geomspace(0.5, 10_000, 25), [1.0, 2.0, 3.0, 6.0, 600.0]])
PROBS = np.concatenate(
    [np.geomspace(1e-6, 0.5, 12), 1.0 - np.geomspace(1e-6, 0.5, 12)[:-1], [0.025, 0.975]]
)


@pytest.mark.parametrize("dof", DOFS.tolist())
def test_quantile_matches_scipy_over_the_grid(dof: float) -> None:
    got = np.array([chi2_quantile(p, dof) for p in PROBS])
    np.testing.assert_allclose(got, stats.chi2.ppf(PROBS, dof), rtol=1e-10, atol=0)


def test_six_dof_per_step_band_is_the_c_cores_constants() -> None:
    lo, hi = per_step_band()
    assert lo == pytest.approx(1.2373442457912027, rel=1e-13)
    assert hi == pytest.approx(14.44937533544792, rel=1e-13)


def test_quantile_of_a_huge_dof_against_mpmath() -> None:
    mp = pytest.importorskip("mpmath")
    mp.mp.dps = 40
    for p in (2.5e-6, 0.025, 0.5, 0.975, 1 - 1e-6):
        x = chi2_quantile(p, 1e6)
        cdf = mp.gammainc(5e5, 0, x / 2, regularized=True)
        assert float(cdf) == pytest.approx(p, rel=1e-9)


def test_nees_band_is_the_runs_times_dim_quantiles_over_runs() -> None:
    for runs in (1, 10, 100):
        lo, hi = nees_band(runs)
        assert lo == pytest.approx(stats.chi2.ppf(0.025, 6 * runs) / runs, rel=1e-12)
        assert hi == pytest.approx(stats.chi2.ppf(0.975, 6 * runs) / runs, rel=1e-12)
    lo, hi = nees_band(50, dim=3, level=0.99)
    assert lo == pytest.approx(stats.chi2.ppf(0.005, 150) / 50, rel=1e-12)
    assert hi == pytest.approx(stats.chi2.ppf(0.995, 150) / 50, rel=1e-12)


def test_nis_band_is_the_total_dof_quantiles_over_updates() -> None:
    lo, hi = nis_band(4500, 1000)
    assert lo == pytest.approx(stats.chi2.ppf(0.025, 4500) / 1000, rel=1e-12)
    assert hi == pytest.approx(stats.chi2.ppf(0.975, 4500) / 1000, rel=1e-12)
    assert lo < 4.5 < hi


@pytest.mark.parametrize(
    ("call", "name"),
    [
        (lambda: chi2_quantile(0.0, 6), "p must be in (0, 1)"),
        (lambda: chi2_quantile(1.0, 6), "p must be in (0, 1)"),
        (lambda: chi2_quantile(math.nan, 6), "p must be finite"),
        (lambda: chi2_quantile(0.5, 0.0), "dof must be in (0, 1e+12]"),
        (lambda: chi2_quantile(0.5, -3), "dof must be in (0, 1e+12]"),
        (lambda: nees_band(0), "runs must be an integer >= 1"),
        (lambda: nees_band(2.5), "runs must be an integer >= 1"),
        (lambda: nees_band(True), "runs must be an integer >= 1"),
        (lambda: nees_band(10, dim=0), "dim must be an integer >= 1"),
        (lambda: nees_band(10, level=1.0), "level must be in (0, 1)"),
        (lambda: nis_band(0.0, 10), "total_dof must be in (0, 1e+12] rows"),
        (lambda: nis_band(30.0, 0), "updates must be an integer >= 1"),
    ],
)
def test_bad_input_names_the_parameter_and_range(call, name: str) -> None:
    with pytest.raises(ValueError, match=re.escape(name)):
        call()


def test_the_module_does_not_import_scipy() -> None:
    code = (
        "import sys, ftc_gym.estimation.consistency as c; c.nees_band(100); "
        "print('scipy' in sys.modules)"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"


def test_summary_of_a_consistent_and_an_overconfident_table() -> None:
    ok = consistency([6.0] * 100)
    assert isinstance(ok, Consistency)
    assert ok.runs == 100 and ok.anees == 6.0 and ok.nees_inside
    assert ok.nees_band == nees_band(100)
    assert ok.anis is None and ok.nis_band is None and ok.step_fraction is None
    bad = consistency([11.7] * 100)
    assert not bad.nees_inside
    assert bad.as_dict()["anees"] == pytest.approx(11.7)


def test_summary_nis_pools_every_runs_updates() -> None:
    # two runs: 10 updates of 3 rows and 10 of 6 rows, NIS summing to the rows
    c = consistency([6.0, 6.0], nis_sum=[30.0, 60.0], nis_dof=[30, 60], nis_updates=[10, 10])
    assert c.anis == pytest.approx(4.5) and c.nis_dof == pytest.approx(4.5)
    assert c.nis_band == nis_band(90.0, 20)
    assert c.nis_inside
    low = consistency([6.0, 6.0], nis_sum=[3.0, 6.0], nis_dof=[30, 60], nis_updates=[10, 10])
    assert low.anis == pytest.approx(0.45) and not low.nis_inside


def test_summary_step_fraction_counts_steps_inside_the_per_step_band() -> None:
    lo, hi = per_step_band()
    c = consistency([6.0], step_nees=np.array([[0.5, lo, 6.0], [hi, 20.0, 7.0]]))
    assert c.step_fraction == pytest.approx(4 / 6)


def test_summary_bad_input_is_named() -> None:
    with pytest.raises(ValueError, match="give all three or none"):
        consistency([6.0], nis_sum=[1.0])
    with pytest.raises(ValueError, match="one entry per run"):
        consistency([6.0, 6.0], nis_sum=[1.0], nis_dof=[3], nis_updates=[1])
    with pytest.raises(ValueError, match="mean_nees must be a non-empty sequence"):
        consistency([])
    with pytest.raises(ValueError, match="mean_nees must be a non-empty sequence"):
        consistency([6.0, math.nan])
