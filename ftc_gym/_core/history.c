/* Latency compensation (FilterConfig.latency_compensation): each robot keeps a ring of
 * its last fp->history filter steps, the estimate before the step and the step's packet.
 * A fix whose capture lies before the current step (a camera with latency) is put in the
 * packet of the step that holds its capture, the estimate is restored to before that
 * step, and that step and every later one are run again to now: the fix changes the
 * estimate as if it had arrived at once. WPILib's pose estimators replayed their
 * buffered inputs so before 2024 (today they offset the vision-corrected pose at the
 * capture by the odometry since), and Pedro Pathing's FusionLocalizer replays forward
 * from the capture (todays-robots.md, section 3). A fix older
 * than the ring, or captured before the newest fix already received, is dropped and
 * counted (ftc_ekf.stale). For any estimator whose whole state is its mean and
 * covariance: the EKF and the UKF. */
#include <math.h>
#include <string.h>

#include "core.h"

/* Times are whole truth steps (>= 0.1 ms apart): this tolerance only absorbs rounding. */
#define TIME_TOL 1e-7

/* The ring's k-th oldest entry of robot f (0 <= k < f->hist_count). */
static inline ftc_hist *entry(const ftc_filter_params *fp, ftc_hist *h, const ftc_ekf *f,
                              int64_t k) {
    return &h[(f->hist_head + k) % fp->history];
}

/* Append the step about to run: the estimate before it and its packet. */
static void remember(const ftc_filter_params *fp, ftc_hist *h, ftc_ekf *f,
                     const ftc_packet *pk) {
    ftc_hist *e;
    if (f->hist_count < fp->history) {
        e = entry(fp, h, f, f->hist_count);
        f->hist_count++;
    } else {
        e = &h[f->hist_head];
        f->hist_head = (f->hist_head + 1) % fp->history;
    }
    memcpy(e->mean, f->mean, sizeof(e->mean));
    memcpy(e->cov, f->cov, sizeof(e->cov));
    e->packet = *pk;
}

/* The ring's entry whose step holds capture time c ((t - period, t]), or -1. */
static int64_t step_of(const ftc_filter_params *fp, ftc_hist *h, const ftc_ekf *f, double c) {
    const double period = fp->dt * (double)fp->substeps;
    for (int64_t k = f->hist_count - 1; k >= 0; k--) {
        const double t = entry(fp, h, f, k)->packet.time;
        if (c <= t + TIME_TOL && c > t - period + TIME_TOL) return k;
        if (c > t + TIME_TOL) return -1;
    }
    return -1;
}

/* Put fix pk in entry k's packet and run steps k.. of the ring again from entry k's
 * estimate. Returns 0, or 1 when the estimate became non-finite (f->bad). */
static int replay(const ftc_filter_params *fp, const ftc_image *images, ftc_hist *h,
                  ftc_ekf *f, int64_t k, const ftc_packet *pk, int64_t *fused, int64_t *gated) {
    ftc_hist *e = entry(fp, h, f, k);
    memcpy(e->packet.camera, pk->camera, sizeof(pk->camera));
    memcpy(e->packet.camera_sd, pk->camera_sd, sizeof(pk->camera_sd));
    e->packet.camera_time = pk->camera_time;
    e->packet.camera_valid = 1;
    e->packet.image = pk->image;
    memcpy(f->mean, e->mean, sizeof(f->mean));
    memcpy(f->cov, e->cov, sizeof(f->cov));
    for (int64_t j = k; j < f->hist_count; j++) {
        e = entry(fp, h, f, j);
        if (j > k) {
            memcpy(e->mean, f->mean, sizeof(e->mean));
            memcpy(e->cov, f->cov, sizeof(e->cov));
        }
        ftc_estimator_step(fp, images, &e->packet, f, NULL, NULL, NULL);
        if (f->bad) return 1;
        if (j == k) {
            *fused = f->fused;
            *gated = f->gated;
        }
    }
    f->replayed = f->hist_count - k;
    return 0;
}

void ftc_compensated_step(const ftc_filter_params *fp, const ftc_image *images,
                          const ftc_packet *pk, ftc_ekf *f, ftc_hist *h) {
    const double period = fp->dt * (double)fp->substeps;
    const int has_fix = pk->camera_valid != 0;
    const int late = has_fix && pk->camera_time <= pk->time - period + TIME_TOL;
    int64_t fused = 0, gated = 0, stale = 0;
    f->replayed = 0;
    if (has_fix && pk->camera_time < f->last_capture - TIME_TOL)
        stale = 1; /* out of order: captured before a fix already received */
    ftc_packet now = *pk;
    if (late || stale) { /* this step runs without the fix */
        memset(now.camera, 0, sizeof(now.camera));
        memset(now.camera_sd, 0, sizeof(now.camera_sd));
        now.camera_time = 0.0;
        now.camera_valid = 0;
        now.image = -1;
    }
    if (late && !stale) {
        const int64_t k = step_of(fp, h, f, pk->camera_time);
        if (k < 0) stale = 1; /* older than the ring */
        else if (replay(fp, images, h, f, k, pk, &fused, &gated)) return;
    }
    if (has_fix && !stale) f->last_capture = pk->camera_time;
    remember(fp, h, f, &now);
    ftc_estimator_step(fp, images, &now, f, NULL, NULL, NULL);
    if (late && !stale && !f->bad) {
        f->fused = fused;
        f->gated = gated;
    }
    f->stale = stale;
    f->late = late && !stale && fused;
}
