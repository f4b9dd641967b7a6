"""An independent, slow transcription of the reference implementation's simulation loop.

Written from reading the paper's reference code (BubblyBingBong/EKF: ``run_iteration.py``,
``robot_actual.py``, ``robot_ekf.py``, ``pure_pursuit.py``), in plain numpy and plain
Python loops, sharing nothing with the compiled simulator, filter and controller except
the kinematics (:mod:`ftc_gym.kinematics`, so that the strafe sign is the paper's, as
everywhere in this project). It is the oracle that ``--reference-code`` is held against:

- noise-free, it must give the same trajectory and estimate as the compiled env with
  :meth:`~ftc_gym.experiments.profiles.Profile.reference_code` (tested);
- with noise, ``ftc-gym reference-check`` compares the two statistically.

One trial, as the reference's ``runIteration(dt, mode)``: ``int(15 / dt)`` filter steps;
each, the controller acts on the last estimate, the truth advances ``int(dt / 1 ms)``
steps of 1 ms (eq. 22-26 with process noise), the sensors read the truth (a camera
reading at every step, noise from the distance to the image in view, or to (0, 0)), and
the EKF predicts over ``dt`` (A at the predicted heading) and updates with all six rows
(R = 1e25 on the camera rows without an image in the predicted view; model mode: encoder
R = 1e8; odometry mode: velocity Q = 1e10; no angle wrap). Errors are accumulated at
every filter step. Randomness comes from a ``numpy.random.Generator`` made from the seed.
Units: inches, radians, seconds.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass

import numpy as np

from ftc_gym.config import RobotGeometry
from ftc_gym.field import get_field
from ftc_gym.kinematics import encoder_matrix, wheel_matrix, wheel_mix
from ftc_gym.output import check_out_file, staged_file
from ftc_gym.paths import get_path

__all__ = ["ReferenceWorld", "reference_filter_step", "run_reference_trial", "FOLLOW_RADIUS"]

FOLLOW_RADIUS = 4.0
GAINS = (5.0, 5.0, 15.0)
MAX_WHEEL = 30.0
DT_TRUE = 0.001  # the truth step (s)


@dataclass(frozen=True)
class ReferenceWorld:
    """The reference code's constants: geometry, images, path, noise scale."""

    geometry: RobotGeometry
    images: np.ndarray  # (K, 4): x1, y1, x2, y2
    path: np.ndarray  # (n, 3): x, y, heading (NaN: face the travel direction)
    half_fov: float = math.radians(70.0) / 2.0
    noise_scale: float = 1.0

    @classmethod
    def accuracy(cls, noise_scale: float = 1.0) -> ReferenceWorld:
        """The accuracy-test field and path (paper Figure 7)."""
        p = get_path("accuracy")
        path = np.column_stack([p.points, p.headings])
        return cls(
            RobotGeometry(), get_field("accuracy").images_array, path, noise_scale=noise_scale
        )


def _sees(x: float, y: float, th: float, px: float, py: float, half_fov: float) -> bool:
    a = math.atan2(py - y, px - x) - th
    return abs(math.remainder(a, 2.0 * math.pi)) <= half_fov


def _best_image(world: ReferenceWorld, x: float, y: float, th: float) -> float | None:
    """Distance to the centre of the nearest image wholly in view, or None."""
    best = None
    for x1, y1, x2, y2 in world.images:
        if _sees(x, y, th, x1, y1, world.half_fov) and _sees(x, y, th, x2, y2, world.half_fov):
            d = math.hypot(0.5 * (x1 + x2) - x, 0.5 * (y1 + y2) - y)
            if best is None or d < best:
                best = d
    return best


