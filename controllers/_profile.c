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

static PyMethodDef methods[] = {
    {"steered_speeds", steered_speeds, METH_VARARGS,
     "The steered admissible speeds of controllers.speed_profile, into out."},
    {NULL, NULL, 0, NULL}};

static struct PyModuleDef module = {PyModuleDef_HEAD_INIT, "_profile",
                                    "The steered speed profile, compiled.", -1, methods};

PyMODINIT_FUNC PyInit__profile(void) { return PyModule_Create(&module); }
