/* ftc_gym core: every struct the C kernels share, declared once.
 *
 * Units are the paper's (Kou & Haggenmiller): inches, radians, seconds, rad/s for the
 * wheels, in/s for the encoders. Python sees each struct as a numpy structured dtype
 * built from the offsets this module reports (ftc_layout, core.c), never by hand.
 *
 * One control step of a robot (ftc_step): saturate the action, take `substeps` truth
 * steps of `dt` (eq. 22-26, process noise eq. 26), read the encoders (eq. 30, noise
 * eq. 32) and the camera (gated on the TRUE pose, noise eq. 32) into its packet, and
 * update its task state (path progress, cross-track, goal and off-field flags).
 */
#ifndef FTC_CORE_H
#define FTC_CORE_H

#include <stddef.h>
#include <stdint.h>

/* State s = [x, y, theta, xdot, ydot, thetadot] (eq. 19): field-frame position (in,
 * rad), body-frame velocity (in/s, rad/s). The only statement of this order in C. */
enum ftc_state_index { FTC_X, FTC_Y, FTC_THETA, FTC_XDOT, FTC_YDOT, FTC_THETADOT,
                       FTC_STATE_DIM };
/* Noise streams of a robot (ftc_gym.noise): one xoshiro256++ generator per source. */
enum ftc_stream { FTC_STREAM_PROCESS, FTC_STREAM_ENCODER, FTC_STREAM_CAMERA, FTC_STREAMS };
enum { FTC_WHEELS = 4, FTC_ENCODERS = 3, FTC_BODY = 3, FTC_STREAM_WORDS = 4 };

/* Obstacles the camera's line of sight can hit (ftc_gym.config checks a field has at
 * most this many). */
enum { FTC_OBSTACLES = 16 };

/* Constants of a world (one per batch). Standard deviations include noise_scale. */
typedef struct ftc_params {
    int64_t n_images;        /* images in the ftc_image array */
    int64_t n_path_points;   /* points in the ftc_path_point array (>= 2) */
    int64_t substeps;        /* truth steps per control step */
    int64_t camera_enabled;  /* 0 / 1 */
    int64_t camera_always;   /* 1: the reference code's camera, reading at every step */
    double max_wheel_speed;  /* rad/s: an action of 1 */
    double dt;               /* s: one truth step */
    double std_pos;          /* in (rad): process noise of x, y, theta per truth step (eq. 26) */
    double std_vel;          /* in/s (rad/s): process noise of the body velocity (eq. 26) */
    double encoder_slope;    /* encoder variance = slope * E^2 + floor (eq. 32), 1 */
    double encoder_floor;    /* in^2/s^2 */
    double camera_slope;     /* camera variance = slope * d^2 + floor (eq. 32), 1 */
    double camera_floor;     /* in^2 */
    double half_fov;         /* rad: half the camera's horizontal field of view */
    double xmin, xmax, ymin, ymax;  /* in: the field's walls */
    double goal_tolerance;   /* in: distance to the path's end that counts as reached */
    double progress_window;  /* in: arc-length window of the path projection, each way */
    double encoder_limit;    /* in/s: encoder readings saturate at +-this */
    double camera_xlo, camera_xhi, camera_ylo, camera_yhi;  /* in: camera saturation */
    double camera_theta_limit;  /* rad: saturation of the unwrapped reference heading */
    double wheel_matrix[FTC_BODY][FTC_WHEELS];  /* eq. 23: body velocity = M wheels */
    double encoder_matrix[FTC_ENCODERS][FTC_BODY];  /* eq. 30: encoders = E body velocity */
    double camera_dropout;   /* probability in [0, 1) that a frame with a reading is lost */
    double camera_rate;      /* Hz: frames at their own truth steps; 0: one per control step */
    int64_t camera_latency;  /* truth steps from a frame's capture to its arrival */
    double camera_outlier;   /* probability in [0, 1] that a delivered fix is wrong */
    double outlier_position; /* in: an outlier's position offset, per axis (one sd) */
    double outlier_heading;  /* rad: an outlier's heading offset (one sd) */
    int64_t camera_mounted;  /* 1: camera_mount is not the robot's centre facing forward */
    double camera_mount[3];  /* the camera's pose on the robot: forward, left (in), yaw (rad) */
    /* The AprilTag camera (a field with tags; sense.c, ftc_gym.config.Camera): */
    int64_t tag_camera;      /* 1: the landmarks are tags, seen by the model below */
    double camera_height;    /* in: the camera's height above the mat */
    double camera_pitch;     /* rad: its pitch, up positive */
    double half_vfov;        /* rad: half its vertical field of view */
    double tag_range;        /* in of range per in of tag size */
    double tag_max_angle;    /* rad: the largest angle between a tag's normal and the camera */
    double tag_sd_position;  /* in: a tag fix's position sd at distance 0, face on */
    double tag_sd_heading;   /* rad: its heading sd (both include the noise scale) */
    double tag_sd_distance;  /* in: the sd grows by 1 + (d / tag_sd_distance)^2 */
    /* The field's obstacles, which hide what lies behind them from the camera (in the
     * plane): kind 0 a rectangle (xmin, xmax, ymin, ymax), kind 1 a circle (cx, cy, r). */
    int64_t n_obstacles;
    int64_t obstacle_kind[FTC_OBSTACLES];
    double obstacle[FTC_OBSTACLES][4];
} ftc_params;

