/* The batched entry points (one call per control step for all robots) and the layout
 * tables the binding reports to Python. */
#include <math.h>
#include <stddef.h>
#include <string.h>

#include "core.h"
#include "kernels.h"
#include "noise.h"
#include "pursuit.h"

/* The first robot whose action has an entry that is not finite, or -1. */
static int64_t first_bad_action(const double *actions, int64_t n) {
    for (int64_t i = 0; i < n; i++)
        for (int j = 0; j < FTC_WHEELS; j++)
            if (!isfinite(actions[FTC_WHEELS * i + j])) return i;
    return -1;
}

/* One robot's control step: the truth, its sensors' packet, its path progress. */
static inline void step_robot(const ftc_params *p, const ftc_image *images,
                              const ftc_path_point *path, ftc_robot *r, ftc_packet *packet,
                              ftc_task *task, const double *action) {
    ftc_simulate(p, images, r, action);
    ftc_sense(p, images, r, packet);
    ftc_task_update(p, path, r, task);
}

int64_t ftc_step(const ftc_params *p, const ftc_image *images, const ftc_path_point *path,
                 ftc_robot *robots, ftc_packet *packets, ftc_task *tasks,
                 const double *actions, int64_t n, int64_t threads) {
    const int64_t bad = first_bad_action(actions, n);
    if (bad >= 0) return bad;
    /* robots are independent: any split over threads gives the same numbers */
#pragma omp parallel for schedule(dynamic, FTC_THREAD_CHUNK) num_threads((int)threads) \
    if (threads > 1 && n >= FTC_THREAD_MIN_ROBOTS)
    for (int64_t i = 0; i < n; i++)
        step_robot(p, images, path, &robots[i], &packets[i], &tasks[i],
                   &actions[FTC_WHEELS * i]);
    return -1;
}

/* Robot i's stages of pl after its simulation step; returns 1 when its estimate became
 * non-finite. */
static inline int after_step(const ftc_pipeline *pl, const ftc_outputs *out, int64_t i) {
    ftc_robot *r = &pl->robots[i];
    ftc_packet *k = &pl->packets[i];
    ftc_ekf *f = NULL;
    int bad = 0;
    if (pl->filter_params != NULL) {
        f = &pl->ekf[i];
        const ftc_filter_params *fp = pl->filter_params;
        ftc_estimator_step(fp, pl->filter_images, k, f,
                           pl->particles == NULL ? NULL : &pl->particles[i * fp->particles],
                           pl->pf == NULL ? NULL : &pl->pf[i],
                           pl->history == NULL ? NULL : &pl->history[i * fp->history],
                           pl->history_particles == NULL
                               ? NULL
                               : &pl->history_particles[i * fp->history * fp->particles]);
        bad = f->bad != 0;
        if (!bad) {
            const ftc_feature_params *tp = pl->feature_params;
            ftc_score_update(f, r->state, &pl->score[i]);
            const double *src = tp->truth_observation ? r->state : f->mean;
            ftc_features_update(tp, pl->feature_path, src, &f->cov[0][0], &pl->features[i]);
        }
    }
    if (pl->readings != NULL) ftc_readings(k, &pl->readings[FTC_READINGS * i]);
    ftc_outcome *oc = pl->outcomes == NULL ? NULL : &pl->outcomes[i];
    if (oc != NULL) ftc_outcomes(pl->reward_params, r, &pl->tasks[i], oc, 1);
    if (out != NULL)
        ftc_write_outputs(out, i, r, k, &pl->tasks[i], oc, f, f == NULL ? NULL : &pl->score[i],
                          f == NULL ? NULL : &pl->features[i]);
    return bad;
}

int64_t ftc_pipeline_step(const ftc_pipeline *pl, const ftc_outputs *out,
                          int64_t *first_bad_estimate) {
    *first_bad_estimate = -1;
    const int64_t n = pl->n;
    const int64_t bad = first_bad_action(pl->actions, n);
    if (bad >= 0) return bad;
    int64_t first_bad = n; /* the first robot whose estimate became non-finite, found in the
                              pass (no second pass over the ekf array) */
#pragma omp parallel for schedule(dynamic, FTC_THREAD_CHUNK) num_threads((int)pl->threads) \
    if (pl->threads > 1 && n >= FTC_THREAD_MIN_ROBOTS) reduction(min : first_bad)
    for (int64_t i = 0; i < n; i++) {
        step_robot(pl->params, pl->images, pl->path, &pl->robots[i], &pl->packets[i],
                   &pl->tasks[i], &pl->actions[FTC_WHEELS * i]);
        if (after_step(pl, out, i) && i < first_bad) first_bad = i;
    }
    if (first_bad < n) *first_bad_estimate = first_bad;
    return -1;
}

