"""The episode summary's consistency entries, over real runs: the readable statement
(:func:`ftc_gym.estimation.metrics.summarize_batch`) equals the C core's summary
(``info["localization"]``, ``score.c``), and each entry means what it says when computed
again from the per-step ``info``: ``nees_in_band`` the fraction of steps whose NEES lies
in :data:`~ftc_gym.estimation.consistency.PER_STEP_BAND`, ``anis_lo/hi`` the band of
:func:`~ftc_gym.estimation.consistency.nis_band` for the episode's rows and updates,
``gated_fixes`` the steps whose camera fix failed the gate."""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
import pytest
from _episodes import episode

import ftc_gym  # noqa: F401  (registers FTCMecanum-v0)
from ftc_gym import _ftc_core
from ftc_gym.config import EnvConfig, FilterConfig
from ftc_gym.core import CoreSimulator, score_accumulators
from ftc_gym.estimation.consistency import PER_STEP_BAND, chi2_quantile, nis_band, per_step_band
from ftc_gym.estimation.localization import Localization
from ftc_gym.estimation.metrics import COUNT_METRICS, METRIC_NAMES, summarize_batch

ROBOTS = 6
STEPS = 300
KEYS = ("nees", "nis", "camera_fused", "camera_gated")
#: (estimator, localization mode) of the runs
RUNS = [
    ("ekf", "model+odometry+camera"),
    ("ekf", "model+odometry"),
    ("ukf", "model+odometry+camera"),
    ("pf", "model+odometry+camera"),
]


def run(estimator: str, mode: str) -> dict[str, Any]:
    """An episode of the vector env (gate 0.99, the sub-stepped prediction), its per-step
    ``KEYS``, its ``localization`` summary, and ``readable``: ``summarize_batch`` of the C
    score's accumulators at the episode's end."""
    env = gym.make_vec(
        "FTCMecanum-v0",
        num_envs=ROBOTS,
        vectorization_mode="vector_entry_point",
        filter_config={"gate": 0.99, "prediction": "substep"},
        localization=mode,
        estimator=estimator,
        max_episode_steps=STEPS,
    )
    out = episode(env, seed=3, keys=KEYS)
    loc = env.unwrapped._loc  # the episode's score, not yet cleared (autoreset next step)
    out["readable"] = summarize_batch(score_accumulators(loc.score), loc.score["error"])
    out["c"] = _ftc_core.summaries(loc.assessor, np.ones(ROBOTS, dtype=np.bool_))
    return out


@pytest.fixture(scope="module", params=RUNS, ids=lambda r: "-".join(r))
def episode_run(request: pytest.FixtureRequest) -> dict[str, Any]:
    return run(*request.param)


#: The entries the readable summary states to rounding only: the NIS band's quantiles
#: (see test_the_readable_nis_band_is_the_c_ones_bit_for_bit).
TO_ROUNDING = ("anis_lo", "anis_hi")


def test_the_readable_summary_equals_the_c_summary(episode_run: dict[str, Any]) -> None:
    summary, readable = episode_run["localization"], episode_run["readable"]
    assert list(readable) == list(METRIC_NAMES)
    for j, name in enumerate(METRIC_NAMES):
        want = readable[name]
        for got in (summary[name], episode_run["c"][j]):
            if name in TO_ROUNDING:
                np.testing.assert_allclose(got, want, rtol=1e-13, atol=0, err_msg=name)
            else:
                np.testing.assert_array_equal(got, want, err_msg=name)
        assert (summary[name].dtype.kind == "i") == (name in COUNT_METRICS), name
    assert (summary["steps"] == STEPS).all()


def c_summaries(nis_dof: np.ndarray, nis_steps: np.ndarray) -> dict[str, np.ndarray]:
    """The C core's summaries (``ftc_score_summary``) of scores with these NIS rows and
    update counts (one robot each), by name."""
    n = nis_dof.size
    loc = Localization(CoreSimulator(EnvConfig(), n), FilterConfig())
    loc.score["steps"] = nis_steps
    loc.score["nis_steps"] = nis_steps
    loc.score["nis_dof"] = nis_dof
    got = _ftc_core.summaries(loc.assessor, np.ones(n, dtype=np.bool_))
    return dict(zip(METRIC_NAMES, got, strict=True))


def test_the_readable_nis_band_is_the_c_ones_bit_for_bit() -> None:
    updates = np.full(400, 300.0)
    rows = 3.0 * (updates + np.arange(400))  # 300 updates, 0 to 399 camera fixes fused
    c = c_summaries(rows, updates)
    readable = np.array([nis_band(r, int(u)) for r, u in zip(rows, updates, strict=True)])
    np.testing.assert_allclose(c["anis_lo"], readable[:, 0], rtol=1e-13, atol=0)
    np.testing.assert_allclose(c["anis_hi"], readable[:, 1], rtol=1e-13, atol=0)
    np.testing.assert_array_equal(c["anis_hi"], readable[:, 1])
    np.testing.assert_array_equal(c["anis_lo"], readable[:, 0])


def test_nees_in_band_is_the_fraction_of_steps_inside_the_per_step_band(
    episode_run: dict[str, Any],
) -> None:
    nees, summary = episode_run["nees"], episode_run["localization"]
    assert nees.shape == (STEPS, ROBOTS)
    lo, hi = PER_STEP_BAND
    inside = ((nees >= lo) & (nees <= hi)).sum(axis=0)
    np.testing.assert_array_equal(summary["nees_in_band"], inside / STEPS)
    np.testing.assert_allclose(summary["mean_nees"], nees.mean(axis=0), rtol=1e-12)
    # neither all nor none: the entry tells the runs apart
    assert 0 < inside.min() and inside.max() < STEPS
    np.testing.assert_array_equal(summary["anees_lo"], np.full(ROBOTS, lo))
    np.testing.assert_array_equal(summary["anees_hi"], np.full(ROBOTS, hi))


