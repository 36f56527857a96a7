/* The steered speed profile in C: controllers.speed_profile.steered_admissible_speeds (the
 * MPC's speed profile and the policy's speed shield, every control step), on the steady turn
 * that estimator/codegen.py generates from estimator/models.py (rgest_ltr of
 * estimator/_rollout_gen.h with beta = beta_d = 0 and r = u kappa:
 * estimator.models.steady_turn_ltr_la). The numpy function stays the reference:
 * tests/test_profile_c.py checks that both give the same speeds.
 *
 * steered_speeds(u_grid, kappa, alpha, out, v_max, target, steer0, step_m, wheelbase,
 *                steer_max, rate, bias, rough, softening, counter_steer, l_min, k_la,
 *                bend_curvature, reached_rad, H, m, k_r, b_r, I_x, I_y, I_z, T_l, T_r)
 *   u_grid: the scan's speeds [m/s] (float64, contiguous, n_grid >= 2, u_grid[0] = 0)
 *   kappa, alpha: the path's curvature [1/m] and bank [rad] at each point (float64, n)
 *   out: float64 (n), written: the admissible speed [m/s] at each point
 *
 * Each step mirrors the numpy one (same operations, same order), evaluating only the margins
 * the numpy result depends on (each point's grid speeds up to the first that breaks the
 * constraint); the trigonometry is the C library's, numpy's may differ by an ulp. */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <math.h>
#include <stdlib.h>

#include "_rollout_gen.h"
#include "_gen_eval.h"


typedef struct {
    double target, bias, rough, soft;
    double veh[9]; /* H, m, k_r, b_r, I_x, I_y, I_z, T_l, T_r */
} Margin;

/* = speed_profile.constraint_margin: target - rough u sqrt(u + soft) - |LTR_La(u) + bias| */
static double margin_at(const Margin *c, double u, double kappa, double alpha)
{
    const casadi_real *arg[RGEST_SZ_ARG];
    casadi_real *res[RGEST_SZ_RES];
    casadi_int iw[RGEST_SZ_IW];
    casadi_real w[RGEST_SZ_W];
    double in[14] = {u, u * kappa, 0.0, 0.0, alpha, c->veh[0], c->veh[1], c->veh[2],
                     c->veh[3], c->veh[4], c->veh[5], c->veh[6], c->veh[7], c->veh[8]};
    double out[2];
    int i;
    for (i = 0; i < RGEST_SZ_ARG; i++) arg[i] = i < 14 ? &in[i] : 0;
    for (i = 0; i < RGEST_SZ_RES; i++) res[i] = i < 2 ? &out[i] : 0;
    rgest_ltr(arg, res, iw, w, 0);
    return c->target - c->rough * u * sqrt(u + c->soft) - fabs(out[1] + c->bias);
}

static double clip(double x, double lo, double hi)
{
    /* np.clip = minimum(maximum(x, lo), hi), NaN propagating */
    if (x != x) return x;
    x = x < lo ? lo : x;
    return x > hi ? hi : x;
}

static double sign(double x) { return x > 0.0 ? 1.0 : (x < 0.0 ? -1.0 : (x == 0.0 ? 0.0 : x)); }

/* = speed_profile.reachable_steering: steer[i * n + j] */
static void reachable(const double *u, Py_ssize_t n_grid, const double *demand, Py_ssize_t n,
                      double steer0, double step_m, double rate, double *steer)
{
    Py_ssize_t i, j;
    for (i = 0; i < n_grid; i++) {
        double reach = u[i] > 0.0 ? rate * step_m / (u[i] > 1e-12 ? u[i] : 1e-12) : INFINITY;
        double d = steer0;
        steer[i * n] = d;
        for (j = 1; j < n; j++) {
            d = d + clip(demand[j] - d, -reach, reach);
            steer[i * n + j] = d;
        }
    }
}

/* the runs of |kappa| >= bend (start, stop exclusive) into runs[2k], runs[2k + 1]: their count */
static Py_ssize_t bend_runs(const double *kappa, Py_ssize_t n, double bend, Py_ssize_t *runs)
{
    Py_ssize_t j, count = 0;
    int in = 0;
    for (j = 0; j <= n; j++) {
        int now = j < n && fabs(kappa[j]) >= bend;
        if (now && !in) runs[2 * count] = j;
        if (!now && in) runs[2 * count++ + 1] = j;
        in = now;
    }
    return count;
}

