"""``report.md`` of ``ftc-gym reproduce``: the paper's two tables beside ours (with z
values), the cycle and period tables, the figures, and why our numbers differ.

Pure text from a finished run's summary (mode -> metric -> mean/sem) and extras; runs
nothing. Units: inches, radians, seconds.
"""

from __future__ import annotations

import math
from typing import Any

from ftc_gym.experiments.paper import (
    METRIC_LABELS,
    PAPER_CAMERA,
    PAPER_NO_CAMERA,
    TABLE_CAMERA,
    TABLE_NO_CAMERA,
)
from ftc_gym.experiments.profiles import Profile

__all__ = ["report", "differences", "z_value", "entry_z", "paper_entries", "Z_SEM_FACTOR"]

#: z of an entry = (ours - paper) / (Z_SEM_FACTOR * our sem): the paper's own 100 trials
#: have about the same spread as ours, so the difference of two means has sqrt(2) x sem.
Z_SEM_FACTOR = math.sqrt(2.0)

#: Values of the reference implementation that differ from the paper's print, compared
#: instead in the reference-code profile (100 trials of the reference code, run
#: separately: mean ± sem).
REFERENCE_IMPLEMENTATION = {"odometry": {"rmse_ydot": 0.421}}


def z_value(ours: dict[str, float], paper: float | None) -> float | None:
    """(ours - paper) / (sqrt(2) sem), or None without a paper value or a spread."""
    if paper is None or not ours["sem"] > 0.0:
        return None
    return (ours["mean"] - paper) / (Z_SEM_FACTOR * ours["sem"])


def _table(
    title: str,
    spec: dict[str, Any],
    paper: dict[str, dict[str, float]],
    summary: dict[str, dict[str, dict[str, float]]],
    substitute: dict[str, dict[str, float]] | None = None,
) -> str:
    """A paper table beside ours; ``substitute`` (mode -> metric -> value) replaces a paper
    value by the reference implementation's (marked with a dagger)."""
    modes = spec["modes"]
    substitute = substitute or {}
    head = "| metric | " + " | ".join(f"{m}: ours | {m}: paper | z" for m in modes) + " |"
    lines = [f"### {title}", "", head, "|" + " --- |" * (1 + 3 * len(modes))]
    for metric in spec["metrics"]:
        cells = [METRIC_LABELS.get(metric, metric)]
        for m in modes:
            s = summary[m][metric]
            p = paper.get(m, {}).get(metric)
            sub = substitute.get(m, {}).get(metric)
            cells.append(f"{s['mean']:.4f} ± {s['sem']:.4f}")
            if sub is not None:
                cells.append(f"{p:.4f} ({sub:.4f}†)")
                p = sub
            else:
                cells.append("—" if p is None else f"{p:.4f}")
            z = z_value(s, p)
            cells.append("—" if z is None else f"{z:+.1f}")
        lines.append("| " + " | ".join(cells) + " |")
    lines.append("")
    lines.append(
        "ours: mean ± standard error over the trials; z = (ours - paper) / (sqrt(2) "
        "sem): the paper's 100 trials have about the same spread as ours."
    )
    if substitute:
        lines.append(
            "† compared with the reference implementation's value instead of the "
            "paper's (see below)."
        )
    return "\n".join(lines)


def _profile_text(profile: Profile) -> str:
    if profile.is_reference_code:
        return (
            "profile **reference code** (every behaviour of the reference implementation "
            "the numbers depend on, `--reference-code`)"
        )
    sw = profile.switched()
    if not sw:
        return (
            "**default** profile (the paper's equations; heading errors wrapped; the "
            "camera reports only what it sees from the true pose)"
        )
    return "default profile with " + ", ".join(f"`{o}` switched" for o in sw)


