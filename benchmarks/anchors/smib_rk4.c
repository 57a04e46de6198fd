/*
 * C anchor for benchmarks/plant_speed.py (issue 13): a plain-C99 port of the single-machine
 * plant's right-hand side smib_rhs and its RK4 loop smib_rk4 (sim_hil/models/smib.py),
 * with everything smib_rhs calls:
 *
 *   machine/seventh_order.py   machine_currents, machine_stator_source, machine_stator_derivatives
 *   network/two_line.py        network_evaluate (all three topologies)
 *   exciter/st1a.py            st1a_regulator, st1a_ceiling, st1a_derivatives (all branches)
 *   governor/thesis_governor.py governor_evaluate
 *   pss/pss1a.py               pss1a_signals, pss1a_derivatives (speed or power, T6 = 0 or > 0)
 *   blocks.py                  clamp, lag, lead-lag, washout, non-windup lag
 *
 * The arithmetic follows the Python source term by term and in the same order (C evaluates
 * a + b + c as (a + b) + c, as Python does), so with IEEE doubles, no FMA contraction
 * (-std=c99 implies -ffp-contract=off in GCC; the driver passes it explicitly too) and the
 * same libm sin/cos the results are expected to be bit-identical to the Python plant.
 *
 * No plant data lives here: every parameter comes from Python at run time in one flat
 * double array, in the order of SMIB_PAR_NAMES below, which the driver
 * (benchmarks/anchors/c_anchor.py) reads through smib_par_names() and fills by name from a
 * constructed SmibPlant object.
 *
 * Build: cc -std=c99 -O2 -ffp-contract=off -shared -fPIC -o smib_rk4.so smib_rk4.c -lm
 */
#include <math.h>

#define SMIB_PARAMS(X) \
    X(n_states) X(has_pss) X(pss_speed_input) X(pss_lagged) \
    X(omega0) X(ra) X(rf) X(rkd) X(rkq) X(xmd) X(H) X(Kd) X(ef_per_efd) \
    X(Nd00) X(Nd01) X(Nd02) X(Nd10) X(Nd11) X(Nd12) X(Nd20) X(Nd21) X(Nd22) \
    X(Nq00) X(Nq01) X(Nq10) X(Nq11) \
    X(r_line) X(x_line) X(topology) X(fault_location) X(fault_resistance) \
    X(TR) X(VIMAX) X(VIMIN) X(TC) X(TB) X(TC1) X(TB1) X(KA) X(TA) X(VAMAX) X(VAMIN) \
    X(VRMAX) X(VRMIN) X(KC) X(KF) X(TF) X(KLR) X(ILR) X(VOEL) X(VUEL) \
    X(gov_a) X(gov_b) X(gov_Tg) \
    X(KS) X(T1) X(T2) X(T3) X(T4) X(T5) X(T6) X(A1) X(A2) X(VSTMAX) X(VSTMIN) \
    X(V_inf) X(Tm) X(Vref) X(pe0)

#define AS_ENUM(name) P_##name,
#define AS_NAME(name) #name ","
enum { SMIB_PARAMS(AS_ENUM) N_PAR };
static const char SMIB_PAR_NAMES[] = SMIB_PARAMS(AS_NAME);

#define N_MAX 23 /* 17 states, 23 with a CPSS */

enum { TOPO_NORMAL = 0, TOPO_FAULTED = 1, TOPO_LINE1_OPEN = 2 };

/* Comma-separated parameter names, in array order (trailing comma). */
const char *smib_par_names(void) { return SMIB_PAR_NAMES; }
int smib_npar(void) { return N_PAR; }

/* ------------------------------------------------------------------ blocks.py */
#include "blocks.h"

/* ------------------------------------------------------------------ seventh_order.py */
static void stator_source(const double *p, double omega, double lam_d, double lam_q,
                          double i_d, double i_q, double i_f, double i_kd, double i_kq,
                          double efd, double *dlam_f, double *dlam_kd, double *dlam_kq,
                          double *h_d, double *h_q)
{
    double w0 = p[P_omega0];
    double sp;
    *dlam_f = w0 * (p[P_ef_per_efd] * efd - p[P_rf] * i_f);
    *dlam_kd = -w0 * p[P_rkd] * i_kd;
    *dlam_kq = -w0 * p[P_rkq] * i_kq;
    sp = 1.0 + omega;
    *h_d = -p[P_Nd00] * (p[P_ra] * i_d + sp * lam_q) -
           (p[P_Nd01] * *dlam_f + p[P_Nd02] * *dlam_kd) / w0;
    *h_q = -p[P_Nq00] * (p[P_ra] * i_q - sp * lam_d) - p[P_Nq01] * *dlam_kq / w0;
}

