# The C core's declarations for the binding (_ftc_core.pyx): core.h, pursuit.h and
# ziggurat.h as Cython sees them. Struct fields are declared only where the binding
# reads them; array widths are the headers' enums, never literals.

from libc.stdint cimport int64_t, uint8_t, uint64_t


cdef extern from "core.h" nogil:
    enum:
        FTC_X
        FTC_Y
        FTC_THETA
        FTC_XDOT
        FTC_YDOT
        FTC_THETADOT
        FTC_STATE_DIM
    enum:
        FTC_STREAM_PROCESS
        FTC_STREAM_ENCODER
        FTC_STREAM_CAMERA
        FTC_STREAMS
    enum:
        FTC_WHEELS
        FTC_ENCODERS
        FTC_BODY
        FTC_STREAM_WORDS
        FTC_OBS_DIM
        FTC_READINGS
        FTC_SUMMARY_DIM
    enum:
        FTC_TERMS
    enum:
        FTC_END_NONE
        FTC_ENDS
    enum:
        FTC_MODE_MODEL
        FTC_MODE_MODEL_ODOMETRY_CAMERA

    ctypedef struct ftc_params:
        int64_t n_images
        int64_t n_path_points
        int64_t substeps
    ctypedef struct ftc_image:
        pass
    ctypedef struct ftc_path_point:
        pass
    ctypedef struct ftc_robot:
        double state[FTC_STATE_DIM]
        double wheels[FTC_WHEELS]
        int64_t tick
    ctypedef struct ftc_packet:
        int64_t image
    ctypedef struct ftc_task:
        double progress
        double cross_track
        double distance_to_goal
    enum:
        FTC_EST_EKF
        FTC_EST_PF
        FTC_ESTIMATORS
    ctypedef struct ftc_filter_params:
        int64_t mode
        int64_t n_images
        int64_t kind
        int64_t substeps
        int64_t particles
        int64_t history
        double dt
    ctypedef struct ftc_particle:
        pass
    ctypedef struct ftc_hist:
        pass
    ctypedef struct ftc_pf_state:
        pass
    ctypedef struct ftc_reward_params:
        pass
    ctypedef struct ftc_outcome:
        double reward
        double terms[FTC_TERMS]
        int64_t terminated
        int64_t truncated
        int64_t end
        int64_t goal_done
    ctypedef struct ftc_ekf:
        double mean[FTC_STATE_DIM]
        double cov[FTC_STATE_DIM][FTC_STATE_DIM]
        double nis
        int64_t fused
        int64_t rejected
        int64_t bad
    ctypedef struct ftc_score:
        double error[FTC_STATE_DIM]
        double nees
    ctypedef struct ftc_feature_params:
        int64_t n_path_points
        double path_length
    ctypedef struct ftc_features:
        double obs[FTC_OBS_DIM]

    ctypedef struct ftc_field_info:
        const char *type_name
        const char *name
        size_t offset
        size_t size
        char kind
        int64_t shape[2]
    ctypedef struct ftc_type_info:
        const char *type_name
        size_t size
    const ftc_field_info ftc_fields[]
    const ftc_type_info ftc_types[]

    enum:
        FTC_OUT_REWARD
        FTC_OUT_TERMS
        FTC_OUT_END
        FTC_OUT_TERMINATED
        FTC_OUT_TRUNCATED
        FTC_OUT_STATE
        FTC_OUT_ESTIMATE
        FTC_OUT_FEATURES
        FTC_OUTPUTS
    enum:
        FTC_GROUP_OUTCOME
        FTC_GROUP_RAW
        FTC_GROUP_ESTIMATE
        FTC_GROUP_FEATURES
        FTC_GROUPS
    ctypedef struct ftc_output_info:
        const char *name
        int64_t group
        char kind
        int64_t width
        int64_t by_row
    const ftc_output_info ftc_output_table[]
    ctypedef struct ftc_outputs:
        int64_t n
        double dt
        void *data[FTC_OUTPUTS]
    void ftc_readings(const ftc_packet *k, float *out)
    void ftc_write_outputs(const ftc_outputs *out, int64_t i, const ftc_robot *r,
                           const ftc_packet *k, const ftc_task *t, const ftc_outcome *oc,
                           const ftc_ekf *f, const ftc_score *s, const ftc_features *ft)

    ctypedef struct ftc_pipeline:
        int64_t n
        int64_t threads
        const ftc_params *params
        const ftc_image *images
        const ftc_path_point *path
        ftc_robot *robots
        ftc_packet *packets
        ftc_task *tasks
        const double *actions
        float *readings
        const ftc_reward_params *reward_params
        ftc_outcome *outcomes
        const ftc_filter_params *filter_params
        const ftc_image *filter_images
        ftc_ekf *ekf
        ftc_particle *particles
        ftc_pf_state *pf
        ftc_hist *history
        ftc_particle *history_particles
        const ftc_feature_params *feature_params
        const ftc_path_point *feature_path
        ftc_score *score
        ftc_features *features
    int64_t ftc_pipeline_step(const ftc_pipeline *pl, const ftc_outputs *out,
                              int64_t *first_bad_estimate)
    int64_t ftc_step(const ftc_params *p, const ftc_image *images,
                     const ftc_path_point *path, ftc_robot *robots, ftc_packet *packets,
                     ftc_task *tasks, const double *actions, int64_t n, int64_t threads)
    void ftc_start(const ftc_params *p, ftc_robot *r, ftc_task *t, ftc_outcome *o,
                   const double *state, double progress, const uint64_t *words)
    void ftc_reset(const ftc_params *p, const ftc_image *images, const ftc_path_point *path,
                   ftc_robot *robots, ftc_packet *packets, ftc_task *tasks,
                   const uint8_t *select, int64_t n)
    int64_t ftc_camera_select(const ftc_params *p, const ftc_image *images, double x,
                              double y, double theta, double *d)
    int64_t ftc_project_on_path(const ftc_path_point *path, int64_t n, double px, double py,
                                double s_prev, double back, double ahead, double *s,
                                double *ct)
    int64_t ftc_filter_step(const ftc_filter_params *fp, const ftc_image *images,
                            const ftc_packet *packets, ftc_ekf *ekf, ftc_particle *particles,
                            ftc_pf_state *pf, ftc_hist *history,
                            ftc_particle *history_particles, int64_t n, int64_t threads)
    void ftc_filter_reset(const ftc_filter_params *fp, const int64_t *rows, int64_t k,
                          const double *mean0, const double *cov0, ftc_ekf *ekf,
                          ftc_particle *particles, ftc_pf_state *pf)
    int64_t ftc_filter_series(const ftc_filter_params *fp, const ftc_image *images,
                              const ftc_packet *packets, int64_t T, ftc_ekf *f,
                              ftc_particle *particles, ftc_pf_state *pf, ftc_hist *hist,
                              ftc_particle *hist_particles, ftc_ekf *steps)
    void ftc_score_series(const ftc_ekf *steps, const double *truth, int64_t T,
                          ftc_score *s)
    void ftc_assess(const ftc_feature_params *tp, const ftc_path_point *path,
                    const ftc_ekf *ekf, const ftc_robot *truth, ftc_score *score,
                    ftc_features *feat, int64_t n, int64_t threads)
    void ftc_assess_reset(const ftc_feature_params *tp, const ftc_path_point *path,
                          const ftc_ekf *ekf, const ftc_robot *truth, const int64_t *rows,
                          int64_t k,
                          const double *progress0, ftc_score *score, ftc_features *feat)
    void ftc_outcomes(const ftc_reward_params *rp, const ftc_robot *robots,
                      const ftc_task *tasks, ftc_outcome *out, int64_t n)
    void ftc_score_summary(const ftc_score *s, double *out)
    double ftc_wrap_angle(double a)
    double ftc_chi2_quantile(double p, double dof)
    void ftc_draw_normals(ftc_robot *r, int64_t stream, double *out, int64_t n)


cdef extern from "pursuit.h" nogil:
    ctypedef struct ftc_pursuit_params:
        int64_t n_path_points
        int64_t segments_ahead
        int64_t wrap_heading
        int64_t reference_search
        double radius
        double max_wheel_speed
    ctypedef struct ftc_pursuit:
        int64_t segment
    void ftc_pursuit_step(const ftc_pursuit_params *p, const ftc_path_point *path,
                          const double *headings, const double *poses, ftc_pursuit *ctrl,
                          double *out, int64_t n)


cdef extern from "ziggurat.h" nogil:
    const double ftc_zig_w[256]
    const int64_t ftc_zig_k[256]
    const double ftc_zig_f[257]
    const double FTC_ZIG_R
