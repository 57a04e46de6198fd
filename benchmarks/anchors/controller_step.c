/* Plain-C port of firmware_py.controller.Controller.step for order 3 (APSS path): a benchmark
 * anchor for benchmarks/step_time.py (issue 13: "Controller step p99 <= 20x the C anchor step
 * in the same run"). Not firmware: nothing runs it but the benchmark and its equivalence test
 * (tests/benchmarks/test_c_controller_anchor.py).
 *
 * C99, double, libm only (clock_gettime from libc for the timed entry point). Build:
 *     cc -std=c99 -O2 -ffp-contract=off -shared -fPIC controller_step.c -o cs.so -lm
 * (benchmarks/anchors/c_controller.py does it at run time). No -ffast-math, and no FMA
 * contraction: each expression is evaluated as the Python source writes it (left to right,
 * the same parentheses), so from the same state the port agrees with Python to the last bit
 * or close to it (libm's pow, atan2, acos, cos, tan are the ones CPython calls too).
 *
 * The configuration arrives at run time as a flat array of doubles, in the order of
 * CS_CONFIG_NAMES (dotted paths into ControllerConfig; the driver builds the array from those
 * names, so the two cannot drift apart). Everything derived from it (delta, the Tustin
 * sections, the rate limits, the initial weights) is computed here as the Python
 * constructors compute it.
 *
 * Ported (the code Controller.step executes with order 3):
 *   controller.py   step: input check and hold, FAILSAFE entry/exit (input lost, identifier
 *                   divergence) with the ramp to 0, washout, CPSS, identifier update, modes
 *                   APSS/CPSS/OFF, WARMUP (zero or CPSS output), DEGRADED on an unusable
 *                   pole-shift result, hold_on_gate, clamp, rate limit, status flags
 *   identifier.py   update_signals/_update (rank-6 RLS, variable forgetting, EFRA bound,
 *                   excitation freeze, innovation gate), reset, _arma_of
 *   poleshift.py    compute_values with optimizer 'exact', both criteria ('predictive' and
 *                   'thesis'), the b1-small fallback, the controller-pole guard with its
 *                   fallback (_guard_polys, admissible_cubic, best_over), _horizon, _safe,
 *                   _sylvester_inverse
 *   shift.py        shift_polys3, shift 'modal' (all cases, _product3 included) and 'all'
 *   alpha_opt.py    alpha_window, exact_on, best_over, admissible_cubic
 *   poly.py         polyval3, critical_points, root_in_bracket, real_roots_in,
 *                   monic_cubic_roots (both forms), _polish, max_root_modulus (with libm's
 *                   hypot where CPython has its own: the last bit of λ may differ)
 *   cpss.py, dsp.py DigitalPSS1A (construction, step, reset), Section, washout/lag/lead_lag
 * Left out (cs_init refuses the configuration, or the step sets CS_UNPORTED):
 *   order 4-6 (identifier_n, poleshift_n); optimizer 'newton'; the LAPACK inverse used when
 *   some |a_i| > 8 (CS_UNPORTED, the result is then not the Python one); a reference
 *   y_r != 0 (the step takes none: y_r = 0, so the feed-forward and reference_after never
 *   act); non-float measurements; the commissioning dither; the external fail-safe/degrade
 *   hooks; counters, snapshots and StepResult objects.
 */
#define _POSIX_C_SOURCE 199309L
#include <math.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

/* ---------------------------------------------------------------- configuration layout -- */
#define CS_CONFIG_LIST(X)                                                                      \
    X(RATE_HZ, "rate_hz")                                                                      \
    X(WASHOUT_S, "washout_s")                                                                  \
    X(U_MAX, "u_max")                                                                          \
    X(U_MIN, "u_min")                                                                          \
    X(RATE_LIMIT, "rate_limit")                                                                \
    X(FAILSAFE_RATE, "failsafe_rate")                                                          \
    X(INPUT_LIMIT, "input_limit")                                                              \
    X(WARMUP_SAMPLES, "warmup_samples")                                                        \
    X(WARMUP_CPSS, "warmup_output")                                                            \
    X(MODE, "mode")                                                                            \
    X(MAX_INVALID, "max_invalid")                                                              \
    X(RECOVERY_SAMPLES, "recovery_samples")                                                    \
    X(ID_ORDER, "identifier.order")                                                            \
    X(ID_LAMBDA0, "identifier.lambda0")                                                        \
    X(ID_SIGMA0, "identifier.sigma0")                                                          \
    X(ID_LAMBDA_MIN, "identifier.lambda_min")                                                  \
    X(ID_LAMBDA_MAX, "identifier.lambda_max")                                                  \
    X(ID_P0, "identifier.p0")                                                                  \
    X(ID_P_MAX, "identifier.p_max")                                                            \
    X(ID_BETA, "identifier.beta")                                                              \
    X(ID_EXCITATION_MIN, "identifier.excitation_min")                                          \
    X(ID_THETA_LIMIT, "identifier.theta_limit")                                                \
    X(ID_A1, "identifier.a_init[0]")                                                           \
    X(ID_A2, "identifier.a_init[1]")                                                           \
    X(ID_A3, "identifier.a_init[2]")                                                           \
    X(ID_B1, "identifier.b_init[0]")                                                           \
    X(ID_B2, "identifier.b_init[1]")                                                           \
    X(ID_B3, "identifier.b_init[2]")                                                           \
    X(ID_GATE, "identifier.innovation_gate")                                                   \
    X(ID_GATE_WINDOW, "identifier.innovation_window")                                          \
    X(ID_GATE_MAX, "identifier.innovation_gate_max")                                           \
    X(PS_SIGMA, "pole_shift.sigma")                                                            \
    X(PS_ALPHA_CAP, "pole_shift.alpha_cap")                                                    \
    X(PS_ALPHA_MIN_RATIO, "pole_shift.alpha_min_ratio")                                        \
    X(PS_NEWTON, "pole_shift.optimizer")                                                       \
    X(PS_MAX_CONDITION, "pole_shift.max_condition")                                            \
    X(PS_B1_MIN, "pole_shift.b1_min")                                                          \
    X(PS_ALPHA_FALLBACK, "pole_shift.alpha_fallback")                                          \
    X(PS_HOLD_ON_GATE, "pole_shift.hold_on_gate")                                              \
    X(PS_EFFORT_WEIGHT, "pole_shift.effort_weight")                                            \
    X(PS_INCREMENT_WEIGHT, "pole_shift.increment_weight")                                      \
    X(PS_PREDICTIVE, "pole_shift.criterion")                                                   \
    X(PS_HORIZON, "pole_shift.horizon")                                                        \
    X(PS_HORIZON_START, "pole_shift.horizon_start")                                            \
    X(PS_MODAL, "pole_shift.shift")                                                            \
    X(PS_BAND_LO, "pole_shift.modal_band_hz[0]")                                               \
    X(PS_BAND_HI, "pole_shift.modal_band_hz[1]")                                               \
    X(PS_F_ROOT_MAX, "pole_shift.f_root_max")                                                  \
    X(PS_UNGUARDED, "pole_shift.no_stable_f")                                                  \
    X(PS_ALPHA_SLEW, "pole_shift.alpha_slew")                                                  \
    X(CP_KS, "cpss.KS")                                                                        \
    X(CP_T1, "cpss.T1")                                                                        \
    X(CP_T2, "cpss.T2")                                                                        \
    X(CP_T3, "cpss.T3")                                                                        \
    X(CP_T4, "cpss.T4")                                                                        \
    X(CP_T5, "cpss.T5")                                                                        \
    X(CP_T6, "cpss.T6")                                                                        \
    X(CP_A1, "cpss.A1")                                                                        \
    X(CP_A2, "cpss.A2")                                                                        \
    X(CP_VSTMAX, "cpss.VSTMAX")                                                                \
    X(CP_VSTMIN, "cpss.VSTMIN")                                                                \
    X(CP_PREWARP_HZ, "cpss.prewarp_hz")

#define CS_ENUM(id, name) K_##id,
#define CS_NAME(id, name) name ","
enum { CS_CONFIG_LIST(CS_ENUM) CS_N_CONFIG };
static const char CS_CONFIG_NAMES[] = CS_CONFIG_LIST(CS_NAME);

/* ------------------------------------------------------------------------ status bits -- */
/* controller.Status */
#define ST_INVALID_INPUT (1L << 0)
#define ST_NONFINITE_INPUT (1L << 1)
#define ST_INPUT_OUT_OF_RANGE (1L << 2)
#define ST_HELD_SAMPLE (1L << 3)
#define ST_IDENT_SKIPPED (1L << 4)
#define ST_IDENT_DIVERGED (1L << 5)
#define ST_PS_ILL_CONDITIONED (1L << 6)
#define ST_PS_B1_SMALL (1L << 7)
#define ST_PS_NONFINITE (1L << 8)
#define ST_OUTPUT_LIMITED (1L << 9)
#define ST_RATE_LIMITED (1L << 10)
#define ST_INPUT_LOST (1L << 11)
#define ST_FALLBACK_CPSS (1L << 14)
#define ST_OUTPUT_NONFINITE (1L << 15)
#define ST_IDENT_LOW_EXCITATION (1L << 17)
#define ST_PS_NO_STABLE_F (1L << 19)
#define ST_PS_NO_MODE (1L << 20)
#define ST_IDENT_GATED (1L << 21)
#define ST_PS_F_UNGUARDED (1L << 22)
#define ST_INPUT_BAD (ST_INVALID_INPUT | ST_NONFINITE_INPUT | ST_INPUT_OUT_OF_RANGE)
#define CS_UNPORTED (1L << 30) /* not a Status bit: the step met a branch this port leaves out */
/* poleshift.PsFlag */
#define PS_ILL 1L
#define PS_B1_SMALL 2L
#define PS_NONFINITE 4L
#define PS_LIMITED 8L
#define PS_UNREACHABLE 16L
#define PS_NO_MODE 64L
#define PS_NO_STABLE_F 128L
#define PS_F_UNGUARDED 256L
#define PS_UNUSABLE (PS_ILL | PS_NONFINITE | PS_NO_STABLE_F)

