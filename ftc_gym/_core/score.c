/* The scoring layer, the only one that sees both the truth and the estimate: this step's
 * error, NEES and the episode's accumulators, added as ftc_gym.estimation.metrics.accumulate
 * adds them, in the same order; bit-identical to the goldens in tests/golden/core.json. */
#include <math.h>

#include "core.h"
#include "kernels.h"

void ftc_score_update(const ftc_ekf *f, const double truth[FTC_STATE_DIM], ftc_score *s) {
    double err[FTC_STATE_DIM];
    FTC_UNROLL
    for (int j = 0; j < FTC_STATE_DIM; j++) err[j] = f->mean[j] - truth[j];
    err[FTC_THETA] = ftc_wrap(err[FTC_THETA]);
    /* NEES = err^T P^-1 err. P is block diagonal in every mode by construction (the
     * prediction zeroes the pose/velocity cross-covariance, the updates are per block,
     * odometry mode zeroes it): two 3x3 solves. */
    double l1[3][3], l2[3][3], s1[3], s2[3];
    FTC_UNROLL
    for (int a = 0; a < 3; a++) {
        s1[a] = err[a];
        s2[a] = err[3 + a];
        FTC_UNROLL
        for (int b = 0; b < 3; b++) {
            l1[a][b] = f->cov[a][b];
            l2[a][b] = f->cov[3 + a][3 + b];
        }
    }
    double nees = NAN;
    int ok = 1;
    ftc_chol_solve_q(1, 3, (double *const[]){&l1[0][0]}, 1, (double *const[]){s1}, &ok);
    if (ok) ftc_chol_solve_q(1, 3, (double *const[]){&l2[0][0]}, 1, (double *const[]){s2}, &ok);
    if (ok) {
        nees = 0.0;
        FTC_UNROLL
        for (int a = 0; a < 3; a++) nees += err[a] * s1[a];
        FTC_UNROLL
        for (int a = 0; a < 3; a++) nees += err[3 + a] * s2[a];
    }
    s->nees = nees;
    FTC_UNROLL
    for (int j = 0; j < FTC_STATE_DIM; j++) s->error[j] = err[j];
    /* the accumulators (metrics.accumulate) */
    FTC_UNROLL
    for (int i = 0; i < FTC_STATE_DIM; i++) s->sq_error[i] += err[i] * err[i];
    s->distance += sqrt(err[0] * err[0] + err[1] * err[1]);
    s->nees_sum += nees;
    s->steps += 1.0;
    if (f->fused) s->fixes += 1.0;
    if (f->rows > 0) {
        s->nis_sum += f->nis;
        s->nis_dof += (double)f->rows;
        s->nis_steps += 1.0;
    }
}

void ftc_score_summary(const ftc_score *s, double out[FTC_SUMMARY_DIM]) {
    const double n = s->steps > 1.0 ? s->steps : 1.0; /* np.maximum(steps, 1) */
    double ms[FTC_STATE_DIM];
    FTC_UNROLL
    for (int i = 0; i < FTC_STATE_DIM; i++) ms[i] = s->sq_error[i] / n;
    out[0] = sqrt(ms[0]);          /* rmse_x */
    out[1] = sqrt(ms[1]);          /* rmse_y */
    out[2] = sqrt(ms[0] + ms[1]);  /* rmse_xy */
    out[3] = sqrt(ms[2]);          /* rmse_theta */
    out[4] = sqrt(ms[3]);          /* rmse_xdot */
    out[5] = sqrt(ms[4]);          /* rmse_ydot */
    out[6] = sqrt(ms[5]);          /* rmse_thetadot */
    out[7] = sqrt(s->distance / n);  /* paper_xy */
    out[8] = s->nees_sum / n;        /* mean_nees */
    out[9] = s->nis_steps > 0.0
                 ? s->nis_sum / (s->nis_steps > 1.0 ? s->nis_steps : 1.0)
                 : 0.0;              /* mean_nis */
    out[10] = s->fixes;              /* camera_fixes */
    out[11] = s->steps;              /* steps */
    out[12] = hypot(s->error[0], s->error[1]);  /* final_position_error */
}
