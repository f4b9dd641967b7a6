/* The sensing layer: three dead-wheel encoders (paper eq. 30, noise eq. 32) and the
 * camera, gated on the TRUE pose (noise eq. 32), as ftc_gym.sensors states them, in
 * the same order; a frame with a reading is lost with
 * probability camera_dropout (ftc_gym.config.Camera.dropout); a camera at its own rate
 * (camera_rate, Camera.rate) takes its frames at their truth steps. */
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

/* Whether the segment p0 + t (p1 - p0), t in [0, 1], enters the open rectangle
 * (Liang-Barsky clipping: the parameter interval inside each slab). */
static int segment_hits_rect(double x0, double y0, double x1, double y1, const double *r) {
    const double dx = x1 - x0, dy = y1 - y0;
    const double q[4] = {x0 - r[0], r[1] - x0, y0 - r[2], r[3] - y0};
    const double pp[4] = {-dx, dx, -dy, dy};
    double lo = 0.0, hi = 1.0;
    for (int i = 0; i < 4; i++) {
        if (pp[i] == 0.0) {
            if (q[i] <= 0.0) return 0; /* parallel, outside (or on) this side */
            continue;
        }
        const double t = q[i] / pp[i];
        if (pp[i] < 0.0)
            lo = ftc_max(lo, t);
        else
            hi = ftc_min(hi, t);
    }
    return lo < hi;
}

/* Whether the segment passes within the circle's radius of its centre (c: cx, cy, r). */
static int segment_hits_circle(double x0, double y0, double x1, double y1, const double *c) {
    const double dx = x1 - x0, dy = y1 - y0, l2 = dx * dx + dy * dy;
    double t = l2 > 0.0 ? ((c[0] - x0) * dx + (c[1] - y0) * dy) / l2 : 0.0;
    t = ftc_clip(t, 0.0, 1.0);
    return hypot(x0 + t * dx - c[0], y0 + t * dy - c[1]) < c[2];
}

int ftc_sight_blocked(const ftc_params *p, double x0, double y0, double x1, double y1) {
    for (int64_t k = 0; k < p->n_obstacles; k++) {
        const double *o = p->obstacle[k];
        if (p->obstacle_kind[k] == 0 ? segment_hits_rect(x0, y0, x1, y1, o)
                                     : segment_hits_circle(x0, y0, x1, y1, o))
            return 1;
    }
    return 0;
}

int64_t ftc_camera_select_in(const ftc_image *images, int64_t n_images, double half_fov,
                             double x, double y, double theta, const ftc_params *occluders,
                             double *d) {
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
            if (occluders != NULL && occluders->n_obstacles > 0 &&
                ftc_sight_blocked(occluders, x, y, cx, cy))
                continue;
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
    return ftc_camera_select_in(images, p->n_images, p->half_fov, x, y, theta, p, d);
}

/* The AprilTag camera (params tag_camera 1, Camera's tag settings): the tags the camera
 * at pose c sees, and the fix's standard deviations sd (in, in, rad) for per-tag sds
 * sd_pos, sd_head at distance 0 face on. A tag is seen when it lies within tag_range *
 * size of the camera, faces it within tag_max_angle (the angle between its normal and
 * the line to the camera), and its left and right edges lie in the horizontal field of
 * view and its top and bottom edges in the vertical one (camera_height, camera_pitch).
 * Each seen tag's sds are the base ones times (1 + (D / tag_sd_distance)^2) / cos(angle)
 * (D: the camera's distance to it; PhotonVision's 1 + d^2/30 in metres, and the
 * foreshortening of an oblique view); several tags combine as independent fixes
 * (inverse-variance). Returns the nearest seen tag, or -1; *count: how many. */