def reference_filter_step(
    x: np.ndarray,
    P: np.ndarray,
    u: np.ndarray,
    z: np.ndarray,
    mode: str,
    dt: float,
    world: ReferenceWorld,
    soft: bool = True,
) -> tuple[np.ndarray, np.ndarray]:
    """One step of the reference EKF on wheel speeds ``u`` (rad/s) and the reading
    ``z = [x_m, y_m, theta_m, E_L, E_R, E_a]``; ``soft=False`` drops the camera rows
    where the reference puts R = 1e25. Returns the new mean and covariance."""
    g = world.geometry
    M, E = wheel_matrix(g), encoder_matrix(g)
    c, s = math.cos(x[2]), math.sin(x[2])
    xp = x.copy()
    xp[0] += dt * (x[3] * c - x[4] * s)
    xp[1] += dt * (x[3] * s + x[4] * c)
    xp[2] += dt * x[5]
    xp[3:] = M @ u
    cp, sp = math.cos(xp[2]), math.sin(xp[2])  # A at the predicted heading
    A = np.eye(6)
    A[3:, 3:] = 0.0
    A[0, 2] = dt * (-x[3] * sp - x[4] * cp)
    A[1, 2] = dt * (x[3] * cp - x[4] * sp)
    A[0, 3], A[0, 4], A[1, 3], A[1, 4], A[2, 5] = dt * cp, -dt * sp, dt * sp, dt * cp, dt
    Q = np.diag([0.002 * dt] * 3 + [0.45] * 3)
    if mode == "odometry":
        Q[3:, 3:] = np.eye(3) * 9999999999.0
    Pp = A @ P @ A.T + Q
    d = None
    if mode == "model+odometry+camera":
        d = _best_image(world, xp[0], xp[1], xp[2])
    dd = 1e25 if d is None else d
    R = np.diag([0.001 * dd * dd + 0.001] * 3 + list(0.002 * z[3:] ** 2 + 0.001))
    if mode == "model":
        R[3:, 3:] = np.eye(3) * 99999999.0
    H = np.zeros((6, 6))
    H[:3, :3] = np.eye(3)
    H[3:, 3:] = E
    rows = np.arange(6) if (soft or d is not None) else np.arange(3, 6)
    Hr, Rr = H[rows], R[np.ix_(rows, rows)]
    y = z[rows] - Hr @ xp  # no angle wrap
    S = Hr @ Pp @ Hr.T + Rr
    K = np.linalg.solve(S.T, (Pp @ Hr.T).T).T
    return xp + K @ y, Pp - K @ Hr @ Pp


def _circle_hits(
    ax: float, ay: float, bx: float, by: float, cx: float, cy: float, r: float, ray: bool
) -> list[float]:
    """Parameters t of the circle's intersections with a + t (b - a): t in [0, 1], or for
    the path's last segment t >= 0 (a point past the end counts as the end, t = 1)."""
    dx, dy = bx - ax, by - ay
    fx, fy = ax - cx, ay - cy
    a = dx * dx + dy * dy
    b = 2.0 * (fx * dx + fy * dy)
    cc = fx * fx + fy * fy - r * r
    disc = b * b - 4.0 * a * cc
    if disc < 0.0:
        return []
    out = []
    for t in ((-b + math.sqrt(disc)) / (2 * a), (-b - math.sqrt(disc)) / (2 * a)):
        if 0.0 <= t <= 1.0:
            out.append(t)
        elif ray and t > 1.0:
            out.append(1.0)
    return out


class _Controller:
    """The reference pure pursuit: all segments from the end backwards, the first the
    circle crosses wins (its point closest to the segment's end), P-only PIDs in the
    body frame, heading error not wrapped, heading output a wheel-rim speed."""

    def __init__(self, world: ReferenceWorld) -> None:
        self.w = world
        self.index = 1  # end point of the current segment
        self.following_end = False
        g = world.geometry
        self.mix = wheel_mix(g)
        self.turn = g.r / (g.L + g.l)

    def step(self, est: np.ndarray) -> np.ndarray:
        path = self.w.path
        n = len(path)
        target = None
        for i in range(n - 1, 0, -1):
            a, b = path[i - 1], path[i]
            ts = _circle_hits(a[0], a[1], b[0], b[1], est[0], est[1], FOLLOW_RADIUS, i == n - 1)
            if ts:
                t = max(ts)
                target = (a[0] + t * (b[0] - a[0]), a[1] + t * (b[1] - a[1]))
                self.index = max(self.index, i)
                break
        if target is None:
            target = (path[self.index][0], path[self.index][1])
        end = path[-1]
        if not self.following_end and (end[0] - target[0]) ** 2 + (end[1] - target[1]) ** 2 < 0.01:
            self.following_end = True
        heading = path[self.index][2]
        if self.following_end:
            target, heading = (end[0], end[1]), end[2]
        if math.isnan(heading):
            heading = math.atan2(target[1] - est[1], target[0] - est[0])
        ex, ey, eth = target[0] - est[0], target[1] - est[1], heading - est[2]
        c, s = math.cos(est[2]), math.sin(est[2])
        vx = GAINS[0] * (c * ex + s * ey)
        vy = GAINS[1] * (-s * ex + c * ey)
        w = GAINS[2] * eth * self.turn
        u = self.mix @ np.array([vx, vy, w])
        peak = max(MAX_WHEEL, float(np.max(np.abs(u))))
        return u * (MAX_WHEEL / peak)


