"""Peer estimators: the filters a user would pick instead of ours, behind the same seam.

Three :class:`~ftc_gym.estimation.base.Estimator` implementations for N robots (a loop
over robots), each reading the same packets as the paper's EKF:

- :class:`FilterpyEKF`: filterpy's ``ExtendedKalmanFilter`` with the paper's f, A, h, H,
  Q and R (eq. 25-27, 31-33, from :mod:`ftc_gym.estimation.models`). It equals the C
  filter (:class:`~ftc_gym.estimation.paper_ekf.PaperEKF` with ``readings_float32=False``)
  to rounding (``tests/test_peers.py``).
- :class:`FilterpyUKF`: filterpy's ``UnscentedKalmanFilter`` with Van der Merwe's scaled
  sigma points on the same f, h, Q, R; the heading's mean is circular and every heading
  difference is wrapped.
- :class:`WPILibMecanum`: robotpy-wpimath's ``MecanumDrivePoseEstimator`` fed from the
  packet (see the class for exactly how).

Each is a factory ``cls(config, n, filter_config=..., localization=...)``: pass the
class (or ``functools.partial(cls, localization=mode)``) as ``estimator=``. filterpy and
robotpy-wpimath are the optional extra ``pip install 'ftc_gym[peers]'``; they are
imported when a peer is built. :data:`PEERS` names them.
"""

from __future__ import annotations

import importlib
import math
from collections.abc import Callable
from types import ModuleType
from typing import Any

import numpy as np

from ftc_gym.config import EnvConfig, FilterConfig, filter_config_of
from ftc_gym.estimation import models
from ftc_gym.estimation.modes import MODEL, MODEL_ODOMETRY_CAMERA, MODES, ODOMETRY, mode_id
from ftc_gym.kinematics import encoder_matrix, wheel_matrix
from ftc_gym.state import wrap_angle, wrap_angle_array

__all__ = ["FilterpyEKF", "FilterpyUKF", "WPILibMecanum", "PEERS", "PEERS_INSTALL_HINT"]

#: How to install what the peers need.
PEERS_INSTALL_HINT = "pip install 'ftc_gym[peers]'"
METRES_PER_INCH = 0.0254


def require(module: str, what: str) -> ModuleType:
    """``module`` imported; ``ImportError`` naming ``what`` and the extra otherwise."""
    try:
        return importlib.import_module(module)
    except ImportError as exc:
        package = module.split(".")[0]
        raise ImportError(
            f"{what} needs {package}, which is not installed: {PEERS_INSTALL_HINT}"
        ) from exc