static double peak_abs(const double *row, Py_ssize_t start, Py_ssize_t stop)
{
    double peak = fabs(row[start]);
    Py_ssize_t j;
    for (j = start + 1; j < stop; j++)
        if (fabs(row[j]) > peak || fabs(row[j]) != fabs(row[j])) peak = fabs(row[j]);
    return peak;
}

typedef struct {
    const double *u, *kappa, *alpha, *steer, *k_c;
    const char *unreached;         /* [run * n_grid + i]: that bend not reached at u_i */
    const Py_ssize_t *run_of;      /* the bend (run) of each point, -1: none */
    Py_ssize_t n_grid, n;
    double k_path0, wheelbase, step_m, rate, reached, share, l_min, k_la;
} Profile;

static double nan_max(double a, double b) { return (a != a || b != b) ? NAN : (a > b ? a : b); }
static double nan_min(double a, double b) { return (a != a || b != b) ? NAN : (a < b ? a : b); }

/* = the numpy margin matrix at (u_i, point j): the path's steady turn (point 0: the sharper
 * of it and the steering now), np.maximum'd with the reached curvature's where the bend is
 * not reached (unreached_bends), np.minimum'd with the counter-steer's where it acts
 * (exit_counter_curvature) */
static double margin_full(const Profile *q, const Margin *c, Py_ssize_t i, Py_ssize_t j)
{
    double u = q->u[i], alpha = q->alpha[j];
    double mg = margin_at(c, u, j == 0 ? q->k_path0 : q->kappa[j], alpha);
    Py_ssize_t b = q->run_of[j];
    if (b >= 0 && q->unreached[b * q->n_grid + i]) {
        double k_drv = j == 0 ? q->k_path0 : tan(q->steer[i * q->n + j]) / q->wheelbase;
        mg = nan_max(mg, margin_at(c, u, k_drv, alpha));
    }
    if (q->k_c) {
        double kc = q->k_c[i * q->n + j];
        if (kc != 0.0) mg = nan_min(mg, margin_at(c, u, kc, alpha));
    }
    return mg;
}

/* the bends: run_of[j] for each point, and unreached[b * n_grid + i]; their count */
static Py_ssize_t mark_bends(Profile *q, const double *demand, double bend, Py_ssize_t *runs,
                             Py_ssize_t *run_of, char *unreached)
{
    Py_ssize_t n_runs = bend_runs(q->kappa, q->n, bend, runs), b, i, j;
    for (j = 0; j < q->n; j++) run_of[j] = -1;
    for (b = 0; b < n_runs; b++) {
        Py_ssize_t start = runs[2 * b], stop = runs[2 * b + 1];
        double need = peak_abs(demand, start, stop) - q->reached;
        for (j = start; j < stop; j++) run_of[j] = b;
        for (i = 0; i < q->n_grid; i++)
            unreached[b * q->n_grid + i] = peak_abs(q->steer + i * q->n, start, stop) < need;
    }
    return n_runs;
}

/* = exit_counter_curvature into k_c (zeroed, n_grid x n) */
static void counter_curvature(const Profile *q, const Py_ssize_t *runs, Py_ssize_t n_runs,
                              double *k_c)
{
    Py_ssize_t b, i, j, n = q->n;
    for (b = 0; b < n_runs; b++) {
        Py_ssize_t start = runs[2 * b], stop = runs[2 * b + 1], arg = start;
        if (stop >= n) continue;                       /* its end beyond the profile */
        for (j = start + 1; j < stop; j++)
            if (fabs(q->kappa[j]) > fabs(q->kappa[arg])) arg = j;
        double s = sign(q->kappa[arg]);
        for (i = 0; i < q->n_grid; i++) {
            double u = q->u[i], peak = peak_abs(q->steer + i * n, start, stop);
            double look = q->k_la * u;
            double reach_m = (q->l_min > look ? q->l_min : look) + u * peak / q->rate;
            double end = (double)stop + ceil(reach_m / q->step_m);
            double kc = -s * q->share * tan(peak) / q->wheelbase;
            for (j = stop; j < n && (double)j < end; j++)
                if (fabs(kc) > fabs(k_c[i * n + j])) k_c[i * n + j] = kc;
        }
    }
}

