/* The unscented Kalman filter for one robot, from its packet alone: the scaled unscented
 * transform and the additive-noise UKF of Wan & van der Merwe 2000 ("The unscented Kalman
 * filter for nonlinear estimation", sec. 3) and van der Merwe 2004 (PhD thesis,
 * "Sigma-point Kalman filters for probabilistic inference in dynamic state-space models",
 * ch. 3), with the paper's model as the EKF uses it (filter_model.h): f of eq. 25, h of
 * eq. 31, Q of eq. 26, R of eq. 32, the same localization modes
 * (ftc_gym.estimation.modes) and the same outputs in ftc_ekf. ftc_gym/estimation/ukf.py
 * states the same filter in numpy (tests/test_ukf.py ties the two together). No path, no
 * truth here.
 *
 * Sigma points (n = 6 states, lambda = alpha^2 (n + kappa) - n): X_0 = x, X_(1+k) = x + l_k,
 * X_(1+n+k) = x - l_k, l_k the k-th column of the lower Cholesky factor of (n + lambda) P;
 * weights Wm_0 = lambda / (n + lambda), Wc_0 = Wm_0 + 1 - alpha^2 + beta,
 * W_i = 1 / (2 (n + lambda)) for i >= 1. Means and covariances are taken from the
 * differences to the central point (D_i = Y_i - Y_0; the weights sum to one, so
 * mean = Y_0 + sum_i W_i D_i), the heading's as a circular mean (circular_offset), every
 * heading difference wrapped to (-pi, pi]. */
#include <math.h>
#include <string.h>

#include "core.h"
#include "filter_model.h"
#include "kernels.h"

enum { NSIG = 2 * N6 + 1, NB = N6 + 1 }; /* sigma points; NB: the row stride of [Pxz^T | y] */

/* The scaled sigma points' spread and weights. */
typedef struct ukf_weights {
    double spread;   /* n + lambda = alpha^2 (n + kappa): the factor of P whose root spreads */
    double wm0, wc0; /* the central point's weights of the mean and of the covariance */
    double wi;       /* every other point's weight, 1 / (2 (n + lambda)) */
} ukf_weights;

static ukf_weights sigma_weights(const ftc_filter_params *fp) {
    const double a2 = fp->ukf_alpha * fp->ukf_alpha;
    const double lambda = a2 * (N6 + fp->ukf_kappa) - N6;
    ukf_weights w;
    w.spread = N6 + lambda;
    w.wm0 = lambda / (N6 + lambda);
    w.wc0 = w.wm0 + (1.0 - a2 + fp->ukf_beta);
    w.wi = 0.5 / (N6 + lambda);
    return w;
}

/* The lower factor L of s P (L L^T = s P), column by column (Cholesky-Crout). A state
 * without variance (a zero pivot whose column is zero as well, as in P = 0 at a start
 * from the truth) gets a zero column: its sigma points do not spread. Returns 0 when s P
 * is not positive semi-definite so (a negative or NaN pivot, or a zero one over a
 * nonzero column). */
static int sigma_factor(const double P[N6][N6], double s, double L[N6][N6]) {
    memset(L, 0, sizeof(double) * N6 * N6);
    for (int j = 0; j < N6; j++) {
        double d = s * P[j][j];
        for (int m = 0; m < j; m++) d -= L[j][m] * L[j][m];
        if (!(d >= 0.0)) return 0;
        const double r = sqrt(d);
        L[j][j] = r;
        for (int i = j + 1; i < N6; i++) {
            double acc = s * P[i][j];
            for (int m = 0; m < j; m++) acc -= L[i][m] * L[j][m];
            if (r > 0.0)
                L[i][j] = acc / r;
            else if (acc != 0.0)
                return 0;
        }
    }
    return 1;
}

/* The 2n + 1 sigma points of mean x with the factor L of (n + lambda) P. The filter draws
 * them around x with its position at the origin, and adds the position back to the
 * moments: f of eq. 25 and h of eq. 31 move with a translation of the field frame (their
 * position and camera rows by it, the rest not at all), and drawn around a position of
 * ~100 in, points ~1e-5 in apart (alpha = 1e-3) would carry its rounding (~1e-14 in)
 * into their differences, which the weights W_i (~1e5) raise to ~1e-8 in per step. */