def report(
    summary: dict[str, Any],
    success: dict[str, float],
    trials: int,
    seed: int,
    profile: Profile,
    fig_files: dict[str, str],
    extra: dict[str, Any],
    elapsed: float,
) -> str:
    """The whole ``report.md``: ``summary`` (mode -> metric -> mean/sem), ``success``
    (mode -> fraction of trials that reached the end), ``fig_files`` (title -> PNG name),
    ``extra`` (``cycles``, ``period``, ``ablation``, ``ghost_fixes_per_run`` when run),
    ``elapsed`` the wall time (s)."""
    sub = REFERENCE_IMPLEMENTATION if profile.is_reference_code else None
    no_cam = _table(
        "Localization without camera (paper section 6.2)",
        TABLE_NO_CAMERA,
        PAPER_NO_CAMERA,
        summary,
        sub,
    )
    cam = _table(
        "Localization with camera (paper section 6.3)", TABLE_CAMERA, PAPER_CAMERA, summary
    )
    parts = [
        "# ftc_gym: reproduction of Kou & Haggenmiller, section 6",
        "",
        f"Accuracy-test path, pure-pursuit baseline, {trials} trials per localization mode "
        f"(seeds {seed}..{seed + trials - 1}, the same seeds for every mode), "
        f"{_profile_text(profile)}; each trial lasts "
        f"{'the full 15 s' if profile.full_episode else 'until the goal or 15 s'}. "
        f"Wall time {elapsed:.1f} s.",
        "",
        no_cam,
        "",
        cam,
        "",
        "Path completed (reached the end within 3 in before 15 s): "
        + ", ".join(f"{m} {100 * s:.0f} %" for m, s in success.items()),
        "",
    ]
    if "consistency" in extra:
        parts += consistency_table(extra["consistency"])
    else:
        parts += [
            "Mean NEES (6 dof; 6 = consistent): "
            + ", ".join(f"{m} {summary[m]['mean_nees']['mean']:.1f}" for m in summary),
            "",
        ]
    if "cycles" in extra:
        parts += _cycles_text(extra["cycles"])
    if "period" in extra:
        parts += _period_text(extra["period"], profile)
    if fig_files:
        parts += ["## Figures", ""]
        for title, name in fig_files.items():
            parts += [f"**{title}**", "", f"![{title}]({name})", ""]
    parts += [differences(summary, profile, extra)]
    return "\n".join(parts)


def consistency_table(cons: dict[str, dict[str, Any]]) -> list[str]:
    """The consistency table of :func:`ftc_gym.estimation.consistency.monte_carlo`'s
    results by row name (a mode, or an estimator and mode): ANEES and ANIS with their
    two-sided 95 % chi-square bands, the fraction of steps inside the per-step NEES band,
    and the gated fixes per run."""
    lines = [
        "### Consistency (95 % chi-square bands; Bar-Shalom et al. 2001, ch. 5.4)",
        "",
        "| | ANEES | band | inside | NEES in per-step band | ANIS | band | gated fixes/run |",
        "| --- | --- | --- | --- | --- | --- | --- | --- |",
    ]
    for name, c in cons.items():
        lo, hi = c["nees_band"]
        anis = "n/a" if c["anis"] is None else f"{c['anis']:.2f}"
        band = "n/a" if c["nis_band"] is None else "[{:.2f}, {:.2f}]".format(*c["nis_band"])
        lines.append(
            f"| {name} | {c['anees']:.2f} | [{lo:.2f}, {hi:.2f}] | "
            f"{'yes' if c['nees_inside'] else 'no'} | {100 * c['nees_in_band']:.0f} % | "
            f"{anis} | {band} | {c['gated_fixes']:.1f} |"
        )
    return [*lines, ""]


def _cycles_text(c: dict[str, Any]) -> list[str]:
    """The Fig. 12 table: mean position error (in) at the end of each cycle, per mode."""
    parts = [
        "### Error over Freight Frenzy cycles (paper Fig. 12)",
        "",
        f"{c['trials_per_mode']} trials per mode. The pure pursuit drives on the true "
        "pose here while the filter runs alongside, so both modes drive the same robot "
        "paths (the same seeds) and differ only in the estimate (acting on a drifting "
        "estimate, the robot would leave the field before five cycles). Mean position "
        "error (in) at the end of each cycle:",
        "",
        "| mode | 1 | 2 | 3 | 4 | 5 |",
        "| --- |" + " --- |" * 5,
    ]
    for label, vals in c["mean_error_after_cycle"].items():
        parts.append(f"| {label} | " + " | ".join(f"{v:.2f}" for v in vals) + " |")
    parts.append("")
    return parts


