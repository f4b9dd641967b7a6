/* The estimation layer: the paper's EKF (eq. 9-18 with the robot model of eq. 25-27,
 * 31-33) for one robot, from its packet alone, as
 * ftc_gym.estimation.localizer._localize_one does it with ftc_gym.estimation.ekf and
 * .models, operation for operation (the same sums in the same order, the same skipped
 * zero terms), so the numbers are bit-identical. No path, no truth here. */
#include <math.h>
#include <string.h>

#include "core.h"
#include "kernels.h"

enum { N6 = FTC_STATE_DIM, N3 = 3 };

/* --- the paper's model (ftc_gym.estimation.models) ---------------------------------- */

/* x <- f(x, u) of eq. 25 over dt: body velocity M u (eq. 24), then ftc_gym.dynamics.
 * transition (the position moves with the previous body velocity, eq. 22). */
static inline void predict_state(double x[N6], const double u[FTC_WHEELS],
                                 const double m[FTC_BODY][FTC_WHEELS], double dt) {
    double bv[FTC_BODY];
    for (int i = 0; i < FTC_BODY; i++) {
        double acc = 0.0;
        for (int j = 0; j < FTC_WHEELS; j++) acc += m[i][j] * u[j];
        bv[i] = acc;
    }
    const double c = cos(x[FTC_THETA]);
    const double sn = sin(x[FTC_THETA]);
    const double vx = x[FTC_XDOT];
    const double vy = x[FTC_YDOT];
    x[FTC_X] += dt * (vx * c - vy * sn);
    x[FTC_Y] += dt * (vx * sn + vy * c);
    x[FTC_THETA] += dt * x[FTC_THETADOT];
    x[FTC_XDOT] = bv[0];
    x[FTC_YDOT] = bv[1];
    x[FTC_THETADOT] = bv[2];
}

/* Eq. 27's A with the velocities of x and the heading theta (rad): eq. 17's Jacobian at
 * theta = x[2], the reference code's at the predicted heading. */
static inline void state_jacobian_at(const double x[N6], double theta, double dt,
                                     double A[N6][N6]) {
    memset(A, 0, sizeof(double) * N6 * N6);
    const double c = cos(theta);
    const double s = sin(theta);
    const double vx = x[FTC_XDOT];
    const double vy = x[FTC_YDOT];
    A[FTC_X][FTC_X] = 1.0;
    A[FTC_Y][FTC_Y] = 1.0;
    A[FTC_THETA][FTC_THETA] = 1.0;
    A[FTC_X][FTC_THETA] = dt * (-vx * s - vy * c);
    A[FTC_Y][FTC_THETA] = dt * (vx * c - vy * s);
    A[FTC_X][FTC_XDOT] = dt * c;
    A[FTC_X][FTC_YDOT] = -dt * s;
    A[FTC_Y][FTC_XDOT] = dt * s;
    A[FTC_Y][FTC_YDOT] = dt * c;
    A[FTC_THETA][FTC_THETADOT] = dt;
    /* rows 3-5 are zero: the velocity prediction depends on u only (eq. 24) */
}

/* R of eq. 32 (diagonal): camera rows cam_slope d^2 + cam_floor (d: distance to the
 * image centre, in), encoder rows enc_slope E_i^2 + enc_floor from the readings z. */
static inline void measurement_covariance(const double z[N6], double d, double enc_slope,
                                          double enc_floor, double cam_slope,
                                          double cam_floor, double R[N6][N6]) {
    memset(R, 0, sizeof(double) * N6 * N6);
    const double dv = cam_slope * d * d + cam_floor;
    for (int i = 0; i < 3; i++) {
        R[i][i] = dv;
        R[3 + i][3 + i] = enc_slope * z[3 + i] * z[3 + i] + enc_floor;
    }
}

/* --- the generic EKF (ftc_gym.estimation.ekf) --------------------------------------- */

/* In place, P <- A P A^T + Q (eq. 9), symmetrised: the upper triangle computed, then
 * mirrored (ekf_predict). */
