/*
 * C anchor for benchmarks/plant_speed.py (issue 13): a plain-C99 port of the five-machine
 * plant's right-hand side MultiMachinePlant._evaluate (with _network) and its RK4 loop
 * MultiMachinePlant.step (sim_hil/models/multimachine.py), with everything it calls:
 *
 *   machine/fifth_order.py      stator v = e'' + alpha i + beta conj(i), field_current,
 *                               derivatives (C.1-C.5, with the optional C.4 coupling)
 *   network (Kron-reduced)      Y_int of the present topology, from Python (plant._Y):
 *                               Y_r,ij = Y_ij conj(c_i) c_j, c = e^{j delta}, and the real
 *                               2N x 2N system i - Y_r beta conj(i) = Y_r e''
 *   exciter/st1a.py             regulator, the simplified ceiling (not scaled by V_T),
 *                               derivatives
 *   governor/thesis_governor.py evaluate
 *   pss/pss1a.py                signals, derivatives (speed or power input)
 *
 * The arithmetic follows the Python source in the same order where the Python source fixes
 * it. It cannot be bit-identical: NumPy's complex products, Y_r @ e'' (BLAS) and
 * np.linalg.solve (LAPACK LU with partial pivoting) round in their own order; here the
 * complex products are written out, the sums run in index order and the solve is a plain
 * LU with partial pivoting. tests/benchmarks/test_c_anchor.py states what that gives.
 *
 * No plant data lives here: the parameter array is [n, n_states, Re Y (n x n, row-major),
 * Im Y (n x n), then per unit MM_UNIT_NAMES in order], and the driver
 * (benchmarks/anchors/c_anchor.py) reads the per-unit names through mm_unit_par_names()
 * and fills them by name from a constructed MultiMachinePlant.
 *
 * Build: cc -std=c99 -O2 -ffp-contract=off -shared -fPIC -o multimachine_rk4.so ... -lm
 */
#include <math.h>

#define MM_UNIT_PARAMS(X) \
    X(o_e) X(o_g) X(o_p) X(pss_speed_input) \
    X(alpha_re) X(alpha_im) X(beta_re) X(beta_im) \
    X(ra) X(xd) X(xdp) X(xdpp) X(xq) X(xqpp) X(Td0p) X(Td0pp) X(Tq0pp) X(H) X(Kd) \
    X(c4_coupling) X(omega0) \
    X(Tm) X(Vref) X(pe0) X(vs_external) \
    X(TR) X(VIMAX) X(VIMIN) X(TC) X(TB) X(TC1) X(TB1) X(KA) X(TA) X(VAMAX) X(VAMIN) \
    X(VRMAX) X(VRMIN) X(KC) X(KF) X(TF) X(KLR) X(ILR) X(VOEL) X(VUEL) \
    X(gov_a) X(gov_b) X(gov_Tg) \
    X(KS) X(T1) X(T2) X(T3) X(T4) X(T5) X(T6) X(A1) X(A2) X(VSTMAX) X(VSTMIN)

#define AS_ENUM(name) U_##name,
#define AS_NAME(name) #name ","
enum { MM_UNIT_PARAMS(AS_ENUM) N_UNIT_PAR };
static const char MM_UNIT_NAMES[] = MM_UNIT_PARAMS(AS_NAME);

#define N_UNITS_MAX 8
#define N_STATES_MAX (N_UNITS_MAX * (5 + 5 + 1 + 6))

/* Comma-separated per-unit parameter names, in block order (trailing comma). */
const char *mm_unit_par_names(void) { return MM_UNIT_NAMES; }
int mm_unit_npar(void) { return N_UNIT_PAR; }
int mm_max_units(void) { return N_UNITS_MAX; }

/* ------------------------------------------------------------------ blocks.py */
#include "blocks.h"

/* ------------------------------------------------------------------ complex helpers */
typedef struct {
    double re, im;
} cplx;

static cplx cmul(cplx a, cplx b)
{
    cplx r;
    r.re = a.re * b.re - a.im * b.im;
    r.im = a.re * b.im + a.im * b.re;
    return r;
}

/* Solve A y = b in place (A n x n row-major, overwritten), LU with partial pivoting.
 * Returns 0, or -1 if a pivot is zero. */
