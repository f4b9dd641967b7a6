/* The estimation layer: the paper's EKF (eq. 9-18 with the robot model of eq. 25-27,
 * 31-33) for one robot, from its packet alone. ftc_gym/estimation/ekf.py and models.py
 * state the same equations in numpy (tests/test_ekf_oracle.py ties the two together);
 * the numbers here are bit-identical to the goldens in tests/golden/core.json, so every
 * sum keeps its order and its skipped zero terms (built with -ffp-contract=off). No
 * path, no truth here. */
#include <math.h>
#include <string.h>

#include "core.h"
#include "filter_model.h"
#include "kernels.h"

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

/* --- the generic EKF (ftc_gym.estimation.ekf) --------------------------------------- */

/* In place, P <- A P A^T + Q (eq. 9), symmetrised: the upper triangle computed, then
 * mirrored; A's zero entries skipped. */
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

/* A 3-state block of the 6-state arrays: its element (i, j) at base[i * N6 + j]. */
#define AT(base, i, j) (base)[(i) * N6 + (j)]

/* Inlined into each caller, whose constant arguments (Q, k, no mask) unroll the loops. */
#define FTC_INLINE static inline __attribute__((always_inline))

/* --- the update of a 3-state block (eq. 10-12, 16, 18), step by step ---------------- */

/* One block's update problem: x (3), P (3x3 in a 6x6 array), z, zp = h(x) (3), H and R
 * (3x3 in 6x6 arrays), its angle rows; the outputs y_out (3), S_out (3x3 in a 6x6 array)
 * and *nis. */
typedef struct ftc_block {
    double *x, *P;
    const double *z, *zp, *H, *R;
    const int *angle;
    double *y_out, *S_out, *nis;
} ftc_block;

enum { C4 = N3 + 1 }; /* the row stride of the right-hand sides [H P | y] */

/* The scratch of Q (1 or 2) block updates over their k (1 to 3) used rows, each k x k
 * matrix at row stride k. */
typedef struct ftc_update_work {
    double hs[2][N3 * N3]; /* H's used rows, k x 3 */
    double rs[2][N3 * N3]; /* R over the used rows, k x k */
    double y[2][N3];       /* the residual z - zp, wrapped on angle rows */
    double po[2][N3 * N3]; /* P H^T, 3 x k */
    double so[2][N3 * N3]; /* S = H P H^T + R, k x k; then its Cholesky factor */
    double ro[2][N3 * C4]; /* [H P | y], k x 4; solved in place: [K^T | S^-1 y] */
    double io[2][N3 * N3]; /* I - K H */
    double to[2][N3 * N3]; /* (I - K H) P */
    double ko[2][N3 * N3]; /* K R, 3 x k */
    int ok[2];             /* 0: that block's S is not positive definite */
} ftc_update_work;

/* Clear a block's update outputs: y_out (3), its 3x3 of S_out and *nis. */
static inline void clear_outputs(const ftc_block *b) {
    FTC_UNROLL
    for (int i = 0; i < N3; i++) {
        b->y_out[i] = 0.0;
        FTC_UNROLL
        for (int j = 0; j < N3; j++) AT(b->S_out, i, j) = 0.0;
    }
    *b->nis = 0.0;
}

/* Block p's k used rows (where mask; mask NULL: all 3), compacted: the residual y = z - zp
 * (wrapped to (-pi, pi] on angle rows), H's rows, R's rows and columns. */
FTC_INLINE void gather_rows(const ftc_block *b, const int *mask, const int k,
                            ftc_update_work *w, const int p) {
    int a = 0;
    FTC_UNROLL
    for (int i = 0; i < N3; i++) {
        if (mask && !mask[i]) continue;
        const double d = b->z[i] - b->zp[i];
        w->y[p][a] = b->angle[i] ? ftc_wrap(d) : d;
        FTC_UNROLL
        for (int j = 0; j < N3; j++) w->hs[p][a * N3 + j] = AT(b->H, i, j);
        int c = 0;
        FTC_UNROLL
        for (int q = 0; q < N3; q++)
            if (!mask || mask[q]) w->rs[p][a * k + c++] = AT(b->R, i, q);
        a++;
    }
}