static inline void ekf_predict(double P[N6][N6], const double A[N6][N6],
                               const double Q[N6][N6]) {
    double ap[N6][N6];
    memset(ap, 0, sizeof(ap));
    FTC_UNROLL
    for (int i = 0; i < N6; i++)
        FTC_UNROLL
        for (int k = 0; k < N6; k++) {
            const double a = A[i][k];
            if (a != 0.0)
                FTC_UNROLL
                for (int j = 0; j < N6; j++) ap[i][j] += a * P[k][j];
        }
    FTC_UNROLL
    for (int i = 0; i < N6; i++)
        FTC_UNROLL
        for (int j = i; j < N6; j++) {
            double acc = Q[i][j];
            FTC_UNROLL
            for (int k = 0; k < N6; k++) acc += ap[i][k] * A[j][k];
            P[i][j] = acc;
        }
    FTC_UNROLL
    for (int i = 0; i < N6; i++)
        FTC_UNROLL
        for (int j = 0; j < i; j++) P[i][j] = P[j][i];
}

/* A 3-state block of the 6-state arrays: element (i, j) at base[i * stride + j]. */
#define AT(base, i, j) (base)[(i) * N6 + (j)]

/* Clear a block's update outputs: y_out (3), its 3x3 of S_out and *nis. */
static inline void clear_outputs(double *y_out, double *S_out, double *nis) {
    FTC_UNROLL
    for (int i = 0; i < N3; i++) {
        y_out[i] = 0.0;
        FTC_UNROLL
        for (int j = 0; j < N3; j++) AT(S_out, i, j) = 0.0;
    }
    *nis = 0.0;
}

/* --- both 3-state blocks with all their rows at once ------------------------------- */

/* One block's update problem (the arguments of ekf_update3). */
typedef struct ftc_block {
    double *x, *P;
    const double *z, *zp, *H, *R;
    const int *angle;
    double *y_out, *S_out, *nis;
} ftc_block;

/* The update of Q (1 or 2) blocks that use all their rows: update_rows' operations with
 * k = 3 for each value (so the same numbers); with Q = 2 the blocks' dependency chains
 * side by side (their divisions and square roots overlap). The outputs y_out, S_out and
 * *nis must be cleared (clear_outputs). st[p]: 3, or -1 when block p's S is not positive
 * definite (then its x and P are unchanged and *nis is NaN, as ekf_update3 leaves them). */
