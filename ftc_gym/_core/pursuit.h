/* ftc_gym core: the batched pure-pursuit path follower (paper section 5), as
 * ftc_gym.agents.pure_pursuit.PurePursuit runs it.
 *
 * Units are the paper's: inches, radians, seconds; wheel speeds in rad/s. Python sees both
 * structs as numpy structured dtypes built from the offsets the layout tables of core.c
 * report, never by hand.
 *
 * Per robot and call (ftc_pursuit_step): find the target point where the look-ahead circle
 * around the pose crosses the path (within a window of segments and arc length, or the
 * reference code's search from the path's end backwards), run three PIDs (eq. 34-37) on
 * the body-frame position error and the heading error, mix their outputs into the four
 * wheel commands and desaturate them to fractions of the max wheel speed.
 */
#ifndef FTC_PURSUIT_H
#define FTC_PURSUIT_H

#include <stdint.h>

#include "core.h"

/* The three PID loops, and a loop's gains in eq. 34's order. */
enum ftc_pid_loop { FTC_PID_X, FTC_PID_Y, FTC_PID_THETA, FTC_PIDS };
enum ftc_pid_gain { FTC_GAIN_P, FTC_GAIN_I, FTC_GAIN_D, FTC_GAINS };

/* The controller's constants (one per batch). */
typedef struct ftc_pursuit_params {
    int64_t n_path_points;     /* points in the ftc_path_point array and headings (>= 2) */
    int64_t segments_ahead;    /* segments past the current one the circle may reach (>= 0) */
    int64_t wrap_heading;      /* 1: wrap the heading error to (-pi, pi] */
    int64_t reference_search;  /* 1: the reference code's target search (from the end back) */
    double radius;             /* in: the look-ahead circle's radius (> 0) */
    /* [loop][P, I, D]: x and y give a body velocity, in/s per in of body-frame error
     * (I per in summed over steps, D per in of change per step); theta gives a wheel-rim
     * speed, in/s per rad of heading error */
    double gains[FTC_PIDS][FTC_GAINS];
    double max_wheel_speed;    /* rad/s: a command of 1 */
    double turn_rate;          /* rad/s of body turn per in/s of rim speed, r / (L + l) */
    double wheel_mix[FTC_WHEELS][FTC_BODY];  /* rad/s per (xdot, ydot in/s, thetadot rad/s) */
} ftc_pursuit_params;

/* One robot's controller state; all zeros is a fresh start. */
typedef struct ftc_pursuit {
    int64_t segment;   /* the current segment (index of its first point) */
    int64_t hold;      /* 1: the target reached the path's end; holding the end pose */
    double target_s;   /* in: the furthest target arc length so far (the window's base) */
    double pid_integral[FTC_PIDS];  /* sum of the errors (in, in, rad) */
    double pid_prev[FTC_PIDS];      /* the previous error (in, in, rad) */
    int64_t pid_has_prev[FTC_PIDS]; /* 1: pid_prev holds an error (after the first update) */
} ftc_pursuit;

/* Wheel commands out (n x 4, fractions of max_wheel_speed, desaturated to [-1, 1]) for
 * poses (n x 3: x, y in, theta rad) on the path path[0..n_path_points) with waypoint
 * headings (rad, NaN: face the direction of travel), updating ctrl[0..n) in place. A
 * robot with a non-finite pose gets zero commands and its state is not touched.
 * Bit-identical to the goldens in tests/golden/pursuit.npz (tests/test_pursuit_core.py). */
void ftc_pursuit_step(const ftc_pursuit_params *p, const ftc_path_point *path,
                      const double *headings, const double *poses, ftc_pursuit *ctrl,
                      double *out, int64_t n);

#endif