/* A landmark the camera localizes on: a wall image, the segment from (x1, y1) to
 * (x2, y2) (in), or, on a field with AprilTags (params tag_camera 1), a tag: its centre
 * (x1, y1) = (x2, y2) and z (in), the unit normal its face points along (nx, ny, nz) and
 * its size (the black square's side, in). A wall image's tag fields are 0. */
typedef struct ftc_image {
    double x1, y1, x2, y2;
    double z, nx, ny, nz, size;
} ftc_image;

/* A path point (in) and the arc length from the path's start to it (in). */
typedef struct ftc_path_point {
    double x, y, s;
} ftc_path_point;

/* Fixes in flight per robot: Camera.latency is at most FTC_FIX_QUEUE - 1 control periods
 * (ftc_gym.config checks it), so the ring never overflows. */
enum { FTC_FIX_QUEUE = 32 };

/* A simulated robot: what the truth integration and the sensors change, and its own
 * noise model and camera when its episode's world was randomized. */
typedef struct ftc_robot {
    double state[FTC_STATE_DIM];  /* true state (enum ftc_state_index) */
    double wheels[FTC_WHEELS];    /* applied wheel speeds, rad/s */
    uint64_t rng[FTC_STREAMS][FTC_STREAM_WORDS];  /* xoshiro256++ states (enum ftc_stream) */
    int64_t tick;                 /* truth steps since the reset */
    /* Per-robot world (per-episode randomization, ftc_gym.config.Randomization): with
     * own_model 1 the simulation and the sensors of this robot use the fields below
     * instead of the params' fields of the same names (packed the same way, by
     * ftc_gym.core.noise_fields: standard deviations include the noise scale); with 0
     * (a zeroed robot, randomization off) they use the params' and ignore these. A new
     * randomized sensor parameter (camera rate, latency) goes here, read the same way. */
    int64_t own_model;
    double std_pos;               /* in (rad) per truth step, eq. 26 */
    double std_vel;               /* in/s (rad/s), eq. 26 */
    double encoder_slope;         /* eq. 32, 1 */
    double encoder_floor;         /* in^2/s^2 */
    double camera_slope;          /* eq. 32, 1 */
    double camera_floor;          /* in^2 */
    double half_fov;              /* rad */
    /* The image truly in view at the last sensing (-1: none), dropped frame or not: what
     * info["camera_image"] reports. The packet's image is that of a delivered fix only. */
    int64_t in_view;
    /* The camera's fixes in flight (a camera at its own rate, or with latency): the next
     * frame's number, and a ring of the delivered frames not yet in a packet, oldest at
     * queue_head: reading (in, in, rad), image and capture truth step. A frame arrives
     * camera_latency truth steps after its capture; one that arrives in the same control
     * step as the ring's newest replaces it (a packet carries the last fix to arrive). */
    int64_t next_frame;
    int64_t queue_head;
    int64_t queue_count;
    double queue_fix[FTC_FIX_QUEUE][3];
    int64_t queue_image[FTC_FIX_QUEUE];
    double queue_sd[FTC_FIX_QUEUE][3];  /* the fix's reported sd (packet camera_sd) */
    int64_t queue_capture[FTC_FIX_QUEUE];
    int64_t camera_latency;       /* truth steps from capture to arrival: the params' at the
                                     start (ftc_start), or the episode's own */
    double camera_outlier;        /* the outlier rate: the same */
    double tag_sd_position;       /* in: the AprilTag camera's (own_model, as above) */
    double tag_sd_heading;        /* rad */
} ftc_robot;

/* What the simulator hands to estimation: one robot's readings of a control step. */
typedef struct ftc_packet {
    double time;                     /* s since the reset */
    double wheels[FTC_WHEELS];       /* applied wheel speeds, rad/s */
    double encoders[FTC_ENCODERS];   /* E_L, E_R, E_a, in/s (eq. 30, 32) */
    double camera[3];                /* fix x, y (in), theta (rad); zeros when invalid */
    double camera_time;              /* s: capture time of the fix; 0 when invalid */
    int64_t camera_valid;            /* 1: the camera fix is a reading */
    int64_t image;                   /* detected image index, -1 for none */
    double camera_sd[3];             /* the fix's standard deviations as the camera reports
                                        them (in, in, rad; an AprilTag fix), else 0: the
                                        filter's own R of eq. 32 */
} ftc_packet;

/* The path-following task's state of a robot. */
typedef struct ftc_task {
    double progress;          /* in: arc length of the robot's projection on the path */
    double progress_delta;    /* in: progress gained in the last control step */
    double cross_track;       /* in: signed distance to the path (positive: left) */
    double distance_to_goal;  /* in: to the path's last point */
    int64_t reached_goal;     /* 1: on the last segment within goal_tolerance of its end */
    int64_t off_field;        /* 1: the true position is outside the walls */
} ftc_task;

/* --- the episode's outcome (task.c): reward terms and termination ------------------ */

/* The reward terms, in ftc_gym.schema.REWARD_TERMS's order. */
enum ftc_term { FTC_TERM_PROGRESS, FTC_TERM_CROSS_TRACK, FTC_TERM_TIME, FTC_TERM_GOAL,
                FTC_TERM_OFF_FIELD, FTC_TERMS };

/* The task's reward weights (ftc_gym.config.RewardWeights) and episode ends. */
typedef struct ftc_reward_params {
    double weights[FTC_TERMS];       /* per in of progress, per in of cross-track, per
                                        step, on reaching the goal, on leaving the field */
    int64_t goal_ends_episode;       /* 1: reaching the goal terminates (else it pays once) */
    int64_t off_field_ends_episode;  /* 1: leaving the field terminates (else paid once) */
    int64_t max_ticks;               /* truth steps of the time limit (truncation) */
} ftc_reward_params;