/* per point: the scan upwards to the first grid speed that breaks the constraint (only the
 * margins the numpy function's result depends on are evaluated), then the chord's crossing */
static void speeds_out(const Profile *q, const Margin *c, double v_max, double *out)
{
    Py_ssize_t j, n_grid = q->n_grid;
    for (j = 0; j < q->n; j++) {
        Py_ssize_t last = -1;
        double m_last = 0.0, m_next = 0.0;
        while (last + 1 < n_grid) {
            m_next = margin_full(q, c, last + 1, j);
            if (!(m_next >= 0.0)) break;
            m_last = m_next;
            last++;
        }
        if (last == n_grid - 1) { out[j] = v_max; continue; }
        if (last < 0) { out[j] = 0.0; continue; }
        double drop = m_last - m_next;
        double share = clip(drop > 0.0 ? m_last / drop : 0.0, 0.0, 1.0);
        out[j] = q->u[last] + share * (q->u[last + 1] - q->u[last]);
    }
}

static int get_buffer(PyObject *obj, Py_buffer *view, int writable, const char *name)
{
    int flags = PyBUF_C_CONTIGUOUS | PyBUF_FORMAT | (writable ? PyBUF_WRITABLE : 0);
    if (PyObject_GetBuffer(obj, view, flags) < 0) return -1;
    if (view->itemsize != 8 || view->format == NULL || strcmp(view->format, "d") != 0) {
        PyBuffer_Release(view);
        PyErr_Format(PyExc_TypeError, "%s must be a contiguous float64 array", name);
        return -1;
    }
    return 0;
}

static int run(Profile *q, Margin *c, double steer0, double steer_max, double bend,
               double v_max, double *out)
{
    Py_ssize_t j, n = q->n, n_grid = q->n_grid;
    double *demand = malloc((size_t)n * sizeof(double));
    double *steer = malloc((size_t)(n_grid * n) * sizeof(double));
    double *k_c = q->share > 0.0 ? calloc((size_t)(n_grid * n), sizeof(double)) : NULL;
    Py_ssize_t *runs = malloc((size_t)(n + 1) * sizeof(Py_ssize_t));
    Py_ssize_t *run_of = malloc((size_t)n * sizeof(Py_ssize_t));
    char *unreached = malloc((size_t)((n / 2 + 1) * n_grid));    /* at most n/2 + 1 runs */
    int rc = -1;
    if (!demand || !steer || !runs || !run_of || !unreached || (q->share > 0.0 && !k_c))
        goto done;
    for (j = 0; j < n; j++)
        demand[j] = clip(atan(q->wheelbase * q->kappa[j]), -steer_max, steer_max);
    reachable(q->u, n_grid, demand, n, steer0, q->step_m, q->rate, steer);
    q->steer = steer;
    double k0 = tan(steer0) / q->wheelbase;     /* Python's max(key=abs): the first on a tie */
    q->k_path0 = fabs(k0) > fabs(q->kappa[0]) ? k0 : q->kappa[0];
    Py_ssize_t n_runs = mark_bends(q, demand, bend, runs, run_of, unreached);
    q->run_of = run_of;
    q->unreached = unreached;
    if (k_c) counter_curvature(q, runs, n_runs, k_c);
    q->k_c = k_c;
    speeds_out(q, c, v_max, out);
    rc = 0;
done:
    free(demand);
    free(steer);
    free(k_c);
    free(runs);
    free(run_of);
    free(unreached);
    if (rc < 0) PyErr_NoMemory();
    return rc;
}