static int solve(double *A, double *b, int n)
{
    int i, j, k;
    for (k = 0; k < n; k++) {
        int piv = k;
        double big = fabs(A[k * n + k]);
        for (i = k + 1; i < n; i++) {
            double v = fabs(A[i * n + k]);
            if (v > big) {
                big = v;
                piv = i;
            }
        }
        if (big == 0.0)
            return -1;
        if (piv != k) {
            double t;
            for (j = 0; j < n; j++) {
                t = A[k * n + j];
                A[k * n + j] = A[piv * n + j];
                A[piv * n + j] = t;
            }
            t = b[k];
            b[k] = b[piv];
            b[piv] = t;
        }
        for (i = k + 1; i < n; i++) {
            double l = A[i * n + k] / A[k * n + k];
            A[i * n + k] = l;
            for (j = k + 1; j < n; j++)
                A[i * n + j] -= l * A[k * n + j];
            b[i] -= l * b[k];
        }
    }
    for (i = n - 1; i >= 0; i--) {
        double s = b[i];
        for (j = i + 1; j < n; j++)
            s -= A[i * n + j] * b[j];
        b[i] = s / A[i * n + i];
    }
    return 0;
}

/* ------------------------------------------------------------------ _evaluate */
static int evaluate(const double *par, const double *x, double *dx)
{
    int n = (int)par[0];
    int ns = (int)par[1];
    const double *Yre = par + 2;
    const double *Yim = par + 2 + n * n;
    const double *units = par + 2 + 2 * n * n;
    cplx c[N_UNITS_MAX], Yr[N_UNITS_MAX * N_UNITS_MAX], e[N_UNITS_MAX], rhs[N_UNITS_MAX];
    cplx cur[N_UNITS_MAX], v[N_UNITS_MAX];
    double M[4 * N_UNITS_MAX * N_UNITS_MAX], sol[2 * N_UNITS_MAX];
    double pe[N_UNITS_MAX], te[N_UNITS_MAX], vt[N_UNITS_MAX], ifd[N_UNITS_MAX];
    double efd[N_UNITS_MAX], g[N_UNITS_MAX];
    int i, j, k, m2 = 2 * n;

    for (k = 0; k < ns; k++)
        dx[k] = 0.0;
    /* _network: c = exp(j delta), Y_r = Y * outer(conj(c), c), e = e''_d + j e''_q */
    for (i = 0; i < n; i++) {
        c[i].re = cos(x[i]);
        c[i].im = sin(x[i]);
        e[i].re = x[4 * n + i];
        e[i].im = x[3 * n + i];
    }
    for (i = 0; i < n; i++) {
        cplx ci = {c[i].re, -c[i].im};
        for (j = 0; j < n; j++) {
            cplx y = {Yre[i * n + j], Yim[i * n + j]};
            Yr[i * n + j] = cmul(y, cmul(ci, c[j]));
        }
    }
    for (i = 0; i < n; i++) { /* rhs = Y_r @ e */
        cplx s = {0.0, 0.0};
        for (j = 0; j < n; j++) {
            cplx t = cmul(Yr[i * n + j], e[j]);
            s.re += t.re;
            s.im += t.im;
        }
        rhs[i] = s;
    }
    for (i = 0; i < n; i++) { /* G = Y_r * beta (per column); M = [[-Gr, -Gi], [-Gi, Gr]] + I */
        for (j = 0; j < n; j++) {
            const double *u = units + j * N_UNIT_PAR;
            cplx b = {u[U_beta_re], u[U_beta_im]};
            cplx G = cmul(Yr[i * n + j], b);
            M[i * m2 + j] = -G.re;
            M[i * m2 + n + j] = -G.im;
            M[(n + i) * m2 + j] = -G.im;
            M[(n + i) * m2 + n + j] = G.re;
        }
    }
    for (i = 0; i < m2; i++)
        M[i * m2 + i] += 1.0;
    for (i = 0; i < n; i++) {
        sol[i] = rhs[i].re;
        sol[n + i] = rhs[i].im;
    }
    if (solve(M, sol, m2) != 0)
        return -1;
    for (i = 0; i < n; i++) { /* i = sol; v = e + alpha i + beta conj(i) */
        const double *u = units + i * N_UNIT_PAR;
        cplx a = {u[U_alpha_re], u[U_alpha_im]}, b = {u[U_beta_re], u[U_beta_im]};
        cplx ai, bi, ic, s;
        cur[i].re = sol[i];
        cur[i].im = sol[n + i];
        ic.re = cur[i].re;
        ic.im = -cur[i].im;
        ai = cmul(a, cur[i]);
        bi = cmul(b, ic);
        v[i].re = e[i].re + ai.re + bi.re;
        v[i].im = e[i].im + ai.im + bi.im;
        s = cmul(v[i], ic); /* s = v conj(i) */
        pe[i] = s.re;
        te[i] = pe[i] + u[U_ra] * (cur[i].re * cur[i].re + cur[i].im * cur[i].im);
        vt[i] = hypot(v[i].re, v[i].im);
        ifd[i] = x[2 * n + i] + (u[U_xd] - u[U_xdp]) * cur[i].re;
    }
    for (k = 0; k < n; k++) { /* the unit loop */
        const double *u = units + k * N_UNIT_PAR;
        int o_e = (int)u[U_o_e], o_g = (int)u[U_o_g], o_p = (int)u[U_o_p];
        double dd = u[U_omega0] * x[n + k];
        double vs = u[U_vs_external];
        const double *xe = x + o_e;
        double vc, va, vf, v_i, y1, y2, v5;
        if (o_p >= 0) {
            const double *xp = x + o_p;
            double vsi = u[U_pss_speed_input] != 0.0 ? dd : pe[k] - u[U_pe0];
            double u6 = u[U_T6] > 0.0 ? xp[0] : vsi;
            double uw = u[U_KS] * u6;
            double w = washout_output(xp[1], uw);
            double z = (u[U_A2] > 0.0 || u[U_A1] > 0.0) ? xp[2] : w;
            double p1 = lead_lag_output(xp[4], z, u[U_T1], u[U_T2]);
            double p2 = lead_lag_output(xp[5], p1, u[U_T3], u[U_T4]);
            double vs_c = clamp(p2, u[U_VSTMIN], u[U_VSTMAX]);
            double *dp = dx + o_p;
            dp[0] = u[U_T6] > 0.0 ? lag_derivative(xp[0], vsi, 1.0, u[U_T6]) : 0.0;
            dp[1] = washout_derivative(xp[1], u[U_KS] * u6, u[U_T5]);
            if (u[U_A2] > 0.0) {
                dp[2] = xp[3];
                dp[3] = (w - xp[2] - u[U_A1] * xp[3]) / u[U_A2];
            } else if (u[U_A1] > 0.0) {
                dp[2] = lag_derivative(xp[2], w, 1.0, u[U_A1]);
                dp[3] = 0.0;
            } else {
                dp[2] = 0.0;
                dp[3] = 0.0;
            }
            dp[4] = u[U_T2] > 0.0 ? lead_lag_derivative(xp[4], z, u[U_T2]) : 0.0;
            dp[5] = u[U_T4] > 0.0 ? lead_lag_derivative(xp[5], p1, u[U_T4]) : 0.0;
            vs += vs_c;
        }
        /* ST1A.regulator(xe, vt_k, Vref_k, vs, ifd_k) */
        vc = u[U_TR] > 0.0 ? xe[0] : vt[k];
        if (u[U_TA] > 0.0) {
            va = clamp(xe[3], u[U_VAMIN], u[U_VAMAX]);
            vf = u[U_KF] > 0.0 ? (u[U_KF] / u[U_TF]) * washout_output(xe[4], va) : 0.0;
            v_i = clamp(u[U_Vref] - vc - vf + vs, u[U_VIMIN], u[U_VIMAX]);
            y1 = lead_lag_output(xe[1], v_i, u[U_TC], u[U_TB]);
            y2 = lead_lag_output(xe[2], y1, u[U_TC1], u[U_TB1]);
        } else {
            v_i = clamp(u[U_Vref] - vc + vs, u[U_VIMIN], u[U_VIMAX]);
            y1 = lead_lag_output(xe[1], v_i, u[U_TC], u[U_TB]);
            y2 = lead_lag_output(xe[2], y1, u[U_TC1], u[U_TB1]);
            va = clamp(u[U_KA] * y2, u[U_VAMIN], u[U_VAMAX]);
        }
        v5 = u[U_KLR] > 0.0 ? va - u[U_KLR] * py_max0(ifd[k] - u[U_ILR]) : va;
        v5 = clamp(v5, u[U_VUEL], u[U_VOEL]);
        /* ST1A.ceiling(v5, 1.0, ifd): simplified, not scaled by V_T */
        efd[k] = clamp(v5, 1.0 * u[U_VRMIN], 1.0 * u[U_VRMAX] - u[U_KC] * ifd[k]);
        /* ST1A.derivatives(xe, vt_k, v_i, y1, y2, va) */
        dx[o_e + 0] = u[U_TR] > 0.0 ? (vt[k] - xe[0]) / u[U_TR] : 0.0;
        dx[o_e + 1] = u[U_TB] > 0.0 ? lead_lag_derivative(xe[1], v_i, u[U_TB]) : 0.0;
        dx[o_e + 2] = u[U_TB1] > 0.0 ? lead_lag_derivative(xe[2], y1, u[U_TB1]) : 0.0;
        dx[o_e + 3] = u[U_TA] > 0.0 ? nonwindup_lag_derivative(xe[3], y2, u[U_KA], u[U_TA],
                                                               u[U_VAMIN], u[U_VAMAX])
                                    : 0.0;
        dx[o_e + 4] = u[U_KF] > 0.0 ? washout_derivative(xe[4], va, u[U_TF]) : 0.0;
        /* ThesisGovernor.evaluate */
        g[k] = u[U_gov_a] * dd + x[o_g];
        dx[o_g] = lag_derivative(x[o_g], dd, u[U_gov_b], u[U_gov_Tg]);
    }
    for (k = 0; k < n; k++) { /* FifthOrderMachine.derivatives */
        const double *u = units + k * N_UNIT_PAR;
        double omega = x[n + k], eqp = x[2 * n + k], eqpp = x[3 * n + k], edpp = x[4 * n + k];
        double i_d = cur[k].re, i_q = cur[k].im;
        double delta_dot = u[U_omega0] * omega;
        double tm_total = u[U_Tm] + g[k];
        double deqp = (efd[k] - eqp - (u[U_xd] - u[U_xdp]) * i_d) / u[U_Td0p];
        dx[k] = delta_dot;
        dx[n + k] = (tm_total + u[U_Kd] * delta_dot - te[k]) / (2.0 * u[U_H]);
        dx[2 * n + k] = deqp;
        dx[3 * n + k] = (eqp - eqpp - (u[U_xdp] - u[U_xdpp]) * i_d) / u[U_Td0pp] +
                        u[U_c4_coupling] * deqp;
        dx[4 * n + k] = ((u[U_xq] - u[U_xqpp]) * i_q - edpp) / u[U_Tq0pp];
    }
    return 0;
}

