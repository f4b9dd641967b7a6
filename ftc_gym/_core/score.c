/* The scoring layer, the only one that sees both the truth and the estimate: this step's
 * error, NEES and the episode's accumulators, added as ftc_gym.estimation.metrics.accumulate
 * adds them, in the same order; bit-identical to the goldens in tests/golden/core.json. */
#include <math.h>

#include "core.h"
#include "kernels.h"

/* The two-sided 95 % band of chi-square with 6 degrees of freedom (scipy.stats.chi2.ppf
 * at 0.025 and 0.975; ftc_gym.estimation.consistency states it and a test ties the two):
 * a consistent filter's NEES lies inside it on 95 % of steps. */
static const double NEES_BAND_LO = 1.2373442457912027;
static const double NEES_BAND_HI = 14.44937533544792;

/* err^T P^-1 err over the full 6x6 P (a filter whose pose/velocity cross-covariance is
 * not zero: the particle filter); NaN when P is not positive definite. */
static double full_nees(const double err[FTC_STATE_DIM],
                        const double cov[FTC_STATE_DIM][FTC_STATE_DIM]) {
    double l[FTC_STATE_DIM][FTC_STATE_DIM], s[FTC_STATE_DIM];
    for (int a = 0; a < FTC_STATE_DIM; a++) {
        s[a] = err[a];
        for (int b = 0; b < FTC_STATE_DIM; b++) l[a][b] = cov[a][b];
    }
    int ok = 1;
    ftc_chol_solve_q(1, FTC_STATE_DIM, (double *const[]){&l[0][0]}, 1, (double *const[]){s},
                     &ok);
    if (!ok) return NAN;
    double nees = 0.0;
    for (int a = 0; a < FTC_STATE_DIM; a++) nees += err[a] * s[a];
    return nees;
}

/* Whether P's pose/velocity cross-covariance is exactly zero (the EKF and UKF in every
 * mode: the velocity prediction depends on u only, and the updates are per block). */
static inline int block_diagonal(const double cov[FTC_STATE_DIM][FTC_STATE_DIM]) {
    for (int a = 0; a < 3; a++)
        for (int b = 0; b < 3; b++)
            if (cov[a][3 + b] != 0.0 || cov[3 + b][a] != 0.0) return 0;
    return 1;
}

/* err^T P^-1 err of a block-diagonal P: two 3x3 solves (NaN when a block is not
 * positive definite). */
static double block_nees(const double err[FTC_STATE_DIM],
                         const double cov[FTC_STATE_DIM][FTC_STATE_DIM]) {
    double l1[3][3], l2[3][3], s1[3], s2[3];
    FTC_UNROLL
    for (int a = 0; a < 3; a++) {
        s1[a] = err[a];
        s2[a] = err[3 + a];
        FTC_UNROLL
        for (int b = 0; b < 3; b++) {
            l1[a][b] = cov[a][b];
            l2[a][b] = cov[3 + a][3 + b];
        }
    }
    double nees = NAN;
    int ok = 1;
    ftc_chol_solve_q(1, 3, (double *const[]){&l1[0][0]}, 1, (double *const[]){s1}, &ok);
    if (ok) ftc_chol_solve_q(1, 3, (double *const[]){&l2[0][0]}, 1, (double *const[]){s2}, &ok);
    if (ok) {
        nees = 0.0;
        FTC_UNROLL
        for (int a = 0; a < 3; a++) nees += err[a] * s1[a];
        FTC_UNROLL
        for (int a = 0; a < 3; a++) nees += err[3 + a] * s2[a];
    }
    return nees;
}