enum { CS_WARMUP = 0, CS_ACTIVE = 1, CS_DEGRADED = 2, CS_FAILSAFE = 3 };
enum { MODE_APSS = 0, MODE_CPSS = 1, MODE_OFF = 2 };

/* Result layout of cs_step's out[] (the driver names them). */
enum {
    O_U, O_FLAGS, O_STATE, O_ALPHA, O_LAM, O_ERROR, O_U_CPSS, O_Y,
    O_A1, O_A2, O_A3, O_B1, O_B2, O_B3, O_UPDATES, CS_N_OUT
};

/* -------------------------------------------------------------------- Python builtins -- */
/* max(a, b) and min(a, b) of Python: the first argument unless the second is strictly
 * greater (smaller); not fmax/fmin (NaN and signed zero behave as in Python). */
static double pmax(double a, double b) { return b > a ? b : a; }
static double pmin(double a, double b) { return b < a ? b : a; }

static const double PY_PI = 3.141592653589793;
static const double INF = HUGE_VAL;

/* ---------------------------------------------------------------------------- dsp.py -- */
typedef struct {
    double b0, b1, b2, a1, a2, s1, s2;
} section;

static double tustin_constant(double h, double prewarp_hz) {
    if (prewarp_hz <= 0.0) return 2.0 / h;
    double wp = 2.0 * PY_PI * prewarp_hz;
    return wp / tan(wp * h / 2.0);
}

static section first_order(double n1, double n0, double d1, double d0, double c) {
    double den = d1 * c + d0;
    section s = {(n1 * c + n0) / den, (n0 - n1 * c) / den, 0.0, (d0 - d1 * c) / den, 0.0, 0.0, 0.0};
    return s;
}

static section second_order(double n2, double n1, double n0, double d2, double d1, double d0,
                            double c) {
    double cc = c * c;
    double den = d2 * cc + d1 * c + d0;
    section s = {(n2 * cc + n1 * c + n0) / den, (2.0 * n0 - 2.0 * n2 * cc) / den,
                 (n2 * cc - n1 * c + n0) / den, (2.0 * d0 - 2.0 * d2 * cc) / den,
                 (d2 * cc - d1 * c + d0) / den, 0.0, 0.0};
    return s;
}

static double section_dc_gain(const section *s) {
    return (s->b0 + s->b1 + s->b2) / (1.0 + s->a1 + s->a2);
}

static double section_step(section *s, double x) {
    double y = s->b0 * x + s->s1;
    s->s1 = s->b1 * x - s->a1 * y + s->s2;
    s->s2 = s->b2 * x - s->a2 * y;
    return y;
}

static void section_reset(section *s, double x) {
    double y = section_dc_gain(s) * x;
    s->s2 = s->b2 * x - s->a2 * y;
    s->s1 = s->b1 * x - s->a1 * y + s->s2;
}

/* --------------------------------------------------------------------------- poly.py -- */
static const double ROOT_XTOL = 1e-13;
#define MAX_ITER 100

static double polyval3(const double *c, double x) {
    return ((c[3] * x + c[2]) * x + c[1]) * x + c[0];
}

static double dpolyval3(const double *c, double x) {
    return (3.0 * c[3] * x + 2.0 * c[2]) * x + c[1];
}

/* critical_points: writes up to 2 sorted points strictly inside (lo, hi); returns the count */
static int critical_points(const double *c, double lo, double hi, double *out) {
    double qa = 3.0 * c[3], qb = 2.0 * c[2], qc = c[1];
    double scale = pmax(pmax(fabs(qa), fabs(qb)), fabs(qc));
    if (scale == 0.0) return 0;
    if (fabs(qa) <= 1e-14 * scale) {
        if (qb != 0.0) {
            double x = -qc / qb;
            if (lo < x && x < hi) {
                out[0] = x;
                return 1;
            }
            return 0;
        }
        return 0;
    }
    double disc = qb * qb - 4.0 * qa * qc;
    if (!(disc >= 0.0)) return 0;
    double sq = sqrt(disc);
    double q = -0.5 * (qb + copysign(sq, qb));
    double x1 = q / qa;
    if (q == 0.0) {
        if (lo < x1 && x1 < hi) {
            out[0] = x1;
            return 1;
        }
        return 0;
    }
    double x2 = qc / q;
    int in1 = lo < x1 && x1 < hi, in2 = lo < x2 && x2 < hi;
    if (in1 && in2) {
        if (x1 <= x2) {
            out[0] = x1;
            out[1] = x2;
        } else {
            out[0] = x2;
            out[1] = x1;
        }
        return 2;
    }
    if (in1) {
        out[0] = x1;
        return 1;
    }
    if (in2) {
        out[0] = x2;
        return 1;
    }
    return 0;
}

static double root_in_bracket(const double *c, double lo, double hi, double flo) {
    double x = 0.5 * (lo + hi);
    for (int it = 0; it < MAX_ITER; it++) {
        double fx = polyval3(c, x);
        if (fx == 0.0) return x;
        if ((fx < 0.0) == (flo < 0.0)) {
            lo = x;
            flo = fx;
        } else {
            hi = x;
        }
        if (hi - lo <= ROOT_XTOL) break;
        double d = dpolyval3(c, x);
        double xn = d != 0.0 ? x - fx / d : lo - 1.0;
        x = (lo < xn && xn < hi) ? xn : 0.5 * (lo + hi);
    }
    return x;
}

static void sort_doubles(double *v, int n) { /* insertion sort (n ≤ 20), stable as sorted() */
    for (int i = 1; i < n; i++) {
        double t = v[i];
        int j = i - 1;
        while (j >= 0 && v[j] > t) {
            v[j + 1] = v[j];
            j--;
        }
        v[j + 1] = t;
    }
}

/* real_roots_in: up to 6 roots (3 pieces, the upper end, 2 tangencies) into out, sorted */
static int real_roots_in(const double *c, double lo, double hi, double *out) {
    if (!(lo <= hi)) return 0;
    double pts[4], vals[4];
    int np = 0;
    pts[np++] = lo;
    np += critical_points(c, lo, hi, pts + 1);
    pts[np++] = hi;
    for (int i = 0; i < np; i++) vals[i] = polyval3(c, pts[i]);
    double scale = pmax(pmax(pmax(fabs(c[0]), fabs(c[1])), fabs(c[2])), fabs(c[3]));
    if (scale == 0.0) return 0;
    int n = 0;
    for (int i = 0; i < np - 1; i++) {
        double a = pts[i], b = pts[i + 1], fa = vals[i], fb = vals[i + 1];
        if (fa == 0.0)
            out[n++] = a;
        else if (fb != 0.0 && (fa < 0.0) != (fb < 0.0))
            out[n++] = root_in_bracket(c, a, b, fa);
    }
    if (vals[np - 1] == 0.0) out[n++] = hi;
    double tol = 1e-14 * scale;
    for (int i = 1; i < np - 1; i++)
        if (vals[i] != 0.0 && fabs(vals[i]) <= tol) out[n++] = pts[i];
    sort_doubles(out, n);
    return n;
}

static double polish(double a1, double a2, double a3, double r) {
    double f = ((r + a1) * r + a2) * r + a3;
    for (int it = 0; it < 2; it++) {
        double d = (3.0 * r + 2.0 * a1) * r + a2;
        if (d == 0.0 || f == 0.0) break;
        double rn = r - f / d;
        double fn = ((rn + a1) * rn + a2) * rn + a3;
        if (!(fabs(fn) < fabs(f))) break;
        r = rn;
        f = fn;
    }
    return r;
}

/* complex numbers as (re, im) pairs: CPython's complex arithmetic, spelled out */
typedef struct {
    double re, im;
} cpx;

/* cmath.sqrt of the real x (imaginary part +0): CPython's algorithm, which for a real
 * argument gives sqrt(|x|) exactly (the scaling by 8 and 4 is by powers of two) */
static cpx cmath_sqrt_real(double x) {
    cpx r;
    double ax = fabs(x);
    double s;
    if (ax < 2.2250738585072014e-308) { /* DBL_MIN: CPython's subnormal branch */
        if (ax == 0.0) {
            r.re = 0.0;
            r.im = 0.0;
            return r;
        }
        ax = ldexp(ax, 53); /* CM_SCALE_UP = 53, CM_SCALE_DOWN = -27 */
        s = ldexp(sqrt(ax + hypot(ax, ldexp(0.0, 53))), -27);
    } else {
        ax /= 8.0;
        s = 2.0 * sqrt(ax + hypot(ax, 0.0 / 8.0));
    }
    double d = 0.0 / (2.0 * s);
    if (x >= 0.0) {
        r.re = s;
        r.im = copysign(d, 0.0);
    } else {
        r.re = d;
        r.im = copysign(s, 0.0);
    }
    return r;
}

