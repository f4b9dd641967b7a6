/* The particle filter for one robot, from its packet alone: the paper's model (f of eq.
 * 25 and its sub-stepped form, h of eq. 31, Q of eq. 26, R of eq. 32: filter_model.h, the
 * same as the EKF's) as a sequential importance resampling filter (Gordon, Salmond &
 * Smith 1993). ftc_gym/estimation/pf.py states the same filter in numpy, draw for draw
 * (tests/test_pf.py ties the two together). Every random number comes from the robot's
 * own xoshiro256++ stream s->rng (noise.h).
 *
 * Per step: each particle moves by f and takes process noise drawn from N(0, Q) at each
 * sub-step (eq. 24-26). The velocity of the last sub-step is what the encoders measure
 * (h eq. 31: E v, R eq. 32), and its prediction M u + noise does not depend on the
 * particle; so it is drawn from the optimal proposal p(v | M u, z_enc) (Doucet, Godsill &
 * Andrieu 2000), a Gaussian in closed form, whose weight factor p(z_enc | M u) is the same
 * for every particle: the encoders cause no weight degeneracy. The camera rows weight the
 * particles by their likelihood, in stages when one would leave the effective sample
 * size below fp->resample_fraction of the particles (progressive correction, fuse_camera):
 * a fix far more precise than the cloud otherwise puts its weight on one particle and the
 * cloud collapses. Systematic resampling (Kitagawa 1996) when the effective sample size
 * falls below that fraction, each resampling followed by the regularised move with kernel
 * shrinkage (regularise: the copies spread apart, the cloud's mean and covariance
 * kept), then roughening (Gordon et al. 1993) when fp->roughening > 0. Built with
 * -ffp-contract=off like the EKF. */
#include <math.h>
#include <string.h>

#include "core.h"
#include "filter_model.h"
#include "kernels.h"
#include "noise.h"

enum {
    FTC_PF_STAGES = 16,    /* progressive correction: at most this many stages per fix */
    FTC_PF_OCTAVES = 20,   /* a stage's exponent: at least 2^-20 of what is left */
    FTC_PF_BISECTIONS = 8, /* halvings of the exponent's octave range */
};

/* --- small dense algebra ------------------------------------------------------------ */

/* L (n x n, row stride n, lower) with A = L L^T for a symmetric positive SEMIdefinite A
 * (row stride lda; its lower triangle is read). A pivot at most 1e-12 of its diagonal
 * entry (zero included: a zero or singular covariance) gives a zero column: no variance
 * in that direction. Returns 0 (L unusable) when A is not positive semidefinite: a
 * negative or non-finite diagonal, a pivot below -1e-9 of its diagonal entry, or an
 * off-diagonal entry left over in a zero column. */
static int psd_cholesky(int n, const double *A, int lda, double *L) {
    for (int j = 0; j < n; j++) {
        const double ajj = A[j * lda + j];
        if (!(ajj >= 0.0) || !isfinite(ajj)) return 0;
        double d = ajj;
        for (int m = 0; m < j; m++) d -= L[j * n + m] * L[j * n + m];
        if (d < -1e-9 * ajj) return 0;
        const int zero = d <= 1e-12 * ajj;
        const double ljj = zero ? 0.0 : sqrt(d);
        L[j * n + j] = ljj;
        for (int i = j + 1; i < n; i++) {
            double acc = A[i * lda + j];
            for (int m = 0; m < j; m++) acc -= L[i * n + m] * L[j * n + m];
            if (zero && fabs(acc) > 1e-6 * sqrt(ajj * A[i * lda + i]) + 1e-300) return 0;
            L[i * n + j] = zero ? 0.0 : acc / ljj;
            L[j * n + i] = 0.0;
        }
    }
    return 1;
}

/* --- the velocity proposal of the last sub-step ------------------------------------- */

/* What the last sub-step's velocity is drawn from, the same for every particle: with t
 * the velocity noise the pose noise brings in (Q's pose/velocity cross terms; zero for eq.
 * 26's diagonal Q), v = c + G t + P n, n three standard normals. The prior: c = M u,
 * G = I, P = chol(Q_vv). The optimal proposal given k encoder rows z (E's rows Em, R's
 * Rm): with Qc = Q_vv - Q_vp Q_pp^-1 Q_pv (the velocity noise given the pose noise),
 * S = Em Qc Em^T + Rm, K = Qc Em^T S^-1: c = M u + K (z - Em M u), G = I - K Em,
 * P = chol(G Qc G^T + K Rm K^T) (Joseph form). Odometry: c = E^-1 z, G = 0,
 * P = E^-1 chol(R_enc) (the uninformative prior's limit, as the EKF's odometry mode). */
