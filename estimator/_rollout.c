/* The estimator's prediction rollout in C: the loop of
 * estimator.prediction.PredictionMixin._rollout for the "corrected" variant (quasi-static
 * roll), on the model steps that estimator/codegen.py generates from estimator/models.py
 * (_rollout_gen.h). The Python loop stays the reference: tests/test_rollout_c.py checks
 * that both give the same numbers, bit for bit.
 *
 * rollout(schedule, r, beta, alpha_r, alpha_p, worst, lo, limit, step_s, turn_bank,
 *         C_f, C_r, m, L_f, L_r, I_x, I_y, I_z, H, k_r, b_r, T_l, T_r)
 *   schedule: a sequence of (speed [m/s], steering [rad]) per prediction step
 *   returns (max |LTR| over the horizon, time to the limit [s], inf if not reached)
 *
 * Built with floating-point contraction off (no FMA), so that every operation rounds as
 * Python's does. */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <math.h>

#include "_rollout_gen.h"
#include "_gen_eval.h"

/* = PredictionMixin._prediction_substeps for the corrected variant: explicit Euler on the
 * yaw model with h |lambda| <= 0.5 */
static int substeps(double m, double L_f, double L_r, double I_z, double u, double C_f,
                    double C_r, double step_s, long *sub)
{
    double lam = (C_f + C_r) / (m * u) + (C_f * pow(L_f, 2.0) + C_r * pow(L_r, 2.0)) / (u * I_z);
    double c = ceil(step_s * lam / 0.5);
    if (!isfinite(c) || c > 1e7) {
        PyErr_SetString(PyExc_ValueError, "prediction sub-steps: the yaw model's eigenvalue "
                        "bound is not finite");
        return -1;
    }
    *sub = c < 1.0 ? 1 : (long)c;
    return 0;
}

static double clip_ltr(double v)
{
    if (v != v) return 0.0;
    return v > 1.0 ? 1.0 : (v < -1.0 ? -1.0 : v);
}

static PyObject *rollout(PyObject *self, PyObject *args)
{
    PyObject *schedule, *seq;
    double r, beta, alpha_r, alpha_p, worst, lo, limit, step_s;
    int turn_bank;
    double C_f, C_r, m, L_f, L_r, I_x, I_y, I_z, H, k_r, b_r, T_l, T_r;
    if (!PyArg_ParseTuple(args, "Oddddddddpddddddddddddd", &schedule, &r, &beta, &alpha_r,
                          &alpha_p, &worst, &lo, &limit, &step_s, &turn_bank, &C_f, &C_r, &m,
                          &L_f, &L_r, &I_x, &I_y, &I_z, &H, &k_r, &b_r, &T_l, &T_r))
        return NULL;
    seq = PySequence_Fast(schedule, "schedule must be a sequence of (speed, steering)");
    if (!seq) return NULL;
    Py_ssize_t n = PySequence_Fast_GET_SIZE(seq), i;
    double prev_t = 0.0, prev_v = worst, t_hit = INFINITY;
    double yaw = 0.0, a_r = alpha_r, last_u = 0.0, h = step_s, beta_d = 0.0;
    long sub = 1, k;
    int have_u = 0;
    for (i = 0; i < n; i++) {
        double u, delta;
        PyObject *item = PySequence_Fast_GET_ITEM(seq, i);
        if (!PyArg_ParseTuple(item, "dd", &u, &delta)) {
            Py_DECREF(seq);
            return NULL;
        }
        if (!have_u || u != last_u) {          /* the stable sub-step depends on the speed */
            if (substeps(m, L_f, L_r, I_z, u, C_f, C_r, step_s, &sub) < 0) {
                Py_DECREF(seq);
                return NULL;
            }
            h = step_s / (double)sub;
            last_u = u;
            have_u = 1;
        }
        for (k = 0; k < sub; k++) {
            double in[11] = {u, r, beta, delta, C_f, C_r, m, L_f, L_r, I_z, a_r}, out[2];
            eval(rgest_yaw, in, 11, out, 2);
            beta_d = out[1];
            yaw += h * r;
            r += h * out[0];
            beta += h * beta_d;
        }
        if (turn_bank) {
            double in[3] = {alpha_r, alpha_p, yaw};
            eval(rgest_bank, in, 3, &a_r, 1);
        }
        double lin[14] = {u, r, beta, beta_d, a_r, H, m, k_r, b_r, I_x, I_y, I_z, T_l, T_r};
        double lout[2];
        eval(rgest_ltr, lin, 14, lout, 2);
        if (!(fabs(lout[0]) < 1.5 && isfinite(r) && isfinite(beta)))
            break;                              /* the model left its domain: stop */
        double v = fabs(clip_ltr(lout[1]));
        if (lo > v) v = lo;
        if (v >= limit && t_hit == INFINITY) {
            double d = v - prev_v;
            double f = (limit - prev_v) / (1e-9 > d ? 1e-9 : d);
            t_hit = prev_t + f * step_s;
        }
        if (v > worst) worst = v;
        prev_t = (double)(i + 1) * step_s;
        prev_v = v;
    }
    Py_DECREF(seq);
    return Py_BuildValue("dd", worst, t_hit);
}