/* P H^T and S = H P H^T + R (the matrix eq. 10 inverts) of the Q blocks, H's zero entries
 * skipped; with Q = 2 the blocks' dependency chains side by side. */
FTC_INLINE void innovation_covariance(const int Q, const int k, const ftc_block *blk,
                                      ftc_update_work *w) {
    FTC_UNROLL
    for (int r = 0; r < N3; r++)
        FTC_UNROLL
        for (int b = 0; b < k; b++)
            FTC_UNROLL
            for (int p = 0; p < Q; p++) {
                double acc = 0.0;
                FTC_UNROLL
                for (int j = 0; j < N3; j++) {
                    const double h = w->hs[p][b * N3 + j];
                    if (h != 0.0) acc += AT(blk[p].P, r, j) * h;
                }
                w->po[p][r * k + b] = acc;
            }
    FTC_UNROLL
    for (int a = 0; a < k; a++)
        FTC_UNROLL
        for (int b = 0; b < k; b++)
            FTC_UNROLL
            for (int p = 0; p < Q; p++) {
                double acc = w->rs[p][a * k + b];
                FTC_UNROLL
                for (int j = 0; j < N3; j++) {
                    const double h = w->hs[p][a * N3 + j];
                    if (h != 0.0) acc += h * w->po[p][j * k + b];
                }
                w->so[p][a * k + b] = acc;
            }
}

/* The outputs y_out and S_out (compacted to the used rows), and the right-hand sides
 * [H P | y] of the solve with S. */
FTC_INLINE void store_outputs(const int Q, const int k, const ftc_block *blk,
                              ftc_update_work *w) {
    FTC_UNROLL
    for (int p = 0; p < Q; p++)
        FTC_UNROLL
        for (int a = 0; a < k; a++) {
            blk[p].y_out[a] = w->y[p][a];
            FTC_UNROLL
            for (int b = 0; b < k; b++) AT(blk[p].S_out, a, b) = w->so[p][a * k + b];
            FTC_UNROLL
            for (int j = 0; j < N3; j++) w->ro[p][a * C4 + j] = w->po[p][j * k + a];
            w->ro[p][a * C4 + N3] = w->y[p][a];
        }
}

/* NIS = y^T S^-1 y and x += K y (eq. 11) for the blocks whose S was positive definite;
 * st[p] = k, or -1 (*nis NaN, x untouched). */
FTC_INLINE void correct_mean(const int Q, const int k, const ftc_block *blk,
                             const ftc_update_work *w, int st[]) {
    FTC_UNROLL
    for (int p = 0; p < Q; p++) {
        st[p] = w->ok[p] ? k : -1;
        if (!w->ok[p]) {
            *blk[p].nis = NAN;
            continue;
        }
        double nis = 0.0;
        FTC_UNROLL
        for (int a = 0; a < k; a++) nis += w->y[p][a] * w->ro[p][a * C4 + N3];
        *blk[p].nis = nis;
    }
    FTC_UNROLL
    for (int j = 0; j < N3; j++)
        FTC_UNROLL
        for (int p = 0; p < Q; p++) {
            if (!w->ok[p]) continue;
            double acc = 0.0;
            FTC_UNROLL
            for (int a = 0; a < k; a++) acc += w->ro[p][a * C4 + j] * w->y[p][a];
            blk[p].x[j] += acc;
        }
}

