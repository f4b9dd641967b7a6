/* The simulation layer: wheel saturation and the 1 ms truth (paper eq. 22-26), as
 * ftc_gym.simulator.control_step and ftc_gym.dynamics do it, in the same order. */
#include <math.h>

#include "core.h"
#include "kernels.h"
#include "noise.h"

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

void ftc_simulate(const ftc_params *p, ftc_robot *r, const double action[FTC_WHEELS]) {
    double bv[FTC_BODY];
    for (int j = 0; j < FTC_WHEELS; j++)
        r->wheels[j] = ftc_clip(action[j], -1.0, 1.0) * p->max_wheel_speed;
    body_velocity_of(p->wheel_matrix, r->wheels, bv);
    double *s = r->state;
    const double dt = p->dt, sp = p->std_pos, sv = p->std_vel;
    ftc_stream_state st = ftc_stream_load(r->rng[FTC_STREAM_PROCESS]);
    for (int64_t k = 0; k < p->substeps; k++) {
        /* eq. 25 plus the process noise of eq. 26 (six normals per truth step, drawn in
         * the order numba draws the step's block of 6 * substeps) */
        double z[FTC_STATE_DIM];
        for (int j = 0; j < FTC_STATE_DIM; j++) z[j] = ftc_normal(&st);
        transition(s, bv, dt);
        s[FTC_X] += sp * z[0];
        s[FTC_Y] += sp * z[1];
        s[FTC_THETA] += sp * z[2];
        s[FTC_XDOT] += sv * z[3];
        s[FTC_YDOT] += sv * z[4];
        s[FTC_THETADOT] += sv * z[5];
    }
    ftc_stream_store(r->rng[FTC_STREAM_PROCESS], st);
    r->tick += p->substeps;
}