static inline __attribute__((always_inline)) void update_all_rows(const int Q,
                                                                   const ftc_block *blk,
                                                                   int st[]) {
    enum { n = N3, c = N3 + 1 };
    double hs[2][9], rs[2][9], y[2][3], po[2][9], so[2][9], ro[2][12];
    double io[2][9], to[2][9], ko[2][9];
    int ok[2] = {1, 1};
    FTC_UNROLL
    for (int p = 0; p < Q; p++) {
        const ftc_block *b = &blk[p];
        FTC_UNROLL
        for (int i = 0; i < N3; i++) {
            const double d = b->z[i] - b->zp[i];
            y[p][i] = b->angle[i] ? ftc_wrap(d) : d;
            FTC_UNROLL
            for (int j = 0; j < n; j++) hs[p][i * n + j] = AT(b->H, i, j);
            FTC_UNROLL
            for (int q = 0; q < N3; q++) rs[p][i * N3 + q] = AT(b->R, i, q);
        }
    }
    FTC_UNROLL
    for (int r = 0; r < n; r++)
        FTC_UNROLL
        for (int bb = 0; bb < N3; bb++)
            FTC_UNROLL
            for (int p = 0; p < Q; p++) {
                double acc = 0.0;
                FTC_UNROLL
                for (int j = 0; j < n; j++) {
                    const double h = hs[p][bb * n + j];
                    if (h != 0.0) acc += AT(blk[p].P, r, j) * h;
                }
                po[p][r * N3 + bb] = acc;
            }
    FTC_UNROLL
    for (int a2 = 0; a2 < N3; a2++)
        FTC_UNROLL
        for (int bb = 0; bb < N3; bb++)
            FTC_UNROLL
            for (int p = 0; p < Q; p++) {
                double acc = rs[p][a2 * N3 + bb];
                FTC_UNROLL
                for (int j = 0; j < n; j++) {
                    const double h = hs[p][a2 * n + j];
                    if (h != 0.0) acc += h * po[p][j * N3 + bb];
                }
                so[p][a2 * N3 + bb] = acc;
            }
    FTC_UNROLL
    for (int p = 0; p < Q; p++) {
        FTC_UNROLL
        for (int a2 = 0; a2 < N3; a2++) {
            blk[p].y_out[a2] = y[p][a2];
            FTC_UNROLL
            for (int bb = 0; bb < N3; bb++) AT(blk[p].S_out, a2, bb) = so[p][a2 * N3 + bb];
            FTC_UNROLL
            for (int j = 0; j < n; j++) ro[p][a2 * c + j] = po[p][j * N3 + a2];
            ro[p][a2 * c + n] = y[p][a2];
        }
    }
    double *const sp[2] = {so[0], so[1]}, *const rp[2] = {ro[0], ro[1]};
    ftc_chol_solve_q(Q, N3, sp, c, rp, ok);
    FTC_UNROLL
    for (int p = 0; p < Q; p++) {
        if (!ok[p]) {
            *blk[p].nis = NAN;
            st[p] = -1;
            continue;
        }
        st[p] = N3;
        double s_nis = 0.0;
        FTC_UNROLL
        for (int a2 = 0; a2 < N3; a2++) s_nis += y[p][a2] * ro[p][a2 * c + n];
        *blk[p].nis = s_nis;
    }
    FTC_UNROLL
    for (int j = 0; j < n; j++) /* x += K y */
        FTC_UNROLL
        for (int p = 0; p < Q; p++) {
            if (!ok[p]) continue;
            double acc = 0.0;
            FTC_UNROLL
            for (int a2 = 0; a2 < N3; a2++) acc += ro[p][a2 * c + j] * y[p][a2];
            blk[p].x[j] += acc;
        }
    FTC_UNROLL
    for (int r = 0; r < n; r++)
        FTC_UNROLL
        for (int j = 0; j < n; j++)
            FTC_UNROLL
            for (int p = 0; p < Q; p++) {
                double acc = r == j ? 1.0 : 0.0;
                FTC_UNROLL
                for (int a2 = 0; a2 < N3; a2++) acc -= ro[p][a2 * c + r] * hs[p][a2 * n + j];
                io[p][r * n + j] = acc;
            }
    FTC_UNROLL
    for (int r = 0; r < n; r++)
        FTC_UNROLL
        for (int j = 0; j < n; j++)
            FTC_UNROLL
            for (int p = 0; p < Q; p++) {
                double acc = 0.0;
                FTC_UNROLL
                for (int q = 0; q < n; q++) acc += io[p][r * n + q] * AT(blk[p].P, q, j);
                to[p][r * n + j] = acc;
            }
    FTC_UNROLL
    for (int r = 0; r < n; r++)
        FTC_UNROLL
        for (int bb = 0; bb < N3; bb++)
            FTC_UNROLL
            for (int p = 0; p < Q; p++) {
                double acc = 0.0;
                FTC_UNROLL
                for (int a2 = 0; a2 < N3; a2++) acc += ro[p][a2 * c + r] * rs[p][a2 * N3 + bb];
                ko[p][r * N3 + bb] = acc;
            }
    FTC_UNROLL
    for (int r = 0; r < n; r++)
        FTC_UNROLL
        for (int j = r; j < n; j++)
            FTC_UNROLL
            for (int p = 0; p < Q; p++) {
                if (!ok[p]) continue;
                double acc = 0.0;
                FTC_UNROLL
                for (int q = 0; q < n; q++) acc += to[p][r * n + q] * io[p][j * n + q];
                FTC_UNROLL
                for (int bb = 0; bb < N3; bb++) acc += ko[p][r * N3 + bb] * ro[p][bb * c + j];
                AT(blk[p].P, r, j) = acc;
            }
    FTC_UNROLL
    for (int p = 0; p < Q; p++) {
        if (!ok[p]) continue;
        FTC_UNROLL
        for (int r = 0; r < n; r++)
            FTC_UNROLL
            for (int j = 0; j < r; j++) AT(blk[p].P, r, j) = AT(blk[p].P, j, r);
    }
}