/* Why an episode ended (ftc_gym.schema.END_NAMES names them). */
enum ftc_end { FTC_END_NONE, FTC_END_GOAL, FTC_END_OFF_FIELD, FTC_END_TIME_LIMIT,
               FTC_ENDS };

/* A robot's outcome of its last control step, and the episode's paid-once flags. */
typedef struct ftc_outcome {
    double reward;            /* the sum of the terms */
    double terms[FTC_TERMS];  /* enum ftc_term */
    int64_t reached;          /* 1: the goal pays this step */
    int64_t off;              /* 1: the off-field penalty is paid this step */
    int64_t terminated;       /* goal or off field (where they end the episode) */
    int64_t truncated;        /* the time limit, not terminated */
    int64_t end;              /* enum ftc_end: why the episode ended at this step */
    int64_t goal_done;        /* the episode reached the goal at some step (is_success) */
    int64_t off_done;         /* off_field_ends_episode 0: the penalty was paid */
} ftc_outcome;

/* --- estimation: the filters (ekf.c, ukf.c, pf.c). They know neither path nor truth. --- */

/* Localization modes (ftc_gym.estimation.modes), in its order. */
enum ftc_mode { FTC_MODE_MODEL, FTC_MODE_ODOMETRY, FTC_MODE_MODEL_ODOMETRY,
                FTC_MODE_MODEL_ODOMETRY_CAMERA };

/* The built-in estimators (ftc_gym.estimation.ESTIMATORS, in its order). */
enum ftc_estimator_kind { FTC_EST_EKF, FTC_EST_UKF, FTC_EST_PF, FTC_ESTIMATORS };

/* The filter's constants (one per batch): its noise model, mode and options, shared by
 * every estimator (the same f, h, Q and R: filter_model.h), then each one's own. */
typedef struct ftc_filter_params {
    int64_t mode;                /* enum ftc_mode */
    int64_t n_images;            /* images in the ftc_image array (predicted gating) */
    int64_t gate_predicted;      /* 1: camera_gating "predicted" (the reference code) */
    int64_t wrap_innovation;     /* 1: wrap the heading innovation to (-pi, pi] */
    int64_t jacobian_predicted;  /* 1: eq. 17's A at the predicted heading */
    int64_t readings_float32;    /* 1: round the readings to float32 first (as the envs'
                                    raw observation carries them) */
    double dt;                   /* s: one prediction sub-step (the whole filter period
                                    with the paper's prediction, substeps 1) */
    double encoder_slope;        /* R's encoder rows: slope * E^2 + floor (eq. 32), 1 */
    double encoder_floor;        /* in^2/s^2 */
    double camera_slope;         /* R's camera rows: slope * d^2 + floor (eq. 32), 1 */
    double camera_floor;         /* in^2 */
    double half_fov;             /* rad: the camera's half field of view (predicted gating) */
    double initial_variance[FTC_STATE_DIM];  /* P's diagonal at a reset */
    double process_cov[FTC_STATE_DIM][FTC_STATE_DIM];  /* Q of eq. 26 with dt (one sub-step) */
    double measurement_jacobian[FTC_STATE_DIM][FTC_STATE_DIM];  /* H of eq. 33 */
    double wheel_matrix[FTC_BODY][FTC_WHEELS];          /* eq. 23 */
    double encoder_matrix[FTC_ENCODERS][FTC_BODY];      /* eq. 30 */
    double encoder_inverse[FTC_BODY][FTC_ENCODERS];     /* E^-1 (odometry mode) */
    int64_t kind;                /* enum ftc_estimator_kind */
    int64_t substeps;            /* prediction sub-steps of dt per filter step: 1 is the
                                    paper's (the pose moves the whole period with the
                                    previous velocity); k > 1 moves like the truth: the
                                    first sub-step with the previous velocity, then the
                                    new one, Q of one sub-step added each */
    int64_t gate;                /* 1: chi-square gate the camera fix */
    double gate_threshold[4];    /* the gate's NIS limit for 0..3 camera rows ([0] unused) */
    double ukf_alpha, ukf_beta, ukf_kappa;  /* the UKF's scaled sigma points (Van der Merwe) */
    int64_t particles;           /* the PF's particles per robot (>= 1) */
    double resample_fraction;    /* the PF resamples when ESS < fraction * particles */
    double roughening;           /* the PF's roughening constant K (0: none) */
    int64_t history;             /* latency compensation: filter steps each robot keeps
                                    (history.c; 0: off, a late fix fused as current) */
    int64_t recovery;            /* consecutive gated fixes that agree before the filter
                                    restarts its pose from the camera (recovery.c; 0: off) */
    double recovery_tolerance[2];  /* in, rad: how far a run's innovations may differ */
    double recovery_variance[2];   /* in^2, rad^2: the restarted pose's variances */
    int64_t camera_mounted;      /* the camera's mounting pose (as ftc_params'): the camera */
    double camera_mount[3];      /* rows' distance d and predicted gating from the camera */
    int64_t packet_time;         /* 1: each step predicts over its packet's own time step
                                    (a log's uneven loop; ftc_step_params), 0: over the
                                    fixed period substeps x dt whatever the packets' times */
} ftc_filter_params;