void ftc_start(const ftc_params *p, ftc_robot *r, ftc_task *t, ftc_outcome *o,
               const double state[FTC_STATE_DIM], double progress, const uint64_t *words) {
    memcpy(r->state, state, sizeof(r->state));
    memset(r->wheels, 0, sizeof(r->wheels));
    memcpy(r->rng, words, sizeof(r->rng));
    for (int j = 0; j < FTC_STREAMS; j++)
        if (!(r->rng[j][0] | r->rng[j][1] | r->rng[j][2] | r->rng[j][3])) r->rng[j][0] = 1;
    r->tick = 0;
    r->next_frame = 0;
    r->queue_head = 0;
    r->queue_count = 0;
    r->camera_latency = p->camera_latency;
    r->camera_outlier = p->camera_outlier;
    r->own_model = 0;
    r->std_pos = p->std_pos;
    r->std_vel = p->std_vel;
    r->encoder_slope = p->encoder_slope;
    r->encoder_floor = p->encoder_floor;
    r->camera_slope = p->camera_slope;
    r->camera_floor = p->camera_floor;
    r->half_fov = p->half_fov;
    r->tag_sd_position = p->tag_sd_position;
    r->tag_sd_heading = p->tag_sd_heading;
    memset(t, 0, sizeof(*t));
    t->progress = progress;
    if (o != NULL) memset(o, 0, sizeof(*o));
}

void ftc_readings(const ftc_packet *k, float out[FTC_READINGS]) {
    for (int j = 0; j < 3; j++) {
        out[j] = (float)k->encoders[j];
        out[3 + j] = (float)k->camera[j];
    }
    out[6] = (float)k->camera_valid;
}

const ftc_output_info ftc_output_table[FTC_OUTPUTS] = {
    [FTC_OUT_REWARD] = {"reward", FTC_GROUP_OUTCOME, 'f', 0, 0},
    [FTC_OUT_TERMS] = {"reward_terms", FTC_GROUP_OUTCOME, 'f', FTC_TERMS, 1},
    [FTC_OUT_END] = {"end", FTC_GROUP_OUTCOME, 'i', 0, 0},
    [FTC_OUT_TERMINATED] = {"terminated", FTC_GROUP_OUTCOME, 'b', 0, 0},
    [FTC_OUT_TRUNCATED] = {"truncated", FTC_GROUP_OUTCOME, 'b', 0, 0},
    [FTC_OUT_STATE] = {"state", FTC_GROUP_RAW, 'f', FTC_STATE_DIM, 0},
    [FTC_OUT_WHEELS] = {"wheel_speeds", FTC_GROUP_RAW, 'f', FTC_WHEELS, 0},
    [FTC_OUT_VISIBLE] = {"camera_visible", FTC_GROUP_RAW, 'b', 0, 0},
    [FTC_OUT_IMAGE] = {"camera_image", FTC_GROUP_RAW, 'i', 0, 0},
    [FTC_OUT_TIME] = {"time", FTC_GROUP_RAW, 'f', 0, 0},
    [FTC_OUT_PROGRESS] = {"progress", FTC_GROUP_RAW, 'f', 0, 0},
    [FTC_OUT_CROSS_TRACK] = {"cross_track", FTC_GROUP_RAW, 'f', 0, 0},
    [FTC_OUT_DISTANCE_TO_GOAL] = {"distance_to_goal", FTC_GROUP_RAW, 'f', 0, 0},
    [FTC_OUT_ESTIMATE] = {"estimate", FTC_GROUP_ESTIMATE, 'f', FTC_STATE_DIM, 0},
    [FTC_OUT_COVARIANCE_DIAG] = {"covariance_diag", FTC_GROUP_ESTIMATE, 'f', FTC_STATE_DIM, 0},
    [FTC_OUT_ERROR] = {"error", FTC_GROUP_ESTIMATE, 'f', FTC_STATE_DIM, 0},
    [FTC_OUT_NEES] = {"nees", FTC_GROUP_ESTIMATE, 'f', 0, 0},
    [FTC_OUT_NIS] = {"nis", FTC_GROUP_ESTIMATE, 'f', 0, 0},
    [FTC_OUT_FUSED] = {"camera_fused", FTC_GROUP_ESTIMATE, 'b', 0, 0},
    [FTC_OUT_REJECTED] = {"rejected_readings", FTC_GROUP_ESTIMATE, 'i', 0, 0},
    [FTC_OUT_GATED] = {"camera_gated", FTC_GROUP_ESTIMATE, 'b', 0, 0},
    [FTC_OUT_FEATURES] = {"features", FTC_GROUP_FEATURES, 'g', FTC_OBS_DIM, 0},
};

/* The typed addresses of output k (NULL when not allocated). */
#define OUT_F(out, k) ((double *)(out)->data[k])
#define OUT_I(out, k) ((int64_t *)(out)->data[k])
#define OUT_B(out, k) ((uint8_t *)(out)->data[k])

static void write_outcome(const ftc_outputs *out, int64_t i, const ftc_outcome *oc) {
    const int64_t n = out->n;
    OUT_F(out, FTC_OUT_REWARD)[i] = oc->reward;
    for (int j = 0; j < FTC_TERMS; j++) OUT_F(out, FTC_OUT_TERMS)[j * n + i] = oc->terms[j];
    OUT_I(out, FTC_OUT_END)[i] = oc->end;
    OUT_B(out, FTC_OUT_TERMINATED)[i] = oc->terminated != 0;
    OUT_B(out, FTC_OUT_TRUNCATED)[i] = oc->truncated != 0;
}