typedef struct pf_velocity {
    double c[N3], G[N3][N3], P[N3][N3];
    int coupled;        /* 1: Q has pose/velocity cross terms (t is not zero) */
    int k;              /* the encoder rows of the optimal proposal (0: none) */
    double Em[N3][N3];  /* their rows of E, compacted */
    double r0[N3];      /* z - Em M u */
    double Sl[N3 * N3]; /* the Cholesky factor of S (k x k) */
} pf_velocity;

/* The optimal proposal of v (pf_velocity) from the k encoder rows z (compacted) with
 * their variances rv, the prior mean bv = M u and Qc; returns 0 when S is not positive
 * definite. *nis: r0^T S^-1 r0 (the encoder rows' NIS when Qc = Q_vv). */
static int optimal_proposal(pf_velocity *pv, const double z[N3], const double rv[N3],
                            const double bv[N3], const double Qc[N3][N3], double *nis) {
    const int k = pv->k;
    double qe[N3][N3], S[N3 * N3] = {0}, X[N3 * N3], w[N3];
    for (int a = 0; a < k; a++) {
        double acc = 0.0;
        for (int j = 0; j < N3; j++) acc += pv->Em[a][j] * bv[j];
        pv->r0[a] = z[a] - acc;
        w[a] = pv->r0[a];
        for (int j = 0; j < N3; j++) { /* qe = Qc Em^T (3 x k), X = Em Qc (k x 3) */
            double q = 0.0;
            for (int m = 0; m < N3; m++) q += Qc[j][m] * pv->Em[a][m];
            qe[j][a] = q;
            X[a * N3 + j] = q;
        }
    }
    for (int a = 0; a < k; a++)
        for (int b = 0; b < k; b++) {
            double acc = a == b ? rv[a] : 0.0;
            for (int j = 0; j < N3; j++) acc += pv->Em[a][j] * qe[j][b];
            S[a * k + b] = acc;
        }
    int ok = 1;
    ftc_chol_solve_q(1, k, (double *const[]){S}, N3, (double *const[]){X}, &ok);
    if (!ok) return 0;
    memcpy(pv->Sl, S, sizeof(S));
    double q = 0.0; /* NIS: w = L^-1 r0 by a forward solve, q = |w|^2 */
    for (int a = 0; a < k; a++) {
        for (int m = 0; m < a; m++) w[a] -= S[a * k + m] * w[m];
        w[a] /= S[a * k + a];
        q += w[a] * w[a];
    }
    *nis = q;
    double J[N3][N3]; /* J = G Qc G^T + K Rm K^T, K = X^T */
    for (int i = 0; i < N3; i++) {
        double acc = bv[i];
        for (int a = 0; a < k; a++) acc += X[a * N3 + i] * pv->r0[a];
        pv->c[i] = acc;
        for (int j = 0; j < N3; j++) {
            double g = i == j ? 1.0 : 0.0;
            for (int a = 0; a < k; a++) g -= X[a * N3 + i] * pv->Em[a][j];
            pv->G[i][j] = g;
        }
    }
    for (int i = 0; i < N3; i++)
        for (int j = 0; j < N3; j++) {
            double acc = 0.0;
            for (int m = 0; m < N3; m++)
                for (int l = 0; l < N3; l++) acc += pv->G[i][m] * Qc[m][l] * pv->G[j][l];
            for (int a = 0; a < k; a++) acc += X[a * N3 + i] * rv[a] * X[a * N3 + j];
            J[i][j] = acc;
        }
    return psd_cholesky(N3, &J[0][0], N3, &pv->P[0][0]);
}

/* The prior proposal (c = M u, G = I, P = chol(Q_vv) = L's velocity block). */
static void prior_proposal(pf_velocity *pv, const double bv[N3], const double L[N6][N6]) {
    for (int i = 0; i < N3; i++) {
        pv->c[i] = bv[i];
        for (int j = 0; j < N3; j++) {
            pv->G[i][j] = i == j ? 1.0 : 0.0;
            pv->P[i][j] = L[3 + i][3 + j];
        }
    }
}

