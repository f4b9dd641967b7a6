/* The task layer: path progress, cross-track error, goal and off-field flags (the path
 * projection as ftc_gym.paths.project_on_path does it, in the same order), the outcome
 * of each control step, and the policy features. */
#include <math.h>

#include "core.h"
#include "kernels.h"

int64_t ftc_project_on_path(const ftc_path_point *path, int64_t n, double px, double py,
                            double s_prev, double back, double ahead, double *s, double *ct) {
    const double lo = s_prev - back;
    const double hi = s_prev + ahead;
    double best_d2 = INFINITY;
    double best_s = s_prev;
    double best_ct = 0.0;
    int64_t best_i = 0;
    for (int64_t i = 0; i < n - 1; i++) {
        const double s0 = path[i].s;
        const double s1 = path[i + 1].s;
        if (s1 < lo || s0 > hi) continue;
        const double ax = path[i].x;
        const double ay = path[i].y;
        const double dx = path[i + 1].x - ax;
        const double dy = path[i + 1].y - ay;
        const double seg_len = s1 - s0;
        double t = ((px - ax) * dx + (py - ay) * dy) / (seg_len * seg_len);
        /* clamp to the part of this segment inside the window */
        const double tmin = ftc_max(0.0, (lo - s0) / seg_len);
        const double tmax = ftc_min(1.0, (hi - s0) / seg_len);
        t = ftc_min(ftc_max(t, tmin), tmax);
        const double qx = ax + t * dx;
        const double qy = ay + t * dy;
        const double ex = px - qx;
        const double ey = py - qy;
        const double d2 = ex * ex + ey * ey;
        /* ties (legs that overlap, e.g. a path doubling back) go to the later segment */
        if (d2 <= best_d2 + 1e-9) {
            best_d2 = d2;
            best_s = s0 + t * seg_len;
            const double cross = (dx * (py - ay) - dy * (px - ax)) / seg_len;
            best_ct = cross != 0.0 ? copysign(sqrt(d2), cross) : sqrt(d2);
            best_i = i;
        }
    }
    *s = best_s;
    *ct = best_ct;
    return best_i;
}

/* Distance (in) from (x, y) to the path's last point. */
static inline double goal_distance(const ftc_params *p, const ftc_path_point *path, double x,
                                   double y) {
    const ftc_path_point *g = &path[p->n_path_points - 1];
    const double gx = g->x - x;
    const double gy = g->y - y;
    return sqrt(gx * gx + gy * gy);
}

void ftc_task_update(const ftc_params *p, const ftc_path_point *path, const ftc_robot *r,
                     ftc_task *t) {
    const double x = r->state[FTC_X];
    const double y = r->state[FTC_Y];
    const double win = p->progress_window;
    double s_new, ct;
    int64_t seg =
        ftc_project_on_path(path, p->n_path_points, x, y, t->progress, win, win, &s_new, &ct);
    t->progress_delta = s_new - t->progress;
    t->progress = s_new;
    t->cross_track = ct;
    const double gd = goal_distance(p, path, x, y);
    t->distance_to_goal = gd;
    t->reached_goal = (seg == p->n_path_points - 2 && gd <= p->goal_tolerance) ? 1 : 0;
    const int inside = p->xmin <= x && x <= p->xmax && p->ymin <= y && y <= p->ymax;
    t->off_field = inside ? 0 : 1;
}

void ftc_task_reset(const ftc_params *p, const ftc_path_point *path, const ftc_robot *r,
                    ftc_task *t) {
    const double x = r->state[FTC_X];
    const double y = r->state[FTC_Y];
    const double win = p->progress_window;
    double s_new, ct;
    ftc_project_on_path(path, p->n_path_points, x, y, t->progress, win, win, &s_new, &ct);
    t->progress_delta = 0.0;
    t->cross_track = ct;
    t->distance_to_goal = goal_distance(p, path, x, y);
    t->reached_goal = 0;
    t->off_field = 0;
}

/* --- the episode's outcome ----------------------------------------------------------- */