static void write_raw(const ftc_outputs *out, int64_t i, const ftc_robot *r,
                      const ftc_packet *k, const ftc_task *t) {
    double *st = &OUT_F(out, FTC_OUT_STATE)[FTC_STATE_DIM * i];
    memcpy(st, r->state, sizeof(r->state));
    st[FTC_THETA] = ftc_wrap(st[FTC_THETA]);
    memcpy(&OUT_F(out, FTC_OUT_WHEELS)[FTC_WHEELS * i], r->wheels, sizeof(r->wheels));
    OUT_I(out, FTC_OUT_IMAGE)[i] = r->in_view;
    OUT_B(out, FTC_OUT_VISIBLE)[i] = r->in_view >= 0;
    OUT_F(out, FTC_OUT_TIME)[i] = (double)r->tick * out->dt;
    OUT_F(out, FTC_OUT_PROGRESS)[i] = t->progress;
    OUT_F(out, FTC_OUT_CROSS_TRACK)[i] = t->cross_track;
    OUT_F(out, FTC_OUT_DISTANCE_TO_GOAL)[i] = t->distance_to_goal;
}

static void write_estimate(const ftc_outputs *out, int64_t i, const ftc_ekf *f,
                           const ftc_score *s) {
    double *es = &OUT_F(out, FTC_OUT_ESTIMATE)[FTC_STATE_DIM * i];
    memcpy(es, f->mean, sizeof(f->mean));
    es[FTC_THETA] = ftc_wrap(es[FTC_THETA]);
    for (int j = 0; j < FTC_STATE_DIM; j++)
        OUT_F(out, FTC_OUT_COVARIANCE_DIAG)[FTC_STATE_DIM * i + j] = f->cov[j][j];
    memcpy(&OUT_F(out, FTC_OUT_ERROR)[FTC_STATE_DIM * i], s->error, sizeof(s->error));
    OUT_F(out, FTC_OUT_NEES)[i] = s->nees;
    OUT_F(out, FTC_OUT_NIS)[i] = f->nis;
    OUT_B(out, FTC_OUT_FUSED)[i] = f->fused > 0;
    OUT_I(out, FTC_OUT_REJECTED)[i] = f->rejected;
    OUT_B(out, FTC_OUT_GATED)[i] = f->gated > 0;
}

void ftc_write_outputs(const ftc_outputs *out, int64_t i, const ftc_robot *r,
                       const ftc_packet *k, const ftc_task *t, const ftc_outcome *oc,
                       const ftc_ekf *f, const ftc_score *s, const ftc_features *ft) {
    if (out->data[FTC_OUT_REWARD] != NULL && oc != NULL) write_outcome(out, i, oc);
    if (out->data[FTC_OUT_STATE] != NULL && r != NULL) write_raw(out, i, r, k, t);
    if (out->data[FTC_OUT_ESTIMATE] != NULL && f != NULL && s != NULL)
        write_estimate(out, i, f, s);
    float *obs = (float *)out->data[FTC_OUT_FEATURES];
    if (obs != NULL && ft != NULL)
        for (int j = 0; j < FTC_OBS_DIM; j++) obs[FTC_OBS_DIM * i + j] = (float)ft->obs[j];
}

void ftc_reset(const ftc_params *p, const ftc_image *images, const ftc_path_point *path,
               ftc_robot *robots, ftc_packet *packets, ftc_task *tasks,
               const uint8_t *select, int64_t n) {
    for (int64_t i = 0; i < n; i++) {
        if (!select[i]) continue;
        ftc_sense(p, images, &robots[i], &packets[i]);
        ftc_task_reset(p, path, &robots[i], &tasks[i]);
    }
}

/* A packet whose time step is within this of the fixed period (s) is one period: the
 * online packets' times are multiples of the truth step, whose differences round away
 * from the period by ulps, and a recorded log's times are the same doubles. */
#define FTC_PERIOD_TOL 1e-9

const ftc_filter_params *ftc_step_params(const ftc_filter_params *fp, double last, double now,
                                         ftc_filter_params *scratch) {
    const double period = fp->dt * (double)fp->substeps;
    const double dt = now - last;
    if (!fp->packet_time || !(dt > 0.0) || fabs(dt - period) <= FTC_PERIOD_TOL) return fp;
    *scratch = *fp;
    const double h = dt / (double)fp->substeps;
    const double r = h / fp->dt, q = sqrt(r); /* Q's pose rows scale with the sub-step */
    scratch->dt = h;
    for (int i = 0; i < FTC_STATE_DIM; i++)
        for (int j = 0; j < FTC_STATE_DIM; j++)
            scratch->process_cov[i][j] *= (i < 3 ? q : 1.0) * (j < 3 ? q : 1.0);
    return scratch;
}

