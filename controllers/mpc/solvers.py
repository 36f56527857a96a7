"""The MPC's solvers: which ipopt linear solvers load here, and the construction of the
warm- and cold-start CasADi solvers of the NLP (ipopt, fatrop, sqpmethod)."""

from __future__ import annotations

import casadi as ca

from rollover_gym.params import ParameterError
from rollover_gym.sim.quiet import quiet_c_output

SOLVERS = ("ipopt", "fatrop", "sqp")
QPSOLS = ("osqp", "qpoases", "qrqp")      # the QP solver of the SQP variant
HSL_SOLVERS = ("ma27", "ma57", "ma77", "ma86", "ma97")   # ipopt loads them from libhsl
LINEAR_SOLVERS = ("mumps",) + HSL_SOLVERS


def hsl_available(ipopt_options: dict | None = None) -> bool:
    """Whether ipopt can load the HSL library: the ``ipopt.hsllib`` path given, or a
    ``libhsl`` / ``libcoinhsl`` on the loader's path. Without it ipopt crashes the process
    (a segmentation fault inside the solve, measured with ``ma97``), so it is checked first."""
    import ctypes.util
    from pathlib import Path
    lib = (ipopt_options or {}).get("ipopt.hsllib")
    if lib:
        return Path(str(lib)).is_file()
    return any(ctypes.util.find_library(n) for n in ("hsl", "coinhsl"))


def check_linear_solver(ipopt_options: dict | None) -> None:
    """``ipopt.linear_solver`` must be one ipopt can load here (MUMPS ships with CasADi)."""
    name = (ipopt_options or {}).get("ipopt.linear_solver")
    if name is None:
        return
    if name not in LINEAR_SOLVERS:
        raise ParameterError(f"ipopt.linear_solver = {name!r} is unknown; allowed: "
                             f"{list(LINEAR_SOLVERS)}")
    if name in HSL_SOLVERS and not hsl_available(ipopt_options):
        raise ParameterError(f"ipopt.linear_solver = {name!r} needs the HSL library (libhsl /"
                             " libcoinhsl on the library path, or ipopt.hsllib), which is not "
                             "installed here; allowed here: ['mumps']")


# fatrop (warm instance): a warm start lies near the optimum, so a small barrier parameter
# and no push away from the bounds (the slack sits at 0); 9 iterations median instead of
# 14 with fatrop's defaults, which the cold instance keeps (robust from a poor guess)
FATROP_WARM = {"mu_init": 1e-4, "bound_push": 1e-6, "bound_frac": 1e-6}


def check_solver_choice(solver, qpsol, ipopt_options, compiled) -> None:
    """The solver, its QP solver and the compile flag are ones this MPC knows; ipopt
    options only with ipopt; ``compiled`` needs a C compiler."""
    if solver not in SOLVERS:
        raise ParameterError(f"mpc.solver = {solver!r} is unknown; allowed: {list(SOLVERS)}")
    if qpsol not in QPSOLS:
        raise ParameterError(f"mpc.qpsol = {qpsol!r} is unknown; allowed: {list(QPSOLS)}")
    if ipopt_options and solver != "ipopt":
        raise ParameterError(f"mpc.ipopt_options apply to solver='ipopt' only (solver is "
                             f"{solver!r})")
    if not isinstance(compiled, bool):
        raise ParameterError(f"mpc.compiled = {compiled!r} must be True or False")
    if compiled:
        from .compiled import compiler
        compiler()


def make_solvers(model, solver: str, qpsol: str, max_iter: int,
                 ipopt_options: dict | None = None, compiled: bool = False):
    """(warm, cold) CasADi solvers of ``model.nlp``, their output silenced: ipopt or fatrop
    (the warm instance starts with a small barrier parameter) or sqpmethod (one instance).
    fatrop takes the stage-wise model's structure (``model.structure``). ``compiled``: the
    NLP's functions from a cached C library (:mod:`.compiled`)."""
    build = _BUILDERS[solver]
    warm, cold = build(model, model.nlp, qpsol, max_iter, dict(ipopt_options or {}))
    if compiled:
        from .compiled import compiled_library
        lib, _ = compiled_library(warm)
        warm, cold = build(model, str(lib), qpsol, max_iter, dict(ipopt_options or {}))
    return warm, cold


def _ipopt(model, nlp, qpsol, max_iter, ipopt_options):
    base = {"ipopt.print_level": 0, "print_time": 0, "ipopt.max_iter": max_iter,
            "ipopt.sb": "yes", "ipopt.tol": 1e-5}
    # warm-started solves start near the optimum: a small barrier parameter (1e-5:
    # 5-7 iterations instead of 10); a cold start (first solve, after a fallback)
    # uses ipopt's default 0.1, robust from a poor initial guess
    warm = ca.nlpsol("mpc", "ipopt", nlp, {
        **base, "ipopt.warm_start_init_point": "yes", "ipopt.mu_init": 1e-5, **ipopt_options})
    cold = ca.nlpsol("mpc_cold", "ipopt", nlp, {**base, **ipopt_options})
    return warm, cold


def _fatrop(model, nlp, qpsol, max_iter, ipopt_options):
    st = model.structure
    base = {"structure_detection": "manual", "nx": st["nx"], "nu": st["nu"],
            "ng": st["ng"], "N": st["N"], "equality": model.equality, "print_time": 0}
    fat = {"print_level": 0, "max_iter": max_iter, "tol": 1e-5}
    warm = ca.nlpsol("mpc", "fatrop", nlp, {**base, "fatrop": {**fat, **FATROP_WARM}})
    cold = ca.nlpsol("mpc_cold", "fatrop", nlp, {**base, "fatrop": fat})
    return warm, cold


def _sqp(model, nlp, qpsol, max_iter, ipopt_options):
    qp_opts = {"error_on_fail": False}
    if qpsol == "qrqp":
        qp_opts.update(print_iter=False, print_header=False)
    elif qpsol == "qpoases":
        qp_opts.update(printLevel="none")
    elif qpsol == "osqp":
        qp_opts.update(osqp={"verbose": False})
    opts = {"qpsol": qpsol, "max_iter": max_iter, "print_header": False,
            "print_iteration": False, "print_status": False, "print_time": 0,
            "error_on_fail": False, "qpsol_options": qp_opts}
    # qpOASES prints its licence banner to stdout when its QP solvers are set up (at
    # construction, twice, whatever its printLevel): silenced at the file descriptor
    with quiet_c_output():
        solver = ca.nlpsol("mpc", "sqpmethod", nlp, opts)
    return solver, solver


_BUILDERS = {"ipopt": _ipopt, "fatrop": _fatrop, "sqp": _sqp}
