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

int64_t ftc_camera_select_in(const ftc_image *images, int64_t n_images, double half_fov,
                             double x, double y, double theta, double *d) {
    int64_t best = -1;
    double best_d = NAN;
    for (int64_t k = 0; k < n_images; k++) {
        const ftc_image *im = &images[k];
        double b1 = ftc_wrap(atan2(im->y1 - y, im->x1 - x) - theta);
        double b2 = ftc_wrap(atan2(im->y2 - y, im->x2 - x) - theta);
        if (fabs(b1) <= half_fov && fabs(b2) <= half_fov) {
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
    out->image = k;
    out->time = (double)r->tick * p->dt;
    out->camera_time = out->camera_valid ? out->time : 0.0;
    for (int j = 0; j < FTC_WHEELS; j++) out->wheels[j] = r->wheels[j];
}