class PaperModel:
    """The paper's model for one world and filter config: f, A, h, H, Q, R (eq. 25-27,
    31-33) through :mod:`ftc_gym.estimation.models`, and which readings a step fuses."""

    def __init__(self, config: EnvConfig, fc: FilterConfig, localization: str) -> None:
        if fc.prediction != "paper" or fc.gate is not None:
            raise ValueError(
                "the peer estimators run the paper's one-step prediction without a camera "
                f"gate: FilterConfig(prediction='paper', gate=None), got prediction="
                f"{fc.prediction!r}, gate={fc.gate!r} (the built-in ekf, ukf and pf have both)"
            )
        self.mode = mode_id(localization)
        self.fc = fc
        self.dt0 = fc.period_for(config.timing.control_period)  # s: the fixed period
        self.dt = self.dt0  # this step's: the packet's own time step (begin)
        self.packet_time = fc.period is None
        self.M = np.ascontiguousarray(wheel_matrix(config.geometry))  # eq. 23
        self.E = np.ascontiguousarray(encoder_matrix(config.geometry))  # eq. 30
        self.E_inv = np.linalg.inv(self.E)
        self.images = models.landmark_array(config.field)  # (K, 4): x1, y1, x2, y2 (in)
        self.half_fov = config.camera.half_fov  # rad
        self.mount = config.camera.mount  # the camera on the robot: forward, left in, yaw
        self.sd = np.zeros(3)  # the last packet's fix's reported sds (camera_sd)
        self.Q0 = np.zeros((6, 6))
        models.process_covariance(self.dt0, fc.position_var_rate, fc.velocity_var, self.Q0)
        self.Q = self.Q0
        self.H = np.zeros((6, 6))
        models.measurement_jacobian(self.E, self.H)

    def begin(self, last: float, now: float) -> None:
        """The step from the packet at ``last`` to the one at ``now`` (s since the reset):
        its ``dt`` and ``Q`` (:func:`~ftc_gym.estimation.models.step_substep`, as the C
        filters)."""
        self.dt = models.step_substep(self.dt0, 1, last, now, self.packet_time)
        self.Q = models.scaled_process_covariance(self.Q0, self.dt / self.dt0)

    def fx(self, x: np.ndarray, wheels: np.ndarray) -> np.ndarray:
        """f(x, u) of eq. 25: a new state from ``x`` and the wheel speeds (rad/s)."""
        out = np.array(x, dtype=np.float64)
        models.predict_state(out, wheels, self.M, self.dt, np.empty(3))
        return out

    def jacobian(self, x: np.ndarray) -> np.ndarray:
        """A of eq. 27 at ``x`` (eq. 17), or at the predicted heading (``jacobian_at``)."""
        A = np.empty((6, 6))
        models.filter_jacobian(x, self.dt, self.fc.jacobian_at, A)
        return A

    def hx(self, x: np.ndarray) -> np.ndarray:
        """h(x) of eq. 31: the pose and the encoder readings of the velocity."""
        out = np.empty(6)
        models.measure(np.asarray(x, dtype=np.float64), self.E, out)
        return out

    def R(self, z: np.ndarray, image: int, x: np.ndarray) -> np.ndarray:
        """R: camera rows the fix's reported sds squared (an AprilTag fix), else eq. 32 from
        the distance (in) of ``x``'s camera to ``image``'s centre (0 without an image);
        encoder rows from the readings ``z[3:]``."""
        return models.filter_measurement_covariance(
            z, x, image, self.images, self.fc, self.sd, self.mount
        )

    def readings(self, packet: np.void, x: np.ndarray) -> tuple[np.ndarray, np.ndarray, int, int]:
        """The packet's ``z`` (camera, encoders), the rows to fuse (``(6,)`` bool), the
        image of the camera fix (-1: none) and the count of non-finite readings dropped
        (:func:`~ftc_gym.estimation.models.measurement`; ``x``: the predicted pose, for
        ``camera_gating="predicted"``)."""
        fuses_camera = self.mode == MODEL_ODOMETRY_CAMERA
        self.sd = np.array(packet["camera_sd"], dtype=np.float64)
        image = models.camera_image(
            packet, fuses_camera, self.fc.camera_gating, x, self.images, self.half_fov
        )
        return models.measurement(packet, image)

    def odometry_velocity(self, x: np.ndarray, P: np.ndarray, z: np.ndarray) -> None:
        """Mode odometry (:mod:`~ftc_gym.estimation.modes`), in place: ``v = E^-1 z_enc``,
        ``P_vv = E^-1 R_enc E^-T``, no pose/velocity cross-covariance."""
        models.odometry_velocity(z, self.E_inv, self.R(z, -1, x)[3:, 3:], x, P)


