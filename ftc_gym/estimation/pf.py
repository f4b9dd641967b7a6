"""The particle filter of ``ftc_gym/_core/pf.c`` in readable numpy, for one robot.

The same filter, draw for draw: it reads the same constants (a ``filter_params`` struct,
:class:`~ftc_gym.core.CoreFilterModel`) and draws from the same xoshiro256++ stream with
the same ziggurat (:mod:`ftc_gym.noise`), in the same order, so on the same packets and
seed words it gives the C filter's particles and estimate to rounding
(``tests/test_pf.py``). Slow (the generator runs in Python): for tests and reading.

Per filter step (units: inches, radians, seconds):

1. Each particle moves by f of eq. 25 over ``substeps`` sub-steps of ``dt`` (one: the
   paper's prediction), each followed by process noise ``L n`` (``L L^T = Q`` of eq. 26,
   a semidefinite Cholesky factor; ``n`` six standard normals, the pose's then the
   velocity's). The last sub-step's velocity, which the encoders measure (h of eq. 31:
   ``E v``, R of eq. 32), comes from the optimal proposal ``p(v | M u, z_enc)`` (Doucet,
   Godsill & Andrieu 2000): its prediction ``M u + noise`` (eq. 24) does not depend on the
   particle, so the proposal is one Gaussian for all and its weight factor
   ``p(z_enc | M u)`` is the same for every particle (no weight degeneracy from the
   encoders). The odometry mode draws ``v = E^-1 z_enc + E^-1 R_enc^(1/2) n`` (the EKF's
   limit of an uninformative prediction); the model mode the prior.
2. A camera fix (its image, d and R of eq. 32 from the predicted cloud's weighted mean)
   is gated, with ``gate``, by its NIS against the cloud's weighted pose mean and
   covariance plus R; fused, it weights each particle by its likelihood
   ``L = N(z; x_pose, R)``, the heading residual wrapped.
3. Progressive correction (Oudjane & Musso 2000), so that a fix far more precise than the
   cloud does not leave all its weight on one particle (the cloud would collapse onto it
   and the NEES explode): with ``floor = resample_fraction * particles``, L is fused at
   once when the ESS stays at or above the floor; else in stages ``L^a_1 ... L^a_k``
   (``a_1 + ... + a_k = 1``), each ``a_j = r 2^e`` (``r`` what is left, ``e`` in
   ``[-PC_OCTAVES, 0]`` the largest, to :data:`PC_BISECTIONS` halvings, whose ESS stays
   at or above the floor), each stage followed by a resampling (step 4), the next stage
   weighing the moved cloud. Stage :data:`PC_STAGES`, or a stage whose smallest exponent
   ``r 2^-PC_OCTAVES`` already falls below the floor, takes what is left;
   ``resample_threshold`` 1 (a floor of all the particles) fuses L at once.
4. The weights are normalised (log-sum-exp); ESS = 1 / sum w^2. The estimate is the
   weighted mean (heading circular, kept continuous) and the weighted sample covariance
   of the cloud. When ESS < ``resample_fraction * particles``: systematic resampling
   (Kitagawa 1996) with one uniform, then regularisation: the post-RPF move (Musso,
   Oudjane & Le Gland 2001) with kernel shrinkage (Liu & West 2001), each state
   ``x <- x - (1 - a) (x - m) + h L n`` (``m``, ``L L^T``: the weighted mean and
   covariance before the resampling, heading difference wrapped; ``n`` six standard
   normals; ``h = (4 / (8 N))^(1/10)`` the Gaussian kernel's optimal bandwidth in 6
   dimensions, ``a = sqrt(1 - h^2)``; ``L`` from the covariance with 1e-9 of its
   diagonal added, so that no pivot of a singular one is decided by rounding): the
   copies of a particle spread apart while the cloud keeps ``m`` and ``L L^T``. Then,
   with ``roughening`` K > 0, jitter of std ``K E_j N^(-1/6)`` per component (``E_j``
   the particles' range; Gordon, Salmond & Smith 1993).

``nis`` is the camera rows' NIS against the predicted cloud plus the encoder rows' NIS
against the prediction ``M u`` with ``Q_vv`` (the EKF's predicted velocity covariance):
the same blocks as the EKF's. The innovation itself is not kept (the C filter leaves
``innovation`` and ``innovation_cov`` zero).
"""