/* complex * real and complex / real as CPython 3.11 does them (the real promoted to a
 * complex with imaginary part 0: _Py_c_prod, _Py_c_quot) */
static cpx c_mul_real(cpx a, double b) {
    cpx r = {a.re * b - a.im * 0.0, a.re * 0.0 + a.im * b};
    return r;
}
static cpx c_div_real(cpx a, double b) { /* b finite, non-zero: the first branch of _Py_c_quot */
    double ratio = 0.0 / b;
    double denom = b + 0.0 * ratio;
    cpx r = {(a.re + a.im * ratio) / denom, (a.im - a.re * ratio) / denom};
    return r;
}

static void monic_cubic_roots_scaled(double a1, double a2, double a3, cpx *out) {
    double third = a1 / 3.0;
    double p = a2 - a1 * third;
    double q = 2.0 * third * third * third - third * a2 + a3;
    double disc = 0.25 * q * q + p * p * p / 27.0;
    if (disc <= 0.0 && p < 0.0) {
        double m = 2.0 * sqrt(-p / 3.0);
        double arg = p * m != 0.0 ? pmax(-1.0, pmin(1.0, 3.0 * q / (p * m))) : 0.0;
        double phi = acos(arg) / 3.0;
        for (int kk = 0; kk < 3; kk++) {
            out[kk].re = polish(a1, a2, a3, m * cos(phi - 2.0 * PY_PI * (double)kk / 3.0) - third);
            out[kk].im = 0.0;
        }
        return;
    }
    double t;
    if (disc > 0.0) {
        double sq = sqrt(disc);
        double w = -0.5 * q + copysign(sq, -q);
        double c = copysign(pow(fabs(w), 1.0 / 3.0), w);
        t = c != 0.0 ? c - p / (3.0 * c) : 0.0;
    } else {
        t = 0.0;
    }
    double r = polish(a1, a2, a3, t - third);
    double pp = a1 + r;
    double qq = a2 + r * pp;
    cpx sq2 = cmath_sqrt_real(pp * pp - 4.0 * qq);
    /* (-pp + sq2) / 2.0 and (-pp - sq2) / 2.0: float ± complex, then complex / float */
    cpx zp = {-pp + sq2.re, sq2.im};
    cpx zm = {-pp - sq2.re, 0.0 - sq2.im};
    out[0].re = r;
    out[0].im = 0.0;
    out[1] = c_div_real(zp, 2.0);
    out[2] = c_div_real(zm, 2.0);
}

/* returns 0, or 1 when s is not finite (the NaN roots of the Python) */
static int monic_cubic_roots(double a1, double a2, double a3, cpx *out) {
    double s = pmax(pmax(fabs(a1), sqrt(fabs(a2))), pow(fabs(a3), 1.0 / 3.0));
    if (!isfinite(s)) {
        for (int i = 0; i < 3; i++) {
            out[i].re = NAN;
            out[i].im = 0.0;
        }
        return 1;
    }
    if (s == 0.0) {
        for (int i = 0; i < 3; i++) {
            out[i].re = 0.0;
            out[i].im = 0.0;
        }
        return 0;
    }
    cpx w[3];
    monic_cubic_roots_scaled(a1 / s, a2 / s / s, a3 / s / s / s, w);
    for (int i = 0; i < 3; i++) out[i] = c_mul_real(w[i], s);
    return 0;
}

/* max_root_modulus (λ of eq. 4.21 for shift 'all'). One difference: CPython's math.hypot is
 * its own (vector_norm), this is libm's hypot; they may differ in the last bit. */
static double max_root_modulus(double a1, double a2, double a3) {
    double s = pmax(pmax(fabs(a1), sqrt(fabs(a2))), pow(fabs(a3), 1.0 / 3.0));
    if (!isfinite(s)) return NAN;
    if (s == 0.0) return 0.0;
    a1 = a1 / s;
    a2 = a2 / s / s;
    a3 = a3 / s / s / s;
    double third = a1 / 3.0;
    double p = a2 - a1 * third;
    double q = 2.0 * third * third * third - third * a2 + a3;
    double disc = 0.25 * q * q + p * p * p / 27.0;
    if (disc <= 0.0 && p < 0.0) {
        double m = 2.0 * sqrt(-p / 3.0);
        double arg = p * m != 0.0 ? pmax(-1.0, pmin(1.0, 3.0 * q / (p * m))) : 0.0;
        double phi = acos(arg) / 3.0;
        double best = 0.0;
        for (int kk = 0; kk < 3; kk++) {
            double v =
                fabs(polish(a1, a2, a3, m * cos(phi - 2.0 * PY_PI * (double)kk / 3.0) - third));
            best = kk == 0 ? v : pmax(best, v);
        }
        return s * best;
    }
    double t;
    if (disc > 0.0) {
        double sq = sqrt(disc);
        double w = -0.5 * q + copysign(sq, -q);
        double c = copysign(pow(fabs(w), 1.0 / 3.0), w);
        t = c != 0.0 ? c - p / (3.0 * c) : 0.0;
    } else {
        t = 0.0;
    }
    double r = polish(a1, a2, a3, t - third);
    double pp = a1 + r;
    double qq = a2 + r * pp;
    double d = pp * pp - 4.0 * qq;
    double pair;
    if (d < 0.0) {
        pair = hypot(0.5 * pp, 0.5 * sqrt(-d));
    } else {
        double sd = sqrt(d);
        pair = pmax(fabs(0.5 * (-pp + sd)), fabs(0.5 * (-pp - sd)));
    }
    return s * pmax(fabs(r), pair);
}

/* -------------------------------------------------------------------------- shift.py -- */
static const double UNIT_EDGE = 1.0 - 1e-9;

/* pole_moves(complex(r), True, band, h) for a real r */
static int real_pole_moves(double r) { return fabs(r) >= UNIT_EDGE; }

static void mul4(const double *p, const double *q, double *out) {
    double o0 = p[0] * q[0];
    double o1 = p[0] * q[1] + p[1] * q[0];
    double o2 = p[0] * q[2] + p[1] * q[1] + p[2] * q[0];
    double o3 = p[0] * q[3] + p[1] * q[2] + p[2] * q[1] + p[3] * q[0];
    out[0] = o0;
    out[1] = o1;
    out[2] = o2;
    out[3] = o3;
}

/* _product3; returns moved */
static int product3(const double *real, double a1, double a2, double a3, double *L, double *lam_out) {
    double lam = 0.0;
    double c[3][4];
    for (int i = 0; i < 3; i++) {
        double r = real[i];
        int rm = real_pole_moves(r);
        if (rm) lam = pmax(lam, fabs(r));
        c[i][0] = rm ? 0.0 : r; /* _term(r, rm, 1) */
        c[i][1] = rm ? r : 0.0;
        c[i][2] = 0.0;
        c[i][3] = 0.0;
    }
    if (lam == 0.0) {
        memset(L, 0, 12 * sizeof(double));
        *lam_out = pmax(pmax(fabs(real[0]), fabs(real[1])), fabs(real[2]));
        return 0;
    }
    double s1[4], s2[4], s3[4], ab[4], ac[4], bc[4];
    for (int d = 0; d < 4; d++) s1[d] = c[0][d] + c[1][d] + c[2][d];
    mul4(c[0], c[1], ab);
    mul4(c[0], c[2], ac);
    mul4(c[1], c[2], bc);
    for (int d = 0; d < 4; d++) s2[d] = ab[d] + ac[d] + bc[d];
    mul4(ab, c[2], s3);
    L[0] = -s1[0] - a1; L[1] = -s1[1]; L[2] = -s1[2]; L[3] = -s1[3];
    L[4] = s2[0] - a2;  L[5] = s2[1];  L[6] = s2[2];  L[7] = s2[3];
    L[8] = -s3[0] - a3; L[9] = -s3[1]; L[10] = -s3[2]; L[11] = -s3[3];
    *lam_out = lam;
    return 1;
}

static void thesis_L(double a1, double a2, double a3, double *L) {
    L[0] = -a1; L[1] = a1; L[2] = 0.0; L[3] = 0.0;
    L[4] = -a2; L[5] = 0.0; L[6] = a2; L[7] = 0.0;
    L[8] = -a3; L[9] = 0.0; L[10] = 0.0; L[11] = a3;
}