void ftc_score_update(const ftc_ekf *f, const double truth[FTC_STATE_DIM], ftc_score *s) {
    double err[FTC_STATE_DIM];
    FTC_UNROLL
    for (int j = 0; j < FTC_STATE_DIM; j++) err[j] = f->mean[j] - truth[j];
    err[FTC_THETA] = ftc_wrap(err[FTC_THETA]);
    /* NEES = err^T P^-1 err. The EKF's and UKF's P is block diagonal in every mode by
     * construction (the prediction zeroes the pose/velocity cross-covariance, the updates
     * are per block, odometry mode zeroes it): two 3x3 solves; else one 6x6 solve. */
    const double nees = block_diagonal(f->cov) ? block_nees(err, f->cov) : full_nees(err, f->cov);
    s->nees = nees;
    FTC_UNROLL
    for (int j = 0; j < FTC_STATE_DIM; j++) s->error[j] = err[j];
    /* the accumulators (metrics.accumulate) */
    FTC_UNROLL
    for (int i = 0; i < FTC_STATE_DIM; i++) s->sq_error[i] += err[i] * err[i];
    s->distance += sqrt(err[0] * err[0] + err[1] * err[1]);
    s->nees_sum += nees;
    s->steps += 1.0;
    if (f->fused) s->fixes += 1.0;
    if (f->rows > 0) {
        s->nis_sum += f->nis;
        s->nis_dof += (double)f->rows;
        s->nis_steps += 1.0;
    }
    if (f->gated) s->gated += 1.0;
    if (f->late) s->late += 1.0;
    if (f->stale) s->stale += 1.0;
    if (f->recovered) s->recoveries += 1.0;
    if (nees >= NEES_BAND_LO && nees <= NEES_BAND_HI) s->nees_inside += 1.0;
}

/* The series of P(a, x), the regularized lower incomplete gamma function (a > 0,
 * x >= 0; it converges fast below x = a + 1), front = x^a e^-x / Gamma(a)
 * (Numerical Recipes, 3rd ed., sec. 6.2). */
static double gamma_series(double a, double x, double front) {
    double ap = a, term = 1.0 / a, sum = term;
    for (int i = 0; i < 100000 && fabs(term) > fabs(sum) * 2.3e-16; i++) {
        ap += 1.0;
        term *= x / ap;
        sum += term;
    }
    return sum * front;
}

/* Q(a, x) = 1 - P(a, x) by its continued fraction, the modified Lentz method (fast at
 * and above x = a + 1; the same section). */
static double gamma_fraction(double a, double x, double front) {
    const double tiny = 1e-300;
    double b = x + 1.0 - a, c = 1.0 / tiny, d = 1.0 / b, h = d;
    for (int i = 1; i < 100000; i++) {
        const double an = -i * (i - a);
        b += 2.0;
        d = an * d + b;
        if (fabs(d) < tiny) d = tiny;
        c = b + an / c;
        if (fabs(c) < tiny) c = tiny;
        d = 1.0 / d;
        const double del = d * c;
        h *= del;
        if (fabs(del - 1.0) < 2.3e-16) break;
    }
    return front * h;
}

/* P(a, x) when lower, else Q(a, x): each from the expansion that converges at x, so the
 * small one of the two is never 1 minus a number near 1 unless it has to be. */
static double gamma_tail(double a, double x, int lower) {
    if (x <= 0.0) return lower ? 0.0 : 1.0;
    const double front = exp(-x + a * log(x) - lgamma(a));
    if (x < a + 1.0) {
        const double pv = gamma_series(a, x, front);
        return lower ? pv : 1.0 - pv;
    }
    const double qv = gamma_fraction(a, x, front);
    return lower ? 1.0 - qv : qv;
}

/* P(a, x / 2) - target (lower) or target - Q(a, x / 2) (upper): increasing in x, zero at
 * the chi-square(2 a) quantile. */
static double residual(double a, double x, int lower, double target) {
    return lower ? gamma_tail(a, 0.5 * x, 1) - target : target - gamma_tail(a, 0.5 * x, 0);
}

/* The chi-square(dof) quantile at p: x with P(dof / 2, x / 2) = p, solved on the lower
 * tail for p <= 0.5 and on the upper one, Q(dof / 2, x / 2) = 1 - p (exact in double
 * there), above: the small tail is never 1 minus a number near 1, so the quantile keeps
 * its relative accuracy near either end (tested against scipy to p = 1 - 1e-12). */