from __future__ import annotations

import math

import numpy as np

from ftc_gym.estimation import models
from ftc_gym.estimation.modes import MODEL, MODEL_ODOMETRY_CAMERA, ODOMETRY
from ftc_gym.noise import fill_normals, next_outputs
from ftc_gym.state import wrap_angle, wrap_angle_array

__all__ = [
    "ParticleFilter",
    "psd_cholesky",
    "systematic_counts",
    "PC_STAGES",
    "PC_OCTAVES",
    "PC_BISECTIONS",
]

#: Progressive correction: at most this many stages per camera fix (pf.c's FTC_PF_STAGES).
PC_STAGES = 16
#: A stage's exponent is at least ``2^-PC_OCTAVES`` of what is left (FTC_PF_OCTAVES).
PC_OCTAVES = 20
#: The halvings of that octave range (pf.c's FTC_PF_BISECTIONS).
PC_BISECTIONS = 8


def psd_cholesky(A: np.ndarray) -> np.ndarray | None:
    """Lower ``L`` with ``A = L L^T`` for a symmetric positive SEMIdefinite ``A`` (its lower
    triangle is read); a pivot at most 1e-12 of its diagonal entry gives a zero column (no
    variance that way: a zero or singular covariance works). None when ``A`` is not
    positive semidefinite (pf.c's ``psd_cholesky``, step for step)."""
    n = A.shape[0]
    L = np.zeros((n, n))
    for j in range(n):
        ajj = float(A[j, j])
        if not (ajj >= 0.0 and math.isfinite(ajj)):
            return None
        d = ajj
        for m in range(j):
            d -= L[j, m] * L[j, m]
        if d < -1e-9 * ajj:
            return None
        zero = d <= 1e-12 * ajj
        L[j, j] = 0.0 if zero else math.sqrt(d)
        for i in range(j + 1, n):
            acc = float(A[i, j])
            for m in range(j):
                acc -= L[i, m] * L[j, m]
            if zero and abs(acc) > 1e-6 * math.sqrt(ajj * float(A[i, i])) + 1e-300:
                return None
            L[i, j] = 0.0 if zero else acc / L[j, j]
    return L


def systematic_counts(w: np.ndarray, u: float) -> np.ndarray:
    """Copies of each particle by systematic resampling (Kitagawa 1996): positions
    ``(u + j) W / n`` (``W = sum w``, u in [0, 1)) against the cumulative sum; positions
    past it (rounding) go to the last particle of positive weight."""
    n = w.shape[0]
    c = np.cumsum(w)
    pos = (u + np.arange(n)) * c[-1] / n
    idx = np.searchsorted(c, pos, side="right")
    idx[idx >= n] = np.flatnonzero(w > 0.0)[-1]
    return np.bincount(idx, minlength=n)