static PyObject *steered_speeds(PyObject *self, PyObject *args)
{
    PyObject *o_u, *o_kappa, *o_alpha, *o_out;
    Py_buffer b_u, b_kappa, b_alpha, b_out;
    Profile q = {0};
    Margin c;
    double v_max, steer0, steer_max, bend;
    if (!PyArg_ParseTuple(args, "OOOOdddddddddddddddddddddddd", &o_u, &o_kappa, &o_alpha,
                          &o_out, &v_max, &c.target, &steer0, &q.step_m, &q.wheelbase,
                          &steer_max, &q.rate, &c.bias, &c.rough, &c.soft, &q.share, &q.l_min,
                          &q.k_la, &bend, &q.reached, &c.veh[0], &c.veh[1], &c.veh[2],
                          &c.veh[3], &c.veh[4], &c.veh[5], &c.veh[6], &c.veh[7], &c.veh[8]))
        return NULL;
    if (get_buffer(o_u, &b_u, 0, "u_grid") < 0) return NULL;
    if (get_buffer(o_kappa, &b_kappa, 0, "kappa") < 0) goto e1;
    if (get_buffer(o_alpha, &b_alpha, 0, "alpha") < 0) goto e2;
    if (get_buffer(o_out, &b_out, 1, "out") < 0) goto e3;
    q.n_grid = b_u.len / 8;
    q.n = b_kappa.len / 8;
    if (q.n_grid < 2 || q.n < 1 || b_alpha.len != b_kappa.len || b_out.len != b_kappa.len) {
        PyErr_SetString(PyExc_ValueError, "steered_speeds: u_grid needs >= 2 speeds, kappa >= 1 "
                        "point, and alpha and out the length of kappa");
        goto e4;
    }
    q.u = b_u.buf;
    q.kappa = b_kappa.buf;
    q.alpha = b_alpha.buf;
    int rc = run(&q, &c, steer0, steer_max, bend, v_max, b_out.buf);
    PyBuffer_Release(&b_out);
    PyBuffer_Release(&b_alpha);
    PyBuffer_Release(&b_kappa);
    PyBuffer_Release(&b_u);
    if (rc < 0) return NULL;
    Py_RETURN_NONE;
e4:
    PyBuffer_Release(&b_out);
e3:
    PyBuffer_Release(&b_alpha);
e2:
    PyBuffer_Release(&b_kappa);
e1:
    PyBuffer_Release(&b_u);
    return NULL;
}


/* ---- the driver's line (controllers.driver_line.line_error_m, decision 84) ------------
 * line_error(xy, s, idx, x, y, psi, r, u, n_max, n_sub, h, rate, scored_m, end_m, window_m,
 *            l_min, k_la, wheelbase, steer_max, C_f, C_r, m, L_f, L_r, I_z, bank_r, bank_p,
 *            yaw_now, mu[, trace]) -> the line's largest |lateral error| [m]; with ``trace`` (a
 *            writable float64 buffer of n_max x 3, or None) also the control steps' (arc
 *            length [m], yaw rate [rad/s], heading [rad]) written into it: (worst, rows)
 *   xy: the route's samples (float64, n x 2), s: their arc lengths (float64, n)
 * The Python loop's steps in its order: PurePursuitDriver.steer and .path_errors on
 * Path.nearest / Path.point_at (np.interp's formula), the generated bank_after_yaw and
 * yaw_model (rgest_bank, rgest_yaw). */
typedef struct {
    const double *xy, *s;
    Py_ssize_t n;
} Route;

/* np.searchsorted(s, v, side="right"): the first index with s[i] > v */
static Py_ssize_t search_right(const Route *q, double v)
{
    Py_ssize_t lo = 0, hi = q->n;
    while (lo < hi) {
        Py_ssize_t mid = lo + (hi - lo) / 2;
        if (q->s[mid] <= v) lo = mid + 1; else hi = mid;
    }
    return lo;
}

/* np.interp(v, s, xy[:, col]) for s[0] <= v */
static double interp(const Route *q, double v, int col)
{
    Py_ssize_t n = q->n, j;
    if (v >= q->s[n - 1]) return q->xy[2 * (n - 1) + col];
    if (v <= q->s[0]) return q->xy[col];
    j = search_right(q, v) - 1;
    if (q->s[j] == v) return q->xy[2 * j + col];
    double slope = (q->xy[2 * (j + 1) + col] - q->xy[2 * j + col]) / (q->s[j + 1] - q->s[j]);
    double out = slope * (v - q->s[j]) + q->xy[2 * j + col];
    if (out != out) out = slope * (v - q->s[j + 1]) + q->xy[2 * (j + 1) + col];
    return out;
}

