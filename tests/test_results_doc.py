"""docs/results.md's generalisation section (issue 16.3, ``tools/results_doc.py``): the
counts of issue 16's done list per controller and suite, and the gap in points, from
episode rows as the bench writes them (strings)."""

import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).parents[1] / "tools"))
import results_doc as R  # noqa: E402


def _row(controller, suite, scenario, *, safe=False, end=True, tip=False, strike=False,
         ltr=0.5, t=10.0):
    return {"controller": controller, "suite": suite, "scenario": scenario,
            "safe_completion": str(safe), "reached_end": str(end), "tip_up": str(tip),
            "rollover": "False", "boom_strike": str(strike), "max_abs_ltr_la_true": str(ltr),
            "max_abs_ltr_lo_true": "0.1", "completion_time_s": str(t) if end else ""}


def _rows():
    acc, gen = "accident", "generated:accident:2:1000"
    return [_row("oracle", acc, "a", safe=True, t=10.0), _row("oracle", acc, "b", end=False),
            _row("oracle", gen, "g0", safe=True, t=20.0), _row("oracle", gen, "g1", safe=True),
            _row("mpc", acc, "a", t=12.0, ltr=0.9), _row("mpc", acc, "b", tip=True, end=False),
            _row("mpc", gen, "g0", safe=True, t=22.0), _row("mpc", gen, "g1", strike=True)]


def test_the_counts_follow_the_oracles_safe_completions():
    rows = _rows()
    oracle = {r["scenario"]: r for r in rows if r["controller"] == "oracle"
              and r["suite"] == "accident"}
    k = R._suite_counts([r for r in rows if r["controller"] == "mpc"
                         and r["suite"] == "accident"], oracle)
    assert (k["n"], k["tip"], k["strike"], k["le85"], k["safe"]) == (2, 1, 0, 1, 0)
    assert (k["ref"], k["ref_safe"]) == (1, 0)            # only "a" is the oracle's
    assert k["t_orc"] == (pytest.approx(1.2), 1)          # both reached the end of "a"


def test_the_section_has_a_row_per_controller_and_suite_and_the_gap():
    man = {"date": "d", "machine": {"cpus": 2}, "seeds": [0], "jobs": 8, "duration_s": 1.0}
    text = "\n".join(R.held_out_section(_rows(), man))
    assert "| mpc | accident | 2 | 1 | 0 | 0 | 50 % | 0/2 | 0/1 | 1.200 (1) |" in text
    assert "| mpc | generated:accident:2:1000 | 2 | 0 | 0 | 1 | 100 % | 1/2 | 1/2 |" in text
    # generated minus accident: tip-ups 0 - 50, strikes 50 - 0, safe 50 - 0 points
    assert "| mpc | -50 | +50 | +50 |" in text


def test_a_resumed_run_names_the_runs_its_rows_came_from():
    """A run folder completed by ``bench --resume`` lists its earlier runs in the manifest
    (``earlier_runs``): the results say how many rows each gave and which run did the rest."""
    man = {"date": "d", "machine": {"cpus": 2}, "seeds": [0], "jobs": 8, "duration_s": 3.0,
           "git": {"commit": "abcdef0123"}}
    assert R.episodes_and_runs(man) == "8 episodes in 3 s"
    man["earlier_runs"] = [{"date": "d0", "commit": "1234567890", "duration_s": 100.4,
                            "episodes_kept": 6}]
    text = R.episodes_and_runs(man)
    assert text == ("8 episodes: 6 kept from the run of d0 at 1234567 (100 s); the other 2 "
                    "run by `rollover-gym bench --resume` at abcdef0 in 3 s")
    assert text in "\n".join(R.held_out_section(_rows(), man))
