"""MPC time per step (solve included) over the accident suite at the default horizon
(3 s, N = 20 x 0.15 s): p50 / p95 / max, solver iterations, fallbacks, the steps over the
20 Hz budget of 50 ms, and the closed loop's safety (tip-ups, true max |LTR|). Several
solver variants run side by side, scenario by scenario in turn, so that their ratios come
from the same minutes of this machine's clock.

Run: python perf/bench_mpc.py [--variants ipopt,fatrop,fatrop+compiled] [--scenarios a,b]

A variant is a solver name (``ipopt``, ``fatrop``, ``sqp``: one real-time iteration) with
``+compiled`` for the NLP's functions compiled to C (built once per machine into the cache
before any episode is timed; the build time is printed), ``+numpy-profile`` for the speed
profile's numpy reference instead of its C extension, or an MPC spec as the bench takes
it, ``mpc(pin_max_iter=100)`` (``--variants`` splits at the commas outside parentheses)."""

from __future__ import annotations

import platform
import time

import gymnasium as gym
import numpy as np

import rollover_gym  # noqa: F401
from controllers import MPCController, run_episode, speed_profile
from rollover_gym.scenarios import list_scenarios


FLAGS = ("compiled", "numpy-profile")


def variant_options(variant: str) -> dict:
    """The MPC's options of a variant; ``_numpy_profile`` (flag ``+numpy-profile``): the
    speed profile by its numpy reference instead of the C extension (the same speeds)."""
    if variant.startswith("mpc("):          # a controller spec: mpc(pin_max_iter=100,...)
        from controllers.registry import parse_mpc_spec
        return parse_mpc_spec(variant)[1]
    solver, *flags = variant.split("+")
    unknown = [f for f in flags if f not in FLAGS]
    if unknown:
        raise SystemExit(f"unknown variant flag {unknown[0]!r} in {variant!r}; allowed: "
                         + ", ".join("+" + f for f in FLAGS))
    kw = {"solver": solver, "compiled": "compiled" in flags}
    if "numpy-profile" in flags:
        kw["_numpy_profile"] = True
    if solver == "sqp":
        kw["max_iter"] = 1
    return kw


def run_variant(name: str, kw: dict, rows: dict) -> None:
    kw = dict(kw)
    speed_profile.COMPILED_PROFILE = not kw.pop("_numpy_profile", False)
    env = gym.make(rollover_gym.ENV_ID, scenario=name)
    mpc = MPCController(env, **kw)
    per_step = []

    def act(c, obs, info):           # the solver iterations of each control step (all solves)
        n = len(c.solver_iterations)
        a = c.act(obs, info)
        per_step.append(sum(c.solver_iterations[n:]))
        return a
    trace = run_episode(env, mpc, seed=0, act=act)
    env.close()
    rows.setdefault("step_iters", []).extend(per_step)
    st = mpc.stats()
    ltr = max(max(abs(t["ltr_la_true"]), abs(t["ltr_lo_true"])) for t in trace)
    rows.setdefault("ms", []).extend(mpc.step_times_ms)
    rows.setdefault("iters", []).extend(mpc.solver_iterations)
    rows["fallbacks"] = rows.get("fallbacks", 0) + st["fallbacks"]
    rows["tip_ups"] = rows.get("tip_ups", 0) + int(bool(trace[-1]["tip_up"]))
    rows.setdefault("per_scenario", {})[name] = (st["step_ms_p50"], st["step_ms_p95"],
                                                st["step_ms_max"], st["iter_p50"],
                                                st["fallbacks"], ltr)


def main() -> None:
    import argparse
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--variants", default="ipopt,fatrop,fatrop+compiled")
    ap.add_argument("--scenarios", default="", help="comma-separated (default: accident suite)")
    a = ap.parse_args()
    from controllers.registry import split_specs
    variants = split_specs(a.variants)
    options = {v: variant_options(v) for v in variants}
    names = [s for s in a.scenarios.split(",") if s] or list_scenarios("accident")
    probe_env = gym.make(rollover_gym.ENV_ID, scenario="smoke_uturn")
    for v, kw in options.items():         # build (and compile into the cache) untimed
        t0 = time.perf_counter()
        probe = MPCController(probe_env, **{k: x for k, x in kw.items() if k != "_numpy_profile"})
        print(f"# {v}: constructed in {time.perf_counter() - t0:.1f} s")
    print(f"# bench_mpc  {time.strftime('%Y-%m-%d %H:%M')}  {platform.machine()}  python "
          f"{platform.python_version()}  N = {probe.N} x {probe.dt} s, warm start, seed 0")
    rows: dict[str, dict] = {v: {} for v in variants}
    for name in names:
        for v in variants:
            run_variant(name, options[v], rows[v])
    print(f"{'scenario':36s} {'variant':24s} {'p50 ms':>7s} {'p95 ms':>7s} {'max ms':>7s} "
          f"{'iter':>5s} {'fallb':>5s} {'max|LTR|':>8s}")
    for name in names:
        for v in variants:
            p50, p95, mx, it, fb, ltr = rows[v]["per_scenario"][name]
            print(f"{name:36s} {v:24s} {p50:7.2f} {p95:7.2f} {mx:7.1f} {it:5.0f} {fb:5d} "
                  f"{ltr:8.3f}")
    base = np.asarray(rows[variants[0]]["ms"])
    print(f"\n{'all':24s} {'p50 ms':>7s} {'p95 ms':>7s} {'max ms':>7s} {'>50ms':>5s} "
          f"{'iter':>5s} {'it/step p95':>11s} {'fallb':>5s} {'tip-ups':>7s} {'p50 x':>6s} "
          f"{'p95 x':>6s}")
    for v in variants:
        t = np.asarray(rows[v]["ms"])
        print(f"{v:24s} {np.percentile(t, 50):7.2f} {np.percentile(t, 95):7.2f} "
              f"{t.max():7.1f} {(t > 50).sum():5d} {np.median(rows[v]['iters']):5.0f} "
              f"{np.percentile(rows[v]['step_iters'], 95):11.0f} "
              f"{rows[v]['fallbacks']:5d} {rows[v]['tip_ups']:7d} "
              f"{np.percentile(base, 50) / np.percentile(t, 50):6.2f} "
              f"{np.percentile(base, 95) / np.percentile(t, 95):6.2f}")
    first = rows[variants[0]]["per_scenario"]
    for v in variants[1:]:
        d = max(abs(rows[v]["per_scenario"][n][-1] - first[n][-1]) for n in names)
        print(f"# {v}: max |change of the true max |LTR|| against {variants[0]}: {d:.3f}")


if __name__ == "__main__":
    main()