/* One robot's filter state: the estimate and what its last step did (every estimator
 * writes these; the assessment reads them). */
typedef struct ftc_ekf {
    double mean[FTC_STATE_DIM];                 /* estimate (enum ftc_state_index) */
    double cov[FTC_STATE_DIM][FTC_STATE_DIM];   /* its covariance P */
    double innovation[6];       /* last y, compacted: used camera rows, then encoder rows */
    double innovation_cov[6][6];  /* its S, compacted the same way (rest zero) */
    double nis;                 /* y^T S^-1 y of the last update (0 without one) */
    int64_t rows;               /* measurement rows the last update used */
    int64_t fused;              /* 1: the last step fused a camera fix */
    int64_t rejected;           /* non-finite readings dropped by the last step */
    int64_t bad;                /* 1: the last step made the estimate non-finite */
    int64_t gated;              /* 1: the last step's camera fix failed the gate */
    /* latency compensation (history.c): the robot's ring of past steps (oldest at
     * hist_head), the capture time (s) of the newest fix received, and what the last
     * step did: steps run again, a late fix fused at its capture, a fix dropped (older
     * than the ring or than a fix already received) */
    int64_t hist_head;
    int64_t hist_count;
    double last_capture;
    int64_t replayed;
    int64_t late;
    int64_t stale;
    /* recovery (recovery.c): the run of consecutive gated fixes, its first innovation
     * (in, in, rad), the sums of its heading innovations' sines and cosines, and 1 when
     * the last step restarted the pose from the camera */
    int64_t gate_run;
    double run_innovation[3];
    double run_heading[2];
    int64_t recovered;
    /* the time (s since the reset) of the last packet stepped: with packet_time the next
     * step predicts over the next packet's time minus this (0 at a reset) */
    double last_time;
} ftc_ekf;


/* One particle of a particle filter: a state and its log weight (pf.c). Robot i's
 * particles are particles[i * fp->particles .. + fp->particles). */
typedef struct ftc_particle {
    double x[FTC_STATE_DIM];
    double logw;
} ftc_particle;

/* A particle filter's own state of one robot, beyond its particles. */
typedef struct ftc_pf_state {
    uint64_t rng[FTC_STREAM_WORDS];  /* xoshiro256++: the filter's own stream */
    double ess;                      /* effective sample size after the last update */
    int64_t resamples;               /* resamplings since the reset */
} ftc_pf_state;

/* One filter step in a robot's history (history.c): the estimate before the step and
 * the step's packet (with a late fix put in the step that holds its capture). Robot i's
 * ring is history[i * fp->history .. + fp->history); a particle filter's particles
 * before each step are in a second array, slot s of robot i at
 * history_particles[(i * fp->history + s) * fp->particles ..). */
typedef struct ftc_hist {
    double mean[FTC_STATE_DIM];
    double cov[FTC_STATE_DIM][FTC_STATE_DIM];
    double last_time; /* the filter's last_time before the step */
    ftc_packet packet;
    ftc_pf_state pf;  /* the particle filter's own state before the step (its particles:
                         the ring's particle array beside this one) */
} ftc_hist;

/* --- scoring (score.c): the only layer that sees truth and estimate ----------------- */

/* One robot's localization score: this step's error and the episode's accumulators
 * (ftc_gym.estimation.metrics). Errors are estimate minus truth, heading wrapped. */
typedef struct ftc_score {
    double error[FTC_STATE_DIM];  /* in, rad, in/s, rad/s */
    double nees;                  /* error^T P^-1 error; NaN when P is not pos. definite */
    double sq_error[FTC_STATE_DIM];  /* sums of squared errors */
    double distance;              /* sum of the position error distances, in */
    double nees_sum;
    double steps;                 /* filter steps scored */
    double fixes;                 /* steps that fused a camera fix */
    double nis_sum;               /* sum of NIS over steps with an update */
    double nis_dof;               /* sum of the rows those updates used */
    double nis_steps;             /* steps with an update */
    double gated;                 /* steps whose camera fix failed the gate */
    double nees_inside;           /* steps whose NEES lies inside the 6-dof 95 % band */
    double late;                  /* late fixes fused at their capture (history.c) */
    double stale;                 /* late fixes dropped: older than the history or out
                                     of order */
    double recoveries;            /* pose restarts from the camera (recovery.c) */
} ftc_score;

/* --- policy features (task.c): the observation's pose, log-variances and path terms -- */

enum { FTC_OBS_DIM = 16 };  /* ftc_gym.observations.OBS_NAMES */

typedef struct ftc_feature_params {
    int64_t n_path_points;       /* points in the ftc_path_point array (>= 2) */
    int64_t truth_observation;   /* 1: observe the truth (the oracle), else the estimate */
    double lookahead;            /* in: the look-ahead point's arc length ahead */
    double progress_window;      /* in: the projection's arc-length window, each way */
    double path_length;          /* in */
    double obs_lo[FTC_OBS_DIM];  /* the observation saturates at these bounds */
    double obs_hi[FTC_OBS_DIM];
} ftc_feature_params;

typedef struct ftc_features {
    double progress;           /* in: arc length of the observed pose's projection */
    double obs[FTC_OBS_DIM];   /* the policy observation (OBS_NAMES) */
} ftc_features;