/* ------------------------------------------------------------------ two_line.py */
static void network_evaluate(const double *p, double omega0, double omega, double y_d,
                             double y_q, double h_d, double h_q, double i_md, double i_mq,
                             double i_ad, double i_aq, double i_bd, double i_bq, double vb_d,
                             double vb_q, double *out /* e_d e_q di_ad di_aq di_bd di_bq */)
{
    double sp = 1.0 + omega;
    double r = p[P_r_line];
    double x = p[P_x_line];
    int topo = (int)p[P_topology];
    double i2d, i2q, w2d, w2q, ra_, xa, fa_d, fa_q, wad, waq, s, e_d, e_q, k, di_ad, di_aq;
    double xb, rb, kb;
    if (topo == TOPO_LINE1_OPEN) {
        double w_d = vb_d + r * i_md - sp * x * i_mq;
        double w_q = vb_q + r * i_mq + sp * x * i_md;
        out[0] = (h_d + w_d / x) / (y_d + 1.0 / x);
        out[1] = (h_q + w_q / x) / (y_q + 1.0 / x);
        out[2] = out[3] = out[4] = out[5] = 0.0;
        return;
    }
    i2d = i_md - i_ad;
    i2q = i_mq - i_aq;
    w2d = vb_d + r * i2d - sp * x * i2q;
    w2q = vb_q + r * i2q + sp * x * i2d;
    if (topo == TOPO_NORMAL) {
        ra_ = r;
        xa = x;
        fa_d = vb_d;
        fa_q = vb_q;
    } else {
        double alpha = p[P_fault_location];
        double rf = p[P_fault_resistance];
        ra_ = alpha * r;
        xa = alpha * x;
        fa_d = rf * (i_ad - i_bd);
        fa_q = rf * (i_aq - i_bq);
    }
    wad = fa_d + ra_ * i_ad - sp * xa * i_aq;
    waq = fa_q + ra_ * i_aq + sp * xa * i_ad;
    s = 1.0 / xa + 1.0 / x;
    e_d = (h_d + wad / xa + w2d / x) / (y_d + s);
    e_q = (h_q + waq / xa + w2q / x) / (y_q + s);
    k = omega0 / xa;
    di_ad = k * (e_d - wad);
    di_aq = k * (e_q - waq);
    out[0] = e_d;
    out[1] = e_q;
    out[2] = di_ad;
    out[3] = di_aq;
    if (topo == TOPO_NORMAL) {
        out[4] = di_ad;
        out[5] = di_aq;
        return;
    }
    xb = (1.0 - p[P_fault_location]) * x;
    rb = (1.0 - p[P_fault_location]) * r;
    kb = omega0 / xb;
    out[4] = kb * (fa_d - vb_d - rb * i_bd + sp * xb * i_bq);
    out[5] = kb * (fa_q - vb_q - rb * i_bq - sp * xb * i_bd);
}