/* Odometry mode with all three encoder readings z (R's variances rv): v = E^-1 z plus
 * E^-1 chol(R_enc) n, independent of the prediction (G = 0). */
static void odometry_proposal(const ftc_filter_params *fp, pf_velocity *pv, const double z[N3],
                              const double rv[N3]) {
    const double (*einv)[3] = fp->encoder_inverse;
    for (int i = 0; i < N3; i++) {
        double acc = 0.0;
        for (int b = 0; b < N3; b++) acc += einv[i][b] * z[b];
        pv->c[i] = acc;
        for (int j = 0; j < N3; j++) {
            pv->G[i][j] = 0.0;
            pv->P[i][j] = einv[i][j] * sqrt(rv[j]);
        }
    }
}

/* The step's velocity proposal from the mode and the encoder rows where mask (z, R of eq.
 * 32); *nis_enc: the encoder rows' NIS against the prediction M u with Q_vv (as the EKF's,
 * whose predicted P_vv is Q_vv), 0 without rows. Returns 0 when an S is not positive
 * definite. */
static int velocity_proposal(const ftc_filter_params *fp, const double L[N6][N6],
                             const double z[N6], const int mask[N6], const double bv[N3],
                             pf_velocity *pv, double *nis_enc) {
    double rv[N3], zm[N3], Qc[N3][N3], Qv[N3][N3];
    int k = 0;
    pv->coupled = 0;
    for (int i = 0; i < N3; i++)
        for (int j = 0; j < N3; j++) {
            pv->coupled |= L[3 + i][j] != 0.0;
            Qv[i][j] = fp->process_cov[3 + i][3 + j];
            double acc = 0.0; /* Qc = L_vv L_vv^T */
            for (int m = 0; m < N3; m++) acc += L[3 + i][3 + m] * L[3 + j][3 + m];
            Qc[i][j] = acc;
        }
    for (int i = 0; i < N3; i++) {
        if (!mask[3 + i]) continue;
        rv[k] = fp->encoder_slope * z[3 + i] * z[3 + i] + fp->encoder_floor; /* eq. 32 */
        zm[k] = z[3 + i];
        for (int j = 0; j < N3; j++) pv->Em[k][j] = fp->encoder_matrix[i][j];
        k++;
    }
    pv->k = 0;
    *nis_enc = 0.0;
    if (fp->mode == FTC_MODE_ODOMETRY && k == N3) {
        odometry_proposal(fp, pv, zm, rv);
        return 1;
    }
    if (fp->mode == FTC_MODE_MODEL || fp->mode == FTC_MODE_ODOMETRY || k == 0) {
        prior_proposal(pv, bv, L);
        return 1;
    }
    pv->k = k;
    if (pv->coupled) { /* the NIS against the marginal prior Q_vv first */
        if (!optimal_proposal(pv, zm, rv, bv, (const double(*)[N3])Qv, nis_enc)) return 0;
        double unused;
        return optimal_proposal(pv, zm, rv, bv, (const double(*)[N3])Qc, &unused);
    }
    return optimal_proposal(pv, zm, rv, bv, (const double(*)[N3])Qv, nis_enc);
}

/* --- propagation -------------------------------------------------------------------- */

/* Particle x over one filter step: fp->substeps sub-steps of f (eq. 25, predict_state),
 * each followed by process noise L n (n six standard normals: the pose's three, then the
 * velocity's), the last sub-step's velocity drawn from pv instead. Returns the log weight
 * factor of the optimal proposal with a coupled Q (-1/2 r^T S^-1 r, r = z - Em (M u + t)),
 * else 0 (the factor is the same for every particle). */
