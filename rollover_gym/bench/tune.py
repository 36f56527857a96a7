"""``rollover-gym tune-mpc``: sweep the MPC's horizon, weights, LTR limit and solver over a
suite; print safety (tip-ups, max |LTR_true|), productivity (completion time vs the
driver) and solve time per configuration.

Each configuration is a controller spec ``mpc(horizon_s=..,margin=..,steer=..,solver=..)``
run through the benchmark's jobs (same episodes, same seeds, any backend).
"""

from __future__ import annotations

import itertools
import math

import numpy as np

from ..envs.config import CostConfig
from .summary import mean_ci
from .runner import count_total, make_jobs, run_jobs


def grid(horizons, margins, steer_weights, solvers) -> list[str]:
    return [f"mpc(horizon_s={h:g},margin={m:g},steer={w:g},solver={s})"
            for h, m, w, s in itertools.product(horizons, margins, steer_weights, solvers)]


def tune(suite="accident", horizons=(2.0, 3.0), margins=(0.1, 0.15), steer_weights=(20.0, 500.0),
         solvers=("ipopt",), seeds=(0,), workers=2, backend="process", quick=False,
         progress=True, ltr_limit=CostConfig().ltr_limit) -> tuple[list[dict], str]:
    specs = grid(horizons, margins, steer_weights, solvers)
    jobs = make_jobs([suite], ["driver"] + specs, seeds, quick=quick)
    rows = run_jobs(jobs, workers, backend, None, progress)
    return rows, table(rows, specs, ltr_limit)


def table(rows: list[dict], specs: list[str], ltr_limit: float) -> str:
    base = {(r["scenario"], r["seed"]): r for r in rows if r["controller"] == "driver"}
    out = ["| MPC configuration | episodes | errors | tip-ups | rollovers | max abs LTR (worst) | "
           f"episodes above {ltr_limit:g} + 0.05 | episode time vs driver | reached end | "
           "step ms p50 / p95 / max | fallbacks |", "|" + "---|" * 11]
    for spec in specs:
        rs = [r for r in rows if r["controller"] == spec]
        ok = [r for r in rs if not r["error"]]
        worst = [max(r["max_abs_ltr_la_true"], r["max_abs_ltr_lo_true"]) for r in ok]
        ratio = [r["episode_time_s"] / base[(r["scenario"], r["seed"])]["episode_time_s"]
                 for r in ok if (r["scenario"], r["seed"]) in base]
        m, h = mean_ci(ratio)
        p50 = np.median([r["step_ms_p50"] for r in ok]) if ok else math.nan
        p95 = max((r["step_ms_p95"] for r in ok), default=math.nan)
        mx = max((r["step_ms_max"] for r in ok), default=math.nan)
        out.append(
            f"| `{spec}` | {len(rs)} | {len(rs) - len(ok)} | {sum(bool(r['tip_up']) for r in ok)} | "
            f"{sum(bool(r['rollover']) for r in ok)} | {max(worst, default=math.nan):.2f} | "
            f"{sum(w > ltr_limit + 0.05 for w in worst)} | {m:.3f}"
            + ("" if math.isnan(h) else f" ± {h:.3f}")
            + f" | {sum(bool(r['reached_end']) for r in ok)}/{len(ok)} | "
            f"{p50:.1f} / {p95:.1f} / {mx:.0f} | {count_total(r['fallbacks'] for r in ok)} |")
    return "\n".join(out)
