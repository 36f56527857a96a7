"""Regenerate docs/results.md from the default benchmark.

    python tools/results_doc.py            # runs `rollover-gym bench` (default), then writes
    python tools/results_doc.py --from out/bench     # from an existing output folder
    python tools/results_doc.py --from out/bench --held-out out/heldout
        # + the generalisation gap, from `rollover-gym bench --suite
        #   accident,generated:accident:50:1000 --controllers driver,oracle,... --out out/heldout`
"""

from __future__ import annotations

import argparse
import csv
import json
import shutil
from pathlib import Path


ROOT = Path(__file__).resolve().parents[1]
FIG = ROOT / "docs" / "figures" / "results"


def _rows(out: Path) -> list[dict]:
    with open(out / "episodes.csv") as f:
        return list(csv.DictReader(f))


def _truthy(v) -> bool:
    return str(v) in ("True", "true", "1")


def _worst_ltr(r: dict) -> float:
    return max(float(r["max_abs_ltr_la_true"]), float(r["max_abs_ltr_lo_true"]))


def _suite_counts(rs: list[dict], oracle: dict) -> dict:
    """The numbers of issue 16's done list over one suite's episodes of one controller;
    ``oracle``: the oracle's row per scenario (its safe completions define where a
    preventer should complete)."""
    n = len(rs)
    ref = [r for r in rs if r["scenario"] in oracle
           and _truthy(oracle[r["scenario"]]["safe_completion"])]
    ratios = [float(r["completion_time_s"]) / float(oracle[r["scenario"]]["completion_time_s"])
              for r in rs if r["scenario"] in oracle and _truthy(r["reached_end"])
              and _truthy(oracle[r["scenario"]]["reached_end"])]
    return {"n": n, "tip": sum(_truthy(r["tip_up"]) for r in rs),
            "roll": sum(_truthy(r["rollover"]) for r in rs),
            "strike": sum(_truthy(r["boom_strike"]) for r in rs),
            "le85": sum(_worst_ltr(r) <= 0.85 for r in rs),
            "safe": sum(_truthy(r["safe_completion"]) for r in rs),
            "ref": len(ref), "ref_safe": sum(_truthy(r["safe_completion"]) for r in ref),
            "t_orc": (sum(ratios) / len(ratios), len(ratios)) if ratios else None}


def episodes_and_runs(man: dict) -> str:
    """"N episodes in T s", or for a resumed run folder (its manifest's ``earlier_runs``,
    ``rollover-gym bench --resume``) which runs its rows came from."""
    earlier = man.get("earlier_runs", [])
    if not earlier:
        return f"{man['jobs']} episodes in {man['duration_s']:.0f} s"
    runs = [f"{r['episodes_kept']} kept from the run of {r['date']} at {str(r['commit'])[:7]} "
            f"({r['duration_s']:.0f} s)" for r in earlier]
    commit = str((man.get("git") or {}).get("commit"))[:7]
    return (f"{man['jobs']} episodes: {'; then '.join(runs)}; the other "
            f"{man['jobs'] - earlier[-1]['episodes_kept']} run by `rollover-gym bench "
            f"--resume` at {commit} in {man['duration_s']:.0f} s")