static double propagate(const ftc_filter_params *fp, const double L[N6][N6],
                        const pf_velocity *pv, const double u[FTC_WHEELS], double x[N6],
                        ftc_stream_state *st) {
    double lw = 0.0;
    for (int64_t s = 0; s < fp->substeps; s++) {
        double n[N6], t[N3];
        predict_state(x, u, fp->wheel_matrix, fp->dt);
        for (int j = 0; j < N6; j++) n[j] = ftc_normal(st);
        for (int i = 0; i < N3; i++) {
            double wp = 0.0, tv = 0.0;
            for (int j = 0; j <= i; j++) wp += L[i][j] * n[j];
            for (int j = 0; j < N3; j++) tv += L[3 + i][j] * n[j];
            x[i] += wp;
            t[i] = tv;
        }
        if (s + 1 < fp->substeps) {
            for (int i = 0; i < N3; i++) {
                double acc = t[i];
                for (int j = 0; j <= i; j++) acc += L[3 + i][3 + j] * n[3 + j];
                x[3 + i] += acc;
            }
            continue;
        }
        for (int i = 0; i < N3; i++) {
            double acc = pv->c[i];
            for (int j = 0; j < N3; j++) acc += pv->G[i][j] * t[j] + pv->P[i][j] * n[3 + j];
            x[3 + i] = acc;
        }
        if (pv->coupled && pv->k > 0) {
            const int k = pv->k;
            double w[N3];
            for (int a = 0; a < k; a++) {
                double acc = pv->r0[a];
                for (int j = 0; j < N3; j++) acc -= pv->Em[a][j] * t[j];
                for (int m = 0; m < a; m++) acc -= pv->Sl[a * k + m] * w[m];
                w[a] = acc / pv->Sl[a * k + a];
                lw -= 0.5 * w[a] * w[a];
            }
        }
    }
    return lw;
}

/* --- weights, moments, resampling --------------------------------------------------- */

/* The weighted mean and covariance of the particles' first dims components (3: the pose,
 * 6: the state), weights exp(logw), in one pass: the sums of w, w d and w d d^T with d the
 * difference from particle 0 (inside the cloud: no cancellation), heading differences
 * wrapped. The heading's mean is circular (particle 0's heading plus atan2 of the
 * weighted sine and cosine sums of d), taken within pi of anchor (the previous estimate's
 * heading) so that it stays continuous like the EKF's. The covariance is the weighted
 * sample covariance sum w (d - c)(d - c)^T / sum w about the mean's offset c (no
 * small-sample factor). */
static void cloud_moments(const ftc_particle *pts, int64_t n, int dims, double anchor,
                          double mean[N6], double cov[N6][N6]) {
    double ref[N6], sd[N6] = {0}, sdd[N6][N6] = {{0}}, sw = 0.0, sn = 0.0, cs = 0.0;
    memcpy(ref, pts[0].x, sizeof(ref));
    for (int64_t p = 0; p < n; p++) {
        const double w = exp(pts[p].logw);
        double d[N6];
        for (int j = 0; j < dims; j++) d[j] = pts[p].x[j] - ref[j];
        d[FTC_THETA] = ftc_wrap(d[FTC_THETA]);
        sw += w;
        sn += w * sin(d[FTC_THETA]);
        cs += w * cos(d[FTC_THETA]);
        for (int i = 0; i < dims; i++) {
            sd[i] += w * d[i];
            for (int j = 0; j <= i; j++) sdd[i][j] += w * d[i] * d[j];
        }
    }
    double c[N6], mu[N6];
    for (int j = 0; j < dims; j++) c[j] = mu[j] = sd[j] / sw;
    c[FTC_THETA] = atan2(sn, cs);
    for (int j = 0; j < dims; j++) mean[j] = ref[j] + c[j];
    mean[FTC_THETA] = anchor + ftc_wrap(mean[FTC_THETA] - anchor);
    for (int i = 0; i < dims; i++)
        for (int j = 0; j <= i; j++)
            cov[i][j] = cov[j][i] = sdd[i][j] / sw - c[i] * mu[j] - mu[i] * c[j] + c[i] * c[j];
}

/* Normalise the log weights by log-sum-exp; returns the ESS 1 / sum w^2 (Kong, Liu &
 * Wong 1994), or NaN when the weights are not finite or all -inf. */
static double normalise(ftc_particle *pts, int64_t n) {
    double mx = -INFINITY;
    for (int64_t p = 0; p < n; p++) mx = ftc_max(mx, pts[p].logw);
    if (!isfinite(mx)) return NAN;
    double s = 0.0, s2 = 0.0;
    for (int64_t p = 0; p < n; p++) {
        const double e = exp(pts[p].logw - mx);
        s += e;
        s2 += e * e;
    }
    const double lse = mx + log(s);
    for (int64_t p = 0; p < n; p++) pts[p].logw -= lse;
    const double ess = s * s / s2;
    return isfinite(ess) ? ess : NAN;
}

