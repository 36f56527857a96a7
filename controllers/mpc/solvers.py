"""The MPC's solvers: which ipopt linear solvers load here, and the construction of the
warm- and cold-start CasADi solvers of the NLP."""

from __future__ import annotations

import casadi as ca

from rollover_gym.params import ParameterError
from rollover_gym.sim.quiet import quiet_c_output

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


def make_solvers(nlp: dict, solver: str, qpsol: str, max_iter: int,
                 ipopt_options: dict | None = None):
    """(warm, cold) CasADi solvers of the NLP, their output silenced: ipopt (the warm
    instance starts with a small barrier parameter) or sqpmethod (one instance)."""
    ipopt_options = dict(ipopt_options or {})
    if solver == "ipopt":
        base = {"ipopt.print_level": 0, "print_time": 0, "ipopt.max_iter": max_iter,
                "ipopt.sb": "yes", "ipopt.tol": 1e-5}
        # warm-started solves start near the optimum: a small barrier parameter (1e-5:
        # 5-7 iterations instead of 10); a cold start (first solve, after a fallback)
        # uses ipopt's default 0.1, robust from a poor initial guess
        solver_ = ca.nlpsol("mpc", "ipopt", nlp, {
            **base, "ipopt.warm_start_init_point": "yes", "ipopt.mu_init": 1e-5,
            **ipopt_options})
        solver_cold = ca.nlpsol("mpc_cold", "ipopt", nlp, {**base, **ipopt_options})
    else:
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
            solver_ = ca.nlpsol("mpc", "sqpmethod", nlp, opts)
        solver_cold = solver_
    return solver_, solver_cold