static int64_t tags_seen(const ftc_params *p, const ftc_image *tags, const double c[3],
                         double half_fov, double sd_pos, double sd_head, double sd[3],
                         int64_t *count) {
    int64_t best = -1;
    double best_d = 0.0, info = 0.0;
    const double cos_max = cos(p->tag_max_angle);
    *count = 0;
    for (int64_t k = 0; k < p->n_images; k++) {
        const ftc_image *t = &tags[k];
        const double dx = t->x1 - c[0], dy = t->y1 - c[1], dz = t->z - p->camera_height;
        const double r = hypot(dx, dy), dist = sqrt(r * r + dz * dz);
        if (!(dist > 0.0) || dist > p->tag_range * t->size) continue;
        const double cosa = -(t->nx * dx + t->ny * dy + t->nz * dz) / dist;
        if (cosa < cos_max) continue;
        const double h = hypot(t->nx, t->ny), half = 0.5 * t->size;
        const double tx = h > 1e-12 ? -t->ny / h : 0.0, ty = h > 1e-12 ? t->nx / h : 0.0;
        if (!bearing_within(dx + half * tx, dy + half * ty, c[2], half_fov) ||
            !bearing_within(dx - half * tx, dy - half * ty, c[2], half_fov))
            continue;
        const double top = atan2(dz + half * h, r) - p->camera_pitch;
        const double bottom = atan2(dz - half * h, r) - p->camera_pitch;
        if (fabs(top) > p->half_vfov || fabs(bottom) > p->half_vfov) continue;
        if (p->n_obstacles > 0 && ftc_sight_blocked(p, c[0], c[1], t->x1, t->y1)) continue;
        const double q = dist / p->tag_sd_distance, g = (1.0 + q * q) / cosa;
        info += 1.0 / (g * g);
        ++*count;
        if (best < 0 || dist < best_d) {
            best = k;
            best_d = dist;
        }
    }
    if (best >= 0) {
        const double f = 1.0 / sqrt(info);
        sd[0] = sd[1] = sd_pos * f;
        sd[2] = sd_head * f;
    }
    return best;
}

/* One camera frame of the robot's current true state: 3 camera normals, then, with
 * camera_dropout > 0 and a reading due, one uniform (the frame is lost below it), then,
 * with an outlier rate and the frame delivered, one uniform (an outlier below it) and
 * for an outlier 3 normals. The reading goes to cam; returns 1 when the frame delivers
 * one. *image: the image truly in view (-1: none). */
static int camera_frame(const ftc_params *p, const ftc_image *images, const ftc_robot *r,
                        ftc_stream_state *st, double cam[3], double sd_out[3],
                        int64_t *image) {
    const double *s = r->state;
    double zc[3];
    for (int j = 0; j < 3; j++) zc[j] = ftc_normal(st);
    /* the robot's own noise model and camera when its episode was randomized */
    const int own = r->own_model != 0;
    const double cam_slope = own ? r->camera_slope : p->camera_slope;
    const double cam_floor = own ? r->camera_floor : p->camera_floor;
    const double half_fov = own ? r->half_fov : p->half_fov;
    int64_t k = -1, tags = 0;
    double d = 0.0, c[3], tsd[3] = {0.0, 0.0, 0.0};
    ftc_camera_pose(p->camera_mounted, p->camera_mount, s, c);
    if (p->camera_enabled && p->tag_camera)
        k = tags_seen(p, images, c, half_fov, own ? r->tag_sd_position : p->tag_sd_position,
                      own ? r->tag_sd_heading : p->tag_sd_heading, tsd, &tags);
    else if (p->camera_enabled)
        k = ftc_camera_select_in(images, p->n_images, half_fov, c[0], c[1], c[2], p, &d);
    *image = k;
    const int always = p->camera_enabled && p->camera_always;
    int deliver = k >= 0 || always;
    if (deliver && p->camera_dropout > 0.0) {
        /* a dropped frame (Camera.dropout): one uniform after the frame's three normals;
         * with no dropout nothing is drawn, so every seed keeps its episode */
        double u = ftc_unit(ftc_next(st));
        if (u < p->camera_dropout) deliver = 0;
    }
    if (!deliver) return 0;
    if (k < 0) /* the reference code's camera: its "image" at the origin */
        d = sqrt(c[0] * c[0] + c[1] * c[1]);
    const double sd = sqrt(cam_slope * d * d + cam_floor);
    const double sdx = tags > 0 ? tsd[0] : sd, sdth = tags > 0 ? tsd[2] : sd;
    for (int j = 0; j < 3; j++) sd_out[j] = tsd[j]; /* the paper's camera reports none */
    double x = s[FTC_X] + sdx * zc[0], y = s[FTC_Y] + sdx * zc[1], th = s[FTC_THETA] + sdth * zc[2];
    if (r->camera_outlier > 0.0 && ftc_unit(ftc_next(st)) < r->camera_outlier) {
        /* a wrong fix (Camera.outlier_rate): the reading offset by three more normals of
         * the outlier's size; with no outliers nothing is drawn */
        x += p->outlier_position * ftc_normal(st);
        y += p->outlier_position * ftc_normal(st);
        th += p->outlier_heading * ftc_normal(st);
    }
    cam[0] = ftc_clip(x, p->camera_xlo, p->camera_xhi);
    cam[1] = ftc_clip(y, p->camera_ylo, p->camera_yhi);
    cam[2] = always ? ftc_clip(th, -p->camera_theta_limit, p->camera_theta_limit) : ftc_wrap(th);
    return 1;
}

