/* The noise streams of ftc_gym.noise, bit for bit: xoshiro256++ (Blackman & Vigna 2021)
 * and 256-layer ziggurat normals (Marsaglia & Tsang 2000) with Marsaglia's exact tail.
 * One 64-bit draw gives the layer (8 bits), the sign (1 bit) and a 52-bit uniform.
 * The caller keeps a stream's four words in a local ftc_stream_state while it draws
 * (registers), and stores them back after. */
#ifndef FTC_NOISE_H
#define FTC_NOISE_H

#include <math.h>
#include <stdint.h>
#include <string.h>

#include "core.h"
#include "ziggurat.h"

typedef struct ftc_stream_state {
    uint64_t s0, s1, s2, s3;
} ftc_stream_state;

static inline ftc_stream_state ftc_stream_load(const uint64_t w[FTC_STREAM_WORDS]) {
    ftc_stream_state st = {w[0], w[1], w[2], w[3]};
    return st;
}

static inline void ftc_stream_store(uint64_t w[FTC_STREAM_WORDS], ftc_stream_state st) {
    w[0] = st.s0;
    w[1] = st.s1;
    w[2] = st.s2;
    w[3] = st.s3;
}

static inline uint64_t ftc_rotl(uint64_t x, int k) { return (x << k) | (x >> (64 - k)); }

/* xoshiro256++: the next 64-bit output, advancing the state. */
static inline uint64_t ftc_next(ftc_stream_state *st) {
    uint64_t result = ftc_rotl(st->s0 + st->s3, 23) + st->s0;
    uint64_t t = st->s1 << 17;
    st->s2 ^= st->s0;
    st->s3 ^= st->s1;
    st->s1 ^= st->s2;
    st->s0 ^= st->s3;
    st->s2 ^= t;
    st->s3 = ftc_rotl(st->s3, 45);
    return result;
}

/* A 64-bit output as a uniform double in [0, 1) (its top 53 bits). */
static inline double ftc_unit(uint64_t r) {
    return (double)(int64_t)(r >> 11) * (1.0 / 9007199254740992.0);
}

/* x with its sign bit flipped when neg is 1: exactly -x (IEEE negation), without the
 * unpredictable branch `neg ? -x : x` compiles to (half the normals are negative). */
static inline double ftc_signed(double x, uint64_t neg) {
    uint64_t b;
    memcpy(&b, &x, sizeof b);
    b ^= neg << 63;
    memcpy(&x, &b, sizeof x);
    return x;
}

/* A normal and the stream's state after it (the ziggurat's rare paths return both). */
typedef struct ftc_normal_draw {
    double x;
    ftc_stream_state st;
} ftc_normal_draw;

/* The ziggurat's rare paths for the 64-bit draw r that missed its layer's rectangle
 * (~1.2% of draws): the tail beyond R in the base layer, else the wedge of layer i; then,
 * on a rejection, the loop of ftc_normal again. Out of line and by value, so that the
 * common path's loop keeps the stream's four words and the output in registers. */
__attribute__((noinline, cold)) static ftc_normal_draw ftc_normal_rare(ftc_stream_state st,
                                                                       uint64_t r);

/* One standard normal by the ziggurat (ftc_gym.noise._normal). */
static inline double ftc_normal(ftc_stream_state *st) {
    const uint64_t r = ftc_next(st);
    const int64_t i = (int64_t)(r & 0xFFu);
    const int64_t u = (int64_t)(r >> 12); /* 52 bits */
    if (__builtin_expect(u < ftc_zig_k[i], 1))
        return ftc_signed((double)u * ftc_zig_w[i], (r >> 8) & 1u);
    const ftc_normal_draw d = ftc_normal_rare(*st, r);
    *st = d.st;
    return d.x;
}

static ftc_normal_draw ftc_normal_rare(ftc_stream_state st, uint64_t r) {
    for (;;) {
        int64_t i = (int64_t)(r & 0xFFu);
        uint64_t neg = (r >> 8) & 1u;
        int64_t u = (int64_t)(r >> 12); /* 52 bits */
        double x = (double)u * ftc_zig_w[i];
        if (u < ftc_zig_k[i]) return (ftc_normal_draw){ftc_signed(x, neg), st};
        if (i == 0) { /* the tail beyond R (Marsaglia 1964): exact */
            for (;;) {
                uint64_t r1 = ftc_next(&st);
                uint64_t r2 = ftc_next(&st);
                double xx = -log1p(-ftc_unit(r1)) / FTC_ZIG_R;
                double yy = -log1p(-ftc_unit(r2));
                if (yy + yy > xx * xx) {
                    double t = FTC_ZIG_R + xx;
                    return (ftc_normal_draw){ftc_signed(t, neg), st};
                }
            }
        }
        /* the wedge of layer i: a uniform height between f(x[i]) and f(x[i+1]) */
        uint64_t r1 = ftc_next(&st);
        double y = ftc_zig_f[i] + ftc_unit(r1) * (ftc_zig_f[i + 1] - ftc_zig_f[i]);
        if (y < exp(-0.5 * x * x)) return (ftc_normal_draw){ftc_signed(x, neg), st};
        r = ftc_next(&st); /* rejected: a new draw, as the loop of ftc_normal */
    }
}

#endif
