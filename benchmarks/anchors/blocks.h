/*
 * The scalar blocks of sim_hil/blocks.py in C, for the plant anchors (smib_rk4.c,
 * multimachine_rk4.c): the same arithmetic in the same order.
 */
#ifndef ANCHOR_BLOCKS_H
#define ANCHOR_BLOCKS_H

static double clamp(double u, double lo, double hi)
{
    if (u < lo)
        return lo;
    if (u > hi)
        return hi;
    return u;
}

static double lag_derivative(double x, double u, double K, double T) { return (K * u - x) / T; }

static double lead_lag_derivative(double x, double u, double TB) { return (u - x) / TB; }

static double lead_lag_output(double x, double u, double TC, double TB)
{
    if (TB == 0.0)
        return u;
    return x + (TC / TB) * (u - x);
}

static double washout_derivative(double x, double u, double T) { return (u - x) / T; }

static double washout_output(double x, double u) { return u - x; }

static double nonwindup_lag_derivative(double x, double u, double K, double T, double lo,
                                       double hi)
{
    double f = (K * u - x) / T;
    if ((x >= hi && f > 0.0) || (x <= lo && f < 0.0))
        return 0.0;
    return f;
}

/* Python's max(a, 0.0): the first argument unless the second is larger. */
static double py_max0(double a) { return 0.0 > a ? 0.0 : a; }

#endif