/* Path.point_at */
static void point_at(const Route *q, double v, double *px, double *py)
{
    Py_ssize_t n = q->n;
    double length = q->s[n - 1];
    if (v > length && n > 1) {
        double dx = q->xy[2 * (n - 1)] - q->xy[2 * (n - 2)];
        double dy = q->xy[2 * (n - 1) + 1] - q->xy[2 * (n - 2) + 1];
        double norm = hypot(dx, dy);
        norm = norm > 1e-12 ? norm : 1e-12;          /* max(float(np.hypot(*d)), 1e-12) */
        *px = q->xy[2 * (n - 1)] + (v - length) * dx / norm;
        *py = q->xy[2 * (n - 1) + 1] + (v - length) * dy / norm;
        return;
    }
    v = v > 0.0 ? v : 0.0;
    *px = interp(q, v, 0);
    *py = interp(q, v, 1);
}

/* Path.nearest(x, y, hint, ahead_m=window): the first sample of least distance */
static Py_ssize_t nearest(const Route *q, double x, double y, Py_ssize_t hint, double window)
{
    Py_ssize_t lo = hint - 10 > 0 ? hint - 10 : 0;
    Py_ssize_t hi = search_right(q, q->s[hint] + window) + 1, i, best = lo;
    hi = hi > lo + 1 ? hi : lo + 1;
    hi = hi < q->n ? hi : q->n;
    double d_best = 0.0;
    for (i = lo; i < hi; i++) {
        double d = hypot(q->xy[2 * i] - x, q->xy[2 * i + 1] - y);
        if (i == lo || d < d_best) {
            d_best = d;
            best = i;
        }
    }
    return best;
}

typedef struct {
    double window, l_min, k_la, wheelbase, steer_max;
} Pursuit;

/* PurePursuitDriver.steer: the command [rad]; *s_out the nearest sample's arc length */
static double pursuit(const Route *q, const Pursuit *d, Py_ssize_t *idx, double x, double y,
                      double yaw, double u, double *s_out)
{
    *idx = nearest(q, x, y, *idx, d->window);
    double s = q->s[*idx], tx, ty;
    double ld = d->k_la * fabs(u);
    ld = d->l_min > ld ? d->l_min : ld;               /* max(l_min, k |v|) */
    point_at(q, s + ld, &tx, &ty);
    double alpha = atan2(ty - y, tx - x) - yaw;
    alpha = atan2(sin(alpha), cos(alpha));
    double dist = hypot(tx - x, ty - y);
    double delta = atan2(2.0 * d->wheelbase * sin(alpha), dist > 1e-3 ? dist : 1e-3);
    double lo = delta > -d->steer_max ? delta : -d->steer_max;   /* max(-lim, delta) */
    *s_out = s;
    return d->steer_max < lo ? d->steer_max : lo;                 /* min(lim, ...) */
}

/* PurePursuitDriver.path_errors(...)[0] */
static double lateral_error(const Route *q, Py_ssize_t idx, double x, double y)
{
    Py_ssize_t j = idx + 1 < q->n - 1 ? idx + 1 : q->n - 1;
    Py_ssize_t i0 = j - 1 > 0 ? j - 1 : 0;
    double tx = q->xy[2 * j] - q->xy[2 * i0], ty = q->xy[2 * j + 1] - q->xy[2 * i0 + 1];
    double heading = atan2(ty, tx);
    double dx = x - q->xy[2 * i0], dy = y - q->xy[2 * i0 + 1];
    return -sin(heading) * dx + cos(heading) * dy;
}