def heading_residual(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``a - b`` with the heading entry (index 2) wrapped to (-pi, pi] (rad)."""
    y = np.subtract(a, b)
    y[2] = wrap_angle(y[2])
    return y


def _num_robots(n: Any) -> int:
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 1:
        raise ValueError(f"num_robots must be an int >= 1, got {n!r}")
    return int(n)


class _Peer:
    """What every peer shares: N, the mode and the paper's model, the ``(N, 6)`` means,
    ``(N, 6, 6)`` covariances and the ``fused`` and ``rejected`` counts it reports."""

    name = ""

    def _setup(
        self,
        config: EnvConfig,
        num_robots: int,
        filter_config: FilterConfig | dict | None,
        localization: str,
    ) -> None:
        self.num_robots = n = _num_robots(num_robots)
        self.localization = localization
        self.model = PaperModel(config, filter_config_of(filter_config), localization)
        self._mean = np.zeros((n, 6))
        self._cov = np.zeros((n, 6, 6))
        self.fused = np.zeros(n, dtype=np.int64)
        self.rejected = np.zeros(n, dtype=np.int64)
        self._last = np.zeros(n)  # s: each robot's last packet time (0 at a reset)

    def _begin(self, i: int, packet: np.void) -> None:
        """Robot ``i``'s step from its last packet to ``packet`` (the model's dt and Q)."""
        now = float(packet["time"])
        self.model.begin(float(self._last[i]), now)
        self._last[i] = now

    @property
    def mean(self) -> np.ndarray:
        """``(N, 6)``: the estimates (heading continuous)."""
        return self._mean

    @property
    def covariance(self) -> np.ndarray:
        """``(N, 6, 6)``: their covariances (:class:`WPILibMecanum`'s: nominal)."""
        return self._cov

    def __repr__(self) -> str:
        name = type(self).__name__
        return f"{name}(num_robots={self.num_robots}, localization={self.localization!r})"


class _FilterpyPeer(_Peer):
    """What the filterpy peers share: the per-robot filters (each with ``x`` and ``P``),
    the Estimator protocol, and the localization modes of :mod:`~.modes`."""

    def __init__(
        self,
        config: EnvConfig,
        num_robots: int = 1,
        filter_config: FilterConfig | dict | None = None,
        localization: str = "model+odometry+camera",
    ) -> None:
        self._setup(config, num_robots, filter_config, localization)
        n = self.num_robots
        self.filters = [self._new_filter() for _ in range(n)]
        self.nis = np.zeros(n)
        self.rows = np.zeros(n, dtype=np.int64)

    def _new_filter(self) -> Any:
        raise NotImplementedError

    def _predict(self, f: Any, wheels: np.ndarray) -> None:
        raise NotImplementedError

    def _update(self, f: Any, z: np.ndarray, mask: np.ndarray, R: np.ndarray) -> None:
        """Update ``f`` with the rows ``mask`` of ``z`` (R: eq. 32, 6 x 6), leaving its
        innovation ``f.y`` and the inverse of its covariance ``f.SI``."""
        raise NotImplementedError

    def reset(self, rows: np.ndarray, mean0: np.ndarray, cov0: np.ndarray) -> None:
        """Start robots ``rows`` at ``mean0`` (``(k, 6)``) with covariance ``cov0``."""
        for k, i in enumerate(np.asarray(rows, dtype=np.int64)):
            f = self.filters[i]
            f.x = np.array(mean0[k], dtype=np.float64)
            f.P = np.array(cov0[k], dtype=np.float64)
            self._mean[i], self._cov[i] = f.x, f.P
        for a in (self.nis, self.rows, self.fused, self.rejected, self._last):
            a[rows] = 0

    def step(self, packets: np.ndarray) -> None:
        """Predict each robot with its packet's wheel speeds, then update as the mode
        says: none (model), the velocity from the encoders (odometry), the encoder rows,
        and the camera rows when the packet carries a fix (model+odometry+camera)."""
        m = self.model
        for i, f in enumerate(self.filters):
            p = packets[i]
            self._begin(i, p)
            f.Q = m.Q
            self._predict(f, np.array(p["wheels"], dtype=np.float64))
            z, mask, image, self.rejected[i] = m.readings(p, f.x)
            nis, rows = 0.0, 0
            if m.mode == ODOMETRY:
                if mask[3:].all():
                    m.odometry_velocity(f.x, f.P, z)
            elif m.mode != MODEL and mask.any():
                self._update(f, z, mask, m.R(z, image, f.x))
                nis = float(f.y @ f.SI @ f.y)
                rows = int(mask.sum())
            self.nis[i], self.rows[i] = nis, rows
            self.fused[i] = int(image >= 0 and rows > 3)
            self._mean[i], self._cov[i] = f.x, f.P


class FilterpyEKF(_FilterpyPeer):
    """filterpy's ``ExtendedKalmanFilter`` per robot with the paper's model: x = f(x, u)
    (eq. 25), ``F`` = A of eq. 27 at the previous estimate, Q of eq. 26, H of eq. 33, R of
    eq. 32 over the rows delivered, the heading residual wrapped (``wrap_innovation``).
    filterpy's update is in Joseph form, as the C filter's."""

    name = "filterpy-ekf"

    def _new_filter(self) -> Any:
        base = require("filterpy.kalman", "FilterpyEKF").ExtendedKalmanFilter
        model = self.model

        class PaperModelEKF(base):  # type: ignore[misc, valid-type]
            """filterpy's EKF with the nonlinear prediction x = f(x, u) of eq. 25."""

            def predict_x(self, u: Any = 0) -> None:
                self.x = model.fx(self.x, u)

        f = PaperModelEKF(dim_x=6, dim_z=6)
        f.Q = model.Q
        return f

    def _predict(self, f: Any, wheels: np.ndarray) -> None:
        f.F = self.model.jacobian(f.x)  # at the state before the prediction (eq. 17)
        f.predict(u=wheels)

    def _update(self, f: Any, z: np.ndarray, mask: np.ndarray, R: np.ndarray) -> None:
        m = self.model
        wrap = mask[2] and m.fc.wrap_innovation  # the camera rows come all or none
        f.update(
            z[mask],
            HJacobian=lambda _x: m.H[mask],
            Hx=lambda x: m.hx(x)[mask],
            R=R[np.ix_(mask, mask)],
            residual=heading_residual if wrap else np.subtract,
        )


def circular_mean(sigmas: np.ndarray, weights: np.ndarray, col: int = 2) -> np.ndarray:
    """The weighted mean of ``sigmas`` (``(2n+1, dim)``) with column ``col`` (a heading,
    rad) averaged on the circle around the first sigma point's (so it stays continuous
    with the heading it is near)."""
    x = weights @ sigmas
    ref = sigmas[0, col]
    d = wrap_angle_array(sigmas[:, col] - ref)
    x[col] = ref + math.atan2(weights @ np.sin(d), weights @ np.cos(d))
    return x


class FilterpyUKF(_FilterpyPeer):
    """filterpy's ``UnscentedKalmanFilter`` per robot with ``MerweScaledSigmaPoints``
    (``alpha``, ``beta``, ``kappa``; the defaults give positive weights) on the paper's f,
    h, Q, R (eq. 25, 26, 31, 32). The heading's mean is circular (``x_mean_fn``; and the
    camera heading's, ``z_mean_fn``) and heading differences are wrapped (``residual_x``,
    ``residual_z``; ``wrap_innovation=False`` leaves the camera's raw)."""

    name = "filterpy-ukf"

    def __init__(
        self,
        config: EnvConfig,
        num_robots: int = 1,
        filter_config: FilterConfig | dict | None = None,
        localization: str = "model+odometry+camera",
        alpha: float = 1.0,
        beta: float = 2.0,
        kappa: float = 0.0,
    ) -> None:
        if not (0.0 < alpha <= 1.0 and beta >= 0.0 and 6 + kappa > 0.0):
            raise ValueError(
                "FilterpyUKF needs 0 < alpha <= 1, beta >= 0 and kappa > -6 (n + kappa > 0, "
                f"n = 6 states), got alpha={alpha!r}, beta={beta!r}, kappa={kappa!r}"
            )
        self.alpha, self.beta, self.kappa = alpha, beta, kappa
        super().__init__(config, num_robots, filter_config, localization)

    def _new_filter(self) -> Any:
        kalman = require("filterpy.kalman", "FilterpyUKF")
        m = self.model
        points = kalman.MerweScaledSigmaPoints(6, self.alpha, self.beta, self.kappa)
        f = kalman.UnscentedKalmanFilter(
            dim_x=6,
            dim_z=6,
            dt=m.dt,
            hx=lambda x, mask: m.hx(x)[mask],
            fx=lambda x, _dt, wheels: m.fx(x, wheels),
            points=points,
            x_mean_fn=circular_mean,
            residual_x=heading_residual,
        )
        f.Q = m.Q
        return f

    def _predict(self, f: Any, wheels: np.ndarray) -> None:
        f.predict(wheels=wheels)

    def _update(self, f: Any, z: np.ndarray, mask: np.ndarray, R: np.ndarray) -> None:
        angle = bool(mask[2])  # the camera rows come all or none: the heading is row 2
        f.z_mean = circular_mean if angle else None
        wrap = angle and self.model.fc.wrap_innovation
        f.residual_z = heading_residual if wrap else np.subtract
        f.update(z[mask], R=R[np.ix_(mask, mask)], mask=mask)


#: paper wheel j (m1..m4 of eq. 23) -> its index in WPILib's (frontLeft, frontRight,
#: rearLeft, rearRight): eq. 24's signs (ydot: + - - +, thetadot: - + - +) are WPILib's
#: (ydot: FL -, FR +, RL +, RR -; omega: FL -, FR +, RL -, RR +) with m1 = rear left,
#: m2 = rear right, m3 = front left, m4 = front right (tests/test_peers.py checks it).
WPILIB_WHEEL = (2, 3, 0, 1)
_WPILIB_NAMES = ("frontLeft", "frontRight", "rearLeft", "rearRight")
WPILIB_MODES = ("model+odometry", "model+odometry+camera")


class WPILibMecanum(_Peer):
    """robotpy-wpimath's ``MecanumDrivePoseEstimator`` per robot, fed from the packet.

    How each packet feeds it (WPILib works in metres and radians; in and out of this
    class the units are inches and radians):

    - Kinematics: ``MecanumDriveKinematics`` with the wheels at (+-l, +-L) in from the
      centre (``config.geometry``; only L + l enters eq. 23). Paper wheels m1, m2, m3, m4
      are WPILib's rear left, rear right, front left, front right
      (:data:`WPILIB_WHEEL`); with that order WPILib's forward kinematics is eq. 23's
      matrix, signs included (tested).
    - Wheel positions (m): the integral of the packet's applied wheel speeds (rad/s)
      times the wheel radius ``r`` (in -> m) over each packet's own time step.
    - Gyro: the packet has no IMU. The gyro angle is the integral of the heading rate
      the dead wheels give, ``(E^-1 z_enc)[2]`` (eq. 30), from the start heading; a
      step with a non-finite encoder reading keeps the last rates (counted in
      ``rejected``).
    - Vision (mode ``model+odometry+camera``): each camera fix (``camera_valid`` set,
      ``image >= 0``, finite) goes to ``addVisionMeasurement(pose, camera_time,
      stdDevs)`` with ``stdDevs`` the square roots of R of eq. 32's camera rows
      (``camera_slope d^2 + camera_floor``, ``d`` the estimate's distance to the image's
      centre; in -> m for x and y).
    - ``stateStdDevs``: ``state_std_devs`` (m, m, rad; WPILib's default 0.1 each).

    Output: the pose estimate (in, heading continuous), the velocity from the dead
    wheels ``E^-1 z_enc`` (in/s, rad/s). WPILib keeps no covariance: :attr:`covariance`
    is NOMINAL, ``state_std_devs`` squared (in^2, rad^2) on the pose block and
    ``E^-1 R_enc E^-T`` (eq. 30, 32) on the velocity block, so a NEES from it is not an
    estimate's (:attr:`nominal_covariance`; the comparison reports "n/a").
    """

    name = "wpilib-mecanum"
    #: the covariance is not estimated (see the class docstring)
    nominal_covariance = True

    def __init__(
        self,
        config: EnvConfig,
        num_robots: int = 1,
        filter_config: FilterConfig | dict | None = None,
        localization: str = "model+odometry+camera",
        state_std_devs: tuple[float, float, float] = (0.1, 0.1, 0.1),
    ) -> None:
        if localization not in WPILIB_MODES:
            raise ValueError(
                f"WPILibMecanum: localization must be one of {list(WPILIB_MODES)} (it needs "
                f"the encoders), got {localization!r}"
            )
        if len(state_std_devs) != 3 or not all(0.0 < s < 1e3 for s in state_std_devs):
            raise ValueError(
                "WPILibMecanum: state_std_devs must be 3 values in (0, 1000) (m, m, rad), "
                f"got {state_std_devs!r}"
            )
        self._wpi = {
            k: require(f"wpimath.{k}", "WPILibMecanum")
            for k in ("estimator", "kinematics", "geometry")
        }
        self._setup(config, num_robots, filter_config, localization)
        n = self.num_robots
        self.radius_m = config.geometry.r * METRES_PER_INCH
        self.state_std_devs = tuple(float(s) for s in state_std_devs)
        self.kinematics = self._kinematics(config)
        self.estimators: list[Any] = [None] * n
        self._wheel_m = np.zeros((n, 4))  # wheel positions (m), paper order
        self._gyro = np.zeros(n)  # rad

    def _kinematics(self, config: EnvConfig) -> Any:
        g = config.geometry
        t = self._wpi["geometry"].Translation2d
        lx, ly = g.l * METRES_PER_INCH, g.L * METRES_PER_INCH
        return self._wpi["kinematics"].MecanumDriveKinematics(
            t(lx, ly), t(lx, -ly), t(-lx, ly), t(-lx, -ly)
        )

    def _positions(self, i: int) -> Any:
        """Robot ``i``'s wheel positions (m) as ``MecanumDriveWheelPositions``."""
        p = self._wpi["kinematics"].MecanumDriveWheelPositions()
        for j, w in enumerate(WPILIB_WHEEL):
            setattr(p, _WPILIB_NAMES[w], float(self._wheel_m[i, j]))
        return p

    def _pose(self, x: float, y: float, theta: float) -> Any:
        """A WPILib ``Pose2d`` from x, y (in) and a heading (rad)."""
        geo = self._wpi["geometry"]
        return geo.Pose2d(x * METRES_PER_INCH, y * METRES_PER_INCH, geo.Rotation2d(theta))

    def reset(self, rows: np.ndarray, mean0: np.ndarray, cov0: np.ndarray) -> None:
        """Start robots ``rows`` at ``mean0`` (``(k, 6)``): a new WPILib estimator at that
        pose, the gyro at its heading, the wheel positions at 0. ``cov0`` is not used
        (WPILib keeps no covariance); the nominal one is reported from the start."""
        geo = self._wpi["geometry"]
        vision0 = (1.0, 1.0, 1.0)  # replaced by each fix's own (addVisionMeasurement)
        for k, i in enumerate(np.asarray(rows, dtype=np.int64)):
            x0 = np.array(mean0[k], dtype=np.float64)
            self._wheel_m[i] = 0.0
            self._gyro[i] = x0[2]
            self.estimators[i] = self._wpi["estimator"].MecanumDrivePoseEstimator(
                self.kinematics,
                geo.Rotation2d(x0[2]),
                self._positions(i),
                self._pose(*x0[:3]),
                self.state_std_devs,
                vision0,
            )
            self._mean[i] = x0
            self._set_covariance(i, None)
        self.fused[rows] = 0
        self.rejected[rows] = 0
        self._last[rows] = 0.0

    def _set_covariance(self, i: int, z: np.ndarray | None) -> None:
        """The nominal covariance of robot ``i`` (see the class); the velocity block from
        the readings ``z`` (None: the floor of eq. 32)."""
        s = np.array(self.state_std_devs) / np.array([METRES_PER_INCH, METRES_PER_INCH, 1.0])
        cov = np.zeros((6, 6))
        cov[range(3), range(3)] = s * s
        m = self.model
        r_enc = m.R(np.zeros(6) if z is None else z, -1, self._mean[i])[3:, 3:]
        cov[3:, 3:] = m.E_inv @ r_enc @ m.E_inv.T
        self._cov[i] = cov

    def step(self, packets: np.ndarray) -> None:
        """Odometry and gyro from each packet, then its camera fix as a vision measurement."""
        m = self.model
        geo = self._wpi["geometry"]
        for i, est in enumerate(self.estimators):
            p = packets[i]
            self._begin(i, p)
            z, mask, image, self.rejected[i] = m.readings(p, self._mean[i])
            if mask[3:].all():
                self._mean[i, 3:] = m.E_inv @ z[3:]  # body velocity from the dead wheels
            self._wheel_m[i] += np.asarray(p["wheels"]) * self.radius_m * m.dt
            self._gyro[i] += m.dt * self._mean[i, 5]
            est.updateWithTime(float(p["time"]), geo.Rotation2d(self._gyro[i]), self._positions(i))
            self.fused[i] = int(image >= 0)
            if image >= 0:
                self._vision(i, est, z, image, float(p["camera_time"]))
            pose = est.getEstimatedPosition()
            prev = self._mean[i, 2]
            self._mean[i, 0] = pose.X() / METRES_PER_INCH
            self._mean[i, 1] = pose.Y() / METRES_PER_INCH
            self._mean[i, 2] = prev + wrap_angle(pose.rotation().radians() - prev)
            self._set_covariance(i, z if mask[3:].all() else None)

    def _vision(self, i: int, est: Any, z: np.ndarray, image: int, t: float) -> None:
        """Robot ``i``'s camera fix ``z[:3]`` (in, in, rad) into WPILib with the std devs
        of eq. 32 at the current estimate's distance to ``image``."""
        var = np.diag(self.model.R(z, image, self._mean[i]))[:3]
        std = np.sqrt(var) * np.array([METRES_PER_INCH, METRES_PER_INCH, 1.0])
        est.addVisionMeasurement(self._pose(*z[:3]), t, tuple(float(s) for s in std))


#: The peers by name: each a factory ``(config, n, filter_config=..., localization=...)``.
PEERS: dict[str, Callable[..., Any]] = {
    "filterpy-ukf": FilterpyUKF,
    "filterpy-ekf": FilterpyEKF,
    "wpilib-mecanum": WPILibMecanum,
}
#: The modes each peer runs in (the filterpy peers: all of :data:`MODES`).
PEER_MODES: dict[str, tuple[str, ...]] = {
    "filterpy-ukf": MODES,
    "filterpy-ekf": MODES,
    "wpilib-mecanum": WPILIB_MODES,
}