static void sigma_points(const double x[N6], const double L[N6][N6], double X[NSIG][N6]) {
    for (int j = 0; j < N6; j++) X[0][j] = x[j];
    for (int k = 0; k < N6; k++)
        for (int j = 0; j < N6; j++) {
            X[1 + k][j] = x[j] + L[j][k];
            X[1 + N6 + k][j] = x[j] - L[j][k];
        }
}

/* The circular mean of an angle row less its central point's angle theta_0, from the
 * wrapped differences D_i (rad, i >= 1; D_0 = 0): the angle of the weighted resultant
 * sum_i W_i e^(i D_i), atan2(W sum_i sin D_i, 1 - W sum_i (1 - cos D_i)) (the weights
 * sum to one; 1 - cos D as sin^2 D / (1 + cos D), without cancellation). The mean itself
 * is theta_0 plus it: as continuous as theta_0. With a negative Wm_0 (alpha^2 (n + kappa)
 * < n, the default) the resultant is no convex combination: its component along theta_0,
 * about 1 - var / 2 for a heading variance var (rad^2), reaches zero near var = 2, past
 * which atan2 would turn the mean by about pi. There the offset is `linear`, the weighted
 * arithmetic mean of the D_i. */
static double circular_offset(const double D[NSIG][N6], int row, const ukf_weights *w,
                              double linear) {
    double s = 0.0, omc = 0.0;
    for (int i = 1; i < NSIG; i++) {
        const double d = D[i][row];
        if (fabs(d) < 0x1p-10) {
            /* sin d and 1 - cos d by their series: the next terms are below 1e-22 of them,
             * so the same values to rounding, without libm's calls (with the default alpha
             * the points lie ~1e-5 rad apart) */
            const double d2 = d * d;
            s += d * (1.0 - d2 * (1.0 / 6.0) * (1.0 - d2 * (1.0 / 20.0)));
            omc += 0.5 * d2 * (1.0 - d2 * (1.0 / 12.0) * (1.0 - d2 * (1.0 / 30.0)));
            continue;
        }
        const double sn = sin(d);
        const double cs = cos(d);
        s += sn;
        omc += cs > 0.0 ? sn * sn / (1.0 + cs) : 1.0 - cs;
    }
    const double c = 1.0 - w->wi * omc;
    if (w->wm0 < 0.0 && !(c > 0.0)) return linear;
    return atan2(w->wi * s, c);
}

/* The unscented transform's moments of the images Y of the sigma points over their first
 * m rows (row `angle`, or -1, an angle in rad): mean = Y_0 + sum_i W_i D_i (circular on
 * the angle row), cov = sum_i Wc_i dev_i dev_i^T (upper triangle, mirrored) with the
 * deviations dev_i = Y_i - mean (the angle row wrapped), which `dev` receives. A row whose
 * images are all equal gets exactly its value as mean and zero deviations. */
static void unscented_moments(const double Y[NSIG][N6], int m, int angle,
                              const ukf_weights *w, double mean[N6], double cov[N6][N6],
                              double dev[NSIG][N6]) {
    double off[N6];
    for (int r = 0; r < m; r++) {
        double acc = 0.0;
        for (int i = 1; i < NSIG; i++) {
            const double d = Y[i][r] - Y[0][r];
            dev[i][r] = r == angle ? ftc_wrap(d) : d;
            acc += dev[i][r];
        }
        off[r] = w->wi * acc;
    }
    if (angle >= 0) off[angle] = circular_offset((const double(*)[N6])dev, angle, w, off[angle]);
    for (int r = 0; r < m; r++) {
        mean[r] = Y[0][r] + off[r];
        dev[0][r] = -off[r];
        for (int i = 1; i < NSIG; i++) {
            const double d = dev[i][r] - off[r];
            dev[i][r] = r == angle ? ftc_wrap(d) : d;
        }
    }
    double acc[N6][N6] = {{0.0}};
    for (int i = 1; i < NSIG; i++)
        for (int a = 0; a < m; a++)
            for (int b = a; b < m; b++) acc[a][b] += dev[i][a] * dev[i][b];
    for (int a = 0; a < m; a++)
        for (int b = a; b < m; b++) cov[a][b] = w->wc0 * dev[0][a] * dev[0][b] + w->wi * acc[a][b];
    for (int a = 0; a < m; a++)
        for (int b = 0; b < a; b++) cov[a][b] = cov[b][a];
}