/* Frame k's capture truth step: the one nearest k / rate s after the reset. */
static inline int64_t frame_tick(const ftc_params *p, int64_t k) {
    return llround((double)k / (p->camera_rate * p->dt));
}

/* Put a delivered frame in flight: it arrives camera_latency truth steps after its
 * capture (now), replacing the ring's newest when both arrive in one control step. */
static void queue_push(const ftc_params *p, ftc_robot *r, const double cam[3],
                       const double sd[3], int64_t image) {
    const int64_t sub = p->substeps;
    const int64_t arrives_in = (r->tick + r->camera_latency + sub - 1) / sub; /* its packet */
    int64_t slot = -1;
    if (r->queue_count > 0) {
        const int64_t newest = (r->queue_head + r->queue_count - 1) % FTC_FIX_QUEUE;
        if ((r->queue_capture[newest] + r->camera_latency + sub - 1) / sub == arrives_in)
            slot = newest;
    }
    if (slot < 0) {
        if (r->queue_count == FTC_FIX_QUEUE) { /* not reached: the config bounds latency */
            r->queue_head = (r->queue_head + 1) % FTC_FIX_QUEUE;
            r->queue_count--;
        }
        slot = (r->queue_head + r->queue_count) % FTC_FIX_QUEUE;
        r->queue_count++;
    }
    for (int j = 0; j < 3; j++) {
        r->queue_fix[slot][j] = cam[j];
        r->queue_sd[slot][j] = sd[j];
    }
    r->queue_image[slot] = image;
    r->queue_capture[slot] = r->tick;
}

/* The last frame in flight that has arrived by now, out of the ring (0: none). */
static int queue_pop(ftc_robot *r, double cam[3], double sd[3], int64_t *image,
                     int64_t *capture) {
    int got = 0;
    while (r->queue_count > 0) {
        const int64_t h = r->queue_head;
        if (r->queue_capture[h] + r->camera_latency > r->tick) break;
        for (int j = 0; j < 3; j++) {
            cam[j] = r->queue_fix[h][j];
            sd[j] = r->queue_sd[h][j];
        }
        *image = r->queue_image[h];
        *capture = r->queue_capture[h];
        r->queue_head = (h + 1) % FTC_FIX_QUEUE;
        r->queue_count--;
        got = 1;
    }
    return got;
}