/* ekf_update3 of two blocks that use all their rows, together (the same numbers). */
static void ekf_update3_pair(const ftc_block *blk, int st[2]) {
    clear_outputs(blk[0].y_out, blk[0].S_out, blk[0].nis);
    clear_outputs(blk[1].y_out, blk[1].S_out, blk[1].nis);
    update_all_rows(2, blk, st);
}

/* The measurement update (eq. 10-12, 16, 18) of a 3-state block with the rows where
 * mask (ekf_update / _update_rows): x (3), P (3x3 in a 6x6 array), z, zp = h(x) (3),
 * H and R (3x3 in 6x6 arrays). y = z - zp (wrapped where angle), S = H P H^T + R,
 * K = P H^T S^-1, x += K y, Joseph-form P, symmetrised. Writes the used rows' y and S
 * compacted to y_out (3) and S_out (3x3 in 6x6, rest zero). Returns the rows used (0:
 * nothing changed; -1: S not positive definite) and *nis = y^T S^-1 y. */
static inline __attribute__((always_inline)) int update_rows(
    double *x, double *P, const double *z, const double *zp, const double *H,
    const double *R, const int *mask, const int *angle, double *y_out, double *S_out,
    double *nis, const int k);

static int ekf_update3(double *x, double *P, const double *z, const double *zp,
                       const double *H, const double *R, const int *mask, const int *angle,
                       double *y_out, double *S_out, double *nis) {
    clear_outputs(y_out, S_out, nis);
    int k = 0;
    FTC_UNROLL
    for (int i = 0; i < N3; i++)
        if (mask[i]) k++;
    if (k == 0) return 0;
    if (k == N3) { /* all rows: the unrolled body with k = 3 (as numba's literal sizes) */
        const ftc_block blk = {x, P, z, zp, H, R, angle, y_out, S_out, nis};
        int st;
        update_all_rows(1, &blk, &st);
        return st;
    }
    return update_rows(x, P, z, zp, H, R, mask, angle, y_out, S_out, nis, k);
}

/* The body of ekf_update3 for its k (1 or 2) used rows (_update_rows; all 3 rows:
 * update_all_rows). */