/* = ObserverMixin._observer's loop of explicit Euler sub-steps (estimator/observer.py):
 * observer(u, delta, r_meas, alpha_r, h, n_sub, corrected, s_meas, beta_ins, load_split,
 *          K, K_beta, G, R, tau_f, s_min, c_lo, c_hi, m, L_f, L_r, I_z,
 *          r_hat, beta, beta_d, F, C) -> (r_hat, beta, beta_d, F, C)
 * on the generated yaw model, mirrored operation for operation. */
static PyObject *observer(PyObject *self, PyObject *args)
{
    double u, delta, r_meas, a_r, h, s_meas, beta_ins, K, K_beta, G, R, tau_f, s_min;
    double c_lo, c_hi, m, L_f, L_r, I_z, r_hat, beta, beta_d, F, C;
    long n_sub, i;
    int corrected, load_split;
    (void)self;
    if (!PyArg_ParseTuple(args, "dddddlpddpddddddddddddddddd", &u, &delta, &r_meas, &a_r,
                          &h, &n_sub, &corrected, &s_meas, &beta_ins, &load_split, &K,
                          &K_beta, &G, &R, &tau_f, &s_min, &c_lo, &c_hi, &m, &L_f, &L_r,
                          &I_z, &r_hat, &beta, &beta_d, &F, &C))
        return NULL;
    for (i = 0; i < n_sub; i++) {
        double eps = r_hat - r_meas, C_f = C, C_r = C, s, beta_d_obs, out[2];
        if (load_split) {                              /* models.axle_stiffness "load" */
            double L = L_f + L_r;
            C_f = 2.0 * C * L_r / L;
            C_r = 2.0 * C * L_f / L;
        }
        {
            double in[11] = {u, r_hat, beta, delta, C_f, C_r, m, L_f, L_r, I_z, a_r};
            eval(rgest_yaw, in, 11, out, 2);
        }
        if (corrected) {
            s = s_meas;
            beta_d_obs = out[1] + K_beta * (beta - beta_ins);
        } else {
            s = delta - 2.0 * beta + (L_r - L_f) * r_hat / u;     /* models.slip_sum */
            beta_d_obs = out[1];
            if (fabs(s) >= s_min) {
                double b = out[0] / C / s;
                F = F + h * G * b * eps / (b * b + 1e-14);
            } else {
                F = C * s;
            }
        }
        if (fabs(s) >= s_min) {
            C = C + h * R * s * (F - C * s) / (s * s);
            C = c_lo > C ? c_lo : C;                             /* min(max(C, lo), hi) */
            C = c_hi < C ? c_hi : C;
        }
        r_hat = r_hat + h * (out[0] + K * eps);
        beta = beta + h * beta_d_obs;
        beta_d = beta_d + h / (tau_f + h) * (out[1] - beta_d);
    }
    return Py_BuildValue("ddddd", r_hat, beta, beta_d, F, C);
}

static PyMethodDef methods[] = {
    {"rollout", rollout, METH_VARARGS,
     "The corrected variant's prediction rollout: (max |LTR|, time to the limit)."},
    {"observer", observer, METH_VARARGS,
     "The yaw observer's sub-steps: (r_hat, beta, beta_d, F, C)."},
    {NULL, NULL, 0, NULL}};

static struct PyModuleDef module = {PyModuleDef_HEAD_INIT, "_rollout",
                                    "The estimator's prediction rollout, compiled.", -1,
                                    methods};

PyMODINIT_FUNC PyInit__rollout(void) { return PyModule_Create(&module); }
