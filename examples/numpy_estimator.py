"""Your own estimator in plain numpy, in the env, the wrapper and the vector env.

``NumpyEKF`` is the paper's filter (model + odometry + camera) written out in numpy,
batched over N robots, as an example of the :class:`ftc_gym.estimation.Estimator`
protocol: ``num_robots``, ``reset(rows, mean0, cov0)``, ``step(packets)``, ``mean``,
``covariance``, and the optional ``nis``, ``fused``, ``rows``. It reads only the
packets (the applied wheel speeds, the encoders and the camera fix); the env scores it
(RMSE, NEES) and builds the policy observation from its mean and covariance exactly as
for the built-in C filter.

    .venv/bin/python examples/numpy_estimator.py            # one episode each way

prints the episode's localization metrics of the built-in filter and of this one on the
same seed (they agree to about 1e-6 in: the built-in reads the readings rounded to
float32, as the raw observation carries them; this one reads the float64 packet), then
runs it in the native vector env.
"""

from __future__ import annotations

import numpy as np

from ftc_gym.config import EnvConfig, FilterConfig
from ftc_gym.estimation import wrap_angle_array
from ftc_gym.kinematics import encoder_matrix, wheel_matrix


class NumpyEKF:
    """The paper's EKF for N robots in numpy (eq. 15-18, 25-27, 30-33).

    Args:
        config: the world: the wheel and encoder matrices, the camera images, the period.
        num_robots: N.
        filter_config: its noise model: Q (eq. 26) from ``position_var_rate`` and
            ``velocity_var``, R (eq. 32) from the slopes and floors, and its period
            (default: the paper's). The envs pass theirs: ``gymnasium.make(...,
            estimator=NumpyEKF, filter_config=...)`` calls
            ``NumpyEKF(config, n, filter_config=...)``.
    """

    def __init__(
        self, config: EnvConfig, num_robots: int = 1, filter_config: FilterConfig | None = None
    ) -> None:
        fc = FilterConfig() if filter_config is None else filter_config
        self.num_robots = n = int(num_robots)
        self.dt = fc.period_for(config.timing.control_period)  # s
        self.M = wheel_matrix(config.geometry)  # body velocity = M wheels (eq. 23)
        self.E = encoder_matrix(config.geometry)  # encoders = E body velocity (eq. 30)
        q = fc.position_var_rate * self.dt
        self.Q = np.diag([q, q, q, fc.velocity_var, fc.velocity_var, fc.velocity_var])
        self.H = np.zeros((6, 6))  # eq. 33
        self.H[:3, :3] = np.eye(3)
        self.H[3:, 3:] = self.E
        self.fc = fc
        imgs = config.field.images_array  # (K, 4): x1, y1, x2, y2
        self.centres = 0.5 * (imgs[:, :2] + imgs[:, 2:])
        self._x = np.zeros((n, 6))
        self._P = np.zeros((n, 6, 6))
        #: optional diagnostics the env reports (info["nis"], info["camera_fused"])
        self.nis = np.zeros(n)
        self.fused = np.zeros(n, dtype=np.int64)
        self.rows = np.zeros(n, dtype=np.int64)

    # -- the Estimator protocol ------------------------------------------------------
    def reset(self, rows: np.ndarray, mean0: np.ndarray, cov0: np.ndarray) -> None:
        self._x[rows] = mean0
        self._P[rows] = cov0
        self.nis[rows] = 0.0
        self.fused[rows] = 0

    def step(self, packets: np.ndarray) -> None:
        x, P, dt = self._x, self._P, self.dt
        n = self.num_robots
        # -- predict (eq. 15, 25): the pose moves with the previous body velocity
        th, vx, vy = x[:, 2], x[:, 3], x[:, 4]
        c, s = np.cos(th), np.sin(th)
        A = np.tile(np.eye(6), (n, 1, 1))  # eq. 27, at the state before the prediction
        A[:, 3:, 3:] = 0.0
        A[:, 0, 2] = dt * (-vx * s - vy * c)
        A[:, 1, 2] = dt * (vx * c - vy * s)
        A[:, 0, 3], A[:, 0, 4] = dt * c, -dt * s
        A[:, 1, 3], A[:, 1, 4] = dt * s, dt * c
        A[:, 2, 5] = dt
        x[:, 0] += dt * (vx * c - vy * s)
        x[:, 1] += dt * (vx * s + vy * c)
        x[:, 2] += dt * x[:, 5]
        x[:, 3:] = packets["wheels"] @ self.M.T  # eq. 24
        P[:] = A @ P @ A.transpose(0, 2, 1) + self.Q  # eq. 9
        # -- update (eq. 10-12, 16, 18): encoders always, the camera fix when it is valid
        enc = packets["encoders"]
        cam = (packets["camera_valid"] > 0) & (packets["image"] >= 0)
        z = np.concatenate([packets["camera"], enc], axis=1)
        y = z - x @ self.H.T
        y[:, 2] = wrap_angle_array(y[:, 2])
        d2 = np.zeros(n)
        if cam.any():
            d = x[cam, :2] - self.centres[packets["image"][cam]]
            d2[cam] = (d * d).sum(axis=1)
        fc = self.fc
        r = np.empty((n, 6))
        r[:, :3] = (fc.camera_slope * d2 + fc.camera_floor)[:, None]  # eq. 32
        r[:, 3:] = fc.encoder_slope * enc * enc + fc.encoder_floor
        # rows without a reading: an infinite variance is a zero gain; done exactly by
        # dropping them (y = 0, their H rows and R columns out of S)
        use = np.ones((n, 6), dtype=bool)
        use[:, :3] = cam[:, None]
        Hm = self.H[None] * use[:, :, None]
        y = np.where(use, y, 0.0)
        S = Hm @ P @ Hm.transpose(0, 2, 1) + np.eye(6) * np.where(use, r, 1.0)[:, None, :]
        K = P @ Hm.transpose(0, 2, 1) @ np.linalg.inv(S)
        x += (K @ y[:, :, None])[:, :, 0]
        ikh = np.eye(6) - K @ Hm
        Rm = np.eye(6) * np.where(use, r, 0.0)[:, None, :]
        P[:] = ikh @ P @ ikh.transpose(0, 2, 1) + K @ Rm @ K.transpose(0, 2, 1)  # Joseph form
        P[:] = 0.5 * (P + P.transpose(0, 2, 1))
        self.nis = (y[:, None, :] @ np.linalg.solve(S, y[:, :, None]))[:, 0, 0]
        self.fused = cam.astype(np.int64)
        self.rows = use.sum(axis=1)

    @property
    def mean(self) -> np.ndarray:
        return self._x

    @property
    def covariance(self) -> np.ndarray:
        return self._P


