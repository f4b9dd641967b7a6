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
 * counted (ftc_ekf.stale). Any built-in estimator: the particle filter's particles and
 * random stream are remembered with each step, so its replay is the run it would have
 * had with the fix on time. */
#include <math.h>
#include <string.h>

#include "core.h"

/* Times are whole truth steps (>= 0.1 ms apart): this tolerance only absorbs rounding. */
#define TIME_TOL 1e-7

/* A robot's ring and what it remembers: its steps, and a particle filter's particles
 * and own state (NULL for the others). */
typedef struct ring {
    ftc_hist *h;
    ftc_particle *hp;   /* the ring's particles: fp->history x fp->particles */
    ftc_particle *pts;  /* the filter's particles now */
    ftc_pf_state *pf;   /* its own state now */
} ring;

/* The slot of the ring's k-th oldest entry of robot f (0 <= k < f->hist_count). */
static inline int64_t slot_of(const ftc_filter_params *fp, const ftc_ekf *f, int64_t k) {
    return (f->hist_head + k) % fp->history;
}

/* Store the filter's state now in slot s: the estimate, and the PF's particles and own
 * state. */
static void save(const ftc_filter_params *fp, const ring *r, const ftc_ekf *f, int64_t s) {
    ftc_hist *e = &r->h[s];
    memcpy(e->mean, f->mean, sizeof(e->mean));
    memcpy(e->cov, f->cov, sizeof(e->cov));
    e->last_time = f->last_time;
    if (r->pts == NULL) return;
    memcpy(&r->hp[s * fp->particles], r->pts, sizeof(ftc_particle) * (size_t)fp->particles);
    e->pf = *r->pf;
}

/* Put the filter back to slot s's state. */
static void restore(const ftc_filter_params *fp, const ring *r, ftc_ekf *f, int64_t s) {
    const ftc_hist *e = &r->h[s];
    memcpy(f->mean, e->mean, sizeof(f->mean));
    memcpy(f->cov, e->cov, sizeof(f->cov));
    f->last_time = e->last_time;
    if (r->pts == NULL) return;
    memcpy(r->pts, &r->hp[s * fp->particles], sizeof(ftc_particle) * (size_t)fp->particles);
    *r->pf = e->pf;
}

/* Append the step about to run: the filter's state before it and its packet. */
static void remember(const ftc_filter_params *fp, const ring *r, ftc_ekf *f,
                     const ftc_packet *pk) {
    int64_t s;
    if (f->hist_count < fp->history) {
        s = slot_of(fp, f, f->hist_count);
        f->hist_count++;
    } else {
        s = f->hist_head;
        f->hist_head = (f->hist_head + 1) % fp->history;
    }
    save(fp, r, f, s);
    r->h[s].packet = *pk;
}

/* The ring's entry whose step holds capture time c ((its previous time, its time]), or
 * -1. */
static int64_t step_of(const ftc_filter_params *fp, const ftc_hist *h, const ftc_ekf *f,
                       double c) {
    for (int64_t k = f->hist_count - 1; k >= 0; k--) {
        const ftc_hist *e = &h[slot_of(fp, f, k)];
        if (c <= e->packet.time + TIME_TOL && c > e->last_time + TIME_TOL) return k;
        if (c > e->packet.time + TIME_TOL) return -1;
    }
    return -1;
}

/* Put fix pk in entry k's packet and run steps k.. of the ring again from entry k's
 * state. Returns 0, or 1 when the estimate became non-finite (f->bad). */
static int replay(const ftc_filter_params *fp, const ftc_image *images, const ring *r,
                  ftc_ekf *f, int64_t k, const ftc_packet *pk, int64_t *fused, int64_t *gated) {
    ftc_packet *e = &r->h[slot_of(fp, f, k)].packet;
    memcpy(e->camera, pk->camera, sizeof(pk->camera));
    memcpy(e->camera_sd, pk->camera_sd, sizeof(pk->camera_sd));
    e->camera_time = pk->camera_time;
    e->camera_valid = 1;
    e->image = pk->image;
    restore(fp, r, f, slot_of(fp, f, k));
    for (int64_t j = k; j < f->hist_count; j++) {
        const int64_t s = slot_of(fp, f, j);
        if (j > k) save(fp, r, f, s);
        ftc_estimator_step(fp, images, &r->h[s].packet, f, r->pts, r->pf, NULL, NULL);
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
                          const ftc_packet *pk, ftc_ekf *f, ftc_particle *particles,
                          ftc_pf_state *pf, ftc_hist *hist, ftc_particle *hist_particles) {
    const ring rg = {hist, hist_particles, particles, pf}, *r = &rg;
    const int has_fix = pk->camera_valid != 0;
    const int late = has_fix && pk->camera_time <= f->last_time + TIME_TOL;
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
        const int64_t k = step_of(fp, hist, f, pk->camera_time);
        if (k < 0) stale = 1; /* older than the ring */
        else if (replay(fp, images, r, f, k, pk, &fused, &gated)) return;
    }
    if (has_fix && !stale) f->last_capture = pk->camera_time;
    remember(fp, r, f, &now);
    ftc_estimator_step(fp, images, &now, f, particles, pf, NULL, NULL);
    if (late && !stale && !f->bad) {
        f->fused = fused;
        f->gated = gated;
    }
    f->stale = stale;
    f->late = late && !stale && fused;
}
