/* The paper's model as every built-in estimator uses it (ftc_gym.estimation.models): f of
 * eq. 25 (and its sub-stepped form), h of eq. 31, R of eq. 32, the measurement z of eq. 21
 * read from the packet, and the camera's chi-square gate. ekf.c, ukf.c and pf.c include
 * it, so the three filters share one statement of the model. */
#ifndef FTC_FILTER_MODEL_H
#define FTC_FILTER_MODEL_H

#include <math.h>

#include "core.h"
#include "kernels.h"

enum { N6 = FTC_STATE_DIM, N3 = 3 };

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

/* x <- f(x, u) over one filter step: fp->substeps sub-steps of fp->dt (one: eq. 25 over
 * the whole period, the paper's; more: the truth's order, the first sub-step with the
 * previous velocity, the rest with M u). */
static inline void predict_mean(const ftc_filter_params *fp, double x[N6],
                                const double u[FTC_WHEELS]) {
    for (int64_t s = 0; s < fp->substeps; s++) predict_state(x, u, fp->wheel_matrix, fp->dt);
}

/* R (diagonal): the camera rows' variances cam_var (camera_variances), the encoder rows
 * enc_slope E_i^2 + enc_floor of eq. 32 from the readings z. */
static inline void measurement_covariance(const double z[N6], const double cam_var[3],
                                          double enc_slope, double enc_floor, double R[N6][N6]) {
    memset(R, 0, sizeof(double) * N6 * N6);
    for (int i = 0; i < 3; i++) {
        R[i][i] = cam_var[i];
        R[3 + i][3 + i] = enc_slope * z[3 + i] * z[3 + i] + enc_floor;
    }
}

/* v rounded to float32 (to nearest), as numpy's astype(float32) then back to float64.
 * Out of line on purpose: GCC 12.2's SLP vectorizer, given this conversion inlined in the
 * packet-reading loop, stored two of the six readings unconverted (observed; see the
 * float32 test of tests/test_core_filter.py). */
__attribute__((noinline)) static double to_float32(double v) {
    const volatile float f = (float)v;
    return (double)f;
}

/* The measurement z = [x_m, y_m, theta_m, E_L, E_R, E_a] of eq. 21 from the packet (its
 * readings rounded to float32 first with readings_float32) and mask, the rows to use:
 * the finite encoder readings; the camera's when the mode fuses it, the camera reported
 * a reading, an image is in view (of the true pose, or with gate_predicted of the
 * predicted pose x) and all three are finite. Adds the non-finite readings looked at to
 * *rejected. Returns the image whose reading is fused, or -1. */
static inline int64_t assemble_measurement(const ftc_filter_params *fp,
                                           const ftc_image *images, const ftc_packet *pk,
                                           const double x[N6], double z[N6], int mask[N6],
                                           int64_t *rejected) {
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
            ++*rejected;
    }
    if (fp->mode != FTC_MODE_MODEL_ODOMETRY_CAMERA || pk->camera_valid == 0) return -1;
    int64_t image = pk->image;
    if (fp->gate_predicted) {
        /* the reference code: fuse the reading when an image is in view of the PREDICTED
         * pose, whatever the true camera saw */
        double unused = 0.0, c[3];
        ftc_camera_pose(fp->camera_mounted, fp->camera_mount, x, c);
        image = ftc_camera_select_in(images, fp->n_images, fp->half_fov, c[0], c[1], c[2],
                                     NULL, &unused);
    }
    if (image < 0) return -1;
    int finite = 1;
    for (int j = 0; j < 3; j++) {
        if (isfinite(z[j])) {
            mask[j] = 1;
        } else {
            ++*rejected;
            finite = 0;
        }
    }
    if (finite) return image;
    mask[0] = mask[1] = mask[2] = 0;
    return -1;
}

/* zp = h(x) of eq. 31: the pose, and the encoder readings E v of the velocity (eq. 30). */
static inline void predicted_measurement(const ftc_filter_params *fp, const double x[N6],
                                         double zp[N6]) {
    zp[0] = x[FTC_X];
    zp[1] = x[FTC_Y];
    zp[2] = x[FTC_THETA];
    for (int i = 0; i < 3; i++) {
        const double *e = fp->encoder_matrix[i];
        zp[3 + i] = e[0] * x[FTC_XDOT] + e[1] * x[FTC_YDOT] + e[2] * x[FTC_THETADOT];
    }
}

/* Mode odometry with all three encoder readings: the limit of an uninformative velocity
 * prediction (ftc_gym.estimation.modes), v = E^-1 z_enc, P_vv = E^-1 R_enc E^-T and a
 * zero pose/velocity cross-covariance; the pose keeps its prediction. */
static inline void odometry_velocity(const ftc_filter_params *fp, const double z[N6],
                                     double x[N6], double P[N6][N6]) {
    const double (*einv)[3] = fp->encoder_inverse;
    double R[N6][N6];
    const double unused[3] = {1.0, 1.0, 1.0}; /* the camera rows are not read */
    measurement_covariance(z, unused, fp->encoder_slope, fp->encoder_floor, R);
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

/* The camera's chi-square gate (FilterConfig.gate): whether a fix of the pose rows
 * with residual y (3, heading wrapped) and innovation covariance S (3x3: the predicted
 * pose's covariance plus R's camera rows) passes: y^T S^-1 y <= the threshold of 3 rows.
 * A fix whose S is not positive definite fails. *nis: y^T S^-1 y (NaN then). */
static inline int camera_gate_passes(const ftc_filter_params *fp, const double y[N3],
                                     const double S[N3][N3], double *nis) {
    double l[N3 * N3], w[N3];
    for (int i = 0; i < N3; i++) {
        w[i] = y[i];
        for (int j = 0; j < N3; j++) l[i * N3 + j] = S[i][j];
    }
    int ok = 1;
    ftc_chol_solve_q(1, N3, (double *const[]){l}, 1, (double *const[]){w}, &ok);
    if (!ok) {
        *nis = NAN;
        return 0;
    }
    double q = 0.0;
    for (int i = 0; i < N3; i++) q += y[i] * w[i];
    *nis = q;
    return q <= fp->gate_threshold[N3];
}

/* The camera rows' distance d (in) of eq. 32: from the camera of pose x (x, y, theta;
 * the camera at fp->camera_mount on the robot) to the centre of image (>= 0), else 0. */
static inline double image_distance(const ftc_filter_params *fp, const ftc_image *images,
                                    int64_t image, const double *x) {
    if (image < 0) return 0.0;
    const ftc_image *im = &images[image];
    double c[3];
    ftc_camera_pose(fp->camera_mounted, fp->camera_mount, x, c);
    return hypot(c[0] - 0.5 * (im->x1 + im->x2), c[1] - 0.5 * (im->y1 + im->y2));
}

/* The camera rows' variances (in^2, in^2, rad^2): the fix's own standard deviations
 * squared when the camera reports them (an AprilTag fix: the packet's camera_sd > 0),
 * else eq. 32's camera_slope d^2 + camera_floor for all three rows, d from the camera of
 * pose x to the fused image's centre. */
static inline void camera_variances(const ftc_filter_params *fp, const ftc_image *images,
                                    int64_t image, const double *x, const double sd[3],
                                    double var[3]) {
    if (sd[0] > 0.0) {
        for (int j = 0; j < 3; j++) var[j] = sd[j] * sd[j];
        return;
    }
    const double d = image_distance(fp, images, image, x);
    var[0] = var[1] = var[2] = fp->camera_slope * d * d + fp->camera_floor;
}

#endif