/* Systematic resampling (Kitagawa 1996), in place: one uniform u from the stream, the
 * positions (u + j) W / n (W: the weights' sum, in particle order), particle p copied as
 * many times as positions fall in its share of the cumulative sum. Each selected particle
 * keeps its slot; its extra copies fill the slots of the unselected ones, in order. The
 * copy counts are kept in logw meanwhile; every logw ends at -log n. */
static void resample(ftc_particle *pts, int64_t n, ftc_stream_state *st) {
    const double u = ftc_unit(ftc_next(st));
    double total = 0.0, c = 0.0;
    for (int64_t p = 0; p < n; p++) total += exp(pts[p].logw);
    int64_t j = 0, last = 0;
    for (int64_t p = 0; p < n; p++) {
        const double w = exp(pts[p].logw);
        c += w;
        if (w > 0.0) last = p;
        int64_t count = 0;
        while (j < n && (u + (double)j) * total / (double)n < c) {
            count++;
            j++;
        }
        pts[p].logw = (double)count;
    }
    pts[last].logw += (double)(n - j); /* rounding: positions past the last sum */
    int64_t free_slot = 0;
    for (int64_t p = 0; p < n; p++)
        for (; pts[p].logw > 1.0; pts[p].logw -= 1.0) {
            while (pts[free_slot].logw != 0.0) free_slot++;
            memcpy(pts[free_slot].x, pts[p].x, sizeof(pts[p].x));
            pts[free_slot].logw = 1.0;
        }
    const double lw = -log((double)n);
    for (int64_t p = 0; p < n; p++) pts[p].logw = lw;
}

/* Roughening (Gordon, Salmond & Smith 1993, sec. 4): each component j of each particle
 * jittered by K E_j n^(-1/6) times a standard normal, E_j the particles' range (max -
 * min) in that component, K = fp->roughening; particle by particle, components in order. */
static void roughen(const ftc_filter_params *fp, ftc_particle *pts, int64_t n,
                    ftc_stream_state *st) {
    double lo[N6], hi[N6], sd[N6];
    for (int j = 0; j < N6; j++) lo[j] = hi[j] = pts[0].x[j];
    for (int64_t p = 1; p < n; p++)
        for (int j = 0; j < N6; j++) {
            lo[j] = ftc_min(lo[j], pts[p].x[j]);
            hi[j] = ftc_max(hi[j], pts[p].x[j]);
        }
    const double scale = fp->roughening * pow((double)n, -1.0 / N6);
    for (int j = 0; j < N6; j++) sd[j] = scale * (hi[j] - lo[j]);
    for (int64_t p = 0; p < n; p++)
        for (int j = 0; j < N6; j++) pts[p].x[j] += sd[j] * ftc_normal(st);
}

/* The post-RPF move (Musso, Oudjane & Le Gland 2001) with kernel shrinkage (Liu & West
 * 2001), after a resampling: each particle's state x moved to x - (1 - a) (x - m) + h L n,
 * m and L L^T = P the cloud's weighted mean and covariance before the resampling (the
 * heading difference wrapped), n six standard normals, particle by particle;
 * h = (4 / (n (d + 2)))^(1 / (d + 4)), d = 6, the optimal bandwidth of a Gaussian kernel,
 * and a = sqrt(1 - h^2), so that the cloud keeps m and P (a^2 P + h^2 P = P) while its
 * copies spread apart (the velocity too: the stages of fuse_camera resample within a
 * step, and copies alone would leave P singular). L is the Cholesky factor of P with
 * 1e-9 of its diagonal added: a cloud of few distinct particles has a singular P, whose
 * factor's zero pivots would be decided by rounding. Nothing when P is not positive
 * semidefinite. */
static void regularise(const double m[N6], const double P[N6][N6], ftc_particle *pts,
                       int64_t n, ftc_stream_state *st) {
    double A[N6][N6], L[N6][N6]; /* A: P with 1e-9 of its diagonal added */
    memcpy(A, P, sizeof(A));
    for (int i = 0; i < N6; i++) A[i][i] *= 1.0 + 1e-9;
    if (!psd_cholesky(N6, &A[0][0], N6, &L[0][0])) return;
    const double h = pow(4.0 / ((double)n * (N6 + 2.0)), 1.0 / (N6 + 4.0));
    const double shrink = 1.0 - sqrt(1.0 - h * h);
    for (int64_t p = 0; p < n; p++) {
        double e[N6];
        for (int j = 0; j < N6; j++) e[j] = ftc_normal(st);
        for (int i = 0; i < N6; i++) {
            double acc = 0.0;
            for (int j = 0; j <= i; j++) acc += L[i][j] * e[j];
            const double d = pts[p].x[i] - m[i];
            pts[p].x[i] += h * acc - shrink * (i == FTC_THETA ? ftc_wrap(d) : d);
        }
    }
}