/* ------------------------------------------------------------------ smib.py smib_rhs */
static void evaluate(const double *p, const double *x, double vs_external, double *dx)
{
    double w0 = p[P_omega0];
    double delta = x[0], omega = x[1], lam_d = x[2], lam_q = x[3], lam_f = x[4];
    double lam_kd = x[5], lam_kq = x[6];
    double i_ad = x[7], i_aq = x[8], i_bd = x[9], i_bq = x[10];
    double i_d, i_q, i_f, i_kd, i_kq, ifd;
    double vs_cpss = 0.0, p_u6 = 0.0, p_w = 0.0, p_z = 0.0, p_y1 = 0.0, vs;
    const double *xp = x + 17;
    const double *xe = x + 11;
    double vc, va, vf, v_i, y1, y2, v5;
    double vb_d, vb_q, y_d, y_q;
    double dlam_f, dlam_kd, dlam_kq, h_d, h_q, net[6], e_d, e_q, vt, efd;
    double dlam_d, dlam_q, sp, te, pe, delta_dot, g, dxg, domega;

    /* SeventhOrderMachine.currents */
    i_d = -(p[P_Nd00] * lam_d + p[P_Nd01] * lam_f + p[P_Nd02] * lam_kd);
    i_f = p[P_Nd10] * lam_d + p[P_Nd11] * lam_f + p[P_Nd12] * lam_kd;
    i_kd = p[P_Nd20] * lam_d + p[P_Nd21] * lam_f + p[P_Nd22] * lam_kd;
    i_q = -(p[P_Nq00] * lam_q + p[P_Nq01] * lam_kq);
    i_kq = p[P_Nq10] * lam_q + p[P_Nq11] * lam_kq;
    ifd = p[P_xmd] * i_f;

    /* PSS1A.signals */
    if (p[P_has_pss] != 0.0) {
        double uw, w, z;
        p_u6 = p[P_pss_lagged] != 0.0 ? xp[0] : w0 * omega;
        uw = p[P_KS] * p_u6;
        w = washout_output(xp[1], uw);
        z = (p[P_A2] > 0.0 || p[P_A1] > 0.0) ? xp[2] : w;
        y1 = lead_lag_output(xp[4], z, p[P_T1], p[P_T2]);
        y2 = lead_lag_output(xp[5], y1, p[P_T3], p[P_T4]);
        vs_cpss = clamp(y2, p[P_VSTMIN], p[P_VSTMAX]);
        p_w = w;
        p_z = z;
        p_y1 = y1;
    }
    vs = vs_cpss + vs_external;

    /* ST1A.regulator(xe, xe[0], Vref, vs, ifd) */
    vc = xe[0]; /* x[0] if T_R > 0 else the vt argument, which smib_rhs passes as xe[0] */
    if (p[P_TA] > 0.0) {
        va = clamp(xe[3], p[P_VAMIN], p[P_VAMAX]);
        vf = p[P_KF] > 0.0 ? (p[P_KF] / p[P_TF]) * washout_output(xe[4], va) : 0.0;
        v_i = clamp(p[P_Vref] - vc - vf + vs, p[P_VIMIN], p[P_VIMAX]);
        y1 = lead_lag_output(xe[1], v_i, p[P_TC], p[P_TB]);
        y2 = lead_lag_output(xe[2], y1, p[P_TC1], p[P_TB1]);
    } else {
        v_i = clamp(p[P_Vref] - vc + vs, p[P_VIMIN], p[P_VIMAX]);
        y1 = lead_lag_output(xe[1], v_i, p[P_TC], p[P_TB]);
        y2 = lead_lag_output(xe[2], y1, p[P_TC1], p[P_TB1]);
        va = clamp(p[P_KA] * y2, p[P_VAMIN], p[P_VAMAX]);
    }
    v5 = p[P_KLR] > 0.0 ? va - p[P_KLR] * py_max0(ifd - p[P_ILR]) : va;
    v5 = clamp(v5, p[P_VUEL], p[P_VOEL]);

    vb_d = p[P_V_inf] * sin(delta);
    vb_q = p[P_V_inf] * cos(delta);
    y_d = p[P_Nd00];
    y_q = p[P_Nq00];
    stator_source(p, omega, lam_d, lam_q, i_d, i_q, i_f, i_kd, i_kq, v5, &dlam_f, &dlam_kd,
                  &dlam_kq, &h_d, &h_q);
    network_evaluate(p, w0, omega, y_d, y_q, h_d, h_q, i_d, i_q, i_ad, i_aq, i_bd, i_bq, vb_d,
                     vb_q, net);
    e_d = net[0];
    e_q = net[1];
    vt = sqrt(e_d * e_d + e_q * e_q);
    /* ST1A.ceiling */
    efd = clamp(v5, vt * p[P_VRMIN], vt * p[P_VRMAX] - p[P_KC] * ifd);
    if (efd != v5) {
        stator_source(p, omega, lam_d, lam_q, i_d, i_q, i_f, i_kd, i_kq, efd, &dlam_f,
                      &dlam_kd, &dlam_kq, &h_d, &h_q);
        network_evaluate(p, w0, omega, y_d, y_q, h_d, h_q, i_d, i_q, i_ad, i_aq, i_bd, i_bq,
                         vb_d, vb_q, net);
        e_d = net[0];
        e_q = net[1];
        vt = sqrt(e_d * e_d + e_q * e_q);
    }
    /* SeventhOrderMachine.stator_derivatives */
    sp = 1.0 + omega;
    dlam_d = w0 * (e_d + p[P_ra] * i_d + sp * lam_q);
    dlam_q = w0 * (e_q + p[P_ra] * i_q - sp * lam_d);
    te = lam_d * i_q - lam_q * i_d;
    pe = e_d * i_d + e_q * i_q;
    delta_dot = w0 * omega;
    /* ThesisGovernor.evaluate */
    g = p[P_gov_a] * delta_dot + x[16];
    dxg = lag_derivative(x[16], delta_dot, p[P_gov_b], p[P_gov_Tg]);
    domega = (p[P_Tm] + g + p[P_Kd] * delta_dot - te) / (2.0 * p[P_H]);

    dx[0] = delta_dot;
    dx[1] = domega;
    dx[2] = dlam_d;
    dx[3] = dlam_q;
    dx[4] = dlam_f;
    dx[5] = dlam_kd;
    dx[6] = dlam_kq;
    dx[7] = net[2];
    dx[8] = net[3];
    dx[9] = net[4];
    dx[10] = net[5];
    /* ST1A.derivatives(xe, vt, v_i, y1, y2, va) */
    dx[11] = p[P_TR] > 0.0 ? (vt - xe[0]) / p[P_TR] : 0.0;
    dx[12] = p[P_TB] > 0.0 ? lead_lag_derivative(xe[1], v_i, p[P_TB]) : 0.0;
    dx[13] = p[P_TB1] > 0.0 ? lead_lag_derivative(xe[2], y1, p[P_TB1]) : 0.0;
    dx[14] = p[P_TA] > 0.0 ? nonwindup_lag_derivative(xe[3], y2, p[P_KA], p[P_TA], p[P_VAMIN],
                                                      p[P_VAMAX])
                           : 0.0;
    dx[15] = p[P_KF] > 0.0 ? washout_derivative(xe[4], va, p[P_TF]) : 0.0;
    dx[16] = dxg;
    /* PSS1A.derivatives(xp, vsi, u6, w, z, y1) */
    if (p[P_has_pss] != 0.0) {
        double vsi = p[P_pss_speed_input] != 0.0 ? delta_dot : pe - p[P_pe0];
        dx[17] = p[P_T6] > 0.0 ? lag_derivative(xp[0], vsi, 1.0, p[P_T6]) : 0.0;
        dx[18] = washout_derivative(xp[1], p[P_KS] * p_u6, p[P_T5]);
        if (p[P_A2] > 0.0) {
            dx[19] = xp[3];
            dx[20] = (p_w - xp[2] - p[P_A1] * xp[3]) / p[P_A2];
        } else if (p[P_A1] > 0.0) {
            dx[19] = lag_derivative(xp[2], p_w, 1.0, p[P_A1]);
            dx[20] = 0.0;
        } else {
            dx[19] = 0.0;
            dx[20] = 0.0;
        }
        dx[21] = p[P_T2] > 0.0 ? lead_lag_derivative(xp[4], p_z, p[P_T2]) : 0.0;
        dx[22] = p[P_T4] > 0.0 ? lead_lag_derivative(xp[5], p_y1, p[P_T4]) : 0.0;
    }
}