static inline void outcome_update(const ftc_reward_params *rp, const ftc_robot *r,
                                  const ftc_task *t, ftc_outcome *o) {
    int64_t reached = t->reached_goal > 0;
    int64_t off = t->off_field > 0;
    if (rp->goal_ends_episode) {
        o->goal_done = o->goal_done || reached;
    } else { /* the goal pays once; the episode runs on to its time limit */
        const int64_t first = reached && !o->goal_done;
        o->goal_done = o->goal_done || reached;
        reached = first;
    }
    if (!rp->off_field_ends_episode) { /* the penalty is paid once; the episode runs on */
        const int64_t first = off && !o->off_done;
        o->off_done = o->off_done || off;
        off = first;
    }
    const double *w = rp->weights;
    const double delta = t->progress_delta;
    double *terms = o->terms;
    terms[FTC_TERM_PROGRESS] = w[FTC_TERM_PROGRESS] * delta;
    terms[FTC_TERM_CROSS_TRACK] = -w[FTC_TERM_CROSS_TRACK] * fabs(t->cross_track);
    terms[FTC_TERM_TIME] = delta * 0.0 - w[FTC_TERM_TIME]; /* as the Python it replaced */
    terms[FTC_TERM_GOAL] = w[FTC_TERM_GOAL] * (double)reached;
    terms[FTC_TERM_OFF_FIELD] = -w[FTC_TERM_OFF_FIELD] * (double)off;
    double reward = terms[FTC_TERM_PROGRESS] + terms[FTC_TERM_CROSS_TRACK];
    reward = reward + terms[FTC_TERM_TIME];
    reward = reward + terms[FTC_TERM_GOAL];
    o->reward = reward + terms[FTC_TERM_OFF_FIELD];
    o->reached = reached;
    o->off = off;
    o->terminated = (reached && rp->goal_ends_episode) || (off && rp->off_field_ends_episode);
    o->truncated = !o->terminated && r->tick >= rp->max_ticks;
    if (o->terminated)
        o->end = (reached && rp->goal_ends_episode) ? FTC_END_GOAL : FTC_END_OFF_FIELD;
    else
        o->end = o->truncated ? FTC_END_TIME_LIMIT : FTC_END_NONE;
}

void ftc_outcomes(const ftc_reward_params *rp, const ftc_robot *robots, const ftc_task *tasks,
                  ftc_outcome *out, int64_t n) {
    for (int64_t i = 0; i < n; i++) outcome_update(rp, &robots[i], &tasks[i], &out[i]);
}

/* --- policy features (ftc_gym.observations.OBS_NAMES) ------------------------------ */

void ftc_point_at_arclength(const ftc_path_point *path, int64_t n, double s, double *x,
                            double *y) {
    if (s <= 0.0) {
        *x = path[0].x;
        *y = path[0].y;
        return;
    }
    if (s >= path[n - 1].s) {
        *x = path[n - 1].x;
        *y = path[n - 1].y;
        return;
    }
    int64_t i = 0;
    while (i < n - 2 && path[i + 1].s <= s) i++;
    const double t = (s - path[i].s) / (path[i + 1].s - path[i].s);
    *x = path[i].x + t * (path[i + 1].x - path[i].x);
    *y = path[i].y + t * (path[i + 1].y - path[i].y);
}

void ftc_features_update(const ftc_feature_params *tp, const ftc_path_point *path,
                         const double src[FTC_STATE_DIM], const double *cov,
                         ftc_features *ft) {
    double *obs = ft->obs;
    const double th = ftc_wrap(src[FTC_THETA]);
    obs[0] = src[FTC_X];
    obs[1] = src[FTC_Y];
    obs[2] = th;
    for (int j = 3; j < 6; j++) obs[j] = src[j];
    for (int j = 0; j < 6; j++) obs[6 + j] = log(ftc_max(cov[7 * j], 1e-300));
    const double w = tp->progress_window;
    const int64_t n = tp->n_path_points;
    double s_new, ct;
    ftc_project_on_path(path, n, src[FTC_X], src[FTC_Y], ft->progress, w, w, &s_new, &ct);
    ft->progress = s_new;
    double lx, ly;
    ftc_point_at_arclength(path, n, s_new + tp->lookahead, &lx, &ly);
    const double dx = lx - src[FTC_X];
    const double dy = ly - src[FTC_Y];
    const double c = cos(th);
    const double s = sin(th);
    obs[12] = c * dx + s * dy;
    obs[13] = -s * dx + c * dy;
    obs[14] = s_new / tp->path_length;
    obs[15] = hypot(path[n - 1].x - src[FTC_X], path[n - 1].y - src[FTC_Y]);
    for (int j = 0; j < FTC_OBS_DIM; j++) /* saturate at the observation's bounds */
        obs[j] = ftc_min(ftc_max(obs[j], tp->obs_lo[j]), tp->obs_hi[j]);
}