/* --- the filter ---------------------------------------------------------------------- */

/* A stream's words, its one forbidden all-zero state made first word 1 (as ftc_start). */
static ftc_stream_state load_stream(ftc_pf_state *s) {
    if ((s->rng[0] | s->rng[1] | s->rng[2] | s->rng[3]) == 0) s->rng[0] = 1;
    return ftc_stream_load(s->rng);
}

void ftc_pf_reset(const ftc_filter_params *fp, ftc_ekf *f, const double mean[FTC_STATE_DIM],
                  const double *cov, ftc_particle *pts, ftc_pf_state *s) {
    const int64_t n = fp->particles;
    double L[N6][N6];
    memset(f, 0, sizeof(*f));
    s->ess = (double)n;
    s->resamples = 0;
    if (n < 1 || !psd_cholesky(N6, cov, N6, &L[0][0])) { /* bad input: the start as given */
        f->bad = 1;
        for (int i = 0; i < N6; i++) {
            f->mean[i] = mean[i];
            for (int j = 0; j < N6; j++) f->cov[i][j] = cov[i * N6 + j];
        }
        for (int64_t p = 0; p < n; p++) memcpy(pts[p].x, mean, sizeof(pts[p].x));
        return;
    }
    ftc_stream_state st = load_stream(s);
    const double lw = -log((double)n);
    for (int64_t p = 0; p < n; p++) { /* x = mean + L z */
        double z[N6];
        for (int j = 0; j < N6; j++) z[j] = ftc_normal(&st);
        for (int i = 0; i < N6; i++) {
            double acc = mean[i];
            for (int j = 0; j <= i; j++) acc += L[i][j] * z[j];
            pts[p].x[i] = acc;
        }
        pts[p].logw = lw;
    }
    ftc_stream_store(s->rng, st);
    cloud_moments(pts, n, N6, mean[FTC_THETA], f->mean, f->cov);
}

/* The camera fix of image (>= 0) in z: its NIS against the predicted cloud (y = z - the
 * weighted pose mean, heading wrapped with wrap_innovation; S = the cloud's weighted pose
 * covariance + R's camera rows, d from the weighted mean: eq. 32), the gate
 * (camera_gate_passes: f->gated 1 and image -1 when it fails) and *dv, R's camera
 * variance. Returns image, or -1. */
static int64_t camera_check(const ftc_filter_params *fp, const ftc_image *images,
                            int64_t image, const double z[N6], const ftc_particle *pts,
                            double anchor, const double sd[3], ftc_ekf *f, double dv[3],
                            double *nis) {
    double m[N6], P[N6][N6], y[N3], S[N3][N3];
    cloud_moments(pts, fp->particles, N3, anchor, m, P);
    camera_variances(fp, images, image, m, sd, dv);
    for (int i = 0; i < N3; i++) {
        const double r = z[i] - m[i];
        y[i] = (i == 2 && fp->wrap_innovation) ? ftc_wrap(r) : r;
        for (int j = 0; j < N3; j++) S[i][j] = P[i][j] + (i == j ? dv[i] : 0.0);
    }
    const int pass = camera_gate_passes(fp, y, (const double(*)[N3])S, nis);
    if (!fp->gate || pass) return image;
    f->gated = 1;
    *nis = 0.0;
    return -1;
}

/* The camera rows' log likelihood of the pose x (constants dropped): -sum y_i^2 / (2
 * dv_i), y = z - x with the heading residual wrapped (wrap_innovation); with the three
 * variances equal (eq. 32's camera), -|y|^2 / (2 dv). */
static double camera_loglik(const ftc_filter_params *fp, const double z[N6], const double dv[3],
                            const double x[N6]) {
    double q = 0.0, qw = 0.0;
    for (int i = 0; i < N3; i++) {
        const double r = z[i] - x[i];
        const double y = (i == 2 && fp->wrap_innovation) ? ftc_wrap(r) : r;
        q += y * y;
        qw += y * y / dv[i];
    }
    return (dv[0] == dv[1] && dv[1] == dv[2]) ? -0.5 * q / dv[0] : -0.5 * qw;
}