/* I - K H, (I - K H) P and K R of the Q blocks (K^T is ro's first 3 columns). */
FTC_INLINE void joseph_factors(const int Q, const int k, const ftc_block *blk,
                               ftc_update_work *w) {
    FTC_UNROLL
    for (int r = 0; r < N3; r++)
        FTC_UNROLL
        for (int j = 0; j < N3; j++)
            FTC_UNROLL
            for (int p = 0; p < Q; p++) {
                double acc = r == j ? 1.0 : 0.0;
                FTC_UNROLL
                for (int a = 0; a < k; a++)
                    acc -= w->ro[p][a * C4 + r] * w->hs[p][a * N3 + j];
                w->io[p][r * N3 + j] = acc;
            }
    FTC_UNROLL
    for (int r = 0; r < N3; r++)
        FTC_UNROLL
        for (int j = 0; j < N3; j++)
            FTC_UNROLL
            for (int p = 0; p < Q; p++) {
                double acc = 0.0;
                FTC_UNROLL
                for (int q = 0; q < N3; q++) acc += w->io[p][r * N3 + q] * AT(blk[p].P, q, j);
                w->to[p][r * N3 + j] = acc;
            }
    FTC_UNROLL
    for (int r = 0; r < N3; r++)
        FTC_UNROLL
        for (int b = 0; b < k; b++)
            FTC_UNROLL
            for (int p = 0; p < Q; p++) {
                double acc = 0.0;
                FTC_UNROLL
                for (int a = 0; a < k; a++) acc += w->ro[p][a * C4 + r] * w->rs[p][a * k + b];
                w->ko[p][r * k + b] = acc;
            }
}

/* P = (I - K H) P (I - K H)^T + K R K^T (eq. 12 in Joseph form) for the blocks whose S
 * was positive definite, symmetrised: the upper triangle, then mirrored. */
FTC_INLINE void joseph_covariance(const int Q, const int k, const ftc_block *blk,
                                  const ftc_update_work *w) {
    FTC_UNROLL
    for (int r = 0; r < N3; r++)
        FTC_UNROLL
        for (int j = r; j < N3; j++)
            FTC_UNROLL
            for (int p = 0; p < Q; p++) {
                if (!w->ok[p]) continue;
                double acc = 0.0;
                FTC_UNROLL
                for (int q = 0; q < N3; q++) acc += w->to[p][r * N3 + q] * w->io[p][j * N3 + q];
                FTC_UNROLL
                for (int b = 0; b < k; b++) acc += w->ko[p][r * k + b] * w->ro[p][b * C4 + j];
                AT(blk[p].P, r, j) = acc;
            }
    FTC_UNROLL
    for (int p = 0; p < Q; p++) {
        if (!w->ok[p]) continue;
        FTC_UNROLL
        for (int r = 0; r < N3; r++)
            FTC_UNROLL
            for (int j = 0; j < r; j++) AT(blk[p].P, r, j) = AT(blk[p].P, j, r);
    }
}

/* The measurement update of Q (1 or 2) blocks over k used rows each (where mask; mask
 * NULL: all 3 rows): y = z - zp, S = H P H^T + R, K = P H^T S^-1, x += K y, Joseph-form
 * P. The outputs must be cleared (clear_outputs). st[p]: k, or -1 when block p's S is not
 * positive definite (its x and P unchanged, *nis NaN). */
FTC_INLINE void update_blocks(const int Q, const int k, const ftc_block *blk,
                              const int *mask, int st[]) {
    ftc_update_work w;
    w.ok[0] = w.ok[1] = 1;
    /* with a mask, only po's used entries are read, which GCC cannot prove once unrolled */
    if (mask) memset(w.po[0], 0, sizeof(w.po[0]));
    FTC_UNROLL
    for (int p = 0; p < Q; p++) gather_rows(&blk[p], mask, k, &w, p);
    innovation_covariance(Q, k, blk, &w);
    store_outputs(Q, k, blk, &w);
    ftc_chol_solve_q(Q, k, (double *const[]){w.so[0], w.so[1]}, C4,
                     (double *const[]){w.ro[0], w.ro[1]}, w.ok);
    correct_mean(Q, k, blk, &w, st);
    if (Q == 1 && !w.ok[0]) return;
    joseph_factors(Q, k, blk, &w);
    joseph_covariance(Q, k, blk, &w);
}