/* The prediction (eq. 25, 26) over fp->substeps sub-steps of fp->dt (one: the paper's),
 * each: sigma points of (x, P), each moved by f over the sub-step (predict_state, the
 * step of predict_mean), their moments, plus Q of one sub-step. Drawing the sigma points
 * again after each sub-step adds Q once per sub-step and carries it through the later
 * sub-steps as the EKF's A P A^T + Q per sub-step does (on a linear f, exactly the same
 * P). After it every point's velocity is M u (eq. 24): the pose/velocity cross-covariance
 * is exactly zero. Returns 0 when a P is not positive semi-definite. */
static int ukf_predict(const ftc_filter_params *fp, const ukf_weights *w,
                       const double u[FTC_WHEELS], double x[N6], double P[N6][N6]) {
    double L[N6][N6], X[NSIG][N6], dev[NSIG][N6];
    for (int64_t s = 0; s < fp->substeps; s++) {
        if (!sigma_factor((const double(*)[N6])P, w->spread, L)) return 0;
        const double px = x[FTC_X], py = x[FTC_Y];
        x[FTC_X] = x[FTC_Y] = 0.0; /* centred: see sigma_points */
        sigma_points(x, (const double(*)[N6])L, X);
        for (int i = 0; i < NSIG; i++) predict_state(X[i], u, fp->wheel_matrix, fp->dt);
        unscented_moments((const double(*)[N6])X, N6, FTC_THETA, w, x, P, dev);
        x[FTC_X] += px;
        x[FTC_Y] += py;
        for (int a = 0; a < N6; a++)
            for (int b = 0; b < N6; b++) P[a][b] += fp->process_cov[a][b];
    }
    return 1;
}

/* What the measurement's sigma points give the update: the predicted measurement zbar,
 * its covariance Pzz (without R), the cross-covariance Pxz of state and measurement, and
 * R (eq. 32). */
typedef struct ukf_predicted {
    double zbar[N6];
    double Pzz[N6][N6];
    double Pxz[N6][N6]; /* state row, measurement column */
    double R[N6][N6];
} ukf_predicted;

/* The sigma points of the predicted (x, P) through h (eq. 31, predicted_measurement): the
 * moments of their images (the heading row circular), Pxz = sum_i W_i (X_i - x) dev_i^T,
 * where X_i - x is exactly +-l_k. When P's pose/velocity cross block is zero (always after
 * the prediction), the camera rows (the pose) and the encoder rows (the velocity) are
 * uncorrelated: Pzz's cross block is set exactly zero (computed, it is a product of two
 * means that are zero up to rounding, ~1e-30), so the update keeps P's zero. Returns 0
 * when P is not positive semi-definite. */