def main() -> None:
    import gymnasium as gym

    import ftc_gym  # noqa: F401  (registers FTCMecanum-v0)

    def episode(**kw: object) -> dict:
        env = gym.make("FTCMecanum-v0", **kw)
        obs, info = env.reset(seed=3)
        from ftc_gym.agents.pure_pursuit import PurePursuit

        pp = PurePursuit.for_env(env)
        done = False
        while not done:
            action, _ = pp.predict(obs)
            obs, _, term, trunc, info = env.step(action)
            done = term or trunc
        return info["localization"]

    ours = episode(estimator=NumpyEKF)  # a factory: NumpyEKF(config, n, filter_config=...)
    builtin = episode()
    for k in ("rmse_xy", "paper_xy", "mean_nees", "camera_fixes", "steps"):
        print(f"{k:>14}: built-in {builtin[k]:.6g}   NumpyEKF {ours[k]:.6g}")
    venv = gym.make_vec(
        "FTCMecanum-v0",
        num_envs=8,
        vectorization_mode="vector_entry_point",
        estimator=NumpyEKF,
    )
    venv.reset(seed=0)
    for _ in range(200):
        venv.step(np.full((8, 4), 0.3, dtype=np.float32))
    print(
        "vector env, 8 robots, 200 steps: position error (in)",
        np.round(np.hypot(*(venv.unwrapped.estimates - venv.unwrapped.states)[:, :2].T), 3),
    )


if __name__ == "__main__":
    main()