/* The update of one block with the rows where mask. Returns the rows used (0: nothing
 * changed; -1: S not positive definite). */
static int ekf_update3(const ftc_block *b, const int *mask) {
    clear_outputs(b);
    int k = 0;
    FTC_UNROLL
    for (int i = 0; i < N3; i++)
        if (mask[i]) k++;
    if (k == 0) return 0;
    int st;
    if (k == N3) /* all rows: k known at compile time, the loops unrolled */
        update_blocks(1, N3, b, NULL, &st);
    else
        update_blocks(1, k, b, mask, &st);
    return st;
}

/* ekf_update3 of two blocks that use all their rows, together (the same numbers). */
static void ekf_update3_pair(const ftc_block *blk, int st[2]) {
    clear_outputs(&blk[0]);
    clear_outputs(&blk[1]);
    update_blocks(2, N3, blk, NULL, st);
}

/* --- the filter step ----------------------------------------------------------------- */

void ftc_ekf_reset(ftc_ekf *f, const double mean[FTC_STATE_DIM], const double *cov) {
    memset(f, 0, sizeof(*f));
    for (int j = 0; j < N6; j++) f->mean[j] = mean[j];
    for (int i = 0; i < N6; i++)
        for (int j = 0; j < N6; j++) f->cov[i][j] = cov[i * N6 + j];
}

/* Predict (eq. 15, 9, 17) over fp->substeps sub-steps of fp->dt (one: the paper's), each:
 * A at the state before it (or, with jacobian_predicted, at its predicted heading),
 * x <- f(x, u) with the packet's wheel speeds, P <- A P A^T + Q. */
static inline void predict(const ftc_filter_params *fp, const ftc_packet *pk, double x[N6],
                           double P[N6][N6]) {
    const double dt = fp->dt;
    for (int64_t s = 0; s < fp->substeps; s++) {
        double A[N6][N6];
        if (fp->jacobian_predicted)
            state_jacobian_at(x, x[FTC_THETA] + dt * x[FTC_THETADOT], dt, A);
        else
            state_jacobian_at(x, x[FTC_THETA], dt, A);
        predict_state(x, pk->wheels, fp->wheel_matrix, dt);
        ekf_predict(P, (const double(*)[N6])A, (const double(*)[N6])fp->process_cov);
    }
}

/* The chi-square gate of the camera fix of image (>= 0) in z (FilterConfig.gate): after
 * eq. 27's prediction H's camera rows are the pose's, so S = P_pose + R_camera. Returns
 * image, or -1 (the camera rows dropped from mask, f->gated 1) when the fix fails. */
static inline int64_t gate_camera(const ftc_filter_params *fp, const ftc_image *images,
                                  int64_t image, const double z[N6], int mask[N6],
                                  const double x[N6], const double P[N6][N6],
                                  const double sd[3], ftc_ekf *f) {
    double dv[3];
    camera_variances(fp, images, image, x, sd, dv);
    double y[N3], S[N3][N3], nis;
    for (int i = 0; i < N3; i++) {
        const double r = z[i] - x[i];
        y[i] = (i == 2 && fp->wrap_innovation) ? ftc_wrap(r) : r;
        for (int j = 0; j < N3; j++) S[i][j] = P[i][j] + (i == j ? dv[i] : 0.0);
    }
    if (camera_gate_passes(fp, y, (const double(*)[N3])S, &nis)) return image;
    mask[0] = mask[1] = mask[2] = 0;
    f->gated = 1;
    return -1;
}

/* f's innovation and its covariance, compacted: the kc camera rows, then the ke encoder
 * rows of y_out and S_out (the blocks' outputs); the rest zero. */