static int predict_measurement(const ftc_filter_params *fp, const ukf_weights *w,
                               const double x[N6], const double P[N6][N6], ukf_predicted *m) {
    double L[N6][N6], X[NSIG][N6], Z[NSIG][N6], dev[NSIG][N6], xc[N6];
    if (!sigma_factor(P, w->spread, L)) return 0;
    for (int j = 0; j < N6; j++) xc[j] = j == FTC_X || j == FTC_Y ? 0.0 : x[j];
    sigma_points(xc, (const double(*)[N6])L, X); /* centred: see sigma_points */
    for (int i = 0; i < NSIG; i++) predicted_measurement(fp, X[i], Z[i]);
    unscented_moments((const double(*)[N6])Z, N6, FTC_THETA, w, m->zbar, m->Pzz, dev);
    m->zbar[0] += x[FTC_X];
    m->zbar[1] += x[FTC_Y];
    for (int a = 0; a < N6; a++)
        for (int r = 0; r < N6; r++) {
            double acc = 0.0;
            for (int k = 0; k < N6; k++) acc += L[a][k] * (dev[1 + k][r] - dev[1 + N6 + k][r]);
            m->Pxz[a][r] = w->wi * acc;
        }
    int uncorrelated = 1;
    for (int a = 0; a < N3; a++)
        for (int b = N3; b < N6; b++) uncorrelated &= P[a][b] == 0.0 && P[b][a] == 0.0;
    if (uncorrelated)
        for (int a = 0; a < N3; a++)
            for (int b = N3; b < N6; b++) m->Pzz[a][b] = m->Pzz[b][a] = 0.0;
    return 1;
}

/* The residual of measurement row r: z - zbar, the heading's wrapped with wrap_innovation. */
static inline double residual(const ftc_filter_params *fp, const double z[N6],
                              const ukf_predicted *m, int r) {
    const double d = z[r] - m->zbar[r];
    return (r == FTC_THETA && fp->wrap_innovation) ? ftc_wrap(d) : d;
}

/* The chi-square gate of the camera fix (FilterConfig.gate): its residual and
 * S = Pzz + R over the camera rows (camera_gate_passes). Returns 1 when it passes; else
 * the camera rows leave mask and f->gated is 1. */
static int gate_camera(const ftc_filter_params *fp, const double z[N6],
                       const ukf_predicted *m, int mask[N6], ftc_ekf *f) {
    double y[N3], S[N3][N3], nis;
    for (int i = 0; i < N3; i++) {
        y[i] = residual(fp, z, m, i);
        for (int j = 0; j < N3; j++) S[i][j] = m->Pzz[i][j] + m->R[i][j];
    }
    if (camera_gate_passes(fp, y, (const double(*)[N3])S, &nis)) return 1;
    mask[0] = mask[1] = mask[2] = 0;
    f->gated = 1;
    return 0;
}

/* The correction with the k rows rows[0..k): y = z - zbar, S = Pzz + R, K = Pxz S^-1 (one
 * Cholesky solve of S [K^T | S^-1 y] = [Pxz^T | y]), x += K y, P -= K S K^T (= K Pxz^T:
 * K S = Pxz), upper triangle, mirrored; f's innovation and its S, compacted. Returns k, or
 * -1 when S is not positive definite (x and P unchanged). *nis = y^T S^-1 y. Inlined into
 * each caller, whose constant k unrolls the loops. */
static inline __attribute__((always_inline)) int64_t correct(const ftc_filter_params *fp,
                                                             const double z[N6],
                                                             const ukf_predicted *m,
                                                             const int rows[N6], const int k,
                                                             ftc_ekf *f, double *nis) {
    double S[N6 * N6], B[N6 * NB], y[N6];
    memset(f->innovation, 0, sizeof(f->innovation));
    memset(f->innovation_cov, 0, sizeof(f->innovation_cov));
    for (int a = 0; a < k; a++) {
        y[a] = residual(fp, z, m, rows[a]);
        f->innovation[a] = B[a * NB + N6] = y[a];
        for (int b = 0; b < k; b++)
            f->innovation_cov[a][b] = S[a * k + b] =
                m->Pzz[rows[a]][rows[b]] + m->R[rows[a]][rows[b]];
        for (int j = 0; j < N6; j++) B[a * NB + j] = m->Pxz[j][rows[a]];
    }
    int ok = 1;
    ftc_chol_solve_q(1, k, (double *const[]){S}, NB, (double *const[]){B}, &ok);
    if (!ok) return -1;
    double q = 0.0;
    for (int a = 0; a < k; a++) q += y[a] * B[a * NB + N6];
    *nis = q;
    double *x = f->mean;
    for (int j = 0; j < N6; j++) {
        double acc = 0.0;
        for (int a = 0; a < k; a++) acc += B[a * NB + j] * y[a];
        x[j] += acc;
    }
    for (int i = 0; i < N6; i++)
        for (int j = i; j < N6; j++) {
            double acc = 0.0;
            for (int a = 0; a < k; a++) acc += B[a * NB + i] * m->Pxz[j][rows[a]];
            f->cov[i][j] -= acc;
        }
    for (int i = 0; i < N6; i++)
        for (int j = 0; j < i; j++) f->cov[i][j] = f->cov[j][i];
    return k;
}

