/* Recovery from a lost estimate (FilterConfig.recovery): a gate alone locks a filter
 * that is far off out of the very fixes that would correct it. When fp->recovery
 * consecutive fixes fail the gate while agreeing with each other (their pose
 * innovations, fix minus estimate, within fp->recovery_tolerance of the run's first:
 * after a kidnap the estimate follows the odometry, so the innovation stays put, while
 * wild fixes scatter), the estimator restarts at the last fix's position and the run's
 * mean heading, with the pose's variances fp->recovery_variance, its velocity and the velocity block of the
 * covariance kept. Any estimator: the restart is its own reset (the PF redraws). */
#include <math.h>
#include <string.h>

#include "core.h"
#include "kernels.h"

/* The restart: mean at the fix's pose (heading kept continuous), the pose rows and
 * columns of the covariance replaced by the recovery variances. */
static void restart(const ftc_filter_params *fp, const double y[3], ftc_ekf *f,
                    ftc_particle *particles, ftc_pf_state *pf) {
    double mean[FTC_STATE_DIM], cov[FTC_STATE_DIM * FTC_STATE_DIM];
    memcpy(mean, f->mean, sizeof(mean));
    for (int j = 0; j < 3; j++) mean[j] += y[j];
    for (int i = 0; i < FTC_STATE_DIM; i++)
        for (int j = 0; j < FTC_STATE_DIM; j++)
            cov[i * FTC_STATE_DIM + j] = (i < 3 || j < 3) ? 0.0 : f->cov[i][j];
    cov[0] = cov[FTC_STATE_DIM + 1] = fp->recovery_variance[0];
    cov[2 * FTC_STATE_DIM + 2] = fp->recovery_variance[1];
    const ftc_ekf step = *f; /* the step's outputs survive the reset */
    ftc_estimator_reset(fp, f, mean, cov, particles, pf);
    memcpy(f->innovation, step.innovation, sizeof(f->innovation));
    memcpy(f->innovation_cov, step.innovation_cov, sizeof(f->innovation_cov));
    f->nis = step.nis;
    f->rows = step.rows;
    f->fused = step.fused;
    f->rejected = step.rejected;
    f->gated = step.gated;
    f->late = step.late;
    f->stale = step.stale;
    f->replayed = step.replayed;
    f->last_capture = step.last_capture;
    f->bad = f->bad || step.bad;
    f->recovered = 1;
}

void ftc_recover(const ftc_filter_params *fp, const ftc_packet *pk, ftc_ekf *f,
                 ftc_particle *particles, ftc_pf_state *pf) {
    f->recovered = 0;
    if (!pk->camera_valid || f->stale) return; /* no fix: the run goes on */
    if (!f->gated) {
        f->gate_run = 0;
        return;
    }
    const double y[3] = {pk->camera[0] - f->mean[FTC_X], pk->camera[1] - f->mean[FTC_Y],
                         ftc_wrap(pk->camera[2] - f->mean[FTC_THETA])};
    const double *r = f->run_innovation;
    if (f->gate_run > 0 && (hypot(y[0] - r[0], y[1] - r[1]) > fp->recovery_tolerance[0] ||
                            fabs(ftc_wrap(y[2] - r[2])) > fp->recovery_tolerance[1]))
        f->gate_run = 0;
    if (f->gate_run == 0) {
        memcpy(f->run_innovation, y, sizeof(y));
        f->run_heading[0] = f->run_heading[1] = 0.0;
    }
    f->gate_run++;
    f->run_heading[0] += sin(y[2]);
    f->run_heading[1] += cos(y[2]);
    if (f->gate_run < fp->recovery) return;
    /* the camera's heading is noisy (the paper's: the position's variance, in rad^2):
     * the run's circular mean, with the last fix's position */
    const double yr[3] = {y[0], y[1], atan2(f->run_heading[0], f->run_heading[1])};
    restart(fp, yr, f, particles, pf);
}
