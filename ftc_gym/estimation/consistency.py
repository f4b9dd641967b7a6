"""Filter consistency: chi-square quantiles, the NEES and NIS bands, and their summary.

A consistent filter's normalized estimation error squared (NEES, ``e^T P^-1 e`` over the
6 states) is chi-square with 6 degrees of freedom at each step, and its normalized
innovation squared (NIS, ``y^T S^-1 y``) chi-square with the update's row count
(Bar-Shalom, Li and Kirubarajan 2001, "Estimation with Applications to Tracking and
Navigation", sec. 5.4.2 and 11.2.2). The two-sided bands here are the tests of that
section: the average NEES of ``runs`` Monte Carlo runs (ANEES) times ``runs`` is
chi-square with ``runs * dim`` degrees of freedom; the sum of NIS over updates with
``total_dof`` rows in all is chi-square with ``total_dof``.

The quantile is the C core's (``ftc_chi2_quantile``, which the episode summaries use too),
without scipy: the regularized incomplete gamma function by its series and its continued
fraction (Numerical Recipes, 3rd ed., sec. 6.2), inverted by safeguarded Newton steps.
"""

from __future__ import annotations

import numbers
from collections.abc import Sequence
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

from ftc_gym import _ftc_core
from ftc_gym._validate import check_range

__all__ = [
    "chi2_quantile",
    "nees_band",
    "nis_band",
    "per_step_band",
    "Consistency",
    "consistency",
    "monte_carlo",
    "PER_STEP_BAND",
    "STATE_DOF",
]

#: The NEES's degrees of freedom: the 6 states.
STATE_DOF = 6


def _check_probability(name: str, p: Any) -> float:
    return check_range(name, p, 0.0, 1.0, low_open=True, high_open=True)


def _check_count(name: str, value: Any) -> int:
    if isinstance(value, bool) or not isinstance(value, numbers.Integral) or value < 1:
        raise ValueError(f"{name} must be an integer >= 1, got {value!r}")
    return int(value)


def chi2_quantile(p: float, dof: float) -> float:
    """The ``p`` quantile of chi-square with ``dof`` degrees of freedom (any real
    ``dof > 0``): ``x`` with ``P(dof / 2, x / 2) = p`` (A&S 26.4.19), to ~1e-11
    relative. ``ValueError`` for ``p`` outside (0, 1) or ``dof`` not in (0, 1e12]."""
    p = _check_probability("p", p)
    dof = check_range("dof", dof, 0.0, 1e12, low_open=True, unit="degrees of freedom")
    return float(_ftc_core.chi2_quantile(p, dof))


def _two_sided(dof: float, level: float) -> tuple[float, float]:
    """The chi-square(``dof``) quantiles at ``(1 - level) / 2`` and ``(1 + level) / 2``."""
    level = _check_probability("level", level)
    tail = 0.5 * (1.0 - level)
    return chi2_quantile(tail, dof), chi2_quantile(1.0 - tail, dof)


def nees_band(runs: int, dim: int = STATE_DOF, level: float = 0.95) -> tuple[float, float]:
    """The two-sided ``level`` band of the average NEES over ``runs`` Monte Carlo runs of
    a ``dim``-state filter: the chi-square(``runs * dim``) quantiles divided by ``runs``
    (Bar-Shalom et al. 2001, eq. 5.4.2-3). ``runs``, ``dim``: integers >= 1."""
    runs = _check_count("runs", runs)
    dim = _check_count("dim", dim)
    lo, hi = _two_sided(runs * dim, level)
    return lo / runs, hi / runs


def per_step_band(dim: int = STATE_DOF, level: float = 0.95) -> tuple[float, float]:
    """The two-sided ``level`` band of one step's NEES: chi-square(``dim``) quantiles
    (6 states, 95 %: 1.2373442457912027 to 14.44937533544792)."""
    return nees_band(1, dim, level)


def nis_band(total_dof: float, updates: int, level: float = 0.95) -> tuple[float, float]:
    """The two-sided ``level`` band of the mean NIS per update over ``updates`` updates
    that used ``total_dof`` measurement rows in all: their NIS sum is
    chi-square(``total_dof``), so the band is its quantiles divided by ``updates``."""
    updates = _check_count("updates", updates)
    total_dof = check_range("total_dof", total_dof, 0.0, 1e12, low_open=True, unit="rows")
    lo, hi = _two_sided(total_dof, level)
    return lo / updates, hi / updates


