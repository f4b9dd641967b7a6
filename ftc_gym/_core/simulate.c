/* The simulation layer: wheel saturation and the 1 ms truth (paper eq. 22-26), with
 * ftc_gym.dynamics' operations in the same order; bit-identical to the goldens in
 * tests/golden/core.json. */
#include <math.h>

#include "core.h"
#include "kernels.h"
#include "noise.h"

/* truth steps whose process normals are drawn together (stack scratch: 6 per step) */
#define FTC_SUBSTEP_BLOCK 32

static inline int64_t ftc_min_i64(int64_t a, int64_t b) { return a < b ? a : b; }

/* out = M wheels: the body velocity (in/s, rad/s) of wheel speeds (rad/s), eq. 24. */
static inline void body_velocity_of(const double m[FTC_BODY][FTC_WHEELS],
                                    const double wheels[FTC_WHEELS], double out[FTC_BODY]) {
    for (int i = 0; i < FTC_BODY; i++) {
        double acc = 0.0;
        for (int j = 0; j < FTC_WHEELS; j++) acc += m[i][j] * wheels[j];
        out[i] = acc;
    }
}

/* s <- f(s, u) over dt (eq. 25), noise-free: the position moves with the previous body
 * velocity rotated into the field frame (eq. 22), the velocity becomes bv (eq. 24). */
static inline void transition(double s[FTC_STATE_DIM], const double bv[FTC_BODY], double dt) {
    double c = cos(s[FTC_THETA]);
    double sn = sin(s[FTC_THETA]);
    double vx = s[FTC_XDOT];
    double vy = s[FTC_YDOT];
    s[FTC_X] += dt * (vx * c - vy * sn);
    s[FTC_Y] += dt * (vx * sn + vy * c);
    s[FTC_THETA] += dt * s[FTC_THETADOT];
    s[FTC_XDOT] = bv[0];
    s[FTC_YDOT] = bv[1];
    s[FTC_THETADOT] = bv[2];
}

/* One truth step of s from the process normals zk (six): eq. 25 plus the noise of
 * eq. 26, position noise sp and velocity noise sv. */
static inline void truth_step(double s[FTC_STATE_DIM], const double bv[FTC_BODY], double dt,
                              double sp, double sv, const double *zk) {
    transition(s, bv, dt);
    s[FTC_X] += sp * zk[0];
    s[FTC_Y] += sp * zk[1];
    s[FTC_THETA] += sp * zk[2];
    s[FTC_XDOT] += sv * zk[3];
    s[FTC_YDOT] += sv * zk[4];
    s[FTC_THETADOT] += sv * zk[5];
}

void ftc_simulate(const ftc_params *p, const ftc_image *images, ftc_robot *r,
                  const double action[FTC_WHEELS]) {
    double bv[FTC_BODY];
    for (int j = 0; j < FTC_WHEELS; j++)
        r->wheels[j] = ftc_clip(action[j], -1.0, 1.0) * p->max_wheel_speed;
    body_velocity_of(p->wheel_matrix, r->wheels, bv);
    double *s = r->state;
    const double dt = p->dt;
    /* the robot's own noise model when its episode was randomized, else the world's */
    const double sp = r->own_model ? r->std_pos : p->std_pos;
    const double sv = r->own_model ? r->std_vel : p->std_vel;
    ftc_stream_state st = ftc_stream_load(r->rng[FTC_STREAM_PROCESS]);
    /* The process normals (six per truth step) are drawn a block of truth steps at a
     * time, then the block is integrated: the same numbers in the same order as drawing
     * all 6 * substeps at once, and the integration's sin/cos calls overlap without
     * the draws' branch mispredictions between them (~1.6x faster than interleaved). */
    double z[FTC_STATE_DIM * FTC_SUBSTEP_BLOCK];
    const int64_t tick0 = r->tick;
    const int timed = p->camera_rate > 0.0;
    for (int64_t k0 = 0; k0 < p->substeps; k0 += FTC_SUBSTEP_BLOCK) {
        const int64_t nk = ftc_min_i64(FTC_SUBSTEP_BLOCK, p->substeps - k0);
        for (int64_t j = 0; j < FTC_STATE_DIM * nk; j++) z[j] = ftc_normal(&st);
        if (!timed) {
            for (int64_t k = 0; k < nk; k++) truth_step(s, bv, dt, sp, sv, &z[FTC_STATE_DIM * k]);
            continue;
        }
        /* a camera at its own rate sees the truth of the step it captures at */
        for (int64_t k = 0; k < nk; k++) {
            truth_step(s, bv, dt, sp, sv, &z[FTC_STATE_DIM * k]);
            r->tick = tick0 + k0 + k + 1;
            ftc_camera_due(p, images, r);
        }
    }
    ftc_stream_store(r->rng[FTC_STREAM_PROCESS], st);
    r->tick = tick0 + p->substeps;
}