def run_reference_trial(
    seed: int,
    mode: str,
    period: float = 0.01,
    world: ReferenceWorld | None = None,
    episode_time: float = 15.0,
    log: bool = False,
    float32_io: bool = False,
) -> dict[str, object]:
    """One trial of the reference loop; returns the metrics (``paper_xy``, ``rmse_xy``,
    ``rmse_x`` ... ``rmse_thetadot``, ``camera_fixes``) and with ``log`` the per-filter-
    step truth and estimate (arrays ``(steps, 6)``). ``float32_io``: round the readings,
    the controller's pose and its wheel commands to float32 and wrap that heading, as the
    Gymnasium env hands them over (for a step-for-step comparison with it)."""
    w = ReferenceWorld.accuracy() if world is None else world
    rng = np.random.default_rng(seed)
    steps = int(episode_time / period)
    sub = int(period / DT_TRUE)
    truth = np.array(get_path("accuracy").start + (0.0, 0.0, 0.0), dtype=np.float64)
    est = truth.copy()
    P = np.zeros((6, 6))
    ctl = _Controller(w)
    M, E = wheel_matrix(w.geometry), encoder_matrix(w.geometry)
    acc = np.zeros(8)  # sums: dist, dx2, dy2, dth2, dvx2, dvy2, dw2, fused
    logs_t, logs_e = [], []
    for _ in range(steps):
        pose = est
        if float32_io:
            pose = est.astype(np.float32).astype(np.float64)
            pose[2] = float(np.float32(math.remainder(est[2], 2.0 * math.pi)))
        u = ctl.step(pose)
        if float32_io:  # the env's action: float32 fractions of the top wheel speed
            u = (u / MAX_WHEEL).astype(np.float32).astype(np.float64) * MAX_WHEEL
        truth = _advance_truth(truth, M @ u, sub, w, rng)
        z = _read_sensors(truth, E, w, rng)
        if float32_io:
            z = z.astype(np.float32).astype(np.float64)
        est_new, P = reference_filter_step(est, P, u, z, mode, period, w)
        xp_pose = _predicted_pose(est, period)
        fused = mode == "model+odometry+camera" and _best_image(w, *xp_pose) is not None
        est = est_new
        e = est - truth
        acc[0] += math.hypot(e[0], e[1])
        acc[1:7] += e * e
        acc[7] += fused
        if log:
            logs_t.append(truth.copy())
            logs_e.append(est.copy())
    out = _metrics(acc, steps)
    if log:
        out["truth"] = np.array(logs_t)
        out["estimate"] = np.array(logs_e)
    return out


def _advance_truth(
    truth: np.ndarray, bv: np.ndarray, sub: int, w: ReferenceWorld, rng: np.random.Generator
) -> np.ndarray:
    """``sub`` truth steps of 1 ms (eq. 22-26) at the body velocity ``bv`` (in/s, rad/s),
    each with process noise drawn from ``rng``."""
    q_std = np.sqrt(w.noise_scale * np.array([0.002 * DT_TRUE] * 3 + [0.45] * 3))
    for _ in range(sub):
        c, s = math.cos(truth[2]), math.sin(truth[2])
        nxt = truth.copy()
        nxt[0] += DT_TRUE * (truth[3] * c - truth[4] * s)
        nxt[1] += DT_TRUE * (truth[3] * s + truth[4] * c)
        nxt[2] += DT_TRUE * truth[5]
        nxt[3:] = bv
        truth = nxt + q_std * rng.standard_normal(6)
    return truth


def _read_sensors(
    truth: np.ndarray, E: np.ndarray, w: ReferenceWorld, rng: np.random.Generator
) -> np.ndarray:
    """The reading ``[x_m, y_m, theta_m, E_L, E_R, E_a]`` of the truth: a camera pose at
    every step (noise from the distance to the image in view, or to (0, 0)) and the
    encoders (in, rad, in/s; ``E`` the encoder matrix, eq. 30)."""
    k = w.noise_scale
    enc = E @ truth[3:]
    d = _best_image(w, truth[0], truth[1], truth[2])
    if d is None:
        d = math.hypot(truth[0], truth[1])  # the reference: the "image" at (0, 0)
    cam_std = math.sqrt(k * (0.001 * d * d + 0.001))
    enc_std = np.sqrt(k * (0.002 * enc**2 + 0.001))
    return np.concatenate(
        [truth[:3] + cam_std * rng.standard_normal(3), enc + enc_std * rng.standard_normal(3)]
    )


