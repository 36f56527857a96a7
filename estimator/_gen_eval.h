/* One generated function of _rollout_gen.h (estimator/codegen.py) on scalars: in[0..n_in),
 * out[0..n_out); shared by estimator/_rollout.c and controllers/_profile.c. Include after
 * _rollout_gen.h. */
#ifndef RGEST_GEN_EVAL_H
#define RGEST_GEN_EVAL_H

typedef int (*gen_fn)(const casadi_real **, casadi_real **, casadi_int *, casadi_real *, int);

static void eval(gen_fn f, const double *in, int n_in, double *out, int n_out)
{
    const casadi_real *arg[RGEST_SZ_ARG];
    casadi_real *res[RGEST_SZ_RES];
    casadi_int iw[RGEST_SZ_IW];
    casadi_real w[RGEST_SZ_W];
    int i;
    for (i = 0; i < RGEST_SZ_ARG; i++) arg[i] = i < n_in ? &in[i] : 0;
    for (i = 0; i < RGEST_SZ_RES; i++) res[i] = i < n_out ? &out[i] : 0;
    f(arg, res, iw, w, 0);
}

#endif
