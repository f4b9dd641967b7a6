/* The pure-pursuit path follower (paper section 5) and its PIDs (eq. 34-37), batched, as
 * ftc_gym.agents.pure_pursuit.PurePursuit runs it; the commands are bit-identical to the
 * goldens in tests/golden/pursuit.npz (tests/test_pursuit_core.py). */
#include <math.h>

#include "core.h"
#include "kernels.h"
#include "pursuit.h"

/* Largest t (in [0, 1], or [0, inf) for a ray) where a + t (b - a) is at distance r from
 * p; -1 when there is none. */
static inline double circle_hit(double ax, double ay, double bx, double by, double px,
                                double py, double r, int ray) {
    const double dx = bx - ax;
    const double dy = by - ay;
    const double fx = ax - px;
    const double fy = ay - py;
    const double a = dx * dx + dy * dy;
    const double b = 2.0 * (fx * dx + fy * dy);
    const double c = fx * fx + fy * fy - r * r;
    const double disc = b * b - 4.0 * a * c;
    if (disc < 0.0) return -1.0;
    const double sq = sqrt(disc);
    const double t2 = (-b + sq) / (2.0 * a);
    const double t1 = (-b - sq) / (2.0 * a);
    const double hi = ray ? INFINITY : 1.0;
    if (0.0 <= t2 && t2 <= hi) return t2;
    if (0.0 <= t1 && t1 <= hi) return t1;
    return -1.0;
}

/* One update of PID `k` (eq. 34-37): p = error, i += p, d = p - p_prev (0 on the first
 * update), per update and not normalised by time, as the paper writes it; returns u. */
static inline double pid_step(ftc_pursuit *c, int k, double error, const double g[FTC_GAINS]) {
    c->pid_integral[k] += error;
    const double d = c->pid_has_prev[k] > 0 ? error - c->pid_prev[k] : 0.0;
    c->pid_prev[k] = error;
    c->pid_has_prev[k] = 1;
    return g[FTC_GAIN_P] * error + g[FTC_GAIN_I] * c->pid_integral[k] + g[FTC_GAIN_D] * d;
}

static inline int64_t imin(int64_t a, int64_t b) { return b < a ? b : a; }
static inline int64_t imax(int64_t a, int64_t b) { return b > a ? b : a; }

/* One robot: its target point (*tx, *ty) and the segment whose end's heading it aims at
 * (the return value), updating its segment, target arc length and hold flag. */
static int64_t find_target(const ftc_pursuit_params *p, const ftc_path_point *path,
                           double px, double py, ftc_pursuit *c, double *tx, double *ty) {
    const double r = p->radius;
    const int64_t nseg = p->n_path_points - 1;
    const ftc_path_point *end = &path[nseg];
    int64_t cur = c->segment;
    int64_t seg_t = nseg - 1;
    *tx = end->x;
    *ty = end->y;
    if (c->hold) return seg_t;  /* holding the end pose */
    if (p->reference_search) {
        /* the reference code: from the last segment backwards, the first crossed wins */
        seg_t = -1;
        double best_t = 0.0;
        for (int64_t k = nseg - 1; k >= 0; k--) {
            const double t = circle_hit(path[k].x, path[k].y, path[k + 1].x, path[k + 1].y,
                                        px, py, r, k == nseg - 1);
            if (t >= 0.0) {
                seg_t = k;
                best_t = ftc_min(t, 1.0); /* beyond the end of the last segment: the end */
                break;
            }
        }
        if (seg_t >= 0) {
            c->segment = imax(c->segment, seg_t);
            *tx = path[seg_t].x + best_t * (path[seg_t + 1].x - path[seg_t].x);
            *ty = path[seg_t].y + best_t * (path[seg_t + 1].y - path[seg_t].y);
        } else {
            *tx = path[cur + 1].x;
            *ty = path[cur + 1].y;
        }
        const double ex0 = *tx - end->x;
        const double ey0 = *ty - end->y;
        if (ex0 * ex0 + ey0 * ey0 < 0.01) {
            c->hold = 1;
            *tx = end->x;
            *ty = end->y;
        }
        return c->segment;
    }
    /* the window: segments cur .. cur + segments_ahead, arc length up to one circle
     * diameter past the target's; the furthest crossing in it wins */
    int found = 0;
    const int64_t last = imin(cur + p->segments_ahead, nseg - 1);
    const double s_max = c->target_s + 2.0 * r;
    double best_s = -1.0;
    double best_t = 0.0;
    for (int64_t k = cur; k <= last; k++) {
        const double t = circle_hit(path[k].x, path[k].y, path[k + 1].x, path[k + 1].y, px,
                                    py, r, k == nseg - 1);
        if (t >= 0.0) {
            const double s_c = path[k].s + t * (path[k + 1].s - path[k].s);
            if (s_c <= s_max && s_c >= best_s) {
                found = 1;
                best_s = s_c;
                best_t = t;
                seg_t = k;
            }
        }
    }
    if (found) {
        c->segment = seg_t;
        c->target_s = ftc_max(c->target_s, best_s);
        if (seg_t == nseg - 1 && best_t >= 1.0) {
            c->hold = 1;
        } else {
            *tx = path[seg_t].x + best_t * (path[seg_t + 1].x - path[seg_t].x);
            *ty = path[seg_t].y + best_t * (path[seg_t + 1].y - path[seg_t].y);
        }
        return seg_t;
    }
    /* No crossing in the window: the pose is more than r off the path. Head for the
     * current segment's end (the reference rule) and keep the window with the robot: the
     * target arc length follows the pose's nearest path point (at most 2 r further per
     * step), so back on the path the crossings are not all beyond the window. */
    double s_p, ct;
    const int64_t seg_p = ftc_project_on_path(path, p->n_path_points, px, py, c->target_s,
                                              0.0, 2.0 * r, &s_p, &ct);
    c->target_s = ftc_max(c->target_s, s_p);
    cur = imin(imax(cur, seg_p), nseg - 1);
    c->segment = cur;
    *tx = path[cur + 1].x;
    *ty = path[cur + 1].y;
    return cur;
}