/* shift_polys3; returns moved */
static int shift_polys3(double a1, double a2, double a3, int modal, double band_lo,
                        double band_hi, double h, double *L, double *lam) {
    if (!modal) {
        *lam = max_root_modulus(a1, a2, a3);
        thesis_L(a1, a2, a3, L);
        return 1;
    }
    cpx z[3];
    monic_cubic_roots(a1, a2, a3, z);
    if (z[1].im == 0.0 || z[1].im != -z[2].im) {
        double real[3] = {z[0].re, z[1].re, z[2].re};
        return product3(real, a1, a2, a3, L, lam);
    }
    double r = z[0].re;
    double x = z[1].re, yi = z[1].im;
    double p2 = x * x + yi * yi;
    double p1 = -2.0 * x;
    double zmod = sqrt(p2);
    double f = fabs(atan2(yi, x)) / ((2.0 * PY_PI) * h);
    int pair_moves = zmod >= UNIT_EDGE || (band_lo <= f && f <= band_hi);
    int real_moves = fabs(r) >= UNIT_EDGE;
    if (pair_moves && real_moves) {
        *lam = pmax(zmod, fabs(r));
        thesis_L(a1, a2, a3, L);
        return 1;
    }
    if (pair_moves) {
        double rp1 = r * p1, rp2 = r * p2;
        L[0] = -p1; L[1] = p1; L[2] = 0.0; L[3] = 0.0;
        L[4] = rp1 - p2; L[5] = -rp1; L[6] = p2; L[7] = 0.0;
        L[8] = rp2; L[9] = 0.0; L[10] = -rp2; L[11] = 0.0;
        *lam = zmod;
        return 1;
    }
    if (real_moves) {
        double rp1 = r * p1, rp2 = r * p2;
        L[0] = r; L[1] = -r; L[2] = 0.0; L[3] = 0.0;
        L[4] = rp1; L[5] = -rp1; L[6] = 0.0; L[7] = 0.0;
        L[8] = rp2; L[9] = -rp2; L[10] = 0.0; L[11] = 0.0;
        *lam = fabs(r);
        return 1;
    }
    memset(L, 0, 12 * sizeof(double));
    *lam = pmax(zmod, fabs(r));
    return 0;
}

/* ---------------------------------------------------------------------- alpha_opt.py -- */
#define A_LIMITED 8L
#define A_UNREACHABLE 16L

static void alpha_window(double lo, double hi, double prev, double slew, double *wlo,
                         double *whi) {
    if (!(slew < INF && prev == prev)) {
        *wlo = lo;
        *whi = hi;
        return;
    }
    double a = pmax(lo, prev - slew), b = pmin(hi, prev + slew);
    if (a <= b) {
        *wlo = a;
        *whi = b;
        return;
    }
    double x = prev > hi ? hi : lo;
    *wlo = x;
    *whi = x;
}

typedef struct {
    double u, alpha, miss;
    long flags;
} opt_result;

static opt_result exact_on(const double *k, double target, double lo, double hi, double prev,
                           double u_min, double u_max) {
    double pts[4], vals[4] = {0.0, 0.0, 0.0, 0.0}; /* initialised only to quiet -Wall */
    int np = 0;
    pts[np++] = lo;
    if (hi > lo) {
        np += critical_points(k, lo, hi, pts + 1);
        pts[np++] = hi;
    }
    for (int i = 0; i < np; i++) vals[i] = polyval3(k, pts[i]);
    double reach_lo = vals[0], reach_hi = vals[0]; /* min(vals), max(vals): the first extreme */
    for (int i = 1; i < np; i++) {
        if (vals[i] < reach_lo) reach_lo = vals[i];
        if (vals[i] > reach_hi) reach_hi = vals[i];
    }
    double feas_lo = pmax(reach_lo, u_min), feas_hi = pmin(reach_hi, u_max);
    opt_result res;
    long flags = 0;
    double u_star, aim, miss;
    if (feas_lo <= feas_hi) {
        u_star = pmin(feas_hi, pmax(feas_lo, target));
        if (target > u_max || target < u_min) flags = A_LIMITED;
        aim = u_star;
        miss = fabs(u_star - target);
    } else {
        flags = A_UNREACHABLE | A_LIMITED;
        u_star = reach_lo > u_max ? u_max : u_min;
        aim = reach_lo > u_max ? reach_lo : reach_hi;
        miss = INF;
    }
    res.u = u_star;
    res.flags = flags;
    res.miss = miss;
    if (np == 1) {
        res.alpha = lo;
        return res;
    }
    double ref = prev == prev ? prev : hi;
    int best_i = -1;
    double best_d = INF;
    for (int i = 0; i < np - 1; i++) {
        double va = vals[i], vb = vals[i + 1];
        if ((va <= aim && aim <= vb) || (vb <= aim && aim <= va)) {
            double pa = pts[i], pb = pts[i + 1];
            double d = (pa <= ref && ref <= pb) ? 0.0 : pmin(fabs(ref - pa), fabs(ref - pb));
            if (d < best_d) {
                best_i = i;
                best_d = d;
            }
        }
    }
    if (best_i < 0) { /* unreachable by construction, as in the Python */
        int j = 0;
        for (int i = 1; i < np; i++)
            if (fabs(vals[i] - aim) < fabs(vals[j] - aim)) j = i;
        res.alpha = pts[j];
        return res;
    }
    double pa = pts[best_i], pb = pts[best_i + 1];
    double fa = vals[best_i] - aim, fb = vals[best_i + 1] - aim;
    double flat = 1e-12 * pmax(1.0, fabs(aim));
    double alpha;
    if (fabs(fa) <= flat && fabs(fb) <= flat) {
        alpha = pmin(pb, pmax(pa, ref));
    } else if (fa == 0.0) {
        alpha = pa;
    } else if (fb == 0.0) {
        alpha = pb;
    } else {
        double shifted[4] = {k[0] - aim, k[1], k[2], k[3]};
        alpha = root_in_bracket(shifted, pa, pb, fa);
    }
    res.alpha = alpha;
    return res;
}

static opt_result best_over(const double (*iv)[2], int n, const double *k, double target,
                            double prev, double u_min, double u_max) {
    opt_result best = {0.0, 0.0, 0.0, 0};
    int have = 0;
    double key0b = INF, key1b = INF;
    double scale = 1e-12 * pmax(pmax(fabs(u_min), fabs(u_max)), 1e-300);
    double ref = prev == prev ? prev : iv[n - 1][1];
    for (int i = 0; i < n; i++) {
        opt_result res = exact_on(k, target, iv[i][0], iv[i][1], prev, u_min, u_max);
        double key0, key1;
        if (res.miss == INF) {
            key0 = INF;
            key1 = fabs(polyval3(k, res.alpha) - res.u);
        } else {
            key0 = res.miss;
            key1 = fabs(res.alpha - ref);
        }
        if (!have || key0 < key0b - scale || (fabs(key0 - key0b) <= scale && key1 < key1b)) {
            best = res;
            key0b = key0;
            key1b = key1;
            have = 1;
        }
    }
    return best;
}

/* admissible_cubic: at most 2 + 3·6 cut points, so at most 19 spans */
#define MAX_SPANS 24
static int admissible_cubic(const double (*conds)[4], int nc, double lo, double hi,
                            double (*out)[2]) {
    const double margin = 1e-9;
    if (hi <= lo) {
        for (int i = 0; i < nc; i++)
            if (!(polyval3(conds[i], lo) > 0.0)) return 0;
        out[0][0] = lo;
        out[0][1] = lo;
        return 1;
    }
    double cuts[2 + 6 * 3];
    int n = 0;
    cuts[n++] = lo;
    if (hi != lo) cuts[n++] = hi;
    for (int i = 0; i < nc; i++) {
        double r[6];
        int nr = real_roots_in(conds[i], lo, hi, r);
        for (int j = 0; j < nr; j++) {
            int seen = 0; /* a set: an equal value is not added again */
            for (int m = 0; m < n; m++)
                if (cuts[m] == r[j]) seen = 1;
            if (!seen) cuts[n++] = r[j];
        }
    }
    sort_doubles(cuts, n);
    double spans[MAX_SPANS][2];
    int ns = 0;
    for (int i = 0; i + 1 < n; i++) {
        double p = cuts[i], q = cuts[i + 1];
        double mid = 0.5 * (p + q);
        int ok = 1;
        for (int c = 0; c < nc; c++)
            if (!(polyval3(conds[c], mid) > 0.0)) ok = 0;
        if (ok) {
            if (ns && spans[ns - 1][1] == p)
                spans[ns - 1][1] = q;
            else {
                spans[ns][0] = p;
                spans[ns][1] = q;
                ns++;
            }
        }
    }
    int no = 0;
    for (int i = 0; i < ns; i++) {
        double p = spans[i][0], q = spans[i][1];
        double p2 = p == lo ? p : p + margin * (1.0 + fabs(p));
        double q2 = q == hi ? q : q - margin * (1.0 + fabs(q));
        if (p2 <= q2) {
            out[no][0] = p2;
            out[no][1] = q2;
            no++;
        }
    }
    return no;
}

/* ---------------------------------------------------------------------- poleshift.py -- */
static const double A_MAX = 8.0;
static const double ALPHA_CEILING = 100.0;