/* The update with the rows where mask (the camera's gated first with fp->gate): R of eq.
 * 32 (d: the predicted pose's distance to the centre of *image, >= 0), the measurement's
 * sigma points, the correction. *image becomes -1 when the gate drops the fix. Returns
 * the rows used (0: none, f's innovation cleared), or -1 when P or S is not positive
 * (semi-)definite; *nis = y^T S^-1 y. */
static int64_t ukf_update(const ftc_filter_params *fp, const ukf_weights *w,
                          const ftc_image *images, int64_t *image, const double z[N6],
                          int mask[N6], const double sd[3], ftc_ekf *f, double *nis) {
    const double *x = f->mean;
    ukf_predicted m;
    if (!predict_measurement(fp, w, x, (const double(*)[N6])f->cov, &m)) return -1;
    double cam_var[3];
    camera_variances(fp, images, *image, x, sd, cam_var);
    measurement_covariance(z, cam_var, fp->encoder_slope, fp->encoder_floor, m.R);
    if (fp->gate && *image >= 0 && !gate_camera(fp, z, &m, mask, f)) *image = -1;
    int rows[N6], k = 0;
    for (int r = 0; r < N6; r++)
        if (mask[r]) rows[k++] = r;
    *nis = 0.0;
    if (k == 0) {
        memset(f->innovation, 0, sizeof(f->innovation));
        memset(f->innovation_cov, 0, sizeof(f->innovation_cov));
        return 0;
    }
    if (k == N6) return correct(fp, z, &m, rows, N6, f, nis); /* a fix and the encoders */
    if (k == N3) return correct(fp, z, &m, rows, N3, f, nis); /* the encoders (or a fix) */
    return correct(fp, z, &m, rows, k, f, nis);
}

/* The step's end: f's counts of the step, or f->bad (the rest untouched) when it failed
 * (ok 0) or left the mean non-finite. */
static void finish_step(ftc_ekf *f, int ok, int64_t image, int64_t rows, double nis,
                        int64_t rejected) {
    for (int j = 0; ok && j < N6; j++) ok = isfinite(f->mean[j]) != 0;
    f->bad = !ok;
    if (!ok) return;
    f->nis = nis;
    f->rows = rows;
    f->fused = image >= 0 && rows > 3;
    f->rejected = rejected;
}

/* One UKF step from the packet: the prediction, then what the mode reads (ekf.c's
 * ftc_ekf_step, step for step). */
void ftc_ukf_step(const ftc_filter_params *fp, const ftc_image *images, const ftc_packet *pk,
                  ftc_ekf *f) {
    double *x = f->mean;
    double z[N6], nis = 0.0;
    int mask[N6];
    int64_t rejected = 0, rows = 0, image = -1;
    f->gated = 0;
    const ukf_weights w = sigma_weights(fp);
    int ok = ukf_predict(fp, &w, pk->wheels, x, f->cov);
    if (ok) image = assemble_measurement(fp, images, pk, x, z, mask, &rejected);
    if (ok && fp->mode == FTC_MODE_ODOMETRY) {
        if (mask[3] && mask[4] && mask[5]) odometry_velocity(fp, z, x, f->cov);
    } else if (ok && fp->mode != FTC_MODE_MODEL) {
        rows = ukf_update(fp, &w, images, &image, z, mask, pk->camera_sd, f, &nis);
        ok = rows >= 0;
    }
    finish_step(f, ok, image, rows, nis, rejected);
}
