/* The sensing layer: three dead-wheel encoders (paper eq. 30, noise eq. 32) and the
 * camera, gated on the TRUE pose (noise eq. 32), as ftc_gym.sensors states them, in
 * the same order; a frame with a reading is lost with
 * probability camera_dropout (ftc_gym.config.Camera.dropout). */
#include <math.h>

#include "core.h"
#include "kernels.h"
#include "noise.h"

/* value plus noise of variance slope * value^2 + floor (eq. 32) from a N(0, 1) draw */
static inline double noisy_reading(double value, double slope, double floor_,
                                   double normal) {
    return value + sqrt(slope * value * value + floor_) * normal;
}

/* The bearing test of ftc_gym.sensors.camera_select: |wrap(atan2(dy, dx) - theta)| <= hf
 * for the point at (dx, dy) (in) from the camera. */
static inline int bearing_within(double dx, double dy, double theta, double hf) {
    return fabs(ftc_wrap(atan2(dy, dx) - theta)) <= hf;
}

/* The same decision, made without atan2 when the point is clearly inside or outside the
 * wedge, from its coordinates in the camera's frame (c, s: cos and sin of theta;
 * t: tan(hf)): along the axis f = c dx + s dy, across it g = |c dy - s dx| - t f.
 * Rounding moves f and g by less than 1e-15 (1 + t) r (r = |dx| + |dy|) and the formula's
 * bearing by less than 1e-12 rad (|theta| <= 1e3); a margin of FTC_VIEW_MARGIN (1 + t) r
 * keeps every quick decision more than 1e-10 rad from the edge (t <= 1e5), so it is the
 * formula's. Within the margin (and outside those bounds) the formula decides. */
#define FTC_VIEW_MARGIN 1e-9
static inline int in_view(double dx, double dy, double theta, double hf, double c, double s,
                          double t, int quick) {
    if (quick) {
        const double f = c * dx + s * dy;
        const double g = fabs(c * dy - s * dx) - t * f;
        const double m = FTC_VIEW_MARGIN * (1.0 + t) * (fabs(dx) + fabs(dy));
        if (f > m && g < -m) return 1;
        if (g > m || f < -m) return 0;
    }
    return bearing_within(dx, dy, theta, hf);
}

int64_t ftc_camera_select_in(const ftc_image *images, int64_t n_images, double half_fov,
                             double x, double y, double theta, double *d) {
    int64_t best = -1;
    double best_d = NAN;
    /* the quick test's bounds (see in_view): a field of view below 180 degrees by more
     * than 1e-5 rad, a heading within 1e3 rad of zero */
    const double t = tan(half_fov);
    const int quick = half_fov >= 0.0 && t <= 1e5 && fabs(theta) <= 1e3;
    const double c = quick ? cos(theta) : 0.0;
    const double sn = quick ? sin(theta) : 0.0;
    for (int64_t k = 0; k < n_images; k++) {
        const ftc_image *im = &images[k];
        if (in_view(im->x1 - x, im->y1 - y, theta, half_fov, c, sn, t, quick) &&
            in_view(im->x2 - x, im->y2 - y, theta, half_fov, c, sn, t, quick)) {
            double cx = 0.5 * (im->x1 + im->x2);
            double cy = 0.5 * (im->y1 + im->y2);
            double dk = hypot(cx - x, cy - y);
            if (best < 0 || dk < best_d) {
                best = k;
                best_d = dk;
            }
        }
    }
    if (best >= 0) *d = best_d;
    return best;
}

int64_t ftc_camera_select(const ftc_params *p, const ftc_image *images, double x, double y,
                          double theta, double *d) {
    return ftc_camera_select_in(images, p->n_images, p->half_fov, x, y, theta, d);
}

void ftc_sense(const ftc_params *p, const ftc_image *images, ftc_robot *r, ftc_packet *out) {
    const double *s = r->state;
    double z[FTC_ENCODERS];
    ftc_stream_state st = ftc_stream_load(r->rng[FTC_STREAM_ENCODER]);
    for (int j = 0; j < FTC_ENCODERS; j++) z[j] = ftc_normal(&st);
    ftc_stream_store(r->rng[FTC_STREAM_ENCODER], st);
    double zc[3];
    st = ftc_stream_load(r->rng[FTC_STREAM_CAMERA]);
    for (int j = 0; j < 3; j++) zc[j] = ftc_normal(&st);
    ftc_stream_store(r->rng[FTC_STREAM_CAMERA], st);

    /* the robot's own noise model and camera when its episode was randomized */
    const int own = r->own_model != 0;
    const double enc_slope = own ? r->encoder_slope : p->encoder_slope;
    const double enc_floor = own ? r->encoder_floor : p->encoder_floor;
    const double cam_slope = own ? r->camera_slope : p->camera_slope;
    const double cam_floor = own ? r->camera_floor : p->camera_floor;
    const double half_fov = own ? r->half_fov : p->half_fov;
    const double lim = p->encoder_limit;
    for (int i = 0; i < FTC_ENCODERS; i++) {
        const double *e = p->encoder_matrix[i];
        double v = e[0] * s[FTC_XDOT] + e[1] * s[FTC_YDOT] + e[2] * s[FTC_THETADOT];
        double rd = noisy_reading(v, enc_slope, enc_floor, z[i]);
        out->encoders[i] = ftc_clip(rd, -lim, lim);
    }

    int64_t k = -1;
    double d = 0.0;
    if (p->camera_enabled)
        k = ftc_camera_select_in(images, p->n_images, half_fov, s[FTC_X], s[FTC_Y],
                                 s[FTC_THETA], &d);
    const int always = p->camera_enabled && p->camera_always;
    int deliver = k >= 0 || always;
    if (deliver && p->camera_dropout > 0.0) {
        /* a dropped frame (Camera.dropout): one uniform after the frame's three normals;
         * with no dropout nothing is drawn, so every seed keeps its episode */
        st = ftc_stream_load(r->rng[FTC_STREAM_CAMERA]);
        double u = ftc_unit(ftc_next(&st));
        ftc_stream_store(r->rng[FTC_STREAM_CAMERA], st);
        if (u < p->camera_dropout) deliver = 0;
    }
    if (deliver) {
        if (k < 0) /* the reference code's camera: its "image" at the origin */
            d = sqrt(s[FTC_X] * s[FTC_X] + s[FTC_Y] * s[FTC_Y]);
        double sd = sqrt(cam_slope * d * d + cam_floor);
        out->camera[0] = ftc_clip(s[FTC_X] + sd * zc[0], p->camera_xlo, p->camera_xhi);
        out->camera[1] = ftc_clip(s[FTC_Y] + sd * zc[1], p->camera_ylo, p->camera_yhi);
        double th = s[FTC_THETA] + sd * zc[2];
        if (always)
            out->camera[2] = ftc_clip(th, -p->camera_theta_limit, p->camera_theta_limit);
        else
            out->camera[2] = ftc_wrap(th);
        out->camera_valid = 1;
    } else {
        out->camera[0] = 0.0;
        out->camera[1] = 0.0;
        out->camera[2] = 0.0;
        out->camera_valid = 0;
    }
    r->in_view = k;
    out->image = out->camera_valid ? k : -1; /* a lost frame says no image */
    out->time = (double)r->tick * p->dt;
    out->camera_time = out->camera_valid ? out->time : 0.0;
    for (int j = 0; j < FTC_WHEELS; j++) out->wheels[j] = r->wheels[j];
}