/* _sylvester_inverse; returns 0 when M is singular or overflows */
static int sylvester_inverse(double a1, double a2, double a3, double b1, double b2, double b3,
                             double *m) {
    double e = b2 - a1 * b1;
    double s11 = b3 - a2 * b1 - a1 * e;
    double s12 = e;
    double s13 = b1;
    double s21 = -a3 * b1 - a2 * e;
    double s22 = b3 - a2 * b1;
    double s23 = b2;
    double s31 = -a3 * e;
    double s32 = -a3 * b1;
    double s33 = b3;
    double c11 = s22 * s33 - s23 * s32;
    double c12 = s23 * s31 - s21 * s33;
    double c13 = s21 * s32 - s22 * s31;
    double det = s11 * c11 + s12 * c12 + s13 * c13;
    if (!(det != 0.0 && isfinite(det))) return 0;
    double inv_det = 1.0 / det;
    double t11 = c11 * inv_det;
    double t21 = c12 * inv_det;
    double t31 = c13 * inv_det;
    double t12 = (s13 * s32 - s12 * s33) * inv_det;
    double t22 = (s11 * s33 - s13 * s31) * inv_det;
    double t32 = (s12 * s31 - s11 * s32) * inv_det;
    double t13 = (s12 * s23 - s13 * s22) * inv_det;
    double t23 = (s13 * s21 - s11 * s23) * inv_det;
    double t33 = (s11 * s22 - s12 * s21) * inv_det;
    double r11 = a2 - a1 * a1;
    double r21 = a3 - a1 * a2;
    double r31 = -a1 * a3;
    double l11 = -(t11 * r11 + t12 * r21 + t13 * r31);
    double l12 = -(t11 * a1 + t12 * a2 + t13 * a3);
    double l21 = -(t21 * r11 + t22 * r21 + t23 * r31);
    double l22 = -(t21 * a1 + t22 * a2 + t23 * a3);
    double l31 = -(t31 * r11 + t32 * r21 + t33 * r31);
    double l32 = -(t31 * a1 + t32 * a2 + t33 * a3);
    double v[25] = {
        1.0 - b1 * l11, -b1 * l12, -b1 * t11, -b1 * t12, -b1 * t13,
        -a1 - e * l11 - b1 * l21, 1.0 - e * l12 - b1 * l22,
        -(e * t11 + b1 * t21), -(e * t12 + b1 * t22), -(e * t13 + b1 * t23),
        l11, l12, t11, t12, t13,
        l21, l22, t21, t22, t23,
        l31, l32, t31, t32, t33,
    };
    memcpy(m, v, sizeof v);
    return 1;
}

typedef struct {
    /* configuration */
    double u_min, u_max, h, sigma, alpha_cap, alpha_min_ratio, max_condition, b1_min;
    double alpha_fallback, rho_u, rho_d, band_lo, band_hi, f_root_max, alpha_slew;
    int predictive, modal, guard, unguarded, horizon, horizon_start;
    /* state */
    double alpha_prev;
} pole_shift;

static long ps_safe(long flags, double *u, double *alpha) {
    *u = 0.0;
    *alpha = NAN;
    return flags;
}

static int f_stable(const pole_shift *ps, const double *inv, const double *L, double alpha) {
    double rf = ps->f_root_max;
    double x2 = alpha * alpha;
    double x3 = x2 * alpha;
    double lv1 = L[0] + L[1] * alpha + L[2] * x2 + L[3] * x3;
    double lv2 = L[4] + L[5] * alpha + L[6] * x2 + L[7] * x3;
    double lv3 = L[8] + L[9] * alpha + L[10] * x2 + L[11] * x3;
    double f1 = inv[0] * lv1 + inv[1] * lv2 + inv[2] * lv3;
    double f2 = inv[5] * lv1 + inv[6] * lv2 + inv[7] * lv3;
    return rf * rf - f2 > 0.0 && rf + f2 / rf - fabs(f1) > 0.0;
}

static void guard_polys(const pole_shift *ps, const double *inv, const double *L,
                        double (*g)[4]) {
    double rf = ps->f_root_max;
    double f1[4], f2[4];
    for (int d = 0; d < 4; d++) {
        f1[d] = inv[0] * L[d] + inv[1] * L[4 + d] + inv[2] * L[8 + d];
        f2[d] = inv[5] * L[d] + inv[6] * L[4 + d] + inv[7] * L[8 + d];
    }
    g[0][0] = -f2[0] + rf * rf;
    g[1][0] = rf + f2[0] / rf - f1[0];
    g[2][0] = rf + f2[0] / rf + f1[0];
    for (int d = 1; d < 4; d++) {
        g[0][d] = -f2[d];
        g[1][d] = f2[d] / rf - f1[d];
        g[2][d] = f2[d] / rf + f1[d];
    }
}

static void horizon(const pole_shift *ps, double a1, double a2, double a3, double b1, double b2,
                    double b3, double y0, double y1, double y2, double u1, double u2,
                    double y_ref, double *ff, double *sf, double *ss) {
    int n1 = ps->horizon_start, n2 = ps->horizon;
    double bsum = b1 + b2 + b3;
    double s_ff = 0.0, s_sf = 0.0, s_ss = 0.0;
    double fa = y2, fb = y1, fc = y0;
    double sa = 0.0, sb = 0.0, sc = 0.0;
    double ua = u2, ub = u1;
    for (int j = 1; j <= n2; j++) {
        double fn = -a1 * fc - a2 * fb - a3 * fa + b2 * ub + b3 * ua;
        ua = ub;
        ub = 0.0;
        double sn = -a1 * sc - a2 * sb - a3 * sa + (j == 1 ? b1 : j == 2 ? b1 + b2 : bsum);
        fa = fb;
        fb = fc;
        fc = fn;
        sa = sb;
        sb = sc;
        sc = sn;
        if (j >= n1) {
            double d = fn - y_ref;
            s_ff += d * d;
            s_sf += sn * d;
            s_ss += sn * sn;
        }
    }
    *ff = s_ff;
    *sf = s_sf;
    *ss = s_ss;
}

/* compute_values with y_ref = 0 (u and alpha out; returns the PsFlag bits, or with
 * CS_UNPORTED set) */
static long ps_compute(pole_shift *ps, const double *arma, double y0, double y1, double y2,
                       double u1, double u2, double *u_out, double *alpha_out) {
    const double y_ref = 0.0;
    long flags = 0;
    double a1 = arma[0], a2 = arma[1], a3 = arma[2];
    double b1 = arma[3], b2 = arma[4], b3 = arma[5];
    if (!isfinite(a1 + a2 + a3 + b1 + b2 + b3 + y0 + y1 + y2 + u1 + u2 + y_ref))
        return ps_safe(PS_NONFINITE, u_out, alpha_out);
    double inv[25];
    int ok;
    if (fabs(a1) <= A_MAX && fabs(a2) <= A_MAX && fabs(a3) <= A_MAX)
        ok = sylvester_inverse(a1, a2, a3, b1, b2, b3, inv);
    else /* _lu_inverse (LAPACK) is not ported */
        return ps_safe(PS_ILL | CS_UNPORTED, u_out, alpha_out);
    if (!ok) return ps_safe(PS_ILL, u_out, alpha_out);
    double norm_m = pmax(1.0 + fabs(a1) + fabs(a2) + fabs(a3), fabs(b1) + fabs(b2) + fabs(b3));
    double norm_inv = fabs(inv[0]) + fabs(inv[5]) + fabs(inv[10]) + fabs(inv[15]) + fabs(inv[20]);
    for (int j = 1; j < 5; j++)
        norm_inv = pmax(norm_inv, fabs(inv[j]) + fabs(inv[5 + j]) + fabs(inv[10 + j]) +
                                      fabs(inv[15 + j]) + fabs(inv[20 + j]));
    double cond = norm_m * norm_inv;
    if (!(isfinite(cond) && cond <= ps->max_condition)) return ps_safe(PS_ILL, u_out, alpha_out);

    double L[12], rho;
    int moved = shift_polys3(a1, a2, a3, ps->modal, ps->band_lo, ps->band_hi, ps->h, L, &rho);
    if (!moved) flags |= PS_NO_MODE;
    double r1 = -(inv[0] * u1 + inv[5] * u2 + inv[10] * y0 + inv[15] * y1 + inv[20] * y2);
    double r2 = -(inv[1] * u1 + inv[6] * u2 + inv[11] * y0 + inv[16] * y1 + inv[21] * y2);
    double r3 = -(inv[2] * u1 + inv[7] * u2 + inv[12] * y0 + inv[17] * y1 + inv[22] * y2);
    double k[4] = {
        r1 * L[0] + r2 * L[4] + r3 * L[8],
        r1 * L[1] + r2 * L[5] + r3 * L[9],
        r1 * L[2] + r2 * L[6] + r3 * L[10],
        r1 * L[3] + r2 * L[7] + r3 * L[11],
    };
    /* reference feed-forward: y_ref is 0 here, so it never acts (left out) */
    double alpha_s = pmin(pmin(rho > 0.0 ? (1.0 - ps->sigma) / rho : INF, ps->alpha_cap),
                          ALPHA_CEILING);
    double c = b2 * u1 + b3 * u2 - a1 * y0 - a2 * y1 - a3 * y2;
    double rho_u = ps->rho_u, rho_d = ps->rho_d;
    double s_ff = 0.0, s_sf = 0.0, s_ss = 0.0, target = 0.0;
    int small;
    if (ps->predictive) {
        horizon(ps, a1, a2, a3, b1, b2, b3, y0, y1, y2, u1, u2, y_ref, &s_ff, &s_sf, &s_ss);
        small = s_ss < ps->b1_min * ps->b1_min;
        if (!small) target = (rho_d * u1 - s_sf) / (s_ss + rho_u + rho_d);
    } else {
        small = fabs(b1) < ps->b1_min;
        if (!small) {
            double u_mv = (y_ref - c) / b1;
            double bb = b1 * b1;
            target = (bb * u_mv + rho_d * u1) / (bb + rho_u + rho_d);
        }
    }
    double lo = ps->alpha_min_ratio * alpha_s;
    double prev = ps->alpha_prev;
    double u, alpha;
    if (small) {
        flags |= PS_B1_SMALL;
        alpha = pmax(lo, pmin(alpha_s, ps->alpha_fallback));
        u = polyval3(k, alpha);
        if (u > ps->u_max || u < ps->u_min) {
            u = pmin(ps->u_max, pmax(ps->u_min, u));
            flags |= PS_LIMITED;
        }
        if (ps->guard && !f_stable(ps, inv, L, alpha)) {
            if (!ps->unguarded) return ps_safe(flags | PS_NO_STABLE_F, u_out, alpha_out);
            flags |= PS_F_UNGUARDED;
        }
    } else {
        double wlo, whi;
        alpha_window(lo, alpha_s, prev, ps->alpha_slew, &wlo, &whi);
        opt_result r = exact_on(k, target, wlo, whi, prev, ps->u_min, ps->u_max);
        long f = r.flags;
        u = r.u;
        alpha = r.alpha;
        if (ps->guard && !(f & PS_UNREACHABLE) && !f_stable(ps, inv, L, alpha)) {
            double g[3][4], spans[MAX_SPANS][2];
            guard_polys(ps, inv, L, g);
            int ns = admissible_cubic((const double(*)[4])g, 3, wlo, whi, spans);
            if (!ns && (wlo != lo || whi != alpha_s))
                ns = admissible_cubic((const double(*)[4])g, 3, lo, alpha_s, spans);
            if (ns) {
                r = best_over((const double(*)[2])spans, ns, k, target, prev, ps->u_min,
                              ps->u_max);
                u = r.u;
                alpha = r.alpha;
                f = r.flags;
            } else if (ps->unguarded) {
                f |= PS_F_UNGUARDED;
            } else {
                return ps_safe(flags | PS_NO_STABLE_F, u_out, alpha_out);
            }
        }
        flags |= f;
    }
    double J;
    if (ps->predictive) {
        J = s_ff + (2.0 * s_sf + s_ss * u) * u;
    } else {
        double d = c + b1 * u - y_ref;
        J = d * d;
    }
    if (!(isfinite(u) && isfinite(alpha) && isfinite(J)))
        return ps_safe(flags | PS_NONFINITE, u_out, alpha_out);
    ps->alpha_prev = alpha;
    *u_out = u;
    *alpha_out = alpha;
    return flags;
}