/* a times the camera log likelihood added to each particle's logw. */
static void weigh_camera(const ftc_filter_params *fp, const double z[N6], const double *dv, double a,
                         ftc_particle *pts) {
    for (int64_t p = 0; p < fp->particles; p++)
        pts[p].logw += a * camera_loglik(fp, z, dv, pts[p].x);
}

/* The ESS 1 / sum w^2 of the weights w ~ exp(logw - b l), l the camera log likelihood. */
static double ess_without(const ftc_filter_params *fp, const double z[N6], const double *dv, double b,
                          const ftc_particle *pts) {
    double mx = -INFINITY, s = 0.0, s2 = 0.0;
    for (int64_t p = 0; p < fp->particles; p++)
        mx = ftc_max(mx, pts[p].logw - b * camera_loglik(fp, z, dv, pts[p].x));
    for (int64_t p = 0; p < fp->particles; p++) {
        const double e = exp(pts[p].logw - b * camera_loglik(fp, z, dv, pts[p].x) - mx);
        s += e;
        s2 += e * e;
    }
    return s * s / s2;
}

/* Resampling (resample) followed by the post-RPF move (regularise) with m and P, the
 * cloud's weighted mean and covariance before it, then roughening when
 * fp->roughening > 0. */
static void resample_move(const ftc_filter_params *fp, const double m[N6],
                          const double P[N6][N6], ftc_particle *pts, ftc_pf_state *s,
                          ftc_stream_state *st) {
    resample(pts, fp->particles, st);
    regularise(m, P, pts, fp->particles, st);
    if (fp->roughening > 0.0) roughen(fp, pts, fp->particles, st);
    s->resamples++;
}

/* Progressive correction (Oudjane & Musso 2000): the fix's likelihood L (camera_loglik)
 * fused as L^a_1 ... L^a_k, a_1 + ... + a_k = 1, so that a precise fix does not leave
 * its weight on a few particles. One stage (all of L at once) when the ESS stays at or
 * above the floor fp->resample_fraction * particles; else each stage takes a_j = r 2^e,
 * r what is left, e in [-FTC_PF_OCTAVES, 0] the largest (to FTC_PF_BISECTIONS halvings)
 * whose ESS stays at or above the floor, followed by resample_move, and the next stage
 * weighs the moved cloud. The FTC_PF_STAGES-th stage, or a stage whose smallest exponent
 * r 2^-FTC_PF_OCTAVES already falls below the floor, takes what is left; a floor of all
 * the particles (resample_fraction 1) fuses L at once. Returns the final ESS (normalise: NaN when the weights are not finite). */
static double fuse_camera(const ftc_filter_params *fp, const double z[N6], const double *dv,
                          double anchor, ftc_particle *pts, ftc_pf_state *s,
                          ftc_stream_state *st) {
    const int64_t n = fp->particles;
    const double floor = fp->resample_fraction * (double)n;
    double rest = 1.0; /* the exponent of L not fused yet */
    weigh_camera(fp, z, dv, rest, pts);
    double ess = normalise(pts, n);
    const int staged = floor < (double)n; /* a floor of all the particles: no room */
    for (int stage = 1; staged && stage < FTC_PF_STAGES && isfinite(ess) && ess < floor;
         stage++) {
        double lo = -(double)FTC_PF_OCTAVES, hi = 0.0; /* ESS(r 2^lo) >= floor > ESS(r 2^hi) */
        if (ess_without(fp, z, dv, rest - rest * pow(2.0, lo), pts) < floor) break;
        for (int b = 0; b < FTC_PF_BISECTIONS; b++) {
            const double mid = 0.5 * (lo + hi);
            if (ess_without(fp, z, dv, rest - rest * pow(2.0, mid), pts) >= floor) lo = mid;
            else hi = mid;
        }
        const double a = rest * pow(2.0, lo);
        weigh_camera(fp, z, dv, -(rest - a), pts); /* back to L^a of this stage */
        if (!isfinite(normalise(pts, n))) return NAN;
        double m[N6], P[N6][N6];
        cloud_moments(pts, n, N6, anchor, m, P);
        resample_move(fp, m, (const double(*)[N6])P, pts, s, st);
        rest -= a;
        weigh_camera(fp, z, dv, rest, pts);
        ess = normalise(pts, n);
    }
    return ess;
}