def _period_text(p: dict[str, Any], profile: Profile) -> list[str]:
    """The Fig. 13 table: (x, y) errors (in) and outcomes per filter period (s)."""
    how = (
        "As the reference: the truth advances int(dt / 1 ms) ms per filter step of dt, "
        "the robot drives on when it leaves the field. "
        if profile.whole_ms_truth
        else "Each period rounded to whole ms (filter = control period); a trial ends when "
        "the robot leaves the field (which caps its error at long periods). "
    )
    parts = [
        "### Error against the filter period (paper Fig. 13)",
        "",
        f"{p['trials_per_period']} trials per period, model+odometry+camera, the "
        "reference code's periods. "
        + how
        + "`ftc-gym reference-check` holds the reference profile's sweep against a "
        "transcription of the reference loop.",
        "",
        "| period (s) | (x, y) RMSE, true (in) | paper metric (in) | reached the end | "
        "left the field |",
        "| --- | --- | --- | --- | --- |",
    ]
    for k, per in enumerate(p["periods_s"]):
        a = p["rmse_xy (true)"][k]
        b = p["paper_xy"][k]
        parts.append(
            f"| {per:g} | {a['mean']:.3f} ± {a['sem']:.3f} | {b['mean']:.3f} ± "
            f"{b['sem']:.3f} | {100 * p['reached_end'][k]:.0f} % | "
            f"{100 * p['left_field'][k]:.0f} % |"
        )
    parts.append("")
    return parts


def paper_entries() -> list[tuple[str, str, float]]:
    """Every (mode, metric, paper value) of the two tables, the shared column once."""
    out: list[tuple[str, str, float]] = []
    for table in (PAPER_NO_CAMERA, PAPER_CAMERA):
        for mode, row in table.items():
            for k, v in row.items():
                if (mode, k) not in {(m, kk) for m, kk, _ in out}:
                    out.append((mode, k, v))
    return out


def entry_z(
    summary: dict[str, Any],
    mode: str,
    metric: str,
    paper: float,
    substitute: dict[str, dict[str, float]] | None = None,
) -> float:
    """z of one table entry (NaN without a spread); ``substitute`` replaces paper values."""
    ref = (substitute or {}).get(mode, {}).get(metric, paper)
    z = z_value(summary[mode][metric], ref)
    return float("nan") if z is None else z


def _name(mode: str, metric: str) -> str:
    return f"{mode} {metric.removeprefix('rmse_')}"


def differences(summary: dict[str, Any], profile: Profile, extra: dict[str, Any]) -> str:
    """Why our numbers differ from the paper's, from this run's z values and ablation."""
    sub = REFERENCE_IMPLEMENTATION if profile.is_reference_code else None
    lines = ["## How our numbers compare with the paper's", ""]
    zs = {(m, k): entry_z(summary, m, k, v, sub) for m, k, v in paper_entries()}
    if not all(math.isfinite(z) for z in zs.values()):
        return "\n".join([*lines, "(too few trials for standard errors)", ""])
    lines.append(
        f"Largest |z| over all {len(zs)} entries of both tables: "
        f"{max(abs(z) for z in zs.values()):.1f}."
    )
    lines += _off_entries_text(zs, extra.get("ablation", {}), sub)
    if sub:
        lines += [
            "",
            "† odometry ydot: the reference implementation itself gives "
            "0.421 ± 0.001 in/s over 100 trials where the paper prints 0.412, so that "
            "entry is compared with 0.421.",
        ]
    abl = extra.get("ablation")
    if abl:
        lines += _ablation_text(zs, abl, sub)
        if "predicted_gating" in abl:
            lines += _gating_text(summary, abl, extra)
    lines += ["", NOTES]
    return "\n".join(lines)


def _off_entries_text(
    zs: dict[tuple[str, str], float],
    abl: dict[str, Any],
    sub: dict[str, dict[str, float]] | None,
) -> list[str]:
    """The entries more than 3 standard errors off, each with the options that fix it."""
    off = {e: z for e, z in zs.items() if abs(z) > 3.0}
    if not off:
        return [
            "Every entry lies within 3 standard errors (z as in the tables) of the "
            + (
                "paper's value (the reference implementation's where marked)."
                if sub
                else "paper's value."
            )
        ]
    lines = [
        "",
        "Entries more than 3 standard errors from the paper's value, and the "
        "single options that (switched alone, same seeds) bring them within 3:",
        "",
    ]
    paper = {(m, k): v for m, k, v in paper_entries()}
    for (m, k), z in off.items():
        alt = {o: entry_z(a, m, k, paper[(m, k)], sub) for o, a in abl.items()}
        fixes = [f"`{o}` (z {za:+.1f})" for o, za in alt.items() if abs(za) <= 3.0]
        why = (
            ", ".join(fixes)
            if fixes
            else ("none of the single options" if abl else "(run without the ablation)")
        )
        lines.append(f"- {_name(m, k)}: z = {z:+.1f}; within 3 with {why}")
    return lines