/* --------------------------------------------------------------------- identifier.py -- */
typedef struct {
    double lambda0, sigma0, lambda_min, lambda_max, p0, beta, delta, excitation_min;
    double p_trace_max, theta_sq_max, gamma, gate_a, gate_floor;
    double a_init[3], b_init[3];
    long gate_max;
    /* state */
    double c[6], S[21], arma[6], lam, ms;
    long updates, skips, gated;
    int last_gated;
} identifier;

static double R11, R12, R22, R23, R33;

static void arma_of(identifier *id) {
    const double *c = id->c;
    id->arma[0] = -(R11 * c[0]);
    id->arma[1] = -(R12 * c[0] + R22 * c[1]);
    id->arma[2] = -(R23 * c[1] + R33 * c[2]);
    id->arma[3] = R11 * c[3];
    id->arma[4] = R12 * c[3] + R22 * c[4];
    id->arma[5] = R23 * c[4] + R33 * c[5];
}

static void ident_reset(identifier *id) {
    /* c = Wᵀ θ with θ = T (TᵀT)⁻¹ d, d = [−a, b]: c = R⁻ᵀ d (forward substitution with Rᵀ;
     * the Python gets it through numpy's solve and two products: equal to rounding) */
    double d[6] = {-id->a_init[0], -id->a_init[1], -id->a_init[2],
                   id->b_init[0],  id->b_init[1],  id->b_init[2]};
    for (int o = 0; o < 6; o += 3) {
        id->c[o] = d[o] / R11;
        id->c[o + 1] = (d[o + 1] - R12 * id->c[o]) / R22;
        id->c[o + 2] = (d[o + 2] - R23 * id->c[o + 1]) / R33;
    }
    arma_of(id);
    double p0 = id->p0;
    for (int i = 0; i < 21; i++) id->S[i] = 0.0;
    id->S[0] = id->S[6] = id->S[11] = id->S[15] = id->S[18] = id->S[20] = p0;
    id->lam = id->lambda_max;
    id->updates = 0;
    id->ms = 0.0;
    id->skips = 0;
}