def _metrics(acc: np.ndarray, steps: int) -> dict[str, object]:
    """A trial's metrics from the sums ``acc`` over its ``steps`` filter steps of the
    distance, the six squared errors and the fused camera fixes."""
    m = acc / steps
    return {
        "paper_xy": math.sqrt(m[0]),
        "rmse_xy": math.sqrt(m[1] + m[2]),
        "rmse_x": math.sqrt(m[1]),
        "rmse_y": math.sqrt(m[2]),
        "rmse_theta": math.sqrt(m[3]),
        "rmse_xdot": math.sqrt(m[4]),
        "rmse_ydot": math.sqrt(m[5]),
        "rmse_thetadot": math.sqrt(m[6]),
        "camera_fixes": int(acc[7]),
    }


def _predicted_pose(x: np.ndarray, dt: float) -> tuple[float, float, float]:
    """The pose of eq. 25's prediction from ``x`` over ``dt`` (where the reference looks
    for images)."""
    c, s = math.cos(x[2]), math.sin(x[2])
    return (x[0] + dt * (x[3] * c - x[4] * s), x[1] + dt * (x[3] * s + x[4] * c), x[2] + dt * x[5])


#: The accuracy-path metrics the check compares, per mode.
CHECK_METRICS = (
    "paper_xy",
    "rmse_xy",
    "rmse_x",
    "rmse_y",
    "rmse_theta",
    "rmse_xdot",
    "rmse_ydot",
    "rmse_thetadot",
)

#: One group of the check: (mode, filter period (s), trials); and the rows of each
#: group, by its index in the list of cases (the camera mode at 10 ms is in two groups).
Case = tuple[str, float, int]
Rows = dict[int, list[dict[str, object]]]


def reference_check(
    trials: int = 100,
    sweep_trials: int = 10,
    seed: int = 0,
    workers: int = 1,
    progress: bool = True,
    out: str | os.PathLike[str] | None = None,
) -> str:
    """``ftc-gym reference-check``: the reference loop (this module, its own random
    draws) against ``reproduce --reference-code`` (the compiled env), statistically.

    Both run ``trials`` trials per localization mode on the accuracy path and
    ``sweep_trials`` per period of Fig. 13's sweep (camera mode); returns a markdown
    report with the two-sample z of every entry, (a - b) / sqrt(sem_a^2 + sem_b^2).
    ``out``: also write the report to this file (replaced if it exists), through a file
    beside it renamed into place at the end, so an interrupted check leaves it as it
    was; an empty path, an existing folder or a location that cannot be written raises
    ``ValueError`` naming ``out`` before any trial runs.
    """
    for name, v, lo in (
        ("trials", trials, 2),
        ("sweep_trials", sweep_trials, 2),
        ("seed", seed, 0),
        ("workers", workers, 1),
    ):
        if isinstance(v, bool) or not isinstance(v, int) or v < lo:
            raise ValueError(f"{name} must be an int >= {lo}, got {v!r}")
    path = None if out is None else check_out_file(out)
    cases = _cases(trials, sweep_trials)
    if path is None:
        return _check(cases, seed, workers, progress)
    with staged_file(path) as stage:
        text = _check(cases, seed, workers, progress)
        stage.write_text(text)
    return text


def _cases(trials: int, sweep_trials: int) -> list[Case]:
    """Every mode at 10 ms, then the camera mode at each period of the sweep."""
    from ftc_gym.estimation.modes import MODES
    from ftc_gym.experiments.profiles import reference_periods

    cases = [(m, 0.01, trials) for m in MODES]
    return cases + [("model+odometry+camera", p, sweep_trials) for p in reference_periods()]


def _check(cases: list[Case], seed: int, workers: int, progress: bool) -> str:
    """Both sides' trials of ``cases`` on seeds from ``seed``, and the report."""
    port = _run_loop(cases, seed, workers, progress)
    ours = _run_profile(cases, seed, workers, progress)
    return _check_report(port, ours, cases, seed)


def _port_job(job: tuple[str, float, list[int]]) -> list[dict[str, object]]:
    mode, period, seeds = job
    return [run_reference_trial(s, mode, period) for s in seeds]