/* Right-hand side at x (for tests). Returns 0, or -1 if the network matrix is singular. */
int mm_derivative(const double *par, const double *x, double *dx) { return evaluate(par, x, dx); }

/*
 * MultiMachinePlant.step's inner loop: nsteps classical RK4 steps of h, state updated in
 * place. Returns 0, k + 1 if the state became non-finite after step k, -1 for a singular
 * network matrix, -2 for sizes beyond N_UNITS_MAX.
 */
int mm_run(const double *par, double *x, int nsteps, double h)
{
    int n = (int)par[0];
    int ns = (int)par[1];
    double k1[N_STATES_MAX], k2[N_STATES_MAX], k3[N_STATES_MAX], k4[N_STATES_MAX];
    double xt[N_STATES_MAX];
    double hh = 0.5 * h, h6 = h / 6.0;
    int i, k;
    if (n < 1 || n > N_UNITS_MAX || ns < 5 * n || ns > N_STATES_MAX)
        return -2;
    for (k = 0; k < nsteps; k++) {
        double sum = 0.0;
        if (evaluate(par, x, k1) != 0)
            return -1;
        for (i = 0; i < ns; i++)
            xt[i] = x[i] + hh * k1[i];
        if (evaluate(par, xt, k2) != 0)
            return -1;
        for (i = 0; i < ns; i++)
            xt[i] = x[i] + hh * k2[i];
        if (evaluate(par, xt, k3) != 0)
            return -1;
        for (i = 0; i < ns; i++)
            xt[i] = x[i] + h * k3[i];
        if (evaluate(par, xt, k4) != 0)
            return -1;
        for (i = 0; i < ns; i++) {
            x[i] = x[i] + h6 * (k1[i] + 2.0 * (k2[i] + k3[i]) + k4[i]);
            sum += x[i];
        }
        if (!isfinite(sum))
            return k + 1;
    }
    return 0;
}