void ftc_estimator_step(const ftc_filter_params *fp, const ftc_image *images,
                        const ftc_packet *pk, ftc_ekf *f, ftc_particle *particles,
                        ftc_pf_state *pf, ftc_hist *hist, ftc_particle *hist_particles) {
    if (hist != NULL && fp->history > 0 && (fp->kind != FTC_EST_PF || hist_particles != NULL)) {
        ftc_compensated_step(fp, images, pk, f, particles, pf, hist, hist_particles);
    } else {
        ftc_filter_params scratch;
        const ftc_filter_params *sp = ftc_step_params(fp, f->last_time, pk->time, &scratch);
        switch (fp->kind) {
        case FTC_EST_UKF:
            ftc_ukf_step(sp, images, pk, f);
            break;
        case FTC_EST_PF:
            ftc_pf_step(sp, images, pk, f, particles, pf);
            break;
        default:
            ftc_ekf_step(sp, images, pk, f);
        }
    }
    if (fp->recovery > 0 && !f->bad) ftc_recover(fp, pk, f, particles, pf);
    f->last_time = pk->time;
}

void ftc_estimator_reset(const ftc_filter_params *fp, ftc_ekf *f,
                         const double mean[FTC_STATE_DIM], const double *cov,
                         ftc_particle *particles, ftc_pf_state *pf) {
    if (fp->kind == FTC_EST_PF)
        ftc_pf_reset(fp, f, mean, cov, particles, pf);
    else
        ftc_ekf_reset(f, mean, cov);
}

int64_t ftc_filter_step(const ftc_filter_params *fp, const ftc_image *images,
                        const ftc_packet *packets, ftc_ekf *ekf, ftc_particle *particles,
                        ftc_pf_state *pf, ftc_hist *history, ftc_particle *history_particles,
                        int64_t n, int64_t threads) {
#pragma omp parallel for schedule(dynamic, FTC_THREAD_CHUNK) num_threads((int)threads) \
    if (threads > 1 && n >= FTC_THREAD_MIN_ROBOTS)
    for (int64_t i = 0; i < n; i++)
        ftc_estimator_step(fp, images, &packets[i], &ekf[i],
                           particles == NULL ? NULL : &particles[i * fp->particles],
                           pf == NULL ? NULL : &pf[i],
                           history == NULL ? NULL : &history[i * fp->history],
                           history_particles == NULL
                               ? NULL
                               : &history_particles[i * fp->history * fp->particles]);
    for (int64_t i = 0; i < n; i++)
        if (ekf[i].bad) return i;
    return -1;
}

int64_t ftc_filter_series(const ftc_filter_params *fp, const ftc_image *images,
                          const ftc_packet *packets, int64_t T, ftc_ekf *f,
                          ftc_particle *particles, ftc_pf_state *pf, ftc_hist *hist,
                          ftc_particle *hist_particles, ftc_ekf *steps) {
    for (int64_t t = 0; t < T; t++) {
        ftc_estimator_step(fp, images, &packets[t], f, particles, pf, hist, hist_particles);
        steps[t] = *f;
        if (f->bad) return t;
    }
    return -1;
}

void ftc_score_series(const ftc_ekf *steps, const double *truth, int64_t T, ftc_score *s) {
    memset(s, 0, sizeof(*s));
    for (int64_t t = 0; t < T; t++)
        if (!steps[t].bad) ftc_score_update(&steps[t], &truth[FTC_STATE_DIM * t], s);
}

void ftc_filter_reset(const ftc_filter_params *fp, const int64_t *rows, int64_t k,
                      const double *mean0, const double *cov0, ftc_ekf *ekf,
                      ftc_particle *particles, ftc_pf_state *pf) {
    for (int64_t j = 0; j < k; j++) {
        const int64_t i = rows[j];
        ftc_estimator_reset(fp, &ekf[i], &mean0[FTC_STATE_DIM * j],
                            &cov0[FTC_STATE_DIM * FTC_STATE_DIM * j],
                            particles == NULL ? NULL : &particles[i * fp->particles],
                            pf == NULL ? NULL : &pf[i]);
    }
}

void ftc_assess(const ftc_feature_params *tp, const ftc_path_point *path,
                const ftc_ekf *ekf, const ftc_robot *truth, ftc_score *score,
                ftc_features *feat, int64_t n, int64_t threads) {
#pragma omp parallel for schedule(dynamic, FTC_THREAD_CHUNK) num_threads((int)threads) \
    if (threads > 1 && n >= FTC_THREAD_MIN_ROBOTS)
    for (int64_t i = 0; i < n; i++) {
        const ftc_ekf *f = &ekf[i];
        if (f->bad) continue;
        const double *tr = truth[i].state;
        ftc_score_update(f, tr, &score[i]);
        const double *src = tp->truth_observation ? tr : f->mean;
        ftc_features_update(tp, path, src, &f->cov[0][0], &feat[i]);
    }
}

void ftc_assess_reset(const ftc_feature_params *tp, const ftc_path_point *path,
                      const ftc_ekf *ekf, const ftc_robot *truth, const int64_t *rows, int64_t k,
                      const double *progress0, ftc_score *score, ftc_features *feat) {
    for (int64_t j = 0; j < k; j++) {
        int64_t i = rows[j];
        memset(&score[i], 0, sizeof(ftc_score));
        memset(&feat[i], 0, sizeof(ftc_features));
        feat[i].progress = progress0[j];
        const double *src = tp->truth_observation ? truth[i].state : ekf[i].mean;
        ftc_features_update(tp, path, src, &ekf[i].cov[0][0], &feat[i]);
    }
}