/* One field of a struct, as the binding reports it to Python. */
typedef struct ftc_field_info {
    const char *type_name;  /* "ftc_robot", ... */
    const char *name;       /* the field's name, the same in Python */
    size_t offset;          /* offsetof */
    size_t size;            /* sizeof the field */
    char kind;              /* 'f': double, 'i': int64_t, 'u': uint64_t */
    int64_t shape[2];       /* array dimensions, 0 where absent: {0, 0} is a scalar */
} ftc_field_info;

typedef struct ftc_type_info {
    const char *type_name;
    size_t size;
} ftc_type_info;

/* The layout tables (core.c), each ending with a NULL type_name. */
extern const ftc_field_info ftc_fields[];
extern const ftc_type_info ftc_types[];

/* --- the envs' returns, written per robot (core.c) --------------------------------- */

enum { FTC_READINGS = 7 };  /* ftc_gym.observations.RAW_OBS_NAMES */

/* The raw observation of a packet (RAW_OBS_NAMES: E_L, E_R, E_a, camera x, y, theta,
 * valid), each rounded to float32. */
void ftc_readings(const ftc_packet *k, float out[FTC_READINGS]);

/* The return schema: every output of a control step, declared once. The envs derive
 * from this table the arrays a step writes (ftc_write_outputs), the info keys with their
 * "_key" masks (the vector env) and the single env's values (its N = 1 view):
 * ftc_gym.schema. Groups: the outcome (the step's reward .. truncated; the reward terms
 * are info["reward_terms"]), the raw env's info entries, the estimate's info entries, the
 * policy features (the observation). Headings are wrapped to (-pi, pi]. */
enum ftc_output {
    FTC_OUT_REWARD, FTC_OUT_TERMS, FTC_OUT_END, FTC_OUT_TERMINATED, FTC_OUT_TRUNCATED,
    FTC_OUT_STATE, FTC_OUT_WHEELS, FTC_OUT_VISIBLE, FTC_OUT_IMAGE, FTC_OUT_TIME,
    FTC_OUT_PROGRESS, FTC_OUT_CROSS_TRACK, FTC_OUT_DISTANCE_TO_GOAL,
    FTC_OUT_ESTIMATE, FTC_OUT_COVARIANCE_DIAG, FTC_OUT_ERROR, FTC_OUT_NEES, FTC_OUT_NIS,
    FTC_OUT_FUSED, FTC_OUT_REJECTED, FTC_OUT_GATED,
    FTC_OUT_FEATURES,
    FTC_OUTPUTS
};
enum ftc_output_group { FTC_GROUP_OUTCOME, FTC_GROUP_RAW, FTC_GROUP_ESTIMATE,
                        FTC_GROUP_FEATURES, FTC_GROUPS };

/* One output: robot i's entries are data[i * width .. + width) (width 0: data[i]), or,
 * with by_row, data[j * n + i] for j < width (each of the width rows its own (n,)). */
typedef struct ftc_output_info {
    const char *name;   /* the info key (the outcome's: the step's return values) */
    int64_t group;      /* enum ftc_output_group */
    char kind;          /* 'f': double, 'i': int64_t, 'b': a 0/1 byte, 'g': float */
    int64_t width;      /* entries per robot; 0: one, a scalar */
    int64_t by_row;     /* 1: width x n rows (the reward terms) */
} ftc_output_info;

/* The schema, in enum ftc_output's order (core.c). */
extern const ftc_output_info ftc_output_table[FTC_OUTPUTS];

/* Where a step's outputs for n robots go: data[k] holds output k (enum ftc_output) laid
 * out as its ftc_output_info says, robot i at index i. The binding allocates whole
 * groups; a group whose first output's pointer is NULL is skipped. */
typedef struct ftc_outputs {
    int64_t n;                 /* robots the arrays hold */
    double dt;                 /* s per truth step: time = tick * dt */
    void *data[FTC_OUTPUTS];
} ftc_outputs;

/* Robot i's entries of out from its structs: each group whose outputs are allocated and
 * whose structs are given (oc: the outcome; f and s: the estimate; ft: the features;
 * r, k, t: the raw entries). */
void ftc_write_outputs(const ftc_outputs *out, int64_t i, const ftc_robot *r,
                       const ftc_packet *k, const ftc_task *t, const ftc_outcome *oc,
                       const ftc_ekf *f, const ftc_score *s, const ftc_features *ft);

/* --- the batched entry points (core.c) -------------------------------------------- */

/* `threads` > 1 spreads the robots over that many OpenMP threads (when the core is built
 * with OpenMP) for batches of at least FTC_THREAD_MIN_ROBOTS (below, a step is shorter
 * than the threads' start and join); each robot's numbers do not depend on it. */
enum { FTC_THREAD_MIN_ROBOTS = 256 };
/* Robots per chunk a thread takes at a time (dynamic schedule): a thread whose core is
 * busy with another process takes fewer chunks instead of holding up the step. */
enum { FTC_THREAD_CHUNK = 16 };

/* One control step of robots[0..n), in place; actions is n x 4 (fractions of the max
 * wheel speed). Returns -1, or the index of the first robot whose action is not finite
 * (then nothing has changed). */
int64_t ftc_step(const ftc_params *p, const ftc_image *images, const ftc_path_point *path,
                 ftc_robot *robots, ftc_packet *packets, ftc_task *tasks,
                 const double *actions, int64_t n, int64_t threads);

/* Everything one control step of n robots reads and writes, filled once by the binding:
 * the simulation (always), then each stage whose pointers are set (NULL: skipped): the
 * raw observation (readings: n x FTC_READINGS, ftc_readings), the outcomes (with
 * reward_params, ftc_outcomes), and a built-in estimator with scoring and features
 * (filter_params with the ekf, score and features arrays, and the PF's particles and pf
 * arrays: ftc_estimator_step, then ftc_score_update and ftc_features_update of the
 * robots whose estimate stays finite). */