/* _update via update_signals; returns e, sets *diverged, *frozen */
static double ident_update(identifier *id, double y1, double y2, double y3, double u1,
                           double u2, double u3, double y, int *diverged, int *frozen) {
    double z1 = R11 * y1 + R12 * y2;
    double z2 = R22 * y2 + R23 * y3;
    double z3 = R33 * y3;
    double z4 = R11 * u1 + R12 * u2;
    double z5 = R22 * u2 + R23 * u3;
    double z6 = R33 * u3;
    double excitation = z1 * z1 + z2 * z2 + z3 * z3 + z4 * z4 + z5 * z5 + z6 * z6;
    double c1 = id->c[0], c2 = id->c[1], c3 = id->c[2], c4 = id->c[3], c5 = id->c[4],
           c6 = id->c[5];
    double e = y - (c1 * z1 + c2 * z2 + c3 * z3 + c4 * z4 + c5 * z5 + c6 * z6);
    double ms = id->ms;
    double yy = y * y;
    *diverged = 0;
    *frozen = 0;
    if (yy < 1e300) id->ms = ms + id->gate_a * (yy - ms);
    if (id->gamma > 0.0 && e * e > id->gamma * ms + id->gate_floor && id->skips < id->gate_max) {
        id->skips += 1;
        id->gated += 1;
        id->last_gated = 1;
        *frozen = 1;
        return e;
    }
    id->skips = 0;
    id->last_gated = 0;
    if (excitation < id->excitation_min) {
        *frozen = 1;
        return e;
    }
    double lam = pmin(id->lambda0 * id->lam + (1.0 - id->lambda0), 1.0 - e * e / id->sigma0);
    lam = pmin(pmax(lam, id->lambda_min), id->lambda_max);
    const double *S = id->S;
    double s11 = S[0], s12 = S[1], s13 = S[2], s14 = S[3], s15 = S[4], s16 = S[5];
    double s22 = S[6], s23 = S[7], s24 = S[8], s25 = S[9], s26 = S[10];
    double s33 = S[11], s34 = S[12], s35 = S[13], s36 = S[14];
    double s44 = S[15], s45 = S[16], s46 = S[17];
    double s55 = S[18], s56 = S[19];
    double s66 = S[20];
    double v1 = s11 * z1 + s12 * z2 + s13 * z3 + s14 * z4 + s15 * z5 + s16 * z6;
    double v2 = s12 * z1 + s22 * z2 + s23 * z3 + s24 * z4 + s25 * z5 + s26 * z6;
    double v3 = s13 * z1 + s23 * z2 + s33 * z3 + s34 * z4 + s35 * z5 + s36 * z6;
    double v4 = s14 * z1 + s24 * z2 + s34 * z3 + s44 * z4 + s45 * z5 + s46 * z6;
    double v5 = s15 * z1 + s25 * z2 + s35 * z3 + s45 * z4 + s55 * z5 + s56 * z6;
    double v6 = s16 * z1 + s26 * z2 + s36 * z3 + s46 * z4 + s56 * z5 + s66 * z6;
    double den = lam + (z1 * v1 + z2 * v2 + z3 * v3 + z4 * v4 + z5 * v5 + z6 * v6);
    if (!(den > 0.0 && isfinite(den))) {
        *diverged = 1;
        return e;
    }
    double g1 = v1 / den, g2 = v2 / den, g3 = v3 / den;
    double g4 = v4 / den, g5 = v5 / den, g6 = v6 / den;
    c1 = c1 + g1 * e;
    c2 = c2 + g2 * e;
    c3 = c3 + g3 * e;
    c4 = c4 + g4 * e;
    c5 = c5 + g5 * e;
    c6 = c6 + g6 * e;
    double q11 = (s11 - g1 * v1) / lam;
    double q12 = (s12 - g1 * v2) / lam;
    double q13 = (s13 - g1 * v3) / lam;
    double q14 = (s14 - g1 * v4) / lam;
    double q15 = (s15 - g1 * v5) / lam;
    double q16 = (s16 - g1 * v6) / lam;
    double q22 = (s22 - g2 * v2) / lam;
    double q23 = (s23 - g2 * v3) / lam;
    double q24 = (s24 - g2 * v4) / lam;
    double q25 = (s25 - g2 * v5) / lam;
    double q26 = (s26 - g2 * v6) / lam;
    double q33 = (s33 - g3 * v3) / lam;
    double q34 = (s34 - g3 * v4) / lam;
    double q35 = (s35 - g3 * v5) / lam;
    double q36 = (s36 - g3 * v6) / lam;
    double q44 = (s44 - g4 * v4) / lam;
    double q45 = (s45 - g4 * v5) / lam;
    double q46 = (s46 - g4 * v6) / lam;
    double q55 = (s55 - g5 * v5) / lam;
    double q56 = (s56 - g5 * v6) / lam;
    double q66 = (s66 - g6 * v6) / lam;
    double beta = id->beta, delta = id->delta;
    double n11 = q11 + (beta - delta * (q11 * q11 + q12 * q12 + q13 * q13 + q14 * q14 + q15 * q15 + q16 * q16));
    double n12 = q12 - delta * (q11 * q12 + q12 * q22 + q13 * q23 + q14 * q24 + q15 * q25 + q16 * q26);
    double n13 = q13 - delta * (q11 * q13 + q12 * q23 + q13 * q33 + q14 * q34 + q15 * q35 + q16 * q36);
    double n14 = q14 - delta * (q11 * q14 + q12 * q24 + q13 * q34 + q14 * q44 + q15 * q45 + q16 * q46);
    double n15 = q15 - delta * (q11 * q15 + q12 * q25 + q13 * q35 + q14 * q45 + q15 * q55 + q16 * q56);
    double n16 = q16 - delta * (q11 * q16 + q12 * q26 + q13 * q36 + q14 * q46 + q15 * q56 + q16 * q66);
    double n22 = q22 + (beta - delta * (q12 * q12 + q22 * q22 + q23 * q23 + q24 * q24 + q25 * q25 + q26 * q26));
    double n23 = q23 - delta * (q12 * q13 + q22 * q23 + q23 * q33 + q24 * q34 + q25 * q35 + q26 * q36);
    double n24 = q24 - delta * (q12 * q14 + q22 * q24 + q23 * q34 + q24 * q44 + q25 * q45 + q26 * q46);
    double n25 = q25 - delta * (q12 * q15 + q22 * q25 + q23 * q35 + q24 * q45 + q25 * q55 + q26 * q56);
    double n26 = q26 - delta * (q12 * q16 + q22 * q26 + q23 * q36 + q24 * q46 + q25 * q56 + q26 * q66);
    double n33 = q33 + (beta - delta * (q13 * q13 + q23 * q23 + q33 * q33 + q34 * q34 + q35 * q35 + q36 * q36));
    double n34 = q34 - delta * (q13 * q14 + q23 * q24 + q33 * q34 + q34 * q44 + q35 * q45 + q36 * q46);
    double n35 = q35 - delta * (q13 * q15 + q23 * q25 + q33 * q35 + q34 * q45 + q35 * q55 + q36 * q56);
    double n36 = q36 - delta * (q13 * q16 + q23 * q26 + q33 * q36 + q34 * q46 + q35 * q56 + q36 * q66);
    double n44 = q44 + (beta - delta * (q14 * q14 + q24 * q24 + q34 * q34 + q44 * q44 + q45 * q45 + q46 * q46));
    double n45 = q45 - delta * (q14 * q15 + q24 * q25 + q34 * q35 + q44 * q45 + q45 * q55 + q46 * q56);
    double n46 = q46 - delta * (q14 * q16 + q24 * q26 + q34 * q36 + q44 * q46 + q45 * q56 + q46 * q66);
    double n55 = q55 + (beta - delta * (q15 * q15 + q25 * q25 + q35 * q35 + q45 * q45 + q55 * q55 + q56 * q56));
    double n56 = q56 - delta * (q15 * q16 + q25 * q26 + q35 * q36 + q45 * q46 + q55 * q56 + q56 * q66);
    double n66 = q66 + (beta - delta * (q16 * q16 + q26 * q26 + q36 * q36 + q46 * q46 + q56 * q56 + q66 * q66));
    double trace = n11 + n22 + n33 + n44 + n55 + n66;
    double theta_sq = c1 * c1 + c2 * c2 + c3 * c3 + c4 * c4 + c5 * c5 + c6 * c6;
    double off = n12 + n13 + n14 + n15 + n16 + n23 + n24 + n25 + n26 + n34 + n35 + n36 + n45 +
                 n46 + n56;
    if (!(isfinite(trace + theta_sq + off) && 0.0 < trace && trace <= id->p_trace_max &&
          theta_sq <= id->theta_sq_max)) {
        *diverged = 1;
        return e;
    }
    double nS[21] = {n11, n12, n13, n14, n15, n16, n22, n23, n24, n25, n26,
                     n33, n34, n35, n36, n44, n45, n46, n55, n56, n66};
    memcpy(id->S, nS, sizeof nS);
    id->c[0] = c1;
    id->c[1] = c2;
    id->c[2] = c3;
    id->c[3] = c4;
    id->c[4] = c5;
    id->c[5] = c6;
    arma_of(id);
    id->lam = lam;
    id->updates += 1;
    return e;
}

/* --------------------------------------------------------------------- controller.py -- */
typedef struct {
    /* configuration */
    double u_max, u_min, input_limit, du_max, du_failsafe, vstmax, vstmin;
    long warmup_samples, max_invalid, recovery_samples;
    int warmup_cpss, mode, hold_on_gate, have_washout, n_cpss;
    /* parts */
    identifier id;
    pole_shift ps;
    section washout, cpss[5];
    /* state */
    int primed;
    double raw, y[4], u[3];
    long cycle, clean, n_invalid, n_valid, failsafe;
    double out[CS_N_OUT];
} cs_state;

static void cpss_reset(cs_state *s, double x) {
    for (int i = 0; i < s->n_cpss; i++) {
        section_reset(&s->cpss[i], x);
        x = section_dc_gain(&s->cpss[i]) * x;
    }
}

static double cpss_step(cs_state *s, double x) {
    for (int i = 0; i < s->n_cpss; i++) x = section_step(&s->cpss[i], x);
    return pmin(s->vstmax, pmax(s->vstmin, x));
}

static void set_failsafe(cs_state *s, long reason, int active) {
    s->failsafe = active ? (s->failsafe | reason) : (s->failsafe & ~reason);
}

static double step(cs_state *s, double x, int valid) {
    s->cycle += 1;
    long flags = 0;
    if (!valid) flags |= ST_INVALID_INPUT;
    if (!isfinite(x))
        flags |= ST_NONFINITE_INPUT;
    else if (fabs(x) > s->input_limit)
        flags |= ST_INPUT_OUT_OF_RANGE;
    /* y_ref = 0.0: finite, no BAD_REFERENCE */
    if (!(flags & ST_INPUT_BAD)) {
        if (!s->primed) {
            s->primed = 1;
            if (s->have_washout) section_reset(&s->washout, x);
            cpss_reset(s, x);
        }
        s->raw = x;
        s->n_invalid = 0;
        s->n_valid += 1;
        s->clean += 1;
    } else {
        flags |= ST_HELD_SAMPLE;
        s->n_invalid += 1;
        s->n_valid = 0;
        s->clean = 0;
    }
    double raw = s->raw;
    if (s->n_invalid > s->max_invalid)
        set_failsafe(s, ST_INPUT_LOST, 1);
    else if (s->n_valid >= s->recovery_samples)
        set_failsafe(s, ST_INPUT_LOST | ST_IDENT_DIVERGED, 0);

    double y = s->have_washout ? section_step(&s->washout, raw) : raw;
    double u_cpss = cpss_step(s, raw);
    double *yh = s->y, *uh = s->u;
    yh[3] = yh[2];
    yh[2] = yh[1];
    yh[1] = yh[0];
    yh[0] = y;

    identifier *id = &s->id;
    double error = NAN;
    if (s->clean > 3 && !s->failsafe) {
        int diverged, frozen;
        error = ident_update(id, yh[1], yh[2], yh[3], uh[0], uh[1], uh[2], y, &diverged, &frozen);
        if (frozen) flags |= id->last_gated ? ST_IDENT_GATED : ST_IDENT_LOW_EXCITATION;
        if (diverged) {
            flags |= ST_IDENT_DIVERGED;
            ident_reset(id);
            s->n_valid = 0;
            set_failsafe(s, ST_IDENT_DIVERGED, 1);
        }
    } else {
        flags |= ST_IDENT_SKIPPED;
    }
    const double *arma = id->arma;

    double alpha = NAN, target;
    int warm = id->updates >= s->warmup_samples;
    int state;
    if (s->failsafe) {
        state = CS_FAILSAFE;
        target = 0.0;
        flags |= s->failsafe;
    } else {
        state = warm ? CS_ACTIVE : CS_WARMUP;
        if (s->mode == MODE_OFF) {
            target = 0.0;
        } else if (s->mode == MODE_CPSS) {
            target = u_cpss;
        } else if (!warm) {
            target = s->warmup_cpss ? u_cpss : 0.0;
        } else {
            double ps_u;
            long pf = ps_compute(&s->ps, arma, yh[0], yh[1], yh[2], uh[0], uh[1], &ps_u, &alpha);
            if (pf & CS_UNPORTED) flags |= CS_UNPORTED;
            if (pf & PS_B1_SMALL) flags |= ST_PS_B1_SMALL;
            if (pf & PS_NO_MODE) flags |= ST_PS_NO_MODE;
            if (pf & PS_F_UNGUARDED) flags |= ST_PS_F_UNGUARDED;
            if (pf & (PS_LIMITED | PS_UNREACHABLE)) flags |= ST_OUTPUT_LIMITED;
            if (pf & PS_UNUSABLE) {
                if (pf & PS_ILL) flags |= ST_PS_ILL_CONDITIONED;
                if (pf & PS_NONFINITE) flags |= ST_PS_NONFINITE;
                if (pf & PS_NO_STABLE_F) flags |= ST_PS_NO_STABLE_F;
                state = CS_DEGRADED;
                target = u_cpss;
                flags |= ST_FALLBACK_CPSS;
            } else if ((flags & ST_IDENT_GATED) && s->hold_on_gate) {
                target = uh[0];
            } else {
                target = ps_u;
            }
        }
    }

    double u_prev = uh[0];
    if (!isfinite(target)) {
        flags |= ST_OUTPUT_NONFINITE;
        target = 0.0;
    }
    double u = pmin(s->u_max, pmax(s->u_min, target));
    if (u != target) flags |= ST_OUTPUT_LIMITED;
    double du_max = s->failsafe ? s->du_failsafe : s->du_max;
    if (u - u_prev > du_max) {
        u = u_prev + du_max;
        flags |= ST_RATE_LIMITED;
    } else if (u_prev - u > du_max) {
        u = u_prev - du_max;
        flags |= ST_RATE_LIMITED;
    }
    if (!isfinite(u)) {
        u = 0.0;
        flags |= ST_OUTPUT_NONFINITE;
    }
    uh[2] = uh[1];
    uh[1] = uh[0];
    uh[0] = u;

    double *o = s->out;
    o[O_U] = u;
    o[O_FLAGS] = (double)flags;
    o[O_STATE] = state;
    o[O_ALPHA] = alpha;
    o[O_LAM] = id->lam;
    o[O_ERROR] = error;
    o[O_U_CPSS] = u_cpss;
    o[O_Y] = y;
    for (int i = 0; i < 6; i++) o[O_A1 + i] = arma[i];
    o[O_UPDATES] = (double)id->updates;
    return u;
}