double ftc_chi2_quantile(double p, double dof) {
    if (!(p > 0.0 && p < 1.0 && dof > 0.0)) return NAN;
    const double a = 0.5 * dof;
    const int lower = p <= 0.5;
    const double target = lower ? p : 1.0 - p;
    /* bracket [lo, hi], then Newton steps kept inside it (bisection when a step leaves
     * it): the density is the derivative */
    double lo = 0.0, hi = dof > 1.0 ? dof : 1.0;
    while (residual(a, hi, lower, target) < 0.0) {
        lo = hi;
        hi *= 2.0;
    }
    double x = 0.5 * (lo + hi);
    for (int i = 0; i < 200; i++) {
        const double f = residual(a, x, lower, target);
        if (f < 0.0) lo = x;
        else hi = x;
        const double dens = exp((a - 1.0) * log(0.5 * x) - 0.5 * x - lgamma(a)) * 0.5;
        double next = x - f / dens;
        if (!(next > lo && next < hi)) next = 0.5 * (lo + hi);
        if (fabs(next - x) <= 1e-15 * x || hi - lo <= 1e-15 * hi) return next;
        x = next;
    }
    return x;
}

/* The two-sided band (level 0.95) of the mean of `count` chi-square draws whose degrees
 * of freedom sum to dof: [q(0.025), q(0.975)] of chi-square(dof), over count. */
static void mean_band(double dof, double count, double *lo, double *hi) {
    if (!(dof > 0.0 && count > 0.0)) {
        *lo = *hi = NAN;
        return;
    }
    /* the tails as ftc_gym.estimation.consistency computes them, bit for bit */
    const double tail = 0.5 * (1.0 - 0.95);
    *lo = ftc_chi2_quantile(tail, dof) / count;
    *hi = ftc_chi2_quantile(1.0 - tail, dof) / count;
}

void ftc_score_summary(const ftc_score *s, double out[FTC_SUMMARY_DIM]) {
    const double n = s->steps > 1.0 ? s->steps : 1.0; /* np.maximum(steps, 1) */
    double ms[FTC_STATE_DIM];
    FTC_UNROLL
    for (int i = 0; i < FTC_STATE_DIM; i++) ms[i] = s->sq_error[i] / n;
    out[0] = sqrt(ms[0]);          /* rmse_x */
    out[1] = sqrt(ms[1]);          /* rmse_y */
    out[2] = sqrt(ms[0] + ms[1]);  /* rmse_xy */
    out[3] = sqrt(ms[2]);          /* rmse_theta */
    out[4] = sqrt(ms[3]);          /* rmse_xdot */
    out[5] = sqrt(ms[4]);          /* rmse_ydot */
    out[6] = sqrt(ms[5]);          /* rmse_thetadot */
    out[7] = sqrt(s->distance / n);  /* paper_xy */
    out[8] = s->nees_sum / n;        /* mean_nees */
    out[9] = s->nis_steps > 0.0
                 ? s->nis_sum / (s->nis_steps > 1.0 ? s->nis_steps : 1.0)
                 : 0.0;              /* mean_nis */
    out[10] = s->fixes;              /* camera_fixes */
    out[11] = s->steps;              /* steps */
    out[12] = hypot(s->error[0], s->error[1]);  /* final_position_error */
    out[13] = s->gated;                          /* gated_fixes */
    out[14] = s->nees_inside / n;                /* nees_in_band */
    /* anees_lo, anees_hi: one run of 6 dimensions (the per-step band) */
    out[15] = s->steps > 0.0 ? NEES_BAND_LO : NAN;
    out[16] = s->steps > 0.0 ? NEES_BAND_HI : NAN;
    mean_band(s->nis_dof, s->nis_steps, &out[17], &out[18]);  /* anis_lo, anis_hi */
    out[19] = s->nis_steps;                      /* nis_updates */
    out[20] = s->nis_dof;                        /* nis_rows */
    out[21] = s->late;                           /* late_fixes */
    out[22] = s->stale;                          /* stale_fixes */
    out[23] = s->recoveries;                     /* recoveries */
}