def test_nis_entries_count_the_updates_and_their_rows(episode_run: dict[str, Any]) -> None:
    """Every step updates with the 3 encoder rows, and a fused camera fix adds 3 more (a
    gated one none); ``anis_lo/hi`` are ``nis_band`` of those rows and updates."""
    s = episode_run["localization"]
    fused = episode_run["camera_fused"].sum(axis=0)
    gated = episode_run["camera_gated"].sum(axis=0)
    np.testing.assert_array_equal(s["camera_fixes"], fused)
    np.testing.assert_array_equal(s["gated_fixes"], gated)
    np.testing.assert_array_equal(s["nis_updates"], np.full(ROBOTS, STEPS))
    np.testing.assert_array_equal(s["nis_rows"], 3 * (STEPS + fused))
    np.testing.assert_allclose(s["mean_nis"], episode_run["nis"].mean(axis=0), rtol=1e-12)
    for i in range(ROBOTS):
        band = nis_band(int(s["nis_rows"][i]), int(s["nis_updates"][i]))
        np.testing.assert_allclose([s["anis_lo"][i], s["anis_hi"][i]], band, rtol=1e-13, atol=0)
        assert band[0] < s["nis_rows"][i] / s["nis_updates"][i] < band[1]


def test_the_per_step_band_is_scipys() -> None:
    """The C core's band constants (``score.c``, as ``PER_STEP_BAND`` states them) are the
    2.5 % and 97.5 % quantiles of chi-square with 6 degrees of freedom."""
    stats = pytest.importorskip("scipy.stats")
    want = stats.chi2.ppf([0.025, 0.975], 6)
    np.testing.assert_allclose(PER_STEP_BAND, per_step_band(), rtol=1e-13, atol=0)
    np.testing.assert_allclose(PER_STEP_BAND, want, rtol=1e-13, atol=0)


def test_the_summary_bands_are_scipys(episode_run: dict[str, Any]) -> None:
    """Each episode's bands, as the C summary states them, are scipy's two-sided 95 %
    chi-square quantiles over n: ANEES one run (n = 1) of d = 6 states; ANIS the episode's
    rows over its updates."""
    stats = pytest.importorskip("scipy.stats")
    s = episode_run["localization"]
    for name, q in (("anees_lo", 0.025), ("anees_hi", 0.975)):
        np.testing.assert_allclose(s[name], stats.chi2.ppf(q, 6), rtol=1e-9, atol=0)
    rows, updates = s["nis_rows"], s["nis_updates"]
    for name, q in (("anis_lo", 0.025), ("anis_hi", 0.975)):
        want = stats.chi2.ppf(q, rows) / updates
        np.testing.assert_allclose(s[name], want, rtol=1e-9, atol=0, err_msg=name)


def test_the_c_nis_band_is_scipys_over_rows_and_updates() -> None:
    """The C summary's ANIS band (``ftc_score_summary``) over a grid of row counts and
    updates, against ``scipy.stats.chi2.ppf(0.025 / 0.975, rows) / updates``."""
    stats = pytest.importorskip("scipy.stats")
    updates = np.repeat([1.0, 7.0, 300.0, 1500.0], 6)
    rows = updates * np.tile([1.0, 2.0, 3.0, 4.0, 5.0, 6.0], 4)
    c = c_summaries(rows, updates)
    np.testing.assert_allclose(c["anis_lo"], stats.chi2.ppf(0.025, rows) / updates, rtol=1e-9)
    np.testing.assert_allclose(c["anis_hi"], stats.chi2.ppf(0.975, rows) / updates, rtol=1e-9)
    assert (c["anis_lo"] < rows / updates).all() and (rows / updates < c["anis_hi"]).all()


#: The degrees of freedom the summaries and tables use: a fix's rows, the NEES's 6, a
#: Monte Carlo table's runs * 6, an episode's NIS rows; and fractional ones.
GRID_DOF = [0.5, 1.0, 2.0, 3.0, 4.5, 6.0, 12.0, 60.0, 600.0, 900.0, 2700.0, 6000.0, 9000.0]
#: The bands' tails, the gates' quantiles, the extremes down to a tail of 1e-8 above.
GRID_P = [1e-12, 1e-9, 1e-4, 0.005, 0.025, 0.1, 0.5, 0.9, 0.975, 0.99, 0.995, 0.999, 1 - 1e-8]


def quantile_error(p: list[float], dof: list[float]) -> np.ndarray:
    """``chi2_quantile``'s relative error against ``scipy.stats.chi2.ppf`` over the grid of
    ``p`` (rows) by ``dof`` (columns)."""
    stats = pytest.importorskip("scipy.stats")
    got = np.array([[chi2_quantile(q, d) for d in dof] for q in p])
    return np.abs(got / stats.chi2.ppf(np.array(p)[:, None], dof) - 1.0)


def test_chi2_quantile_is_scipys_over_a_grid_of_dof_and_p() -> None:
    rel = quantile_error(GRID_P, GRID_DOF)
    assert rel.max() < 1e-9, rel.max()


def test_chi2_quantile_holds_1e_9_in_the_far_upper_tail() -> None:
    rel = quantile_error([1 - 1e-9, 1 - 1e-12], GRID_DOF)
    assert rel.max() < 1e-9, rel.max()