void ftc_pursuit_step(const ftc_pursuit_params *p, const ftc_path_point *path,
                      const double *headings, const double *poses, ftc_pursuit *ctrl,
                      double *out, int64_t n) {
    const int64_t nseg = p->n_path_points - 1;
    const double maxw = p->max_wheel_speed;
    for (int64_t i = 0; i < n; i++) {
        const double px = poses[3 * i];
        const double py = poses[3 * i + 1];
        const double th = poses[3 * i + 2];
        double *o = &out[FTC_WHEELS * i];
        ftc_pursuit *c = &ctrl[i];
        if (!(isfinite(px) && isfinite(py) && isfinite(th))) {
            for (int j = 0; j < FTC_WHEELS; j++) o[j] = 0.0;
            continue;
        }
        double tx, ty;
        const int64_t seg_t = find_target(p, path, px, py, c, &tx, &ty);
        double hd = headings[seg_t + 1];
        if (c->hold) {
            hd = headings[nseg];
            if (!isfinite(hd))
                hd = atan2(path[nseg].y - path[nseg - 1].y, path[nseg].x - path[nseg - 1].x);
        } else if (!isfinite(hd)) {
            hd = atan2(ty - py, tx - px); /* face the direction of travel */
        }
        /* errors in the body frame (the field-frame error rotated by -theta) */
        const double ex = tx - px;
        const double ey = ty - py;
        const double cs = cos(th);
        const double sn = sin(th);
        const double bx = cs * ex + sn * ey;
        const double by = -sn * ex + cs * ey;
        double eth = hd - th;
        if (p->wrap_heading) eth = ftc_wrap(eth);
        const double vx = pid_step(c, FTC_PID_X, bx, p->gains[FTC_PID_X]);
        const double vy = pid_step(c, FTC_PID_Y, by, p->gains[FTC_PID_Y]);
        /* the heading PID's rim speed as the body turn rate the wheel mix takes */
        const double w = p->turn_rate * pid_step(c, FTC_PID_THETA, eth, p->gains[FTC_PID_THETA]);
        double wheels[FTC_WHEELS];
        double peak = 0.0;
        for (int j = 0; j < FTC_WHEELS; j++) {
            const double *m = p->wheel_mix[j];
            wheels[j] = m[0] * vx + m[1] * vy + m[2] * w;
            peak = ftc_max(peak, fabs(wheels[j]));
        }
        double scale = 1.0 / maxw;
        if (peak > maxw) scale = 1.0 / peak; /* desaturate: all wheels down together */
        for (int j = 0; j < FTC_WHEELS; j++) o[j] = wheels[j] * scale;
    }
}