typedef struct ftc_pipeline {
    int64_t n;                              /* robots */
    int64_t threads;                        /* OpenMP threads (see FTC_THREAD_MIN_ROBOTS) */
    const ftc_params *params;               /* the simulation */
    const ftc_image *images;
    const ftc_path_point *path;
    ftc_robot *robots;
    ftc_packet *packets;
    ftc_task *tasks;
    const double *actions;                  /* n x FTC_WHEELS */
    float *readings;                        /* the raw observation, or NULL */
    const ftc_reward_params *reward_params; /* the outcomes, or NULL */
    ftc_outcome *outcomes;
    const ftc_filter_params *filter_params; /* the estimator and the assessment, or NULL */
    const ftc_image *filter_images;
    ftc_ekf *ekf;
    ftc_particle *particles;                /* the PF's (n x fp->particles), else NULL */
    ftc_pf_state *pf;                       /* the PF's (n), else NULL */
    ftc_hist *history;                      /* latency compensation's rings (n x
                                               fp->history), else NULL */
    ftc_particle *history_particles;        /* the PF's particles in them, else NULL */
    const ftc_feature_params *feature_params;
    const ftc_path_point *feature_path;
    ftc_score *score;
    ftc_features *features;
} ftc_pipeline;

/* One control step of pl's robots through its stages, robot by robot in one pass (one
 * parallel region with threads): the same numbers as the stages' separate calls. When
 * out is not NULL each robot's share of the env's return is written too
 * (ftc_write_outputs), while its structs are in cache and by the thread that stepped
 * it. Returns -1, or the first robot whose action is not finite (then nothing changed);
 * *first_bad_estimate: -1, or the first robot whose estimate became non-finite. */
int64_t ftc_pipeline_step(const ftc_pipeline *pl, const ftc_outputs *out,
                          int64_t *first_bad_estimate);

/* Put robot r at the start of an episode: true state (6), at rest (wheels 0, tick 0), its
 * noise streams' states words (FTC_STREAMS x FTC_STREAM_WORDS; a stream whose four words
 * are all zero, xoshiro's one forbidden state, gets first word 1), the world's noise model
 * (own_model 0, the params' fields copied); its task state cleared at arc length
 * progress (in) and, when o is not NULL, its outcome cleared. */
void ftc_start(const ftc_params *p, ftc_robot *r, ftc_task *t, ftc_outcome *o,
               const double state[FTC_STATE_DIM], double progress, const uint64_t *words);

/* At a reset, for the robots where select[i]: the packet of the current state without
 * moving (ftc_sense) and the task state at the current progress (ftc_task_reset);
 * progress_delta and the flags become 0. */
void ftc_reset(const ftc_params *p, const ftc_image *images, const ftc_path_point *path,
               ftc_robot *robots, ftc_packet *packets, ftc_task *tasks,
               const uint8_t *select, int64_t n);

/* --- estimation, scoring and features, batched (core.c) ---------------------------- */

/* Estimation (a built-in estimator, fp->kind): one filter step of ekf[0..n) from
 * packets[0..n) (ftc_estimator_step; particles and pf: the PF's arrays, else NULL).
 * Returns -1, or the first robot whose estimate became non-finite (its ekf.bad is 1).
 * Knows neither the truth, the path nor the task. */
int64_t ftc_filter_step(const ftc_filter_params *fp, const ftc_image *images,
                        const ftc_packet *packets, ftc_ekf *ekf, ftc_particle *particles,
                        ftc_pf_state *pf, ftc_hist *history, ftc_particle *history_particles,
                        int64_t n, int64_t threads);

/* Start the filters of robots rows[j] (j < k) at mean0[j] (6) with covariance cov0[j]
 * (36, row-major); their other fields are cleared. The PF draws its particles from its
 * own stream (pf[rows[j]].rng, set before). */
void ftc_filter_reset(const ftc_filter_params *fp, const int64_t *rows, int64_t k,
                      const double *mean0, const double *cov0, ftc_ekf *ekf,
                      ftc_particle *particles, ftc_pf_state *pf);

/* One robot's filter step and reset by fp->kind (particles and pf: that robot's, NULL
 * unless the PF). */
void ftc_estimator_step(const ftc_filter_params *fp, const ftc_image *images,
                        const ftc_packet *pk, ftc_ekf *f, ftc_particle *particles,
                        ftc_pf_state *pf, ftc_hist *hist, ftc_particle *hist_particles);
void ftc_estimator_reset(const ftc_filter_params *fp, ftc_ekf *f,
                         const double mean[FTC_STATE_DIM], const double *cov,
                         ftc_particle *particles, ftc_pf_state *pf);

/* The params of one step from the filter's last packet time to now (s): fp itself when
 * fp->packet_time is 0 or the step is the fixed period (substeps x dt, to 1e-9 s; a time
 * not after the last one counts as the period), else a copy in scratch whose substeps
 * sub-steps together span now - last and whose Q's pose rows and columns scale with the
 * sub-step (eq. 26: the pose's variance grows with time, the velocity's is per step). */
const ftc_filter_params *ftc_step_params(const ftc_filter_params *fp, double last, double now,
                                         ftc_filter_params *scratch);