def _run_loop(cases: list[Case], seed: int, workers: int, progress: bool) -> Rows:
    """The reference loop's rows per (mode, period): chunks of seeds over processes."""
    from concurrent.futures import ProcessPoolExecutor

    from ftc_gym.experiments.runner import progress_wrap

    jobs, groups = [], []
    for g, (mode, p, n) in enumerate(cases):
        seeds = list(range(seed, seed + n))
        parts = max(1, min(workers * 2, n))
        jobs += [(mode, p, seeds[k * n // parts : (k + 1) * n // parts]) for k in range(parts)]
        groups += [g] * parts
    port: Rows = {}
    bar = progress_wrap(progress, "reference loop")
    with ProcessPoolExecutor(max_workers=workers) as pool:
        results = pool.map(_port_job, jobs)

        def rows():  # noqa: ANN202
            for g, res in zip(groups, results, strict=True):
                port.setdefault(g, []).extend(res)
                yield from res

        for _ in bar(rows(), sum(n for _, _, n in cases)):
            pass
    return port


def _run_profile(cases: list[Case], seed: int, workers: int, progress: bool) -> Rows:
    """The compiled env's rows per (mode, period) with ``Profile.reference_code()``."""
    from ftc_gym.experiments.profiles import Profile
    from ftc_gym.experiments.runner import Trial, progress_wrap, run_trials

    prof = Profile.reference_code()
    trials, groups = [], []
    for g, (mode, p, n) in enumerate(cases):
        timing, flt = prof.period_setup(p)
        kw, ctl, fc = prof.env_kwargs(timing), prof.controller(), prof.filter_config(flt)
        trials += [Trial(mode, seed + i, kw, ctl, filter_config=fc) for i in range(n)]
        groups += [g] * n
    rows = run_trials(trials, workers, progress_wrap(progress, "reference profile"))
    ours: Rows = {}
    for g, r in zip(groups, rows, strict=True):
        ours.setdefault(g, []).append(r)
    return ours


def _stat(rows: list[dict[str, object]], k: str) -> dict[str, float]:
    from ftc_gym.experiments.runner import mean_sem

    return mean_sem([float(r[k]) for r in rows])  # type: ignore[arg-type]


def _z(a: dict[str, float], b: dict[str, float]) -> float:
    """The two-sample z of two mean/sem pairs (NaN without a spread)."""
    s = math.hypot(a["sem"], b["sem"])
    return (a["mean"] - b["mean"]) / s if s > 0 else float("nan")


def _check_report(port: Rows, ours: Rows, cases: list[Case], seed: int) -> str:
    """The markdown report: every mode's metrics, then the sweep's true (x, y) RMSE."""
    from ftc_gym.estimation.modes import MODES

    lines = [
        "# The compiled reference profile against the reference loop",
        "",
        f"{cases[0][2]} trials per mode (accuracy path, 10 ms) and {cases[-1][2]} per "
        "period of the sweep; each side its own random draws (seeds "
        f"{seed}..). z = (ours - loop) / sqrt(sem_ours^2 + sem_loop^2).",
        "",
        "| mode | metric | reference loop | ours (--reference-code) | z |",
        "| --- | --- | --- | --- | --- |",
    ]
    zs = []
    for g, (mode, _, _) in enumerate(cases[: len(MODES)]):
        for k in CHECK_METRICS:
            a, b = _stat(ours[g], k), _stat(port[g], k)
            zs.append(_z(a, b))
            lines.append(
                f"| {mode} | {k} | {b['mean']:.4f} ± {b['sem']:.4f} | "
                f"{a['mean']:.4f} ± {a['sem']:.4f} | {zs[-1]:+.1f} |"
            )
    lines += [
        "",
        "Fig. 13 sweep, camera mode, true (x, y) RMSE (in):",
        "",
        "| period (s) | reference loop | ours | z |",
        "| --- | --- | --- | --- |",
    ]
    for g, (_, p, _) in enumerate(cases[len(MODES) :], start=len(MODES)):
        a, b = _stat(ours[g], "rmse_xy"), _stat(port[g], "rmse_xy")
        zs.append(_z(a, b))
        lines.append(
            f"| {p:.6g} | {b['mean']:.3f} ± {b['sem']:.3f} | "
            f"{a['mean']:.3f} ± {a['sem']:.3f} | {zs[-1]:+.1f} |"
        )
    worst = max([0.0, *(abs(z) for z in zs)])
    lines += ["", f"Largest |z| over the {len(zs)} entries: {worst:.1f}.", ""]
    return "\n".join(lines)