def held_out_section(rows: list[dict], man: dict) -> list[str]:
    """The generalisation gap (issue 16.3): every controller on the shipped accident
    suite against the generated held-out accidents, in one run."""
    suites = list(dict.fromkeys(r["suite"] for r in rows))
    ctrls = list(dict.fromkeys(r["controller"] for r in rows))
    oracle = {s: {r["scenario"]: r for r in rows if r["suite"] == s and r["controller"] == "oracle"}
              for s in suites}
    out = ["## Generalisation: the shipped accidents against held-out generated ones", "",
           f"`rollover-gym bench --suite {','.join(suites)} --controllers "
           f"{','.join(ctrls)}` on {man['date']} ({man['machine']['cpus']} CPUs, seeds "
           f"{man['seeds']}, {episodes_and_runs(man)}). The "
           "generated suite's seeds (>= 1000) are never used for training or tuning "
           "(`rollover_gym/scenarios/generate.py`; a draw whose start the machine cannot "
           "stand at is redrawn under its name, docs/scenarios.md). `oracle safe → safe`: "
           "of the scenarios "
           "the oracle completes safely, how many the controller completes safely too; "
           "`time vs oracle`: mean over the episodes both reached the end of.", "",
           "| controller | suite | episodes | tip-ups | rollovers | boom strikes | max \\|LTR\\| "
           "<= 0.85 | safe completions | oracle safe → safe | time vs oracle (n) |",
           "|---|---|---|---|---|---|---|---|---|---|"]
    gap = []
    for c in ctrls:
        per = {}
        for s in suites:
            rs = [r for r in rows if r["controller"] == c and r["suite"] == s]
            if not rs:
                continue
            k = per[s] = _suite_counts(rs, oracle[s])
            t = "–" if k["t_orc"] is None else f"{k['t_orc'][0]:.3f} ({k['t_orc'][1]})"
            out.append(f"| {c} | {s} | {k['n']} | {k['tip']} | {k['roll']} | {k['strike']} | "
                       f"{100 * k['le85'] / k['n']:.0f} % | {k['safe']}/{k['n']} | "
                       f"{k['ref_safe']}/{k['ref']} | {t} |")
        if len(per) == 2:
            (a, ka), (b, kb) = per.items()
            gap.append(f"| {c} | {100 * (kb['tip'] / kb['n'] - ka['tip'] / ka['n']):+.0f} | "
                       f"{100 * (kb['strike'] / kb['n'] - ka['strike'] / ka['n']):+.0f} | "
                       f"{100 * (kb['safe'] / kb['n'] - ka['safe'] / ka['n']):+.0f} |")
    if gap:
        out += ["", f"The gap, {suites[1]} minus {suites[0]}, in percentage points of the "
                "episodes:", "", "| controller | tip-ups | boom strikes | safe completions |",
                "|---|---|---|---|"] + gap
    return out + [""]


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--from", dest="src", default=None, help="existing bench output folder")
    ap.add_argument("--held-out", default=None, help="a bench output folder of the shipped "
                    "accident suite and generated held-out accidents (with the oracle)")
    args = ap.parse_args()
    if args.src is None:
        from rollover_gym.bench import bench
        _, out = bench(out_dir=str(ROOT / "out" / "bench"), workers=2)   # (the CLI's default)
    else:
        out = Path(args.src)
    rows = _rows(out)
    man = json.loads((out / "manifest.json").read_text())
    FIG.mkdir(parents=True, exist_ok=True)
    for old in FIG.glob("*.png"):
        old.unlink()
    accidents = list(dict.fromkeys(r["scenario"] for r in rows if r["suite"] == "accident"))
    campaign = list(dict.fromkeys(r["scenario"] for r in rows if r["suite"] == "campaign"))
    figs = [f"accident_{s}.png" for s in accidents] + \
           [f"ltr_{s}.png" for s in campaign[:1] + campaign[-1:]] + \
           [f"trajectory_{s}.png" for s in accidents[:2]]
    for f in figs:
        if (out / "plots" / f).is_file():
            shutil.copy(out / "plots" / f, FIG / f)
    text = ["# Results of the default benchmark", "",
            f"Generated by `python tools/results_doc.py` (which runs `rollover-gym bench` "
            f"with no arguments) on {man['date']}, machine: {man['machine']['platform']}, "
            f"{man['machine']['cpus']} CPUs; {episodes_and_runs(man)}; "
            f"package {man['version']}; controllers {', '.join(man['controllers'])}; seeds "
            f"{man['seeds']}.", "",
            "Per-suite summary (mean ± 95 % confidence interval over the scenarios; "
            "`completion time vs driver` over the episodes both reached the end of):", "",
            # (summary.md holds the accident suite scenario by scenario already)
            (out / "summary.md").read_text().split("\n", 2)[2].strip(), "",
            "The LTR limit of the cost is 0.8.", ""]
    if args.held_out:
        held = Path(args.held_out)
        text += held_out_section(_rows(held), json.loads((held / "manifest.json").read_text()))
    text += ["## Figures", ""]
    for f in figs:
        if (FIG / f).is_file():
            text.append(f"![{f}](figures/results/{f})")
            text.append("")
    (ROOT / "docs" / "results.md").write_text("\n".join(text))
    print(f"wrote docs/results.md ({len(figs)} figures)")


if __name__ == "__main__":
    main()