/* Draw frame(s) now into flight: this step's frame (timed 0) or those due (timed 1). */
static void take_frames(const ftc_params *p, const ftc_image *images, ftc_robot *r,
                        int timed) {
    while (!timed || frame_tick(p, r->next_frame) <= r->tick) {
        ftc_stream_state st = ftc_stream_load(r->rng[FTC_STREAM_CAMERA]);
        double cam[3], sd[3];
        int64_t k;
        if (camera_frame(p, images, r, &st, cam, sd, &k)) queue_push(p, r, cam, sd, k);
        ftc_stream_store(r->rng[FTC_STREAM_CAMERA], st);
        if (!timed) return;
        r->next_frame++;
    }
}

void ftc_camera_due(const ftc_params *p, const ftc_image *images, ftc_robot *r) {
    take_frames(p, images, r, 1);
}

/* The image truly in view now (-1: none), dropped frame or not. */
static int64_t image_in_view(const ftc_params *p, const ftc_image *images, const ftc_robot *r) {
    if (!p->camera_enabled) return -1;
    const double half_fov = r->own_model ? r->half_fov : p->half_fov;
    double d, c[3], sd[3];
    int64_t count;
    ftc_camera_pose(p->camera_mounted, p->camera_mount, r->state, c);
    if (p->tag_camera) return tags_seen(p, images, c, half_fov, 1.0, 1.0, sd, &count);
    return ftc_camera_select_in(images, p->n_images, half_fov, c[0], c[1], c[2], p, &d);
}

/* The packet's camera part: this control step's frame (the paper's camera), or the last
 * fix to arrive since the last packet (a camera at its own rate, or with latency). */
static void sense_camera(const ftc_params *p, const ftc_image *images, ftc_robot *r,
                         ftc_packet *out) {
    int delivered;
    int64_t image = -1, capture = r->tick;
    double cam[3] = {0.0, 0.0, 0.0}, sd[3] = {0.0, 0.0, 0.0};
    if (p->camera_rate > 0.0 || r->camera_latency > 0) {
        take_frames(p, images, r, p->camera_rate > 0.0); /* at a reset: frame 0 */
        r->in_view = image_in_view(p, images, r);
        delivered = queue_pop(r, cam, sd, &image, &capture);
    } else {
        ftc_stream_state st = ftc_stream_load(r->rng[FTC_STREAM_CAMERA]);
        delivered = camera_frame(p, images, r, &st, cam, sd, &image);
        ftc_stream_store(r->rng[FTC_STREAM_CAMERA], st);
        r->in_view = image;
    }
    for (int j = 0; j < 3; j++) {
        out->camera[j] = delivered ? cam[j] : 0.0;
        out->camera_sd[j] = delivered ? sd[j] : 0.0;
    }
    out->camera_valid = delivered ? 1 : 0;
    out->image = delivered ? image : -1; /* a lost frame says no image */
    out->camera_time = delivered ? (double)capture * p->dt : 0.0;
}

void ftc_sense(const ftc_params *p, const ftc_image *images, ftc_robot *r, ftc_packet *out) {
    const double *s = r->state;
    double z[FTC_ENCODERS];
    ftc_stream_state st = ftc_stream_load(r->rng[FTC_STREAM_ENCODER]);
    for (int j = 0; j < FTC_ENCODERS; j++) z[j] = ftc_normal(&st);
    ftc_stream_store(r->rng[FTC_STREAM_ENCODER], st);
    const int own = r->own_model != 0;
    const double enc_slope = own ? r->encoder_slope : p->encoder_slope;
    const double enc_floor = own ? r->encoder_floor : p->encoder_floor;
    const double lim = p->encoder_limit;
    for (int i = 0; i < FTC_ENCODERS; i++) {
        const double *e = p->encoder_matrix[i];
        double v = e[0] * s[FTC_XDOT] + e[1] * s[FTC_YDOT] + e[2] * s[FTC_THETADOT];
        double rd = noisy_reading(v, enc_slope, enc_floor, z[i]);
        out->encoders[i] = ftc_clip(rd, -lim, lim);
    }
    sense_camera(p, images, r, out);
    out->time = (double)r->tick * p->dt;
    for (int j = 0; j < FTC_WHEELS; j++) out->wheels[j] = r->wheels[j];
}
