"""The generic EKF (ftc_gym.estimation.ekf) and the paper's model Jacobians (eq. 27, 33)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from filterpy.kalman import ExtendedKalmanFilter as FilterpyEKF
from filterpy.kalman import KalmanFilter

import ftc_gym  # noqa: F401 - registers FTCMecanum-v0
from ftc_gym.agents.pure_pursuit import PurePursuit
from ftc_gym.config import (
    RobotGeometry,
)
from ftc_gym.estimation import models
from ftc_gym.estimation.ekf import ExtendedKalmanFilter, ekf_predict, ekf_update
from ftc_gym.kinematics import encoder_matrix, wheel_matrix
from ftc_gym.state import wrap_angle

DT = 0.01


def _random_states(rng: np.random.Generator, n: int) -> np.ndarray:
    """States spread over the field, headings everywhere incl. next to +-pi, fast and slow."""
    xs = np.empty((n, 6))
    xs[:, 0] = rng.uniform(-20.0, 150.0, n)
    xs[:, 1] = rng.uniform(-30.0, 110.0, n)
    xs[:, 2] = rng.uniform(-math.pi, math.pi, n)
    xs[:, 3:5] = rng.uniform(-60.0, 60.0, (n, 2))
    xs[:, 5] = rng.uniform(-8.0, 8.0, n)
    k = n // 4
    # headings within 1e-3 of +-pi (and exactly +-pi)
    xs[:k, 2] = np.where(rng.random(k) < 0.5, 1.0, -1.0) * (math.pi - rng.uniform(0, 1e-3, k))
    xs[0, 2] = math.pi
    xs[1, 2] = -math.pi
    # large velocities
    xs[k : 2 * k, 3:5] = rng.uniform(-300.0, 300.0, (k, 2))
    xs[k : 2 * k, 5] = rng.uniform(-40.0, 40.0, k)
    return xs


def _f(x: np.ndarray, wheels: np.ndarray, m: np.ndarray) -> np.ndarray:
    out = np.array(x, dtype=np.float64)
    models.predict_state(out, wheels, m, DT, np.empty(3))
    return out


def _h(x: np.ndarray, e: np.ndarray) -> np.ndarray:
    out = np.empty(6)
    models.measure(np.asarray(x, dtype=np.float64), e, out)
    return out


def _central_jacobian(fun, x: np.ndarray, eps: float = 1e-6) -> np.ndarray:
    n = x.size
    cols = []
    for j in range(n):
        step = np.zeros(n)
        step[j] = eps
        cols.append((fun(x + step) - fun(x - step)) / (2.0 * eps))
    return np.stack(cols, axis=1)


# -- the model's Jacobians ----------------------------------------------------------------


def test_state_jacobian_matches_finite_differences():
    rng = np.random.default_rng(20240527)
    g = RobotGeometry()
    m = np.ascontiguousarray(wheel_matrix(g))
    xs = _random_states(rng, 256)
    A = np.empty((6, 6))
    worst = 0.0
    for x in xs:
        wheels = rng.uniform(-30.0, 30.0, 4)
        models.state_jacobian(x.copy(), DT, A)
        fd = _central_jacobian(lambda s, w=wheels: _f(s, w, m), x)
        np.testing.assert_allclose(A, fd, rtol=0.0, atol=1e-6)
        worst = max(worst, float(np.abs(A - fd).max()))
        # eq. 24: the predicted velocity is M u, independent of the state
        assert not A[3:6].any()
        assert not fd[3:6].any()
    assert worst < 1e-6
    # the A of a moving robot really depends on theta (the test is not vacuous)
    x = np.array([0.0, 0.0, 0.3, 40.0, -20.0, 1.0])
    models.state_jacobian(x, DT, A)
    assert abs(A[0, 2]) > 0.05 and abs(A[1, 2]) > 0.05


def test_state_jacobian_at_the_old_state_not_the_new_one():
    """A is evaluated at x before the prediction: f(x + d) - f(x) ~ A(x) d."""
    g = RobotGeometry()
    m = np.ascontiguousarray(wheel_matrix(g))
    x = np.array([10.0, 5.0, math.pi - 1e-4, 80.0, -50.0, 6.0])
    wheels = np.array([30.0, -30.0, 30.0, -30.0])
    A = np.empty((6, 6))
    models.state_jacobian(x.copy(), DT, A)
    d = np.array([0.0, 0.0, 1e-7, 1e-7, -1e-7, 0.0])
    np.testing.assert_allclose(_f(x + d, wheels, m) - _f(x, wheels, m), A @ d, atol=1e-12)


def test_measurement_jacobian_matches_finite_differences():
    rng = np.random.default_rng(7)
    e = np.ascontiguousarray(encoder_matrix(RobotGeometry()))
    H = np.empty((6, 6))
    models.measurement_jacobian(e, H)
    expected = np.zeros((6, 6))
    expected[:3, :3] = np.eye(3)
    expected[3:, 3:] = e
    np.testing.assert_array_equal(H, expected)
    for x in _random_states(rng, 200):
        fd = _central_jacobian(lambda s: _h(s, e), x)
        np.testing.assert_allclose(H, fd, rtol=0.0, atol=1e-6)
        np.testing.assert_allclose(_h(x, e), H @ x, rtol=1e-13, atol=1e-10)


# -- a linear model: the EKF is the Kalman filter ----------------------------------------


def _random_spd(rng: np.random.Generator, n: int, scale: float) -> np.ndarray:
    a = rng.normal(size=(n, n))
    return scale * (a @ a.T / n + 0.1 * np.eye(n))


def _linear_problem(seed: int = 3):
    rng = np.random.default_rng(seed)
    dt = 0.1
    F = np.array([[1, 0, dt, 0], [0, 1, 0, dt], [0, 0, 1, 0], [0, 0, 0, 1]], dtype=np.float64)
    H = np.array([[1, 0, 0, 0], [0, 1, 0, 0]], dtype=np.float64)
    Q = _random_spd(rng, 4, 0.05)
    R = _random_spd(rng, 2, 0.5)
    x0 = rng.normal(size=4)
    P0 = _random_spd(rng, 4, 2.0)
    zs = rng.normal(scale=3.0, size=(50, 2)) + np.arange(50)[:, None] * 0.2
    return F, H, Q, R, x0, P0, zs


def test_ekf_equals_closed_form_and_filterpy_on_a_linear_model():
    F, H, Q, R, x0, P0, zs = _linear_problem()
    ekf = ExtendedKalmanFilter(4, 2)
    ekf.x = x0.copy()
    ekf.P = P0.copy()
    ekf.Q = Q.copy()
    ekf.R = R.copy()

    kf = KalmanFilter(dim_x=4, dim_z=2)
    kf.x = x0.reshape(4, 1).copy()
    kf.P = P0.copy()
    kf.F, kf.H, kf.Q, kf.R = F.copy(), H.copy(), Q.copy(), R.copy()

    x, P = x0.copy(), P0.copy()
    eye = np.eye(4)
    for z in zs:
        # closed form
        x = F @ x
        P = F @ P @ F.T + Q
        S = H @ P @ H.T + R
        K = P @ H.T @ np.linalg.inv(S)
        y = z - H @ x
        x = x + K @ y
        ikh = eye - K @ H
        P = ikh @ P @ ikh.T + K @ R @ K.T
        # ours
        ekf.predict(lambda s, u: F @ s, lambda s, u: F)
        ekf.update(z, lambda s: H, lambda s: H @ s)
        # filterpy
        kf.predict()
        kf.update(z.reshape(2, 1))

        np.testing.assert_allclose(ekf.x, x, rtol=0, atol=1e-10)
        np.testing.assert_allclose(ekf.P, P, rtol=0, atol=1e-10)
        np.testing.assert_allclose(ekf.y, y, rtol=0, atol=1e-10)
        np.testing.assert_allclose(ekf.S, S, rtol=0, atol=1e-10)
        np.testing.assert_allclose(ekf.K, K, rtol=0, atol=1e-10)
        assert ekf.nis == pytest.approx(float(y @ np.linalg.solve(S, y)), rel=1e-10)
        np.testing.assert_allclose(kf.x.ravel(), x, rtol=0, atol=1e-10)
        np.testing.assert_allclose(kf.P, P, rtol=0, atol=1e-10)
        np.testing.assert_array_equal(ekf.P, ekf.P.T)
    # the run moved the filter far from its start (not a trivially passing comparison)
    assert np.abs(ekf.x - x0).max() > 1.0


def _wrapped_residual(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """z - h(x) with the heading row (2) wrapped to (-pi, pi], for filterpy."""
    y = np.asarray(a, dtype=np.float64) - b
    y[2] = wrap_angle(y[2])
    return y


def test_paper_model_equals_filterpys_extended_kalman_filter():
    """The paper's robot (f, A of eq. 25, 27; h, H of eq. 31, 33; Q of eq. 26; R of eq. 32
    from the readings) filtered by this EKF and by filterpy's ExtendedKalmanFilter on the
    same noisy readings, the heading turning past +-pi: the same x, P, y, S and K."""
    g = RobotGeometry()
    m = np.ascontiguousarray(wheel_matrix(g))
    e = np.ascontiguousarray(encoder_matrix(g))
    rng = np.random.default_rng(21)
    Q = np.empty((6, 6))
    models.process_covariance(DT, 0.002, 0.45, Q)
    H = np.empty((6, 6))
    models.measurement_jacobian(e, H)

    def jac(x: np.ndarray, _u: object = None) -> np.ndarray:
        A = np.empty((6, 6))
        models.state_jacobian(np.asarray(x, dtype=np.float64), DT, A)
        return A

    truth = np.array([20.0, 30.0, 3.0, 0.0, 0.0, 0.0])
    ours = ExtendedKalmanFilter(6, 6, angle_rows=[2])
    theirs = FilterpyEKF(6, 6)
    for f in (ours, theirs):
        f.x = truth.copy()
        f.P = np.diag([1.0, 1.0, 0.1, 4.0, 4.0, 1.0])
        f.Q = Q.copy()
    for k in range(300):
        wheels = np.array([-40.0, 70.0, -40.0, 70.0]) + 15.0 * math.sin(0.02 * k)
        truth = _f(truth, wheels, m) + rng.normal(0.0, [0.01, 0.01, 0.001, 0.5, 0.5, 0.05])
        z = _h(truth, e) + rng.normal(0.0, [0.5, 0.5, 0.02, 0.3, 0.3, 0.3])
        z[2] = wrap_angle(z[2])  # the camera reports a wrapped heading
        R = np.empty((6, 6))
        d = 10.0 + 5.0 * math.cos(0.1 * k)
        models.measurement_covariance(z, d, 0.002, 0.001, 0.001, 0.001, R)
        ours.predict(lambda x, u: _f(x, u, m), jac, wheels)
        theirs.F = jac(theirs.x)  # A at the state before the prediction (eq. 17)
        theirs.predict_x = lambda u, w=wheels: setattr(theirs, "x", _f(theirs.x, w, m))
        theirs.predict()
        ours.update(z, lambda x: H, lambda x: _h(x, e), R=R)
        theirs.update(z, lambda x: H, lambda x: _h(x, e), R=R, residual=_wrapped_residual)
        for name in ("x", "P", "y", "S", "K"):
            np.testing.assert_allclose(
                getattr(ours, name), getattr(theirs, name), rtol=1e-9, atol=1e-12, err_msg=name
            )
    # the run turned the heading past +-pi several times and the wrap mattered
    assert abs(ours.x[2]) > 4.0 * math.pi
    assert abs(z[2] - ours.x[2]) > 1.0


def test_functions_directly_on_a_linear_model():
    F, H, Q, R, x0, P0, zs = _linear_problem(seed=11)
    x, P = x0.copy(), P0.copy()
    xk, Pk = x0.copy(), P0.copy()
    mask = np.ones(2, dtype=np.bool_)
    angle = np.zeros(2, dtype=np.bool_)
    eye = np.eye(4)
    for z in zs:
        x = F @ x
        P = F @ P @ F.T + Q
        xk = F @ xk  # the caller predicts the mean
        Pk = ekf_predict(Pk, F, Q)
        np.testing.assert_allclose(Pk, P, rtol=0, atol=1e-10)
        S = H @ P @ H.T + R
        K = P @ H.T @ np.linalg.inv(S)
        y = z - H @ x
        x = x + K @ y
        ikh = eye - K @ H
        P = ikh @ P @ ikh.T + K @ R @ K.T
        u = ekf_update(xk, Pk, z, H @ xk, H, R, mask, angle)
        xk, Pk = u.x, u.P
        assert u.y.shape == (2,)
        assert u.nis == pytest.approx(float(y @ np.linalg.solve(S, y)), rel=1e-10)
        np.testing.assert_allclose(u.y, y, rtol=0, atol=1e-10)
        np.testing.assert_allclose(u.S, S, rtol=0, atol=1e-10)
        np.testing.assert_allclose(u.K, K, rtol=0, atol=1e-10)
        np.testing.assert_allclose(xk, x, rtol=0, atol=1e-10)
        np.testing.assert_allclose(Pk, P, rtol=0, atol=1e-10)


def test_ekf_predict_is_a_p_at_plus_q_for_dense_matrices():
    """The whole of P is replaced, exactly symmetric."""
    rng = np.random.default_rng(12)
    for n in (1, 3, 6, 9):
        A = rng.normal(size=(n, n))
        P = _random_spd(rng, n, 1.0)
        Q = _random_spd(rng, n, 0.1)
        expected = A @ P @ A.T + Q
        Pk = ekf_predict(P.copy(), A, Q)
        np.testing.assert_allclose(Pk, expected, rtol=1e-12, atol=1e-12)
        np.testing.assert_array_equal(Pk, Pk.T)


# -- masks, skips, angles, failures -------------------------------------------------------


def _filter(n: int, m: int, rng: np.random.Generator, angle_rows=()) -> ExtendedKalmanFilter:
    f = ExtendedKalmanFilter(n, m, angle_rows=angle_rows)
    f.x = rng.normal(size=n)
    f.P = _random_spd(rng, n, 1.0)
    f.R = _random_spd(rng, m, 0.3)
    return f


def test_masked_rows_equal_an_update_with_only_the_remaining_rows():
    rng = np.random.default_rng(5)
    n, m = 6, 5
    H = rng.normal(size=(n - 1, n))
    full = _filter(n, m, rng)
    keep = np.array([0, 2, 3])
    mask = np.zeros(m, dtype=bool)
    mask[keep] = True
    small = ExtendedKalmanFilter(n, keep.size)
    small.x, small.P = full.x.copy(), full.P.copy()
    small.R = full.R[np.ix_(keep, keep)].copy()
    z = rng.normal(size=m)
    z[~mask] = np.nan  # dropped rows may hold anything
    full.update(z, lambda s: H, lambda s: H @ s, mask=mask)
    small.update(z[keep], lambda s: H[keep], lambda s: H[keep] @ s)
    np.testing.assert_allclose(full.x, small.x, rtol=0, atol=1e-12)
    np.testing.assert_allclose(full.P, small.P, rtol=0, atol=1e-12)
    np.testing.assert_allclose(full.y, small.y, rtol=0, atol=1e-12)
    np.testing.assert_allclose(full.S, small.S, rtol=0, atol=1e-12)
    np.testing.assert_allclose(full.K, small.K, rtol=0, atol=1e-12)
    assert full.nis == pytest.approx(small.nis, rel=1e-12)
    assert full.y.shape == (3,) and full.K.shape == (n, 3)


def test_all_rows_masked_changes_nothing():
    rng = np.random.default_rng(6)
    f = _filter(4, 3, rng)
    H = rng.normal(size=(3, 4))
    x0, P0 = f.x.copy(), f.P.copy()
    f.update(rng.normal(size=3), lambda s: H, lambda s: H @ s, mask=np.zeros(3, bool))
    np.testing.assert_array_equal(f.x, x0)
    np.testing.assert_array_equal(f.P, P0)
    assert f.y.shape == (0,)


def test_z_none_skips_the_update():
    rng = np.random.default_rng(8)
    f = _filter(4, 2, rng)
    x0, P0 = f.x.copy(), f.P.copy()

    def boom(_s):
        raise AssertionError("the Jacobian must not be evaluated when z is None")

    f.update(None, boom, boom)
    np.testing.assert_array_equal(f.x, x0)
    np.testing.assert_array_equal(f.P, P0)
    assert f.K.shape == (4, 0) and f.nis == 0.0


def test_angle_residual_is_wrapped():
    f = ExtendedKalmanFilter(1, 1, angle_rows=[0])
    f.x = np.array([-3.1])
    f.P = np.array([[0.01]])
    f.R = np.array([[0.01]])
    f.update(np.array([3.1]), lambda s: np.eye(1), lambda s: s.copy())
    expected = 6.2 - 2.0 * math.pi  # -0.083..., not 6.2
    assert f.y[0] == pytest.approx(expected, abs=1e-12)
    # equal P and R: the estimate moves half the wrapped residual, across -pi
    assert f.x[0] == pytest.approx(-3.1 + expected / 2.0, abs=1e-12)
    # the same row without angle handling takes the 6.2 at face value
    g = ExtendedKalmanFilter(1, 1)
    g.x, g.P, g.R = np.array([-3.1]), np.array([[0.01]]), np.array([[0.01]])
    g.update(np.array([3.1]), lambda s: np.eye(1), lambda s: s.copy())
    assert g.y[0] == pytest.approx(6.2, abs=1e-12)


def test_angle_rows_out_of_range_rejected():
    with pytest.raises(ValueError):
        ExtendedKalmanFilter(2, 2, angle_rows=[2])


@pytest.mark.parametrize(
    ("dims", "name"),
    [((0, 2), "dim_x"), ((2, 0), "dim_z"), ((2.5, 1), "dim_x"), ((1, True), "dim_z")],
)
def test_bad_dimensions_rejected_by_name(dims: tuple, name: str):
    with pytest.raises(ValueError, match=f"{name} must be an int >= 1"):
        ExtendedKalmanFilter(*dims)


def test_mask_of_the_wrong_shape_rejected():
    f = ExtendedKalmanFilter(2, 2)
    with pytest.raises(ValueError, match=r"mask must have shape \(2,\)"):
        f.update(np.zeros(2), lambda s: np.eye(2), lambda s: s, mask=np.ones(3, bool))


def test_non_positive_definite_s_raises_and_changes_nothing():
    rng = np.random.default_rng(9)
    f = _filter(3, 2, rng)
    H = rng.normal(size=(2, 3))
    f.R = -100.0 * np.eye(2)
    x0, P0 = f.x.copy(), f.P.copy()
    with pytest.raises(np.linalg.LinAlgError):
        f.update(rng.normal(size=2), lambda s: H, lambda s: H @ s)
    np.testing.assert_array_equal(f.x, x0)
    np.testing.assert_array_equal(f.P, P0)


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_non_finite_z_on_used_rows_raises_and_changes_nothing(bad):
    rng = np.random.default_rng(10)
    f = _filter(3, 3, rng)
    H = rng.normal(size=(3, 3))
    x0, P0 = f.x.copy(), f.P.copy()
    z = rng.normal(size=3)
    z[1] = bad
    with pytest.raises(ValueError):
        f.update(z, lambda s: H, lambda s: H @ s)
    np.testing.assert_array_equal(f.x, x0)
    np.testing.assert_array_equal(f.P, P0)
    # the same value on a dropped row is fine
    f.update(z, lambda s: H, lambda s: H @ s, mask=np.array([True, False, True]))
    assert np.isfinite(f.x).all() and np.isfinite(f.P).all()


# -- the paper's filter over a long run ----------------------------------------------------


def test_covariance_stays_symmetric_positive_definite_over_100k_robot_steps():
    """64 robots x 1600 steps on the vector env through autoresets: half under pure
    pursuit, half under random commands (spinning, skidding); P checked every 100 steps."""
    from ftc_gym.vector import FTCMecanumVectorEnv

    n = 64
    venv = FTCMecanumVectorEnv(n)
    pp = PurePursuit(venv.config.path, n_envs=n)
    rng = np.random.default_rng(2024)
    obs, _ = venv.reset(seed=123)
    start = np.ones(n, dtype=bool)
    ends = 0
    checked = 0
    for t in range(1, 1601):
        action, _ = pp.predict(obs, episode_start=start)
        action[n // 2 :] = rng.uniform(-1.0, 1.0, (n - n // 2, 4))
        obs, _, term, trunc, info = venv.step(action)
        start = term | trunc
        ends += int(start.sum())
        if t % 100 == 0:
            P = venv.covariances
            assert np.isfinite(P).all()
            assert np.abs(P - P.transpose(0, 2, 1)).max() < 1e-12
            ev = np.linalg.eigvalsh(0.5 * (P + P.transpose(0, 2, 1)))
            assert ev.min() > 0.0, (t, ev.min())
            np.testing.assert_array_equal(np.diagonal(P, axis1=1, axis2=2), info["covariance_diag"])
            checked += 1
    assert checked == 16
    assert ends >= 40  # episodes ended and the filters restarted along the way


def test_ekf_rejects_wrong_shapes() -> None:
    f = ExtendedKalmanFilter(2, 1)
    with pytest.raises(ValueError, match="FJacobian"):
        f.predict(lambda x, u: x, lambda x, u: np.eye(3))
    with pytest.raises(ValueError, match=r"R must have shape \(1, 1\)"):
        f.update(np.array([1.0]), lambda x: np.ones((1, 2)), lambda x: x[:1], R=np.eye(2))
    with pytest.raises(ValueError, match="HJacobian"):
        f.update(np.array([1.0]), lambda x: np.ones((2, 2)), lambda x: x[:1])
    with pytest.raises(ValueError, match="z must have shape"):
        f.update(np.array([1.0, 2.0]), lambda x: np.ones((1, 2)), lambda x: x[:1])
    np.testing.assert_array_equal(f.x, np.zeros(2))  # nothing changed
