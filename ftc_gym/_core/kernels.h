/* Small helpers the layers share, inlined; each keeps the Python source's exact
 * operation order (the kernels are compiled with -ffp-contract=off, no -ffast-math). */
#ifndef FTC_KERNELS_H
#define FTC_KERNELS_H

#include <math.h>

#include "core.h"

#define FTC_PI 3.141592653589793
#define FTC_TWO_PI (2.0 * FTC_PI)

/* A small loop unrolled completely (3 or 6 rows): GCC does not peel triangular loops on
 * its own. The same operations in the same order. */
#define FTC_UNROLL _Pragma("GCC unroll 16")

/* max(a, b) / min(a, b) as Python's builtins pick: b when b > a (b < a), else a. */
static inline double ftc_max(double a, double b) { return b > a ? b : a; }
static inline double ftc_min(double a, double b) { return b < a ? b : a; }
/* min(max(v, lo), hi) */
static inline double ftc_clip(double v, double lo, double hi) {
    return ftc_min(ftc_max(v, lo), hi);
}

/* Wrap an angle (rad) to (-pi, pi]; fmod is exact (ftc_gym.state.wrap_angle). An angle
 * already there is returned as it is: what fmod would give, without its call. */
static inline double ftc_wrap(double a) {
    if (a > -FTC_PI && a <= FTC_PI) return a;
    double r = fmod(a, FTC_TWO_PI);
    if (r > FTC_PI)
        r -= FTC_TWO_PI;
    else if (r <= -FTC_PI)
        r += FTC_TWO_PI;
    return r;
}

/* The camera's pose in the field (c: x, y in, theta rad) from the robot's pose s (x, y,
 * theta) and the camera's mounting pose m in the robot's frame (forward, left in, yaw
 * rad; Camera.mount). mounted 0 (the default mount, the robot's centre facing forward):
 * the robot's pose itself, bit for bit. */
static inline void ftc_camera_pose(int64_t mounted, const double m[3], const double *s,
                                   double c[3]) {
    if (!mounted) {
        c[0] = s[0];
        c[1] = s[1];
        c[2] = s[2];
        return;
    }
    const double co = cos(s[2]), si = sin(s[2]);
    c[0] = s[0] + co * m[0] - si * m[1];
    c[1] = s[1] + si * m[0] + co * m[1];
    c[2] = s[2] + m[2];
}

/* Solve S[p] X = B[p] in place of B[p] by Cholesky for the Q problems p (1 or 2): S[p]
 * (k x k, row stride k) becomes its lower factor L, column by column; B[p] is k x c (row
 * stride c), each column solved forward (L w = b), then backward (L^T x = w). With Q = 2
 * the problems' independent chains side by side (their divisions and square roots
 * overlap). ok[p] becomes 0 when S[p] is not positive definite (its B[p] is then not a
 * solution; nothing else is touched). The one Cholesky solve of the filter and scoring. */
static inline __attribute__((always_inline)) void ftc_chol_solve_q(const int Q, const int k,
                                                                    double *const S[],
                                                                    const int c,
                                                                    double *const B[],
                                                                    int ok[]) {
    FTC_UNROLL
    for (int j = 0; j < k; j++) {
        double d[2];
        FTC_UNROLL
        for (int p = 0; p < Q; p++) {
            d[p] = S[p][j * k + j];
            FTC_UNROLL
            for (int m = 0; m < j; m++) d[p] -= S[p][j * k + m] * S[p][j * k + m];
            if (!(d[p] > 0.0)) ok[p] = 0;
            d[p] = sqrt(d[p] > 0.0 ? d[p] : 1.0); /* a failed problem's values go unused */
            S[p][j * k + j] = d[p];
        }
        FTC_UNROLL
        for (int i = j + 1; i < k; i++)
            FTC_UNROLL
            for (int p = 0; p < Q; p++) {
                double acc = S[p][i * k + j];
                FTC_UNROLL
                for (int m = 0; m < j; m++) acc -= S[p][i * k + m] * S[p][j * k + m];
                S[p][i * k + j] = acc / d[p];
            }
    }
    FTC_UNROLL
    for (int col = 0; col < c; col++) {
        FTC_UNROLL
        for (int i = 0; i < k; i++) /* forward: L w = b */
            FTC_UNROLL
            for (int p = 0; p < Q; p++) {
                double acc = B[p][i * c + col];
                FTC_UNROLL
                for (int m = 0; m < i; m++) acc -= S[p][i * k + m] * B[p][m * c + col];
                B[p][i * c + col] = acc / S[p][i * k + i];
            }
        FTC_UNROLL
        for (int i = k - 1; i >= 0; i--) /* backward: L^T x = w */
            FTC_UNROLL
            for (int p = 0; p < Q; p++) {
                double acc = B[p][i * c + col];
                FTC_UNROLL
                for (int m = i + 1; m < k; m++) acc -= S[p][m * k + i] * B[p][m * c + col];
                B[p][i * c + col] = acc / S[p][i * k + i];
            }
    }
}

#endif