static inline __attribute__((always_inline)) int update_rows(
    double *x, double *P, const double *z, const double *zp, const double *H,
    const double *R, const int *mask, const int *angle, double *y_out, double *S_out,
    double *nis, const int k) {
    enum { n = N3, m = N3, c = N3 + 1 };
    /* po zeroed: only its used entries are read, which GCC cannot prove once unrolled */
    double hs[N3 * n], rs[N3 * N3], y[N3], po[n * N3] = {0}, so[N3 * N3], ro[N3 * c];
    double io[n * n], to[n * n], ko[n * N3];
    int a = 0;
    FTC_UNROLL
    for (int i = 0; i < m; i++) {
        if (!mask[i]) continue;
        const double d = z[i] - zp[i];
        y[a] = angle[i] ? ftc_wrap(d) : d;
        FTC_UNROLL
        for (int j = 0; j < n; j++) hs[a * n + j] = AT(H, i, j);
        int b = 0;
        FTC_UNROLL
        for (int q = 0; q < m; q++)
            if (mask[q]) {
                rs[a * k + b] = AT(R, i, q);
                b++;
            }
        a++;
    }
    FTC_UNROLL
    for (int r = 0; r < n; r++)
        FTC_UNROLL
        for (int b = 0; b < k; b++) {
            double acc = 0.0;
            FTC_UNROLL
            for (int j = 0; j < n; j++) {
                const double h = hs[b * n + j];
                if (h != 0.0) acc += AT(P, r, j) * h;
            }
            po[r * k + b] = acc;
        }
    FTC_UNROLL
    for (int a2 = 0; a2 < k; a2++)
        FTC_UNROLL
        for (int b = 0; b < k; b++) {
            double acc = rs[a2 * k + b];
            FTC_UNROLL
            for (int j = 0; j < n; j++) {
                const double h = hs[a2 * n + j];
                if (h != 0.0) acc += h * po[j * k + b];
            }
            so[a2 * k + b] = acc;
        }
    FTC_UNROLL
    for (int a2 = 0; a2 < k; a2++) {
        y_out[a2] = y[a2];
        FTC_UNROLL
        for (int b = 0; b < k; b++) AT(S_out, a2, b) = so[a2 * k + b];
    }
    FTC_UNROLL
    for (int a2 = 0; a2 < k; a2++) {
        FTC_UNROLL
        for (int j = 0; j < n; j++) ro[a2 * c + j] = po[j * k + a2];
        ro[a2 * c + n] = y[a2];
    }
    int ok = 1;
    ftc_chol_solve_q(1, k, (double *const[]){so}, c, (double *const[]){ro}, &ok);
    if (!ok) {
        *nis = NAN;
        return -1;
    }
    double s_nis = 0.0;
    FTC_UNROLL
    for (int a2 = 0; a2 < k; a2++) s_nis += y[a2] * ro[a2 * c + n];
    *nis = s_nis;
    FTC_UNROLL
    for (int j = 0; j < n; j++) { /* x += K y */
        double acc = 0.0;
        FTC_UNROLL
        for (int a2 = 0; a2 < k; a2++) acc += ro[a2 * c + j] * y[a2];
        x[j] += acc;
    }
    FTC_UNROLL
    for (int r = 0; r < n; r++)
        FTC_UNROLL
        for (int j = 0; j < n; j++) {
            double acc = r == j ? 1.0 : 0.0;
            FTC_UNROLL
            for (int a2 = 0; a2 < k; a2++) acc -= ro[a2 * c + r] * hs[a2 * n + j];
            io[r * n + j] = acc;
        }
    FTC_UNROLL
    for (int r = 0; r < n; r++)
        FTC_UNROLL
        for (int j = 0; j < n; j++) {
            double acc = 0.0;
            FTC_UNROLL
            for (int q = 0; q < n; q++) acc += io[r * n + q] * AT(P, q, j);
            to[r * n + j] = acc;
        }
    FTC_UNROLL
    for (int r = 0; r < n; r++)
        FTC_UNROLL
        for (int b = 0; b < k; b++) {
            double acc = 0.0;
            FTC_UNROLL
            for (int a2 = 0; a2 < k; a2++) acc += ro[a2 * c + r] * rs[a2 * k + b];
            ko[r * k + b] = acc;
        }
    FTC_UNROLL
    for (int r = 0; r < n; r++)
        FTC_UNROLL
        for (int j = r; j < n; j++) {
            double acc = 0.0;
            FTC_UNROLL
            for (int q = 0; q < n; q++) acc += to[r * n + q] * io[j * n + q];
            FTC_UNROLL
            for (int b = 0; b < k; b++) acc += ko[r * k + b] * ro[b * c + j];
            AT(P, r, j) = acc;
        }
    FTC_UNROLL
    for (int r = 0; r < n; r++)
        FTC_UNROLL
        for (int j = 0; j < r; j++) AT(P, r, j) = AT(P, j, r);
    return k;
}

/* --- the filter step ----------------------------------------------------------------- */

void ftc_ekf_reset(ftc_ekf *f, const double mean[FTC_STATE_DIM], const double *cov) {
    memset(f, 0, sizeof(*f));
    for (int j = 0; j < N6; j++) f->mean[j] = mean[j];
    for (int i = 0; i < N6; i++)
        for (int j = 0; j < N6; j++) f->cov[i][j] = cov[i * N6 + j];
}