static inline void store_innovation(ftc_ekf *f, int kc, int ke, const double y_out[N6],
                                    const double S_out[N6][N6]) {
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

/* The update (eq. 10-12, 16, 18) with the rows where mask: R of eq. 32 (d: the predicted
 * pose's distance to the fused image's centre, image >= 0), h(x) of eq. 31, then the
 * camera rows on the pose and the encoder rows on the velocity as two 3-state updates
 * (after eq. 27's prediction the pose/velocity cross-covariance is exactly zero and H of
 * eq. 33 is block diagonal), the innovation stored in f. Returns the rows used, or -1
 * when an S was not positive definite; *nis = y^T S^-1 y. */
static inline int64_t measurement_update(const ftc_filter_params *fp, const ftc_image *images,
                                         int64_t image, double z[N6], const int mask[N6],
                                         const double sd[3], ftc_ekf *f,
                                         double *nis) {
    double *x = f->mean;
    double R[N6][N6], S_out[N6][N6], zp[N6], y_out[N6], nis_c, nis_e;
    int angle[N6], st[2];
    double cam_var[3];
    camera_variances(fp, images, image, x, sd, cam_var);
    measurement_covariance(z, cam_var, fp->encoder_slope, fp->encoder_floor, R);
    for (int j = 0; j < N6; j++) {
        if (!mask[j]) z[j] = 0.0; /* dropped rows: keep NaN out of all arithmetic */
        angle[j] = j == 2 && fp->wrap_innovation;
    }
    predicted_measurement(fp, x, zp);
    const double *H = &fp->measurement_jacobian[0][0];
    const ftc_block blk[2] = {
        {&x[0], &f->cov[0][0], &z[0], &zp[0], H, &R[0][0], &angle[0], &y_out[0], &S_out[0][0],
         &nis_c},
        {&x[3], &f->cov[3][3], &z[3], &zp[3], H + 3 * N6 + 3, &R[3][3], &angle[3], &y_out[3],
         &S_out[3][3], &nis_e}};
    if (mask[0] && mask[1] && mask[2] && mask[3] && mask[4] && mask[5]) {
        ekf_update3_pair(blk, st); /* a camera fix and all encoders: both blocks together */
    } else {
        st[0] = ekf_update3(&blk[0], &mask[0]);
        st[1] = ekf_update3(&blk[1], &mask[3]);
    }
    if (st[0] < 0 || st[1] < 0) return -1;
    store_innovation(f, st[0], st[1], y_out, (const double(*)[N6])S_out);
    *nis = nis_c + nis_e;
    return st[0] + st[1];
}

void ftc_ekf_step(const ftc_filter_params *fp, const ftc_image *images, const ftc_packet *pk,
                  ftc_ekf *f) {
    double *x = f->mean;
    double z[N6];
    int mask[N6];
    int64_t rejected = 0, rows = 0;
    double nis = 0.0;
    f->bad = 0;
    f->gated = 0;
    predict(fp, pk, x, f->cov);
    int64_t image = assemble_measurement(fp, images, pk, x, z, mask, &rejected);
    if (fp->gate && image >= 0)
        image = gate_camera(fp, images, image, z, mask, x, (const double(*)[N6])f->cov,
                            pk->camera_sd, f);
    if (fp->mode == FTC_MODE_ODOMETRY) {
        if (mask[3] && mask[4] && mask[5]) odometry_velocity(fp, z, x, f->cov);
    } else if (fp->mode != FTC_MODE_MODEL) {
        rows = measurement_update(fp, images, image, z, mask, pk->camera_sd, f, &nis);
        if (rows < 0) {
            f->bad = 1;
            return;
        }
    }
    for (int j = 0; j < N6; j++)
        if (!isfinite(x[j])) {
            f->bad = 1;
            return;
        }
    f->nis = nis;
    f->rows = rows;
    f->fused = (image >= 0 && rows > 3) ? 1 : 0;
    f->rejected = rejected;
}