/* One robot's filter over a log (replay): ftc_estimator_step on packets[0..T) in turn
 * (particles, pf, hist, hist_particles: that robot's, as ftc_estimator_step takes them),
 * the filter's state after each step copied to steps[t]. Returns -1, or the first row
 * whose estimate became non-finite (steps up to it written). */
int64_t ftc_filter_series(const ftc_filter_params *fp, const ftc_image *images,
                          const ftc_packet *packets, int64_t T, ftc_ekf *f,
                          ftc_particle *particles, ftc_pf_state *pf, ftc_hist *hist,
                          ftc_particle *hist_particles, ftc_ekf *steps);

/* The score of a series of filter states (steps[0..T), skipping any marked bad) against
 * the truth (T x 6): ftc_score_update of each in turn into s (cleared first). */
void ftc_score_series(const ftc_ekf *steps, const double *truth, int64_t T, ftc_score *s);

/* Scoring and policy features of robots[0..n) from any estimator's mean and covariance
 * (held in ekf[i].mean / .cov, with .nis, .rows, .fused when the estimator has them):
 * ftc_score_update against the true state, then ftc_features_update of the estimate
 * (or, with tp->truth_observation, of the truth). Robots whose ekf.bad is 1 are skipped. */
void ftc_assess(const ftc_feature_params *tp, const ftc_path_point *path,
                const ftc_ekf *ekf, const ftc_robot *truth, ftc_score *score,
                ftc_features *feat, int64_t n, int64_t threads);

/* At a reset of robots rows[0..k): the score cleared, the features start at arc length
 * progress0[j] (in) and observe ekf[rows[j]]'s (just reset) mean, or with
 * tp->truth_observation the true state truth[rows[j]] (a particle filter's or a given
 * start's mean is not the truth). */
void ftc_assess_reset(const ftc_feature_params *tp, const ftc_path_point *path,
                      const ftc_ekf *ekf, const ftc_robot *truth, const int64_t *rows, int64_t k,
                      const double *progress0, ftc_score *score, ftc_features *feat);

/* The layers, per robot (ekf.c, score.c, task.c). */

/* Start the filter at mean (6) with covariance cov (6x6, row-major); clear the rest. */
void ftc_ekf_reset(ftc_ekf *f, const double mean[FTC_STATE_DIM], const double *cov);

/* One filter step from the packet: predict with its wheel speeds (eq. 15, 9, 17, 25-27),
 * update with its encoder readings and camera fix as the mode says (eq. 10-12, 16, 18,
 * 31-33). Non-finite readings are dropped (counted in f->rejected). Sets f->bad. */
void ftc_ekf_step(const ftc_filter_params *fp, const ftc_image *images, const ftc_packet *pk,
                  ftc_ekf *f);

/* Latency compensation's step (history.c): with a fix captured before this step, put it
 * in the remembered step that holds its capture and run the steps since again
 * (f->replayed, f->late), or drop it when older than the ring or than a fix already
 * received (f->stale); then remember this step and run it. hist: the robot's ring of
 * fp->history entries; the PF's particles and stream are remembered too
 * (hist_particles: its fp->history x fp->particles), so its replay draws as it would
 * have. */
void ftc_compensated_step(const ftc_filter_params *fp, const ftc_image *images,
                          const ftc_packet *pk, ftc_ekf *f, ftc_particle *particles,
                          ftc_pf_state *pf, ftc_hist *hist, ftc_particle *hist_particles);

/* Recovery (recovery.c), after a step of any estimator: a fix that failed the gate
 * extends the robot's run of gated fixes when its pose innovation (fix minus estimate)
 * lies within fp->recovery_tolerance of the run's first, else starts a new run; a fix
 * that passed ends the run. At fp->recovery fixes the estimator restarts
 * (ftc_estimator_reset) at the last fix's position and the run's circular mean heading
 * innovation, its velocity kept, the pose's variances fp->recovery_variance
 * (f->recovered 1); the step's other outputs are kept. */
void ftc_recover(const ftc_filter_params *fp, const ftc_packet *pk, ftc_ekf *f,
                 ftc_particle *particles, ftc_pf_state *pf);

/* The unscented Kalman filter's step (ukf.c): the same f, h, Q, R and modes as
 * ftc_ekf_step, with scaled sigma points (fp->ukf_alpha, beta, kappa), the heading's
 * mean circular and every angle difference wrapped. Sets f->bad. */
void ftc_ukf_step(const ftc_filter_params *fp, const ftc_image *images, const ftc_packet *pk,
                  ftc_ekf *f);

/* The particle filter (pf.c): start robot f's fp->particles particles pts drawn from
 * N(mean, cov) with its own stream s->rng, equal weights; f's mean and cov their
 * weighted mean and covariance. */
void ftc_pf_reset(const ftc_filter_params *fp, ftc_ekf *f, const double mean[FTC_STATE_DIM],
                  const double *cov, ftc_particle *pts, ftc_pf_state *s);

/* One PF step: propagate every particle (the same f and Q as the EKF, draws from s->rng),
 * weight by the readings' likelihood (the same h and R), resample systematically when
 * the ESS falls below fp->resample_fraction of the particles; f's mean and cov the
 * weighted mean and covariance (heading circular). Sets f->bad. */
void ftc_pf_step(const ftc_filter_params *fp, const ftc_image *images, const ftc_packet *pk,
                 ftc_ekf *f, ftc_particle *pts, ftc_pf_state *s);