class ParticleFilter:
    """The particle filter for one robot with the constants ``filter_params`` (a
    ``ftc_filter_params`` struct: :attr:`~ftc_gym.core.CoreFilterModel.filter_params`)
    and the camera ``images`` (``ftc_image`` array), drawing from the xoshiro256++ stream
    ``words`` (4 uint64; all zero: first word 1, as the C core).

    After :meth:`reset` and each :meth:`step`: ``x`` (``(particles, 6)``), ``logw``
    (normalised log weights), ``mean``, ``cov``, ``nis``, ``rows``, ``fused``,
    ``rejected``, ``gated``, ``ess``, ``resamples`` and ``words`` (the stream's state).
    """

    def __init__(self, filter_params: np.ndarray, images: np.ndarray, words: np.ndarray) -> None:
        fp = np.asarray(filter_params)[()]
        self.fp = fp
        self.n = int(fp["particles"])
        if self.n < 1:
            raise ValueError(f"filter_params.particles must be >= 1, got {self.n}")
        self.images = np.stack([images[k] for k in ("x1", "y1", "x2", "y2")], axis=-1)
        self.words = np.array(words, dtype=np.uint64).copy()
        if not self.words.any():
            self.words[0] = 1
        self.Q0 = np.array(fp["process_cov"])  # of the fixed sub-step fp["dt"]
        self.Q, self.dt = self.Q0, float(fp["dt"])  # this step's (models.step_substep)
        self.last_time = 0.0  # s: the last packet's time (0 at a reset)
        self.M = np.array(fp["wheel_matrix"])  # eq. 23
        self.E = np.array(fp["encoder_matrix"])  # eq. 30
        self.resamples = 0
        self.ess = float(self.n)

    # -- the stream --------------------------------------------------------------------
    def normals(self, shape: tuple[int, ...]) -> np.ndarray:
        """Standard normals from the stream, filled in C order (pf.c's draw order)."""
        out = np.empty(int(np.prod(shape)))
        fill_normals(self.words, 0, out, 0, out.shape[0])
        return out.reshape(shape)

    def uniform(self) -> float:
        """One uniform in [0, 1) from the stream (the top 53 bits of a draw)."""
        r = next_outputs(self.words, 0, 1)[0]
        return float(int(r) >> 11) * (1.0 / 9007199254740992.0)

    # -- reset and step ----------------------------------------------------------------
    def reset(self, mean: np.ndarray, cov: np.ndarray) -> None:
        """Draw the particles from N(mean, cov) (``x = mean + L n``, particle by particle),
        equal weights; the estimate is their sample mean and covariance. ``ValueError``
        when ``cov`` (6 x 6) is not positive semidefinite."""
        L = psd_cholesky(np.asarray(cov, dtype=np.float64))
        if L is None:
            raise ValueError(f"cov must be a positive semidefinite 6 x 6 matrix, got {cov!r}")
        self.x = np.asarray(mean, dtype=np.float64) + self.normals((self.n, 6)) @ L.T
        self.logw = np.full(self.n, -math.log(self.n))
        self.mean, self.cov = self.moments(6, float(mean[2]))
        self.ess, self.resamples = float(self.n), 0
        self.nis, self.rows, self.fused, self.rejected, self.gated = 0.0, 0, 0, 0, 0
        self.last_time = 0.0

    def step(self, packet: np.void) -> None:
        """One filter step from ``packet`` (a ``ftc_packet`` record), predicted over the
        packet's own time step (:func:`~ftc_gym.estimation.models.step_substep`)."""
        fp = self.fp
        now, dt0 = float(packet["time"]), float(fp["dt"])
        k = int(fp["substeps"])
        self.dt = models.step_substep(dt0, k, self.last_time, now, bool(fp["packet_time"]))
        self.Q = models.scaled_process_covariance(self.Q0, self.dt / dt0)
        self.last_time = now
        anchor = float(self.mean[2])
        z, mask, image = self.measurement(packet)
        nis_enc, weighted = self.predict(np.asarray(packet["wheels"], dtype=np.float64), z, mask)
        nis_cam, self.gated, dv = 0.0, 0, 0.0
        if image >= 0:
            image, dv, nis_cam = self.camera_check(image, z, anchor)
        weighted = weighted or image >= 0
        if weighted:  # else the weights stay as they are, normalised
            self.ess = self.fuse_camera(z, dv, anchor) if image >= 0 else self.normalise()
        self.mean, self.cov = self.moments(6, anchor)
        if weighted and self.ess < fp["resample_fraction"] * self.n:
            self.resample(self.mean, self.cov)
        uses_encoders = fp["mode"] not in (MODEL, ODOMETRY)
        self.rows = (int(mask[3:].sum()) if uses_encoders else 0) + (3 if image >= 0 else 0)
        self.fused = int(image >= 0 and self.rows > 3)
        self.nis = nis_cam + nis_enc

    def measurement(self, packet: np.void) -> tuple[np.ndarray, np.ndarray, int]:
        """z of eq. 21, the row mask and the fused image (filter_model.h's
        ``assemble_measurement``); dropped rows of z are 0. Sets ``rejected``."""
        fp = self.fp
        fuses_camera = fp["mode"] == MODEL_ODOMETRY_CAMERA
        gating, x = "true", self.mean
        if fp["gate_predicted"]:  # an image in view of the estimate's prediction
            gating, x = "predicted", self.predicted_mean(packet)
        image = models.camera_image(packet, fuses_camera, gating, x, self.images, fp["half_fov"])
        z, mask, image, self.rejected = models.measurement(
            packet, image, bool(fp["readings_float32"])
        )
        z[~mask] = 0.0
        return z, mask, image

    def predicted_mean(self, packet: np.void) -> np.ndarray:
        """The estimate moved by f of eq. 25 over the packet's ``substeps`` sub-steps with
        its wheel speeds (no noise): the pose ``camera_gating="predicted"`` looks from."""
        xp = self.mean.copy()
        for _ in range(int(self.fp["substeps"])):
            xp = self.motion(xp[None], self.M @ packet["wheels"])[0]
        return xp

    def motion(self, x: np.ndarray, bv: np.ndarray) -> np.ndarray:
        """f of eq. 25 over the step's sub-step ``dt`` for each row of ``x``: the pose moves
        with the previous body velocity (eq. 22), the velocity becomes ``bv = M u`` (eq. 24)."""
        dt = self.dt
        out = x.copy()
        c, s = np.cos(x[:, 2]), np.sin(x[:, 2])
        out[:, 0] += dt * (x[:, 3] * c - x[:, 4] * s)
        out[:, 1] += dt * (x[:, 3] * s + x[:, 4] * c)
        out[:, 2] += dt * x[:, 5]
        out[:, 3:] = bv
        return out

    def predict(self, u: np.ndarray, z: np.ndarray, mask: np.ndarray) -> tuple[float, bool]:
        """Move every particle (step 1 of the module); returns the encoder rows' NIS and
        whether the weights changed (the optimal proposal with a coupled Q)."""
        L = psd_cholesky(self.Q)
        if L is None:
            raise ValueError("filter_params.process_cov is not positive semidefinite")
        bv = self.M @ u
        c, G, P, prop = self.proposal(L, bv, z, mask)
        k = int(self.fp["substeps"])
        n = self.normals((self.n, k, 6))
        for s in range(k):
            self.x = self.motion(self.x, bv)
            self.x[:, :3] += n[:, s, :3] @ L[:3, :3].T
            t = n[:, s, :3] @ L[3:, :3].T  # velocity noise the pose noise brings (Q_vp)
            if s + 1 < k:
                self.x[:, 3:] += t + n[:, s, 3:] @ L[3:, 3:].T
            else:
                self.x[:, 3:] = c + t @ G.T + n[:, s, 3:] @ P.T
        if prop is None:
            return 0.0, False
        Em, Sl, r0 = prop
        coupled = bool(L[3:, :3].any())
        if coupled:  # p(z | M u + t) differs between particles
            r = r0 - t @ Em.T
            w = np.linalg.solve(Sl, r.T).T
            self.logw -= 0.5 * (w * w).sum(axis=1)
        S = Em @ self.Q[3:, 3:] @ Em.T + np.diag(self.encoder_variances(z, mask))
        return float(r0 @ np.linalg.solve(S, r0)), coupled

    def encoder_variances(self, z: np.ndarray, mask: np.ndarray) -> np.ndarray:
        """R's encoder rows of eq. 32 over the used rows: slope E_i^2 + floor."""
        ze = z[3:][mask[3:]]
        return self.fp["encoder_slope"] * ze * ze + self.fp["encoder_floor"]

    def proposal(
        self, L: np.ndarray, bv: np.ndarray, z: np.ndarray, mask: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, tuple | None]:
        """The last sub-step's velocity ``v = c + G t + P n`` (t: the velocity noise of
        Q's cross terms; pf.c's ``pf_velocity``), and for the optimal proposal (Em, the
        Cholesky factor of S, z - Em M u) of the used encoder rows, else None."""
        fp, rows = self.fp, mask[3:]
        rv = self.encoder_variances(z, mask)
        if fp["mode"] == ODOMETRY and rows.all():
            einv = np.array(fp["encoder_inverse"])
            return einv @ z[3:], np.zeros((3, 3)), einv * np.sqrt(rv), None
        if fp["mode"] in (MODEL, ODOMETRY) or not rows.any():
            return bv, np.eye(3), L[3:, 3:], None
        Em = self.E[rows]
        Qc = L[3:, 3:] @ L[3:, 3:].T if L[3:, :3].any() else self.Q[3:, 3:]
        S = Em @ Qc @ Em.T + np.diag(rv)
        K = np.linalg.solve(S, Em @ Qc).T  # K = Qc Em^T S^-1
        r0 = z[3:][rows] - Em @ bv
        G = np.eye(3) - K @ Em
        J = G @ Qc @ G.T + K @ np.diag(rv) @ K.T  # Joseph form
        P = psd_cholesky(J)
        assert P is not None, "the proposal's covariance is positive semidefinite"
        return bv + K @ r0, G, P, (Em, np.linalg.cholesky(S), r0)

    def camera_check(self, image: int, z: np.ndarray, anchor: float) -> tuple[int, float, float]:
        """The fix's R (d from the predicted cloud's weighted mean, eq. 32) and NIS against
        the cloud; with the gate, ``(-1, dv, 0)`` (``gated`` 1) when it fails."""
        fp = self.fp
        m, P = self.moments(3, anchor)
        d = models.camera_distance(m, self.images, image)
        dv = fp["camera_slope"] * d * d + fp["camera_floor"]
        y = z[:3] - m[:3]
        if fp["wrap_innovation"]:
            y[2] = wrap_angle(y[2])
        nis = float(y @ np.linalg.solve(P[:3, :3] + dv * np.eye(3), y))
        if fp["gate"] and not nis <= fp["gate_threshold"][3]:
            self.gated = 1
            return -1, dv, 0.0
        return image, dv, nis

    def moments(self, dims: int, anchor: float) -> tuple[np.ndarray, np.ndarray]:
        """The weighted mean and covariance of the first ``dims`` components (6 x 6, the
        rest zero), from the differences ``d`` to particle 0 (heading wrapped): the
        heading's mean circular (atan2 of the weighted sine and cosine sums of ``d``),
        within pi of ``anchor``; the weighted sample covariance about the mean."""
        w = np.exp(self.logw)
        ref = self.x[0, :dims].copy()
        d = self.x[:, :dims] - ref
        d[:, 2] = wrap_angle_array(d[:, 2])
        sw = float(w.sum())
        mu = (w @ d) / sw
        c = mu.copy()
        c[2] = math.atan2(float(w @ np.sin(d[:, 2])), float(w @ np.cos(d[:, 2])))
        mean = np.zeros(6)
        mean[:dims] = ref + c
        mean[2] = anchor + wrap_angle(mean[2] - anchor)
        cov = np.zeros((6, 6))
        dc = d - c
        cov[:dims, :dims] = (dc * w[:, None]).T @ dc / sw
        return mean, cov

    def normalise(self) -> float:
        """Normalise the log weights (log-sum-exp); returns the ESS 1 / sum w^2."""
        e = np.exp(self.logw - self.logw.max())
        s = float(e.sum())
        self.logw -= self.logw.max() + math.log(s)
        return s * s / float((e * e).sum())

    def camera_loglik(self, z: np.ndarray, dv: float) -> np.ndarray:
        """The camera rows' log likelihood of each particle (constants dropped):
        ``-|z - x_pose|^2 / (2 dv)``, the heading residual wrapped with ``wrap_innovation``."""
        y = z[:3] - self.x[:, :3]
        if self.fp["wrap_innovation"]:
            y[:, 2] = wrap_angle_array(y[:, 2])
        return -0.5 * (y * y).sum(axis=1) / dv

    def ess_without(self, loglik: np.ndarray, b: float) -> float:
        """The ESS of the weights ``exp(logw - b loglik)`` (b of the fix taken back)."""
        lw = self.logw - b * loglik
        e = np.exp(lw - lw.max())
        return float(e.sum()) ** 2 / float((e * e).sum())

    def fuse_camera(self, z: np.ndarray, dv: float, anchor: float) -> float:
        """Fuse the camera fix by progressive correction (step 3 of the module); returns
        the final ESS."""
        floor = self.fp["resample_fraction"] * self.n
        rest = 1.0  # the exponent of the likelihood not fused yet
        loglik = self.camera_loglik(z, dv)
        self.logw += rest * loglik
        ess = self.normalise()
        stage = 1
        staged = floor < self.n  # a floor of all the particles: no room for a stage
        while staged and stage < PC_STAGES and math.isfinite(ess) and ess < floor:
            lo, hi = -float(PC_OCTAVES), 0.0  # ESS(rest 2^lo) >= floor > ESS(rest 2^hi)
            if self.ess_without(loglik, rest - rest * 2.0**lo) < floor:
                break  # not even the smallest exponent: the rest at once (fused already)
            for _ in range(PC_BISECTIONS):
                mid = 0.5 * (lo + hi)
                if self.ess_without(loglik, rest - rest * 2.0**mid) >= floor:
                    lo = mid
                else:
                    hi = mid
            a = rest * 2.0**lo
            self.logw += -(rest - a) * loglik  # back to this stage's exponent a
            self.normalise()
            self.resample(*self.moments(6, anchor))
            rest -= a
            loglik = self.camera_loglik(z, dv)  # the particles moved
            self.logw += rest * loglik
            ess = self.normalise()
            stage += 1
        return ess

    def resample(self, m: np.ndarray, P: np.ndarray) -> None:
        """Systematic resampling in place (pf.c's order: a selected particle keeps its
        slot, its extra copies fill the unselected slots in order), then the regularised
        move with the weighted pose mean ``m`` and covariance ``P`` from before it, then
        roughening."""
        counts = systematic_counts(np.exp(self.logw), self.uniform())
        free = np.flatnonzero(counts == 0)
        extra = np.repeat(np.arange(self.n), np.maximum(counts - 1, 0))
        self.x[free] = self.x[extra]
        self.logw[:] = -math.log(self.n)
        self.resamples += 1
        self.regularise(m, P)
        k = float(self.fp["roughening"])
        if k > 0.0:
            sd = k * np.ptp(self.x, axis=0) * self.n ** (-1.0 / 6.0)
            self.x += sd * self.normals((self.n, 6))

    def regularise(self, m: np.ndarray, P: np.ndarray) -> None:
        """The shrunk kernel move of the states (step 4 of the module); nothing when P is
        not positive semidefinite."""
        A = P.copy()
        A[np.diag_indices(6)] *= 1.0 + 1e-9  # no pivot decided by rounding (pf.c)
        L = psd_cholesky(A)
        if L is None:
            return
        h = (4.0 / (self.n * 8.0)) ** (1.0 / 10.0)
        shrink = 1.0 - math.sqrt(1.0 - h * h)
        noise = self.normals((self.n, 6)) @ L.T
        d = self.x - m
        d[:, 2] = wrap_angle_array(d[:, 2])
        self.x += h * noise - shrink * d