static PyObject *line_error(PyObject *self, PyObject *args)
{
    PyObject *o_xy, *o_s;
    Py_buffer b_xy, b_s;
    Py_ssize_t idx, n_max, n_sub, i, k;
    double x, y, psi, r, u, h, rate, scored, end, c_f, c_r, m, L_f, L_r, I_z, bank_r, bank_p;
    double yaw_now, mu, *rec = NULL;
    PyObject *o_trace = Py_None;
    Py_buffer b_trace;
    Py_ssize_t rows = 0;
    Pursuit d;
    if (!PyArg_ParseTuple(args, "OOndddddnnddddddddddddddddddd|O", &o_xy, &o_s, &idx, &x, &y,
                          &psi, &r, &u, &n_max, &n_sub, &h, &rate, &scored, &end, &d.window,
                          &d.l_min, &d.k_la, &d.wheelbase, &d.steer_max, &c_f, &c_r, &m, &L_f,
                          &L_r, &I_z, &bank_r, &bank_p, &yaw_now, &mu, &o_trace))
        return NULL;
    if (o_trace != Py_None) {
        if (get_buffer(o_trace, &b_trace, 1, "trace") < 0) return NULL;
        if (b_trace.len < 3 * 8 * (n_max > 0 ? n_max : 0)) {
            PyBuffer_Release(&b_trace);
            PyErr_SetString(PyExc_ValueError, "line_error: trace must hold n_max x 3 floats");
            return NULL;
        }
        rec = b_trace.buf;
    }
    if (get_buffer(o_xy, &b_xy, 0, "xy") < 0) goto e0;
    if (get_buffer(o_s, &b_s, 0, "s") < 0) {
        PyBuffer_Release(&b_xy);
        goto e0;
    }
    Route q = {b_xy.buf, b_s.buf, b_s.len / 8};
    if (q.n < 2 || b_xy.len != 2 * b_s.len || idx < 0 || idx >= q.n) {
        PyBuffer_Release(&b_s);
        PyBuffer_Release(&b_xy);
        PyErr_SetString(PyExc_ValueError, "line_error: xy must be (n, 2) and s (n,), n >= 2, "
                        "and the start index within them");
        goto e0;
    }
    double beta = 0.0, steer = 0.0, worst = 0.0;
    for (i = 0; i < n_max; i++) {
        double xr = x - L_r * cos(psi), yr = y - L_r * sin(psi), s;
        double cmd = pursuit(&q, &d, &idx, xr, yr, psi, u, &s);
        if (rec != NULL) {
            rec[3 * rows] = s; rec[3 * rows + 1] = r; rec[3 * rows + 2] = psi;
            rows++;
        }
        if (s >= scored) {
            double e = fabs(lateral_error(&q, idx, xr, yr));
            worst = e > worst ? e : worst;
        }
        if (s >= end) break;
        for (k = 0; k < n_sub; k++) {
            double ds = cmd - steer, in_b[3], in_y[12], out_y[2], a_r;
            ds = ds > -rate ? ds : -rate;
            steer += rate < ds ? rate : ds;
            in_b[0] = bank_r; in_b[1] = bank_p; in_b[2] = psi - yaw_now;
            eval(rgest_bank, in_b, 3, &a_r, 1);
            in_y[0] = u; in_y[1] = r; in_y[2] = beta; in_y[3] = steer; in_y[4] = c_f;
            in_y[5] = c_r; in_y[6] = m; in_y[7] = L_f; in_y[8] = L_r; in_y[9] = I_z;
            in_y[10] = a_r; in_y[11] = mu;
            eval(rgest_yaw_sat, in_y, 12, out_y, 2);
            x += u * cos(psi + beta) * h;
            y += u * sin(psi + beta) * h;
            psi += r * h;
            r += out_y[0] * h;
            beta += out_y[1] * h;
        }
    }
    PyBuffer_Release(&b_s);
    PyBuffer_Release(&b_xy);
    if (rec == NULL) return PyFloat_FromDouble(worst);
    PyBuffer_Release(&b_trace);
    return Py_BuildValue("(dn)", worst, rows);
e0:
    if (rec != NULL) PyBuffer_Release(&b_trace);
    return NULL;
}

static PyMethodDef methods[] = {
    {"steered_speeds", steered_speeds, METH_VARARGS,
     "The steered admissible speeds of controllers.speed_profile, into out."},
    {"line_error", line_error, METH_VARARGS,
     "The driver's line's largest lateral error of controllers.driver_line.line_error_m."},
    {NULL, NULL, 0, NULL}};

static struct PyModuleDef module = {PyModuleDef_HEAD_INIT, "_profile",
                                    "The steered speed profile and the driver's line, "
                                    "compiled.", -1, methods};

PyMODINIT_FUNC PyInit__profile(void) { return PyModule_Create(&module); }