/* Score the filter's estimate against the true state (6): error, NEES, accumulators. */
void ftc_score_update(const ftc_ekf *f, const double truth[FTC_STATE_DIM], ftc_score *s);

/* The episode's localization metrics from its score, in the order of
 * ftc_gym.estimation.metrics.METRIC_NAMES (rmse_x .. rmse_thetadot, paper_xy, mean_nees,
 * mean_nis, camera_fixes, steps, final_position_error, gated_fixes, nees_in_band, the
 * 95 % bands anees_lo, anees_hi, anis_lo, anis_hi, nis_updates, nis_rows; the counts as
 * doubles), as metrics.summarize_batch computes them, operation for operation. */
enum { FTC_SUMMARY_DIM = 24 };
void ftc_score_summary(const ftc_score *s, double out[FTC_SUMMARY_DIM]);

/* The p quantile (0 < p < 1) of chi-square with dof > 0 degrees of freedom (NaN
 * otherwise), to about 1e-14 relative: the regularized incomplete gamma function inverted
 * by safeguarded Newton steps. ftc_gym.estimation.consistency.chi2_quantile. */
double ftc_chi2_quantile(double p, double dof);

/* The policy features of pose/velocity src (6; the estimate or the truth) with the
 * filter's covariance cov (6x6, row-major): updates ft->progress and ft->obs. */
void ftc_features_update(const ftc_feature_params *tp, const ftc_path_point *path,
                         const double src[FTC_STATE_DIM], const double *cov,
                         ftc_features *ft);

/* The camera's image in view of pose (x, y, theta) among images[0..n_images) with half
 * field of view half_fov (rad), the nearest by distance to its centre (*d, in) of those
 * wholly in the view and, with occluders (a world's params, else NULL), whose centre is
 * not hidden behind one of its obstacles. -1 when none. */
int64_t ftc_camera_select_in(const ftc_image *images, int64_t n_images, double half_fov,
                             double x, double y, double theta, const ftc_params *occluders,
                             double *d);

/* 1 when the segment from (x0, y0) to (x1, y1) passes through one of p's obstacles (a
 * rectangle's inside, a circle's inside): the line of sight is blocked. */
int ftc_sight_blocked(const ftc_params *p, double x0, double y0, double x1, double y1);

/* The path point at arc length s (in), clamped to the path (ftc_gym.paths). */
void ftc_point_at_arclength(const ftc_path_point *path, int64_t n, double s, double *x,
                            double *y);

/* --- the layers, per robot (noise.h, simulate.c, sense.c, task.c) ----------------- */

/* Saturate the action, then `substeps` truth steps (eq. 22-26); tick += substeps. With
 * camera_rate > 0 the camera's frames due at each truth step are taken there
 * (ftc_camera_due). */
void ftc_simulate(const ftc_params *p, const ftc_image *images, ftc_robot *r,
                  const double action[FTC_WHEELS]);

/* The camera at its own rate (camera_rate > 0): every frame due by the robot's tick
 * (frame k at the truth step nearest k / camera_rate s), each seen from the true state
 * now and drawn as ftc_sense draws a frame; a delivered one goes in flight (the robot's
 * ring), to arrive camera_latency truth steps later. */
void ftc_camera_due(const ftc_params *p, const ftc_image *images, ftc_robot *r);

/* The packet of the robot's current true state (eq. 30-32; camera select). Draws 3
 * encoder and 3 camera normals, then, with camera_dropout > 0 and a reading due, one
 * camera uniform (the frame is lost when it is below camera_dropout). With camera_rate
 * > 0 or a latency the frame goes in flight instead (with a rate, the frames were
 * taken by ftc_camera_due), and the camera part is the last fix to arrive by now. */
void ftc_sense(const ftc_params *p, const ftc_image *images, ftc_robot *r, ftc_packet *out);

/* The camera's image in view from pose (x, y, theta) and the distance to its centre
 * (*d, in); -1 (and *d untouched) when none is. */
int64_t ftc_camera_select(const ftc_params *p, const ftc_image *images, double x, double y,
                          double theta, double *d);

/* Nearest point of the path to (px, py) within the arc-length window
 * [s_prev - back, s_prev + ahead]: its arc length *s, the signed cross-track *ct; returns
 * its segment. Reproduces ftc_gym.paths.project_on_path. */
int64_t ftc_project_on_path(const ftc_path_point *path, int64_t n, double px, double py,
                            double s_prev, double back, double ahead, double *s, double *ct);

/* The task state after a control step from the robot's new true position. */
void ftc_task_update(const ftc_params *p, const ftc_path_point *path, const ftc_robot *r,
                     ftc_task *t);

/* The outcome of robots[0..n)'s last control step from their task state and tick
 * (the reward terms, the paid-once rules, termination and truncation), as
 * ftc_gym.env.reward_terms and the envs' step had it; the episode flags carry over. */
void ftc_outcomes(const ftc_reward_params *rp, const ftc_robot *robots, const ftc_task *tasks,
                  ftc_outcome *out, int64_t n);

/* The task state at a reset (progress as set, nothing gained, flags 0). */
void ftc_task_reset(const ftc_params *p, const ftc_path_point *path, const ftc_robot *r,
                    ftc_task *t);

/* Angle wrapped to (-pi, pi], radians: as ftc_gym.state.wrap_angle. */
double ftc_wrap_angle(double a);

/* n standard normals from stream `stream` of robot r (for tests and offline use). */
void ftc_draw_normals(ftc_robot *r, int64_t stream, double *out, int64_t n);

#endif
