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

/* Python's max(a, b) / min(a, b) as numba compiles them: b when b > a (b < a), else a. */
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

#endif
