"""``summary.md``: one table per suite (mean ± 95 % CI over the episodes), the accident
suite scenario by scenario, and links to the episode videos."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from .runner import count_total

MIN_CI_N = 3            # no confidence interval over fewer values (t(0.975, 1) = 12.7)
CI_NOTE = ("Ranked by safe completions (the end reached on the path, no event, true |LTR| "
           "within the limit), then by the time vs the driver. ± is the half-width of the "
           "95 % confidence interval of the mean over the episodes (scenarios × seeds; Student t), shown from 3 episodes on. `truncated`: "
           "the scenario's time ran out before the end of the path; `off path`: the machine "
           "was farther from the path than the run's tramline (`--tramline-m`, default 1 m) at "
           "some time; `completion time vs driver`: over the episodes both reached the end of (n).")

_T975 = [12.706, 4.303, 3.182, 2.776, 2.571, 2.447, 2.365, 2.306, 2.262, 2.228, 2.201,
         2.179, 2.160, 2.145, 2.131, 2.120, 2.110, 2.101, 2.093, 2.086, 2.080, 2.074, 2.069,
         2.064, 2.060, 2.056, 2.052, 2.048, 2.045, 2.042]


def mean_ci(values) -> tuple[float, float]:
    """Mean and the half-width of its 95 % confidence interval (Student t, NaNs dropped;
    NaN half-width with fewer than :data:`MIN_CI_N` values)."""
    v = np.asarray([x for x in values if x is not None and not
                    (isinstance(x, float) and math.isnan(x))], dtype=float)
    if len(v) == 0:
        return float("nan"), float("nan")
    if len(v) < MIN_CI_N:
        return float(v.mean()), float("nan")
    t = _T975[len(v) - 2] if len(v) - 1 <= len(_T975) else 1.96
    return float(v.mean()), float(t * v.std(ddof=1) / math.sqrt(len(v)))


def truthy(v) -> bool:
    """A boolean cell from a row (bool) or from episodes.csv (the string "True")."""
    return v is True or (isinstance(v, str) and v.strip().lower() == "true") or \
        (isinstance(v, (int, float)) and not isinstance(v, bool) and v == 1)


def _is_number(v) -> bool:
    try:
        return math.isfinite(float(v))
    except (TypeError, ValueError):
        return False


def _invalid_note(rows: list[dict]) -> str:
    n = count_total(r.get("user_est_invalid", float("nan")) for r in rows)
    return f" ({n} non-finite outputs)" if n else ""


def invalid_user_outputs(rows: list[dict]) -> int:
    """Steps at which the user's estimator returned a non-finite LTR, over all rows."""
    return count_total(r.get("user_est_invalid", float("nan")) for r in rows)


def _off_path(r: dict) -> bool:
    """Not on the path (the worker decided it with the run's tramline)."""
    v = r.get("on_path")
    return v is False or (isinstance(v, str) and v.strip().lower() == "false")


def _fmt_ci(m: float, h: float, fmt: str = "{:.2f}") -> str:
    if math.isnan(m):
        return "–"
    return fmt.format(m) + ("" if math.isnan(h) else " ± " + fmt.format(h))


HEADER = ("| controller | safe completions | episodes | errors | tip-ups | rollovers | boom strikes "
          "| left field "
          "| max abs LTR_La "
          "| max abs LTR_Lo | time above limit s | reached end | truncated | off path | "
          "completion time vs driver (n) | time vs oracle (n) | path RMS m | min boom clearance m "
          "| mean speed m/s | estimator RMSE La | step ms p95 | fallbacks |")


def _time_ratios(ok: list[dict], base: dict) -> list[float]:
    """Completion time over the reference's, over the episodes both reached the end of."""
    return [float(r["completion_time_s"]) / float(base[(r["scenario"], r["seed"])]["completion_time_s"])
            for r in ok if (r["scenario"], r["seed"]) in base
            and truthy(r["reached_end"]) and truthy(base[(r["scenario"], r["seed"])]["reached_end"])]


def _controller_line(c: str, rs: list[dict], base: dict, oracle: dict, user: bool) -> str:
    ok = [r for r in rs if not r["error"]]
    ratio = _time_ratios(ok, base)
    vs_oracle = _time_ratios(ok, oracle)

    def mc(key, fmt="{:.2f}"):
        return _fmt_ci(*mean_ci([float(r[key]) if _is_number(r[key]) else float("nan")
                                 for r in ok]), fmt)

    def n(key):
        return sum(truthy(r.get(key)) for r in ok)
    rm, rh = mean_ci(ratio)
    om, oh = mean_ci(vs_oracle)
    return (f"| {c} | {n('safe_completion')}/{len(rs)} | {len(rs)} | {len(rs) - len(ok)} | "
            f"{n('tip_up')} | {n('rollover')} | "
            f"{n('boom_strike')} | {n('left_field')} | {mc('max_abs_ltr_la_true')} | "
            f"{mc('max_abs_ltr_lo_true')} | "
            f"{mc('time_above_limit_s')} | {n('reached_end')}/{len(ok)} | {n('truncated')} | "
            f"{sum(_off_path(r) for r in ok)} | {_fmt_ci(rm, rh, '{:.3f}')} ({len(ratio)}) | "
            + (f"{_fmt_ci(om, oh, '{:.3f}')} ({len(vs_oracle)})" if oracle else "–") + " | "
            f"{mc('path_rms_m')} | {mc('min_boom_clearance_m')} | {mc('mean_speed_mps')} | "
            f"{mc('est_rmse_la', '{:.3f}')} | {mc('step_ms_p95')} | "
            f"{count_total(r['fallbacks'] for r in ok)} |"
            + (f" {mc('user_est_rmse_la', '{:.3f}')}{_invalid_note(ok)} |" if user else ""))