/* v rounded to float32 (to nearest), as numpy's astype(float32) then back to float64.
 * Out of line on purpose: GCC 12.2's SLP vectorizer, given this conversion inlined in the
 * packet-reading loop, stored two of the six readings unconverted (observed; see the
 * float32 test of tests/test_core_filter.py). */
__attribute__((noinline)) static double to_float32(double v) {
    const volatile float f = (float)v;
    return (double)f;
}

void ftc_ekf_step(const ftc_filter_params *fp, const ftc_image *images, const ftc_packet *pk,
                  ftc_ekf *f) {
    const int64_t mode = fp->mode;
    const double dt = fp->dt;
    double *x = f->mean;
    double (*P)[N6] = f->cov;
    double A[N6][N6], R[N6][N6], S_out[N6][N6];
    double z[N6], zp[N6], y_out[N6];
    int mask[N6], angle[N6];
    for (int j = 0; j < N6; j++) angle[j] = j == 2 && fp->wrap_innovation;
    f->bad = 0;
    /* -- predict (eq. 15, 9, 17): A at the old state, or at the predicted heading */
    if (fp->jacobian_predicted)
        state_jacobian_at(x, x[FTC_THETA] + dt * x[FTC_THETADOT], dt, A);
    else
        state_jacobian_at(x, x[FTC_THETA], dt, A);
    predict_state(x, pk->wheels, fp->wheel_matrix, dt);
    ekf_predict(P, (const double(*)[N6])A, (const double(*)[N6])fp->process_cov);
    /* -- measurement z = [x_m, y_m, theta_m, E_L, E_R, E_a] (eq. 21) */
    int64_t rejected = 0;
    for (int j = 0; j < 3; j++) {
        z[j] = pk->camera[j];
        z[3 + j] = pk->encoders[j];
    }
    if (fp->readings_float32)
        for (int j = 0; j < N6; j++) z[j] = to_float32(z[j]);
    for (int j = 0; j < N6; j++) mask[j] = 0;
    for (int j = 3; j < N6; j++) {
        if (isfinite(z[j]))
            mask[j] = 1;
        else
            rejected++;
    }
    const int with_camera = mode == FTC_MODE_MODEL_ODOMETRY_CAMERA;
    const int valid = pk->camera_valid != 0;
    int64_t k_use = pk->image;
    if (fp->gate_predicted && with_camera && valid) {
        /* the reference code: fuse the reading when an image is in view of the PREDICTED
         * pose, whatever the true camera saw */
        double unused = 0.0;
        k_use = ftc_camera_select_in(images, fp->n_images, fp->half_fov, x[0], x[1], x[2],
                                     &unused);
    }
    int cam_ok = with_camera && valid && k_use >= 0;
    if (cam_ok) {
        for (int j = 0; j < 3; j++) {
            if (isfinite(z[j])) {
                mask[j] = 1;
            } else {
                rejected++;
                cam_ok = 0;
            }
        }
        if (!cam_ok) mask[0] = mask[1] = mask[2] = 0;
    }
    int64_t rows = 0;
    double nis = 0.0;
    if (mode == FTC_MODE_ODOMETRY) {
        if (mask[3] && mask[4] && mask[5]) {
            /* the limit of an uninformative velocity prediction: v = E^-1 z_enc */
            const double (*einv)[3] = fp->encoder_inverse;
            measurement_covariance(z, 0.0, fp->encoder_slope, fp->encoder_floor, 1.0, 1.0, R);
            for (int a = 0; a < 3; a++) {
                double acc = 0.0;
                for (int b = 0; b < 3; b++) acc += einv[a][b] * z[3 + b];
                x[3 + a] = acc;
            }
            for (int a = 0; a < 3; a++)
                for (int b = 0; b < 3; b++) {
                    double acc = 0.0;
                    for (int q = 0; q < 3; q++) acc += einv[a][q] * R[3 + q][3 + q] * einv[b][q];
                    P[3 + a][3 + b] = acc;
                }
            for (int a = 0; a < 3; a++)
                for (int b = 0; b < 3; b++) {
                    P[a][3 + b] = 0.0;
                    P[3 + b][a] = 0.0;
                }
        }
    } else if (mode != FTC_MODE_MODEL) {
        double d = 0.0;
        if (cam_ok) {
            const ftc_image *im = &images[k_use];
            const double cx = 0.5 * (im->x1 + im->x2);
            const double cy = 0.5 * (im->y1 + im->y2);
            d = hypot(x[0] - cx, x[1] - cy);
        }
        measurement_covariance(z, d, fp->encoder_slope, fp->encoder_floor, fp->camera_slope,
                               fp->camera_floor, R);
        for (int j = 0; j < N6; j++)
            if (!mask[j]) z[j] = 0.0; /* dropped rows: keep NaN out of all arithmetic */
        /* h(x) of eq. 31 */
        zp[0] = x[FTC_X];
        zp[1] = x[FTC_Y];
        zp[2] = x[FTC_THETA];
        for (int i = 0; i < 3; i++) {
            const double *e = fp->encoder_matrix[i];
            zp[3 + i] = e[0] * x[FTC_XDOT] + e[1] * x[FTC_YDOT] + e[2] * x[FTC_THETADOT];
        }
        /* After eq. 27's prediction the pose/velocity cross-covariance is exactly zero and
         * H (eq. 33) is block diagonal: two 3-state updates, camera rows on the pose,
         * encoder rows on the velocity (as the numba filter does). */
        const double *H = &fp->measurement_jacobian[0][0];
        double nis_c, nis_e;
        int kc, ke;
        if (mask[0] && mask[1] && mask[2] && mask[3] && mask[4] && mask[5]) {
            /* a camera fix and all encoders: both blocks together (the same numbers) */
            const ftc_block blk[2] = {
                {&x[0], &P[0][0], &z[0], &zp[0], H, &R[0][0], &angle[0], &y_out[0],
                 &S_out[0][0], &nis_c},
                {&x[3], &P[3][3], &z[3], &zp[3], H + 3 * N6 + 3, &R[3][3], &angle[3],
                 &y_out[3], &S_out[3][3], &nis_e}};
            int st[2];
            ekf_update3_pair(blk, st);
            kc = st[0];
            ke = st[1];
        } else {
            kc = ekf_update3(&x[0], &P[0][0], &z[0], &zp[0], H, &R[0][0], &mask[0],
                             &angle[0], &y_out[0], &S_out[0][0], &nis_c);
            ke = ekf_update3(&x[3], &P[3][3], &z[3], &zp[3], H + 3 * N6 + 3, &R[3][3],
                             &mask[3], &angle[3], &y_out[3], &S_out[3][3], &nis_e);
        }
        if (kc < 0 || ke < 0) {
            f->bad = 1;
            return;
        }
        rows = kc + ke;
        nis = nis_c + nis_e;
        /* ekf_update3 wrote each block's 3 x 3 of S_out before returning its rows (<= 3);
         * GCC, once the loops are unrolled, cannot prove it and warns */
#pragma GCC diagnostic push
#pragma GCC diagnostic ignored "-Wmaybe-uninitialized"
        memset(f->innovation, 0, sizeof(f->innovation));
        memset(f->innovation_cov, 0, sizeof(f->innovation_cov));
        for (int a = 0; a < kc; a++) {
            f->innovation[a] = y_out[a];
            for (int b = 0; b < kc; b++) f->innovation_cov[a][b] = S_out[a][b];
        }
        for (int a = 0; a < ke; a++) {
            f->innovation[kc + a] = y_out[3 + a];
            for (int b = 0; b < ke; b++) f->innovation_cov[kc + a][kc + b] = S_out[3 + a][3 + b];
        }
#pragma GCC diagnostic pop
    }
    for (int j = 0; j < N6; j++)
        if (!isfinite(x[j])) {
            f->bad = 1;
            return;
        }
    f->nis = nis;
    f->rows = rows;
    f->fused = (cam_ok && rows > 3) ? 1 : 0;
    f->rejected = rejected;
}