def _ablation_text(
    zs: dict[tuple[str, str], float],
    abl: dict[str, Any],
    sub: dict[str, dict[str, float]] | None,
) -> list[str]:
    """The one-option-at-a-time table: the entries each option moves by more than 2 in z."""
    lines = [
        "",
        "### One option at a time",
        "",
        "Each reference-code option switched alone from this run's profile (same "
        "seeds, the same trials): the entries "
        "whose z moves by more than 2.",
        "",
        "| option switched | entries (z here -> z with the option) |",
        "| --- | --- |",
    ]
    for o, a in abl.items():
        moved = []
        for m, k, v in paper_entries():
            z0, z1 = zs[(m, k)], entry_z(a, m, k, v, sub)
            if abs(z1 - z0) > 2.0:
                moved.append(f"{_name(m, k)} {z0:+.1f} -> {z1:+.1f}")
        lines.append(f"| `{o}` | {'; '.join(moved) if moved else 'no entry moves by 2'} |")
    return lines


def _gating_text(summary: dict[str, Any], abl: dict[str, Any], extra: dict[str, Any]) -> list[str]:
    """The camera fixes fused with and without ``predicted_gating``."""
    g = abl["predicted_gating"]["model+odometry+camera"]
    h = summary["model+odometry+camera"]
    return [
        "",
        f"Camera fixes: this profile's camera-mode filter fused "
        f"{h['camera_fixes']['mean']:.0f} fixes per run "
        f"({extra.get('ghost_fixes_per_run', 0.0):.0f} of them readings that "
        "no real camera delivers: no image in view of the true pose); with "
        f"`predicted_gating` switched it fused {g['camera_fixes']['mean']:.0f}, "
        f"and its true (x, y) RMSE went from {h['rmse_xy']['mean']:.2f} to "
        f"{g['rmse_xy']['mean']:.2f} in.",
    ]


NOTES = """### Notes

- **Metric.** The paper's "(x, y) RMSE" is sqrt(mean(distance)) (the authors' code), not an
  RMSE; we report it as `paper_xy` and also the true RMSE `rmse_xy` = sqrt(mean(dx^2 + dy^2)).
  Compare the paper's (x, y) column with `paper_xy`.
- **Heading loop units.** The pure pursuit's heading gain (P = 15) is a wheel-rim speed per
  radian, as in the reference mix (m1 = x - y - t, ...): the robot turns at
  15 r / (L + l) = 1.30 rad/s per radian of error. Before this was fixed, our heading loop
  was 11.5 times stiffer and every velocity RMSE of the encoder modes was 15 to 48 standard
  errors from the paper's.
- **Heading wrap.** The reference controller does not wrap its heading error: about 11.7 s
  into the path it turns about 5 rad the long way in every run, slowing the robot's forward
  motion over the last seconds. That turn is in the paper's velocity RMSEs; the default
  profile wraps the error (the short turn) and keeps driving forward there (see the
  one-option table: `wrap_heading` moves the velocity entries).
- **The reference camera** returns a reading at every step, and its filter fuses it whenever
  an image is in view of the *predicted* pose, R from there; so it fuses readings no real
  camera would deliver (counted above). The default profile gates the camera on the true
  pose (what a camera sees). This qualifies the paper's camera table.
- **Checked against the reference loop.** `ftc-gym reference-check` runs a plain-numpy
  transcription of the reference implementation's loop (`ftc_gym/experiments/reference_loop.py`)
  beside `--reference-code`: noise-free the two agree step for step (tested), and with noise
  every entry of both tables and every period of the sweep agree statistically.
- **Soft skips.** Where no image is fused the reference filter uses R = 1e25, in model mode
  encoder R = 1e8, in odometry mode a velocity Q of 1e10; we drop the rows (or take the exact
  limit). A test holds our compiled filter (with every reference option) against a numpy
  transcription of the reference filter with its soft values on recorded packets: the
  estimates agree to 1e-9 relative per step (model mode 1.1e-7: its R = 1e8 is that soft),
  and R = 1e25 equals dropping the camera rows to 1e-12.
- **Trials** last the full 15 s (1500 filter steps), as the paper's: after reaching the goal
  the robot holds the end pose ("success" counts the trials that reached it at any time).
- **Random streams** differ from the authors' code (per robot, one xoshiro256++ stream per
  noise source, seeded from the env's `np_random`: `ftc_gym.noise`), so individual trials
  differ; only the statistics are comparable.
- **Fig. 13 in the reference code** plots, per period, the sum of two runs' sqrt(mean
  distance) (one without images, one with: both append to the list it sums), in the stored
  version of its `main.py`; our figure shows each quantity for the camera mode alone.
"""