/* ---------------------------------------------------------------------------- the API -- */
const char *cs_config_names(void) { return CS_CONFIG_NAMES; }
int cs_config_size(void) { return CS_N_CONFIG; }
int cs_out_size(void) { return CS_N_OUT; }

cs_state *cs_new(void) { return (cs_state *)calloc(1, sizeof(cs_state)); }
void cs_free(cs_state *s) { free(s); }

/* 0: ready; < 0: the configuration asks for a path this port leaves out (or n is wrong):
 * -1 size, -2 order, -3 optimizer newton, -5 pre-warp at/above Nyquist */
int cs_init(cs_state *s, const double *k, int n) {
    if (n != CS_N_CONFIG) return -1;
    if (k[K_ID_ORDER] != 3.0) return -2;
    if (k[K_PS_NEWTON] != 0.0) return -3;
    memset(s, 0, sizeof *s);
    R11 = sqrt(2.0);
    R12 = -1.0 / sqrt(2.0);
    R22 = sqrt(2.5);
    R23 = -1.0 / sqrt(2.5);
    R33 = sqrt(1.6);
    double h = 1.0 / k[K_RATE_HZ];
    s->u_max = k[K_U_MAX];
    s->u_min = k[K_U_MIN];
    s->input_limit = k[K_INPUT_LIMIT];
    s->du_max = k[K_RATE_LIMIT] * h;
    s->du_failsafe = k[K_FAILSAFE_RATE] * h;
    s->warmup_samples = (long)k[K_WARMUP_SAMPLES];
    s->warmup_cpss = k[K_WARMUP_CPSS] != 0.0;
    s->mode = (int)k[K_MODE];
    s->max_invalid = (long)k[K_MAX_INVALID];
    s->recovery_samples = (long)k[K_RECOVERY_SAMPLES];
    s->hold_on_gate = k[K_PS_HOLD_ON_GATE] != 0.0;
    /* identifier (IdentifierConfig.delta, .p_trace_limit; FlnIdentifier.__init__) */
    identifier *id = &s->id;
    id->lambda0 = k[K_ID_LAMBDA0];
    id->sigma0 = k[K_ID_SIGMA0];
    id->lambda_min = k[K_ID_LAMBDA_MIN];
    id->lambda_max = k[K_ID_LAMBDA_MAX];
    id->p0 = k[K_ID_P0];
    id->beta = k[K_ID_BETA];
    double lam = id->lambda_max < 1.0 ? id->lambda_max : id->lambda_min;
    id->delta = (1.0 / lam - 1.0) / k[K_ID_P_MAX];
    id->p_trace_max = 1e3 * 10 * k[K_ID_P_MAX];
    id->theta_sq_max = pow(k[K_ID_THETA_LIMIT], 2.0); /* theta_limit**2: CPython calls pow */
    id->excitation_min = k[K_ID_EXCITATION_MIN];
    id->gamma = k[K_ID_GATE];
    id->gate_a = 1.0 / k[K_ID_GATE_WINDOW];
    id->gate_floor = k[K_ID_EXCITATION_MIN];
    id->gate_max = (long)k[K_ID_GATE_MAX];
    for (int i = 0; i < 3; i++) {
        id->a_init[i] = k[K_ID_A1 + i];
        id->b_init[i] = k[K_ID_B1 + i];
    }
    ident_reset(id);
    /* pole shift */
    pole_shift *ps = &s->ps;
    ps->u_min = k[K_U_MIN];
    ps->u_max = k[K_U_MAX];
    ps->h = h;
    ps->sigma = k[K_PS_SIGMA];
    ps->alpha_cap = k[K_PS_ALPHA_CAP];
    ps->alpha_min_ratio = k[K_PS_ALPHA_MIN_RATIO];
    ps->max_condition = k[K_PS_MAX_CONDITION];
    ps->b1_min = k[K_PS_B1_MIN];
    ps->alpha_fallback = k[K_PS_ALPHA_FALLBACK];
    ps->rho_u = k[K_PS_EFFORT_WEIGHT];
    ps->rho_d = k[K_PS_INCREMENT_WEIGHT];
    ps->predictive = k[K_PS_PREDICTIVE] != 0.0;
    ps->modal = k[K_PS_MODAL] != 0.0;
    ps->horizon = (int)k[K_PS_HORIZON];
    ps->horizon_start = (int)k[K_PS_HORIZON_START];
    ps->band_lo = k[K_PS_BAND_LO];
    ps->band_hi = k[K_PS_BAND_HI];
    ps->f_root_max = k[K_PS_F_ROOT_MAX];
    ps->guard = isfinite(ps->f_root_max);
    ps->unguarded = k[K_PS_UNGUARDED] != 0.0;
    ps->alpha_slew = k[K_PS_ALPHA_SLEW];
    ps->alpha_prev = NAN;
    /* washout on the measurement: no pre-warp (controller.py: washout(washout_s, h)) */
    s->have_washout = k[K_WASHOUT_S] != 0.0;
    if (s->have_washout)
        s->washout = first_order(k[K_WASHOUT_S], 0.0, k[K_WASHOUT_S], 1.0, tustin_constant(h, 0.0));
    /* DigitalPSS1A.__init__ */
    double p = k[K_CP_PREWARP_HZ];
    if (p > 0.0 && 2.0 * PY_PI * p * h / 2.0 >= PY_PI / 2.0) return -5;
    double c = tustin_constant(h, p);
    int nc = 0;
    s->cpss[nc++] = first_order(0.0, k[K_CP_KS], k[K_CP_T6], 1.0, c);
    if (k[K_CP_T5] != 0.0) s->cpss[nc++] = first_order(k[K_CP_T5], 0.0, k[K_CP_T5], 1.0, c);
    if (k[K_CP_A1] != 0.0 || k[K_CP_A2] != 0.0)
        s->cpss[nc++] = second_order(0.0, 0.0, 1.0, k[K_CP_A2], k[K_CP_A1], 1.0, c);
    s->cpss[nc++] = first_order(k[K_CP_T1], 1.0, k[K_CP_T2], 1.0, c);
    s->cpss[nc++] = first_order(k[K_CP_T3], 1.0, k[K_CP_T4], 1.0, c);
    s->n_cpss = nc;
    s->vstmax = k[K_CP_VSTMAX];
    s->vstmin = k[K_CP_VSTMIN];
    return 0;
}

/* One Controller.step(x, valid) (y_ref = 0); returns u, the rest in out[cs_out_size()]. */
double cs_step(cs_state *s, double x, int valid, double *out) {
    double u = step(s, x, valid);
    memcpy(out, s->out, sizeof s->out);
    return u;
}

/* cs_step with valid = 1, timed inside C (CLOCK_MONOTONIC around the step alone, not the
 * ctypes call); returns the nanoseconds, u in out[0] and the rest as cs_step. */
long long cs_step_timed(cs_state *s, double x, double *out) {
    struct timespec t0, t1;
    clock_gettime(CLOCK_MONOTONIC, &t0);
    step(s, x, 1);
    clock_gettime(CLOCK_MONOTONIC, &t1);
    memcpy(out, s->out, sizeof s->out);
    return (long long)(t1.tv_sec - t0.tv_sec) * 1000000000LL + (t1.tv_nsec - t0.tv_nsec);
}