/* Predict every particle (propagate) with the step's velocity proposal; *weighted 1 when
 * the proposal's weight factor differs between particles (a coupled Q). Returns 0 when Q
 * is not positive semidefinite or an S of the proposal not positive definite. */
static int predict_particles(const ftc_filter_params *fp, const ftc_packet *pk,
                             const double z[N6], const int mask[N6], ftc_particle *pts,
                             ftc_stream_state *st, double *nis_enc, int *weighted) {
    double L[N6][N6], bv[N3];
    if (!psd_cholesky(N6, &fp->process_cov[0][0], N6, &L[0][0])) return 0;
    for (int i = 0; i < N3; i++) {
        double acc = 0.0;
        for (int j = 0; j < FTC_WHEELS; j++) acc += fp->wheel_matrix[i][j] * pk->wheels[j];
        bv[i] = acc; /* M u (eq. 24) */
    }
    pf_velocity pv;
    if (!velocity_proposal(fp, (const double(*)[N6])L, z, mask, bv, &pv, nis_enc)) return 0;
    *weighted = pv.coupled && pv.k > 0;
    for (int64_t p = 0; p < fp->particles; p++)
        pts[p].logw += propagate(fp, (const double(*)[N6])L, &pv, pk->wheels, pts[p].x, st);
    return 1;
}

void ftc_pf_step(const ftc_filter_params *fp, const ftc_image *images, const ftc_packet *pk,
                 ftc_ekf *f, ftc_particle *pts, ftc_pf_state *s) {
    const int64_t n = fp->particles;
    double z[N6], dv[3] = {0.0, 0.0, 0.0}, nis_cam = 0.0, nis_enc = 0.0;
    int mask[N6];
    int64_t rejected = 0;
    f->bad = 0;
    f->gated = 0;
    const double anchor = f->mean[FTC_THETA];
    double xp[N6]; /* the estimate's prediction f(x, u): camera_gating "predicted"'s pose */
    memcpy(xp, f->mean, sizeof(xp));
    predict_mean(fp, xp, pk->wheels);
    int64_t image = assemble_measurement(fp, images, pk, xp, z, mask, &rejected);
    for (int j = 0; j < N6; j++)
        if (!mask[j]) z[j] = 0.0; /* dropped rows: keep NaN out of all arithmetic */
    ftc_stream_state st = load_stream(s);
    int weighted = 0; /* 1: the weights changed (else they stay normalised as they are) */
    int ok = n >= 1 && predict_particles(fp, pk, z, mask, pts, &st, &nis_enc, &weighted);
    if (ok && image >= 0) image = camera_check(fp, images, image, z, pts, anchor, pk->camera_sd, f, dv, &nis_cam);
    weighted |= image >= 0;
    if (ok && weighted) {
        const double ess = image >= 0 ? fuse_camera(fp, z, dv, anchor, pts, s, &st)
                                      : normalise(pts, n);
        ok = isfinite(ess);
        if (ok) s->ess = ess;
    }
    if (ok) { /* the estimate from the weighted cloud, before a resampling */
        cloud_moments(pts, n, N6, anchor, f->mean, f->cov);
        if (weighted && s->ess < fp->resample_fraction * (double)n)
            resample_move(fp, f->mean, (const double(*)[N6])f->cov, pts, s, &st);
    }
    ftc_stream_store(s->rng, st);
    const int64_t enc = fp->mode == FTC_MODE_MODEL || fp->mode == FTC_MODE_ODOMETRY
                            ? 0
                            : mask[3] + mask[4] + mask[5];
    const int64_t rows = enc + (image >= 0 ? N3 : 0);
    f->nis = nis_cam + nis_enc;
    f->bad = !(ok && isfinite(f->nis));
    for (int j = 0; j < N6; j++) f->bad |= !isfinite(f->mean[j]);
    if (f->bad) return;
    memset(f->innovation, 0, sizeof(f->innovation));
    memset(f->innovation_cov, 0, sizeof(f->innovation_cov));
    f->rows = rows;
    f->fused = (image >= 0 && rows > 3) ? 1 : 0;
    f->rejected = rejected;
}
