"""A timing baseline in the *style* of the authors' simulation loop (NOT part of ftc_gym).

This file exists only so ``bench_reproduce.py`` can put a number beside the package's
speed. It re-creates how the paper's code is organised (paper section 4,
../shared/spec/reference-parameters.md), not its exact results:

- the true state at 1 ms (eq. 22, 24, 26), the body velocity from the wheel speeds through
  ``np.linalg.pinv`` of the (hand-written) inverse-kinematics matrix, recomputed at every
  1 ms step, and the truth history grown with ``np.append`` at every 1 ms step;
- every 10 ms: encoder velocities (eq. 30, 32) and, when an image is wholly inside the
  70-degree field of view, a camera fix (eq. 32; otherwise a huge variance, as the paper
  describes); an EKF in plain numpy (eq. 25, 27, 31, 33) with ``np.linalg.inv`` of the
  innovation covariance, its estimate history grown with ``np.append``;
- a pure-pursuit controller (paper section 5, the reference gains) in plain Python.

Nothing here is made slow on purpose; it is ordinary numpy code of that shape. Its
numbers are not checked against anything, and nothing in the package imports it.

    python benchmarks/paper_style_baseline.py [--episodes 3]
"""

from __future__ import annotations

import argparse
import math
import statistics
import time

import numpy as np

# reference parameters (inches, radians, seconds)
L, LL, R_WHEEL, W_ENC, D_ENC, MAX_WHEEL = 5.0, 6.5, 1.0, 2.0, 1.0, 30.0
DT_TRUE, DT_EKF, EPISODE = 0.001, 0.01, 15.0
RADIUS, KX, KY, KTH = 4.0, 5.0, 5.0, 15.0
NONE = 99999.0  # "face the direction of travel", as the authors' code writes it
PATH = [
    (0, 0, math.pi / 2),
    (0, 25, math.pi / 6),
    (50, 50, math.pi / 6),
    (50, 75, math.pi / 2),
    (75.3, 71.7, NONE),
    (87.4, 66.7, NONE),
    (95.2, 61.7, NONE),
    (100.7, 56.7, NONE),
    (104.5, 51.7, NONE),
    (107.2, 46.7, NONE),
    (108.7, 31.7, NONE),
    (107.2, 26.7, NONE),
    (104.5, 21.7, NONE),
    (100.7, 16.7, NONE),
    (95.2, 11.7, NONE),
    (87.4, 6.7, NONE),
    (75.3, 1.7, math.pi),
]
IMAGES = [((55.0, -20.0), (65.0, -20.0)), ((55.0, 100.0), (65.0, 100.0))]
FOV = math.radians(70.0)

# wheel speeds from body velocity (the inverse of eq. 23, written out by hand)
INV_KIN = (
    np.array(
        [
            [1, 1, -(L + LL)],
            [1, -1, L + LL],
            [1, -1, -(L + LL)],
            [1, 1, L + LL],
        ]
    )
    / R_WHEEL
)
H = np.array(
    [
        [1, 0, 0, 0, 0, 0],
        [0, 1, 0, 0, 0, 0],
        [0, 0, 1, 0, 0, 0],
        [0, 0, 0, 1, 0, -W_ENC],
        [0, 0, 0, 1, 0, W_ENC],
        [0, 0, 0, 0, 1, -D_ENC],
    ],
    dtype=float,
)


def _wrap(a: float) -> float:
    return (a + math.pi) % (2 * math.pi) - math.pi


class PurePursuit:
    """Look-ahead circle, furthest intersection, three P controllers, plain Python."""

    def __init__(self) -> None:
        self.seg = 0
        self.done = False

    def __call__(self, x: float, y: float, th: float) -> list[float]:
        tx, ty = PATH[-1][0], PATH[-1][1]
        heading = PATH[-1][2]
        if not self.done:
            found = False
            for i in range(self.seg, min(self.seg + 3, len(PATH) - 1)):
                (ax, ay, _), (bx, by, h) = PATH[i], PATH[i + 1]
                dx, dy, fx, fy = bx - ax, by - ay, ax - x, ay - y
                a, b = dx * dx + dy * dy, 2 * (fx * dx + fy * dy)
                c = fx * fx + fy * fy - RADIUS * RADIUS
                disc = b * b - 4 * a * c
                if disc < 0:
                    continue
                t = (-b + math.sqrt(disc)) / (2 * a)
                last = i == len(PATH) - 2
                if t >= 0 and (t <= 1 or last):
                    found, self.seg = True, i
                    if last and t >= 1:
                        self.done = True
                    else:
                        tx, ty, heading = ax + t * dx, ay + t * dy, h
            if not found:
                tx, ty, heading = PATH[self.seg + 1]
        if heading == NONE:
            heading = math.atan2(ty - y, tx - x)
        ex, ey = tx - x, ty - y
        bx = math.cos(th) * ex + math.sin(th) * ey
        by = -math.sin(th) * ex + math.cos(th) * ey
        vx, vy, w = KX * bx, KY * by, KTH * _wrap(heading - th)
        wheels = [
            (vx + vy - (L + LL) * w) / R_WHEEL,
            (vx - vy + (L + LL) * w) / R_WHEEL,
            (vx - vy - (L + LL) * w) / R_WHEEL,
            (vx + vy + (L + LL) * w) / R_WHEEL,
        ]
        peak = max(abs(m) for m in wheels)
        if peak > MAX_WHEEL:
            wheels = [m * MAX_WHEEL / peak for m in wheels]
        return wheels


