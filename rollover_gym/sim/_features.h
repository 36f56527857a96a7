/* The terrain's single features at one point, in C (rollover_gym/sim/features.py):
 * feature_height_and_gradient on scalars, mirrored operation for operation (the same order
 * of every product and sum, the same libm functions numpy's float64 loops call; built with
 * floating-point contraction off), so that the kernel's contact normal and Terrain.normal /
 * height_m on one point give numpy's values bit for bit (tests/test_features_c.py).
 *
 * A terrain's features arrive packed (features.py::pack_features): FEATURE_DOUBLES doubles
 * each, in a bytes object:
 *     kind (0 bump, 1 ridge, 2 ditch, 3 kerb, 4 incline), x_m, y_m, h (the height factor:
 *     height_m, -height_m for a ditch, grade_pct / 100 for an incline), half = width_m / 2,
 *     cos(heading), sin(heading), length_m
 */
#ifndef ROLLOVER_GYM_FEATURES_H
#define ROLLOVER_GYM_FEATURES_H

#include <math.h>

#define FEATURE_DOUBLES 8
#define FK_BUMP 0
#define FK_KERB 3
#define FK_INCLINE 4

/* np.clip(v, lo, hi) (NaN stays NaN) */
static double f_clip(double v, double lo, double hi)
{
    return v < lo ? lo : (v > hi ? hi : v);
}

/* np.sign */
static double f_sign(double v)
{
    return v > 0.0 ? 1.0 : (v < 0.0 ? -1.0 : (v == 0.0 ? 0.0 : v));
}

/* _cosine_bump(u, half): (1 + cos(pi u / half)) / 2 inside |u| < half, and d/du */
static void f_cosine_bump(double u, double half, double *c, double *dc)
{
    int inside = fabs(u) < half;
    double a = M_PI * u / half;
    *c = inside ? 0.5 * (1.0 + cos(a)) : 0.0;
    *dc = inside ? -0.5 * M_PI / half * sin(a) : 0.0;
}

/* _kerb_step(u, half) */
static void f_kerb_step(double u, double half, double *c, double *dc)
{
    double t = f_clip((u + half) / (2.0 * half), 0.0, 1.0);
    int inside = (t > 0.0) && (t < 1.0);
    *c = 0.5 * (1.0 - cos(M_PI * t));
    *dc = inside ? 0.5 * M_PI / (2.0 * half) * sin(M_PI * t) : 0.0;
}

/* _ramp(u, half) */
static void f_ramp(double u, double half, double *c, double *dc)
{
    double t = f_clip(u + half, 0.0, 2.0 * half);
    double quad = t * t / (4.0 * half);
    *c = u >= half ? u : quad;
    *dc = u >= half ? 1.0 : t / (2.0 * half);
}

/* _along_window(s, length, taper) */
static void f_along_window(double s, double length, double taper, double *w, double *dw)
{
    double over = fabs(s) - 0.5 * length;
    double t = f_clip(over / taper, 0.0, 1.0);
    int inside = (t > 0.0) && (t < 1.0);
    *w = 0.5 * (1.0 + cos(M_PI * t));
    *dw = inside ? -0.5 * M_PI / taper * sin(M_PI * t) * f_sign(s) : 0.0;
}

/* feature_height_and_gradient(features, x, y) at one point: out = (z, dz/dx, dz/dy) */
static void features_at(const double *pack, long n, double x, double y, double out[3])
{
    double z = 0.0, gx = 0.0, gy = 0.0;
    long i;
    for (i = 0; i < n; i++) {
        const double *f = pack + i * FEATURE_DOUBLES;
        int kind = (int)f[0];
        double dx = x - f[1], dy = y - f[2], h = f[3], half = f[4];
        double ct = f[5], st = f[6], s, d, prof, dprof, win, dwin, dz_dd, dz_ds;
        if (kind == FK_BUMP) {
            double r = hypot(dx, dy), c, dc, rs;
            f_cosine_bump(r, half, &c, &dc);
            rs = r > 1e-12 ? r : 1.0;
            z = z + h * c;
            gx = gx + h * dc * dx / rs;
            gy = gy + h * dc * dy / rs;
            continue;
        }
        s = ct * dx + st * dy;
        d = -st * dx + ct * dy;
        if (kind == FK_KERB) f_kerb_step(d, half, &prof, &dprof);
        else if (kind == FK_INCLINE) f_ramp(d, half, &prof, &dprof);
        else f_cosine_bump(d, half, &prof, &dprof);
        f_along_window(s, f[7], half, &win, &dwin);
        z = z + h * prof * win;
        dz_dd = h * dprof * win;
        dz_ds = h * prof * dwin;
        gx = gx + dz_ds * ct - dz_dd * st;
        gy = gy + dz_ds * st + dz_dd * ct;
    }
    out[0] = z; out[1] = gx; out[2] = gy;
}

#endif