@dataclass(frozen=True)
class Consistency:
    """A Monte Carlo table's consistency entries.

    ``anees``: the mean over runs of each run's mean NEES (6 states), ``nees_band`` its
    two-sided band for that many runs, ``nees_inside`` whether it lies in it.
    ``anis``: the mean NIS per update over all runs' updates, ``nis_dof`` the mean rows
    per update (what ``anis`` should be), ``nis_band`` its band, ``nis_inside``; all None
    without updates. ``step_fraction``: the fraction of the given per-step NEES values
    inside :func:`per_step_band` (None if none given). ``level``: the bands' level.
    """

    runs: int
    anees: float
    nees_band: tuple[float, float]
    nees_inside: bool
    anis: float | None
    nis_dof: float | None
    nis_band: tuple[float, float] | None
    nis_inside: bool | None
    step_fraction: float | None
    level: float

    def as_dict(self) -> dict[str, Any]:
        """The entries as plain Python values (JSON-ready)."""
        return asdict(self)


def _as_vector(name: str, values: Any, n: int | None = None) -> np.ndarray:
    """``values`` as a finite float64 vector (of ``n`` entries if given)."""
    try:
        v = np.asarray(values, dtype=np.float64).reshape(-1)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a sequence of finite numbers, got {values!r}") from None
    if v.size == 0 or not np.isfinite(v).all() or (v < 0).any():
        raise ValueError(f"{name} must be a non-empty sequence of finite numbers >= 0")
    if n is not None and v.size != n:
        raise ValueError(f"{name} must have one entry per run ({n}), got {v.size}")
    return v


def consistency(
    mean_nees: Sequence[float] | np.ndarray,
    nis_sum: Sequence[float] | np.ndarray | None = None,
    nis_dof: Sequence[float] | np.ndarray | None = None,
    nis_updates: Sequence[float] | np.ndarray | None = None,
    step_nees: np.ndarray | None = None,
    dim: int = STATE_DOF,
    level: float = 0.95,
) -> Consistency:
    """The :class:`Consistency` of runs: each run's mean NEES (``mean_nees``, one entry
    per run, as ``info["localization"]["mean_nees"]``), optionally each run's NIS sum,
    rows used and update count (the score's ``nis_sum``, ``nis_dof``, ``nis_steps``),
    and any per-step NEES values (``step_nees``, any shape)."""
    nees = _as_vector("mean_nees", mean_nees)
    runs = nees.size
    anees = float(nees.mean())
    band = nees_band(runs, dim, level)
    anis = dof = nband = ninside = None
    given = [x is not None for x in (nis_sum, nis_dof, nis_updates)]
    if any(given) and not all(given):
        raise ValueError("nis_sum, nis_dof and nis_updates go together: give all three or none")
    if all(given):
        s = _as_vector("nis_sum", nis_sum, runs).sum()
        k = _as_vector("nis_dof", nis_dof, runs).sum()
        m = _as_vector("nis_updates", nis_updates, runs).sum()
        if m >= 1 and k > 0:
            anis, dof = float(s / m), float(k / m)
            nband = nis_band(float(k), int(round(m)), level)
            ninside = nband[0] <= anis <= nband[1]
    fraction = None
    if step_nees is not None:
        steps = _as_vector("step_nees", step_nees)
        lo, hi = per_step_band(dim, level)
        fraction = float(((steps >= lo) & (steps <= hi)).mean())
    return Consistency(
        runs, anees, band, band[0] <= anees <= band[1], anis, dof, nband, ninside, fraction, level
    )


#: The per-step 95 % band of a 6-state NEES as the C core's scoring states it
#: (``NEES_BAND_LO``, ``NEES_BAND_HI`` in score.c: ``scipy.stats.chi2.ppf`` at 0.025 and
#: 0.975 with 6 dof); :func:`per_step_band` gives the same to 1e-13.
PER_STEP_BAND: tuple[float, float] = (1.2373442457912027, 14.44937533544792)


def monte_carlo(rows: Sequence[dict[str, Any]], level: float = 0.95) -> dict[str, Any]:
    """A Monte Carlo table's consistency entries from M runs' ``info["localization"]``
    metrics (``rows``, one per run: ``mean_nees``, ``mean_nis``, ``nis_updates``,
    ``nis_rows``, ``nees_in_band``, ``gated_fixes``): :func:`consistency`'s entries, with
    ``nees_in_band`` (the mean over runs of the fraction of steps whose NEES lies in the
    per-step band) and ``gated_fixes`` (per run)."""
    if len(rows) < 1:
        raise ValueError("rows must hold at least one run")
    updates = [r["nis_updates"] for r in rows]
    nis = None
    if sum(updates) > 0:
        nis = {
            "nis_sum": [r["mean_nis"] * u for r, u in zip(rows, updates, strict=True)],
            "nis_dof": [r["nis_rows"] for r in rows],
            "nis_updates": updates,
        }
    c = consistency([r["mean_nees"] for r in rows], level=level, **(nis or {}))
    m = len(rows)
    return {
        **c.as_dict(),
        "nees_in_band": sum(r["nees_in_band"] for r in rows) / m,
        "gated_fixes": sum(r["gated_fixes"] for r in rows) / m,
    }