def rank_key(rs: list[dict], base: dict) -> tuple:
    """Preventers ranked by safe completions (most first), then time vs the driver."""
    ok = [r for r in rs if not r["error"]]
    m, _ = mean_ci(_time_ratios(ok, base))
    return (-sum(truthy(r.get("safe_completion")) for r in ok), m if not math.isnan(m) else math.inf)


def _oracle_name(ctls: list[str]) -> str:
    """The reference for ``time vs oracle``: ``oracle`` if it ran, else the first
    ``oracle(...)`` (e.g. ``oracle(completion=true)``)."""
    if "oracle" in ctls:
        return "oracle"
    return next((c for c in ctls if c.startswith("oracle(")), "oracle")


def suite_tables(rows: list[dict]) -> list[str]:
    out = []
    ctls = list(dict.fromkeys(r["controller"] for r in rows))
    user = any(_is_number(r.get("user_est_invalid")) for r in rows)
    for suite in dict.fromkeys(r["suite"] for r in rows):
        def ref(name):
            return {(r["scenario"], r["seed"]): r for r in rows
                    if r["suite"] == suite and r["controller"] == name and not r["error"]}
        base, oracle = ref("driver"), ref(_oracle_name(ctls))
        of = {c: [r for r in rows if r["suite"] == suite and r["controller"] == c] for c in ctls}
        ncol = HEADER.count("|") - 1 + (1 if user else 0)
        out += [f"### {suite}", "", HEADER + (" your estimator RMSE La |" if user else ""),
                "|" + "---|" * ncol]
        out += [_controller_line(c, of[c], base, oracle, user)
                for c in sorted(ctls, key=lambda c: rank_key(of[c], base))]
        out.append("")
    return out


def accident_cell(r: dict | None) -> str:
    """One episode of the accident table: event, worst true |LTR|, and how it ended."""
    if r is None:
        return "–"
    if r["error"]:
        return "error"
    worst = max(float(r["max_abs_ltr_la_true"]), float(r["max_abs_ltr_lo_true"]))
    ev = ("**rollover**" if truthy(r["rollover"]) else "**tip-up**" if truthy(r["tip_up"])
          else "**left field**" if truthy(r.get("left_field")) else "safe")
    flags = [f for f, on in (("boom strike", truthy(r.get("boom_strike"))),
                             ("truncated", truthy(r.get("truncated"))),
                             (f"off path {float(r['max_path_error_m']):.1f} m", _off_path(r)))
             if on]
    if (str(r.get("controller", "")).partition("(")[0] == "oracle"
            and str(r.get("oracle_feasible", "")) != ""):
        cap = r.get("oracle_cap_mps")
        flags.append("no safe cap" if not truthy(r["oracle_feasible"]) else
                     f"cap {float(cap) * 3.6:.1f} km/h" if _is_number(cap) else "uncapped")
    return f"{ev}, {worst:.2f}" + "".join(f", {f}" for f in flags)


def accident_table(rows: list[dict]) -> list[str]:
    """The accident suite scenario by scenario (first seed), one column per controller."""
    acc = [r for r in rows if r["suite"] == "accident"]
    if not acc:
        return []
    ctls = list(dict.fromkeys(r["controller"] for r in acc))
    lines = ["| accident scenario | " + " | ".join(ctls) + " |", "|---|" + "---|" * len(ctls)]
    for sc in dict.fromkeys(r["scenario"] for r in acc):
        cells = []
        for c in ctls:
            rs = sorted((r for r in acc if r["scenario"] == sc and r["controller"] == c),
                        key=lambda r: int(r["seed"]))
            cells.append(accident_cell(rs[0] if rs else None))
        lines.append(f"| `{sc}` | " + " | ".join(cells) + " |")
    return lines


def summarise(rows: list[dict], videos: list[Path] | tuple = ()) -> str:
    """Markdown: one table per suite, one line per controller (mean ± 95 % CI), the
    accident suite scenario by scenario, the errors and the videos (relative links)."""
    out = suite_tables(rows) + [CI_NOTE, ""]
    acc = accident_table(rows)
    if acc:
        out += ["### accident suite, scenario by scenario", "",
                "Event, the worst true max(|LTR_La|, |LTR_Lo|), and how the episode ended "
                "(first seed).", ""] + acc + [""]
    errs = [r for r in rows if r["error"]]
    if errs:
        out += ["### errors", ""] + [f"- {r['controller']} / {r['scenario']} / seed {r['seed']}: "
                                     f"{r['error']}" for r in errs] + [""]
    if videos:
        out += ["### videos", ""] + [f"- [{Path(v).stem}](videos/{Path(v).name})"
                                     for v in videos] + [""]
    return "\n".join(out)