def _camera(state: np.ndarray) -> tuple[np.ndarray | None, float]:
    best, best_d = None, math.inf
    for p, q in IMAGES:
        ok = all(
            abs(_wrap(math.atan2(e[1] - state[1], e[0] - state[0]) - state[2])) <= FOV / 2
            for e in (p, q)
        )
        if ok:
            d = math.hypot((p[0] + q[0]) / 2 - state[0], (p[1] + q[1]) / 2 - state[1])
            if d < best_d:
                best, best_d = state[:3], d
    return best, best_d


def simulate(seed: int = 0) -> dict[str, float]:
    """One 15 s accuracy-path episode (1 ms truth, 10 ms EKF); a few end-of-run numbers."""
    rng = np.random.default_rng(seed)
    s = np.zeros(6)
    truth = np.array([s])
    est_hist = np.array([s])
    xe, P = np.zeros(6), np.eye(6) * 1e-4
    Q = np.diag([0.002 * DT_EKF] * 3 + [0.45] * 3)
    pp = PurePursuit()
    u = np.zeros(4)
    sub = round(DT_EKF / DT_TRUE)
    for _ in range(round(EPISODE / DT_EKF)):
        u = np.array(pp(xe[0], xe[1], xe[2]))
        for _ in range(sub):  # the truth, at 1 ms
            kin = np.linalg.pinv(INV_KIN)
            x, y, th, vx, vy, w = s
            pos = np.array(
                [
                    x + DT_TRUE * (vx * math.cos(th) - vy * math.sin(th)),
                    y + DT_TRUE * (vx * math.sin(th) + vy * math.cos(th)),
                    th + DT_TRUE * w,
                ]
            )
            pos = pos + rng.normal(0.0, math.sqrt(0.002 * DT_TRUE), 3)
            vel = kin @ u + rng.normal(0.0, math.sqrt(0.45), 3)
            s = np.append(pos, vel)
            truth = np.append(truth, [s], axis=0)
        # sensors
        enc = H[3:] @ s
        enc = enc + rng.normal(0.0, 1.0, 3) * np.sqrt(0.002 * enc**2 + 0.001)
        cam, d = _camera(s)
        var_cam = 0.001 * d**2 + 0.001 if cam is not None else 1e10
        z_cam = cam + rng.normal(0.0, math.sqrt(var_cam), 3) if cam is not None else xe[:3]
        z = np.concatenate([z_cam, enc])
        # EKF predict (eq. 25, 27)
        x, y, th, vx, vy, w = xe
        A = np.array(
            [
                [
                    1,
                    0,
                    DT_EKF * (-vx * math.sin(th) - vy * math.cos(th)),
                    DT_EKF * math.cos(th),
                    -DT_EKF * math.sin(th),
                    0,
                ],
                [
                    0,
                    1,
                    DT_EKF * (vx * math.cos(th) - vy * math.sin(th)),
                    DT_EKF * math.sin(th),
                    DT_EKF * math.cos(th),
                    0,
                ],
                [0, 0, 1, 0, 0, DT_EKF],
                [0] * 6,
                [0] * 6,
                [0] * 6,
            ]
        )
        xp = np.append(
            [
                x + DT_EKF * (vx * math.cos(th) - vy * math.sin(th)),
                y + DT_EKF * (vx * math.sin(th) + vy * math.cos(th)),
                th + DT_EKF * w,
            ],
            np.linalg.pinv(INV_KIN) @ u,
        )
        Pp = A @ P @ A.T + Q
        # EKF update (eq. 10-12, 31-33)
        R = np.diag([var_cam] * 3 + list(0.002 * z[3:] ** 2 + 0.001))
        K = Pp @ H.T @ np.linalg.inv(H @ Pp @ H.T + R)
        innov = z - H @ xp
        innov[2] = _wrap(innov[2])
        xe = xp + K @ innov
        P = (np.eye(6) - K @ H) @ Pp
        est_hist = np.append(est_hist, [xe], axis=0)
    # errors at the 10 ms steps (the authors' "(x, y) RMSE" and the others)
    err = est_hist - truth[::sub]
    rmse = np.sqrt(np.mean(err**2, axis=0))
    return {
        "paper_xy": math.sqrt(np.mean(np.hypot(err[:, 0], err[:, 1]))),
        "rmse_theta": float(rmse[2]),
        "rmse_xdot": float(rmse[3]),
        "goal_distance": math.hypot(s[0] - PATH[-1][0], s[1] - PATH[-1][1]),
    }


def run_episode(seed: int = 0) -> float:
    """Wall seconds of one 15 s episode of :func:`simulate` (runs to 15 s; no early stop)."""
    t0 = time.perf_counter()
    simulate(seed)
    return time.perf_counter() - t0


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--episodes", type=int, default=3)
    a = p.parse_args()
    times = [run_episode(i) for i in range(a.episodes)]
    print(
        f"paper-style baseline: median {statistics.median(times):.3f} s per 15 s episode "
        f"({', '.join(f'{t:.3f}' for t in times)})"
    )


if __name__ == "__main__":
    main()