double ftc_wrap_angle(double a) { return ftc_wrap(a); }

void ftc_draw_normals(ftc_robot *r, int64_t stream, double *out, int64_t n) {
    ftc_stream_state st = ftc_stream_load(r->rng[stream]);
    for (int64_t j = 0; j < n; j++) out[j] = ftc_normal(&st);
    ftc_stream_store(r->rng[stream], st);
}

/* --- layout tables ---------------------------------------------------------------- */
#define FIELD(T, f, kind, d0, d1) {#T, #f, offsetof(T, f), sizeof(((T *)0)->f), kind, {d0, d1}}
/* ftc_hist's packet's fields, named packet_<field> */
#define HIST_PACKET(f, kind, d0)                                                            \
    {"ftc_hist", "packet_" #f, offsetof(ftc_hist, packet.f), sizeof(((ftc_hist *)0)->packet.f), \
     kind, {d0, 0}}

const ftc_field_info ftc_fields[] = {
    FIELD(ftc_params, n_images, 'i', 0, 0),
    FIELD(ftc_params, n_path_points, 'i', 0, 0),
    FIELD(ftc_params, substeps, 'i', 0, 0),
    FIELD(ftc_params, camera_enabled, 'i', 0, 0),
    FIELD(ftc_params, camera_always, 'i', 0, 0),
    FIELD(ftc_params, max_wheel_speed, 'f', 0, 0),
    FIELD(ftc_params, dt, 'f', 0, 0),
    FIELD(ftc_params, std_pos, 'f', 0, 0),
    FIELD(ftc_params, std_vel, 'f', 0, 0),
    FIELD(ftc_params, encoder_slope, 'f', 0, 0),
    FIELD(ftc_params, encoder_floor, 'f', 0, 0),
    FIELD(ftc_params, camera_slope, 'f', 0, 0),
    FIELD(ftc_params, camera_floor, 'f', 0, 0),
    FIELD(ftc_params, half_fov, 'f', 0, 0),
    FIELD(ftc_params, xmin, 'f', 0, 0),
    FIELD(ftc_params, xmax, 'f', 0, 0),
    FIELD(ftc_params, ymin, 'f', 0, 0),
    FIELD(ftc_params, ymax, 'f', 0, 0),
    FIELD(ftc_params, goal_tolerance, 'f', 0, 0),
    FIELD(ftc_params, progress_window, 'f', 0, 0),
    FIELD(ftc_params, encoder_limit, 'f', 0, 0),
    FIELD(ftc_params, camera_xlo, 'f', 0, 0),
    FIELD(ftc_params, camera_xhi, 'f', 0, 0),
    FIELD(ftc_params, camera_ylo, 'f', 0, 0),
    FIELD(ftc_params, camera_yhi, 'f', 0, 0),
    FIELD(ftc_params, camera_theta_limit, 'f', 0, 0),
    FIELD(ftc_params, wheel_matrix, 'f', FTC_BODY, FTC_WHEELS),
    FIELD(ftc_params, encoder_matrix, 'f', FTC_ENCODERS, FTC_BODY),
    FIELD(ftc_params, camera_dropout, 'f', 0, 0),
    FIELD(ftc_params, camera_rate, 'f', 0, 0),
    FIELD(ftc_params, camera_latency, 'i', 0, 0),
    FIELD(ftc_params, camera_outlier, 'f', 0, 0),
    FIELD(ftc_params, outlier_position, 'f', 0, 0),
    FIELD(ftc_params, outlier_heading, 'f', 0, 0),
    FIELD(ftc_params, camera_mounted, 'i', 0, 0),
    FIELD(ftc_params, camera_mount, 'f', 3, 0),
    FIELD(ftc_params, tag_camera, 'i', 0, 0),
    FIELD(ftc_params, camera_height, 'f', 0, 0),
    FIELD(ftc_params, camera_pitch, 'f', 0, 0),
    FIELD(ftc_params, half_vfov, 'f', 0, 0),
    FIELD(ftc_params, tag_range, 'f', 0, 0),
    FIELD(ftc_params, tag_max_angle, 'f', 0, 0),
    FIELD(ftc_params, tag_sd_position, 'f', 0, 0),
    FIELD(ftc_params, tag_sd_heading, 'f', 0, 0),
    FIELD(ftc_params, tag_sd_distance, 'f', 0, 0),
    FIELD(ftc_params, n_obstacles, 'i', 0, 0),
    FIELD(ftc_params, obstacle_kind, 'i', FTC_OBSTACLES, 0),
    FIELD(ftc_params, obstacle, 'f', FTC_OBSTACLES, 4),
    FIELD(ftc_image, x1, 'f', 0, 0),
    FIELD(ftc_image, y1, 'f', 0, 0),
    FIELD(ftc_image, x2, 'f', 0, 0),
    FIELD(ftc_image, y2, 'f', 0, 0),
    FIELD(ftc_image, z, 'f', 0, 0),
    FIELD(ftc_image, nx, 'f', 0, 0),
    FIELD(ftc_image, ny, 'f', 0, 0),
    FIELD(ftc_image, nz, 'f', 0, 0),
    FIELD(ftc_image, size, 'f', 0, 0),
    FIELD(ftc_path_point, x, 'f', 0, 0),
    FIELD(ftc_path_point, y, 'f', 0, 0),
    FIELD(ftc_path_point, s, 'f', 0, 0),
    FIELD(ftc_robot, state, 'f', FTC_STATE_DIM, 0),
    FIELD(ftc_robot, wheels, 'f', FTC_WHEELS, 0),
    FIELD(ftc_robot, rng, 'u', FTC_STREAMS, FTC_STREAM_WORDS),
    FIELD(ftc_robot, tick, 'i', 0, 0),
    FIELD(ftc_robot, own_model, 'i', 0, 0),
    FIELD(ftc_robot, std_pos, 'f', 0, 0),
    FIELD(ftc_robot, std_vel, 'f', 0, 0),
    FIELD(ftc_robot, encoder_slope, 'f', 0, 0),
    FIELD(ftc_robot, encoder_floor, 'f', 0, 0),
    FIELD(ftc_robot, camera_slope, 'f', 0, 0),
    FIELD(ftc_robot, camera_floor, 'f', 0, 0),
    FIELD(ftc_robot, half_fov, 'f', 0, 0),
    FIELD(ftc_robot, in_view, 'i', 0, 0),
    FIELD(ftc_robot, next_frame, 'i', 0, 0),
    FIELD(ftc_robot, queue_head, 'i', 0, 0),
    FIELD(ftc_robot, queue_count, 'i', 0, 0),
    FIELD(ftc_robot, queue_fix, 'f', FTC_FIX_QUEUE, 3),
    FIELD(ftc_robot, queue_image, 'i', FTC_FIX_QUEUE, 0),
    FIELD(ftc_robot, queue_capture, 'i', FTC_FIX_QUEUE, 0),
    FIELD(ftc_robot, queue_sd, 'f', FTC_FIX_QUEUE, 3),
    FIELD(ftc_robot, camera_latency, 'i', 0, 0),
    FIELD(ftc_robot, camera_outlier, 'f', 0, 0),
    FIELD(ftc_robot, tag_sd_position, 'f', 0, 0),
    FIELD(ftc_robot, tag_sd_heading, 'f', 0, 0),
    FIELD(ftc_packet, time, 'f', 0, 0),
    FIELD(ftc_packet, wheels, 'f', FTC_WHEELS, 0),
    FIELD(ftc_packet, encoders, 'f', FTC_ENCODERS, 0),
    FIELD(ftc_packet, camera, 'f', 3, 0),
    FIELD(ftc_packet, camera_time, 'f', 0, 0),
    FIELD(ftc_packet, camera_valid, 'i', 0, 0),
    FIELD(ftc_packet, image, 'i', 0, 0),
    FIELD(ftc_packet, camera_sd, 'f', 3, 0),
    FIELD(ftc_task, progress, 'f', 0, 0),
    FIELD(ftc_task, progress_delta, 'f', 0, 0),
    FIELD(ftc_task, cross_track, 'f', 0, 0),
    FIELD(ftc_task, distance_to_goal, 'f', 0, 0),
    FIELD(ftc_task, reached_goal, 'i', 0, 0),
    FIELD(ftc_task, off_field, 'i', 0, 0),
    FIELD(ftc_filter_params, mode, 'i', 0, 0),
    FIELD(ftc_filter_params, n_images, 'i', 0, 0),
    FIELD(ftc_filter_params, gate_predicted, 'i', 0, 0),
    FIELD(ftc_filter_params, wrap_innovation, 'i', 0, 0),
    FIELD(ftc_filter_params, jacobian_predicted, 'i', 0, 0),
    FIELD(ftc_filter_params, readings_float32, 'i', 0, 0),
    FIELD(ftc_filter_params, dt, 'f', 0, 0),
    FIELD(ftc_filter_params, encoder_slope, 'f', 0, 0),
    FIELD(ftc_filter_params, encoder_floor, 'f', 0, 0),
    FIELD(ftc_filter_params, camera_slope, 'f', 0, 0),
    FIELD(ftc_filter_params, camera_floor, 'f', 0, 0),
    FIELD(ftc_filter_params, half_fov, 'f', 0, 0),
    FIELD(ftc_filter_params, initial_variance, 'f', FTC_STATE_DIM, 0),
    FIELD(ftc_filter_params, process_cov, 'f', FTC_STATE_DIM, FTC_STATE_DIM),
    FIELD(ftc_filter_params, measurement_jacobian, 'f', FTC_STATE_DIM, FTC_STATE_DIM),
    FIELD(ftc_filter_params, wheel_matrix, 'f', FTC_BODY, FTC_WHEELS),
    FIELD(ftc_filter_params, encoder_matrix, 'f', FTC_ENCODERS, FTC_BODY),
    FIELD(ftc_filter_params, encoder_inverse, 'f', FTC_BODY, FTC_ENCODERS),
    FIELD(ftc_filter_params, kind, 'i', 0, 0),
    FIELD(ftc_filter_params, substeps, 'i', 0, 0),
    FIELD(ftc_filter_params, gate, 'i', 0, 0),
    FIELD(ftc_filter_params, gate_threshold, 'f', 4, 0),
    FIELD(ftc_filter_params, ukf_alpha, 'f', 0, 0),
    FIELD(ftc_filter_params, ukf_beta, 'f', 0, 0),
    FIELD(ftc_filter_params, ukf_kappa, 'f', 0, 0),
    FIELD(ftc_filter_params, particles, 'i', 0, 0),
    FIELD(ftc_filter_params, resample_fraction, 'f', 0, 0),
    FIELD(ftc_filter_params, roughening, 'f', 0, 0),
    FIELD(ftc_filter_params, history, 'i', 0, 0),
    FIELD(ftc_filter_params, recovery, 'i', 0, 0),
    FIELD(ftc_filter_params, recovery_tolerance, 'f', 2, 0),
    FIELD(ftc_filter_params, recovery_variance, 'f', 2, 0),
    FIELD(ftc_filter_params, camera_mounted, 'i', 0, 0),
    FIELD(ftc_filter_params, camera_mount, 'f', 3, 0),
    FIELD(ftc_filter_params, packet_time, 'i', 0, 0),
    FIELD(ftc_ekf, mean, 'f', FTC_STATE_DIM, 0),
    FIELD(ftc_ekf, cov, 'f', FTC_STATE_DIM, FTC_STATE_DIM),
    FIELD(ftc_ekf, innovation, 'f', 6, 0),
    FIELD(ftc_ekf, innovation_cov, 'f', 6, 6),
    FIELD(ftc_ekf, nis, 'f', 0, 0),
    FIELD(ftc_ekf, rows, 'i', 0, 0),
    FIELD(ftc_ekf, fused, 'i', 0, 0),
    FIELD(ftc_ekf, rejected, 'i', 0, 0),
    FIELD(ftc_ekf, bad, 'i', 0, 0),
    FIELD(ftc_ekf, gated, 'i', 0, 0),
    FIELD(ftc_ekf, hist_head, 'i', 0, 0),
    FIELD(ftc_ekf, hist_count, 'i', 0, 0),
    FIELD(ftc_ekf, last_capture, 'f', 0, 0),
    FIELD(ftc_ekf, replayed, 'i', 0, 0),
    FIELD(ftc_ekf, late, 'i', 0, 0),
    FIELD(ftc_ekf, stale, 'i', 0, 0),
    FIELD(ftc_ekf, gate_run, 'i', 0, 0),
    FIELD(ftc_ekf, run_innovation, 'f', 3, 0),
    FIELD(ftc_ekf, run_heading, 'f', 2, 0),
    FIELD(ftc_ekf, recovered, 'i', 0, 0),
    FIELD(ftc_ekf, last_time, 'f', 0, 0),
    FIELD(ftc_hist, mean, 'f', FTC_STATE_DIM, 0),
    FIELD(ftc_hist, cov, 'f', FTC_STATE_DIM, FTC_STATE_DIM),
    FIELD(ftc_hist, last_time, 'f', 0, 0),
    HIST_PACKET(time, 'f', 0),
    HIST_PACKET(wheels, 'f', FTC_WHEELS),
    HIST_PACKET(encoders, 'f', FTC_ENCODERS),
    HIST_PACKET(camera, 'f', 3),
    HIST_PACKET(camera_time, 'f', 0),
    HIST_PACKET(camera_valid, 'i', 0),
    HIST_PACKET(image, 'i', 0),
    HIST_PACKET(camera_sd, 'f', 3),
    {"ftc_hist", "pf_rng", offsetof(ftc_hist, pf.rng), sizeof(((ftc_hist *)0)->pf.rng), 'u',
     {FTC_STREAM_WORDS, 0}},
    {"ftc_hist", "pf_ess", offsetof(ftc_hist, pf.ess), sizeof(double), 'f', {0, 0}},
    {"ftc_hist", "pf_resamples", offsetof(ftc_hist, pf.resamples), sizeof(int64_t), 'i',
     {0, 0}},
    FIELD(ftc_particle, x, 'f', FTC_STATE_DIM, 0),
    FIELD(ftc_particle, logw, 'f', 0, 0),
    FIELD(ftc_pf_state, rng, 'u', FTC_STREAM_WORDS, 0),
    FIELD(ftc_pf_state, ess, 'f', 0, 0),
    FIELD(ftc_pf_state, resamples, 'i', 0, 0),
    FIELD(ftc_score, error, 'f', FTC_STATE_DIM, 0),
    FIELD(ftc_score, nees, 'f', 0, 0),
    FIELD(ftc_score, sq_error, 'f', FTC_STATE_DIM, 0),
    FIELD(ftc_score, distance, 'f', 0, 0),
    FIELD(ftc_score, nees_sum, 'f', 0, 0),
    FIELD(ftc_score, steps, 'f', 0, 0),
    FIELD(ftc_score, fixes, 'f', 0, 0),
    FIELD(ftc_score, nis_sum, 'f', 0, 0),
    FIELD(ftc_score, nis_dof, 'f', 0, 0),
    FIELD(ftc_score, nis_steps, 'f', 0, 0),
    FIELD(ftc_score, gated, 'f', 0, 0),
    FIELD(ftc_score, nees_inside, 'f', 0, 0),
    FIELD(ftc_score, late, 'f', 0, 0),
    FIELD(ftc_score, stale, 'f', 0, 0),
    FIELD(ftc_score, recoveries, 'f', 0, 0),
    FIELD(ftc_feature_params, n_path_points, 'i', 0, 0),
    FIELD(ftc_feature_params, truth_observation, 'i', 0, 0),
    FIELD(ftc_feature_params, lookahead, 'f', 0, 0),
    FIELD(ftc_feature_params, progress_window, 'f', 0, 0),
    FIELD(ftc_feature_params, path_length, 'f', 0, 0),
    FIELD(ftc_feature_params, obs_lo, 'f', FTC_OBS_DIM, 0),
    FIELD(ftc_feature_params, obs_hi, 'f', FTC_OBS_DIM, 0),
    FIELD(ftc_features, progress, 'f', 0, 0),
    FIELD(ftc_features, obs, 'f', FTC_OBS_DIM, 0),
    FIELD(ftc_reward_params, weights, 'f', FTC_TERMS, 0),
    FIELD(ftc_reward_params, goal_ends_episode, 'i', 0, 0),
    FIELD(ftc_reward_params, off_field_ends_episode, 'i', 0, 0),
    FIELD(ftc_reward_params, max_ticks, 'i', 0, 0),
    FIELD(ftc_outcome, reward, 'f', 0, 0),
    FIELD(ftc_outcome, terms, 'f', FTC_TERMS, 0),
    FIELD(ftc_outcome, reached, 'i', 0, 0),
    FIELD(ftc_outcome, off, 'i', 0, 0),
    FIELD(ftc_outcome, terminated, 'i', 0, 0),
    FIELD(ftc_outcome, truncated, 'i', 0, 0),
    FIELD(ftc_outcome, end, 'i', 0, 0),
    FIELD(ftc_outcome, goal_done, 'i', 0, 0),
    FIELD(ftc_outcome, off_done, 'i', 0, 0),
    FIELD(ftc_pursuit_params, n_path_points, 'i', 0, 0),
    FIELD(ftc_pursuit_params, segments_ahead, 'i', 0, 0),
    FIELD(ftc_pursuit_params, wrap_heading, 'i', 0, 0),
    FIELD(ftc_pursuit_params, reference_search, 'i', 0, 0),
    FIELD(ftc_pursuit_params, radius, 'f', 0, 0),
    FIELD(ftc_pursuit_params, gains, 'f', FTC_PIDS, FTC_GAINS),
    FIELD(ftc_pursuit_params, max_wheel_speed, 'f', 0, 0),
    FIELD(ftc_pursuit_params, turn_rate, 'f', 0, 0),
    FIELD(ftc_pursuit_params, wheel_mix, 'f', FTC_WHEELS, FTC_BODY),
    FIELD(ftc_pursuit, segment, 'i', 0, 0),
    FIELD(ftc_pursuit, hold, 'i', 0, 0),
    FIELD(ftc_pursuit, target_s, 'f', 0, 0),
    FIELD(ftc_pursuit, pid_integral, 'f', FTC_PIDS, 0),
    FIELD(ftc_pursuit, pid_prev, 'f', FTC_PIDS, 0),
    FIELD(ftc_pursuit, pid_has_prev, 'i', FTC_PIDS, 0),
    {NULL, NULL, 0, 0, 0, {0, 0}},
};

const ftc_type_info ftc_types[] = {
    {"ftc_params", sizeof(ftc_params)},
    {"ftc_image", sizeof(ftc_image)},
    {"ftc_path_point", sizeof(ftc_path_point)},
    {"ftc_robot", sizeof(ftc_robot)},
    {"ftc_packet", sizeof(ftc_packet)},
    {"ftc_task", sizeof(ftc_task)},
    {"ftc_filter_params", sizeof(ftc_filter_params)},
    {"ftc_ekf", sizeof(ftc_ekf)},
    {"ftc_particle", sizeof(ftc_particle)},
    {"ftc_pf_state", sizeof(ftc_pf_state)},
    {"ftc_hist", sizeof(ftc_hist)},
    {"ftc_score", sizeof(ftc_score)},
    {"ftc_feature_params", sizeof(ftc_feature_params)},
    {"ftc_features", sizeof(ftc_features)},
    {"ftc_reward_params", sizeof(ftc_reward_params)},
    {"ftc_outcome", sizeof(ftc_outcome)},
    {"ftc_pursuit_params", sizeof(ftc_pursuit_params)},
    {"ftc_pursuit", sizeof(ftc_pursuit)},
    {NULL, 0},
};