/* Right-hand side at x (for tests): dx[0..n_states-1]. */
void smib_derivative(const double *par, const double *x, double vs, double *dx)
{
    evaluate(par, x, vs, dx);
}

/*
 * smib_rk4 (SmibPlant.step): nsteps classical RK4 steps of h with the external signal vs
 * held, state x[0..n_states-1] updated in place. Returns 0, or k + 1 if the state became
 * non-finite after step k (x then holds that state), as the Python loop checks once a step.
 */
int smib_run(const double *par, double *x, int nsteps, double h, double vs)
{
    int n = (int)par[P_n_states];
    double hh = 0.5 * h;
    double h6 = h / 6.0;
    double k1[N_MAX], k2[N_MAX], k3[N_MAX], k4[N_MAX], xt[N_MAX];
    int i, k;
    if (n < 17 || n > N_MAX)
        return -1;
    for (k = 0; k < nsteps; k++) {
        double sum = 0.0;
        evaluate(par, x, vs, k1);
        for (i = 0; i < n; i++)
            xt[i] = x[i] + hh * k1[i];
        evaluate(par, xt, vs, k2);
        for (i = 0; i < n; i++)
            xt[i] = x[i] + hh * k2[i];
        evaluate(par, xt, vs, k3);
        for (i = 0; i < n; i++)
            xt[i] = x[i] + h * k3[i];
        evaluate(par, xt, vs, k4);
        for (i = 0; i < n; i++) {
            x[i] = x[i] + h6 * (k1[i] + k2[i] + k2[i] + k3[i] + k3[i] + k4[i]);
            sum += x[i];
        }
        if (!isfinite(sum))
            return k + 1;
    }
    return 0;
}
