"""``rollover-gym estimate LOG.csv``: the estimator on a recorded log (numpy only; the
command line of ``rollover_gym`` delegates here)."""

from __future__ import annotations

import argparse
import logging
import sys
from pathlib import Path

log = logging.getLogger("rollover_gym.estimate")   # shown by the CLI's -q/-v handler

PLOT_SUFFIXES = (".png", ".pdf", ".svg", ".jpg", ".jpeg")


class _row_progress:
    """A tqdm bar over the log's rows (estimated from its size), or nothing."""

    def __init__(self, log: Path, enabled: bool):
        self.enabled, self.log, self.bar, self.done = enabled, log, None, 0

    def __enter__(self):
        if self.enabled:
            from tqdm import tqdm
            try:
                rows = max(1, self.log.stat().st_size // 250)     # ~250 bytes per row
            except OSError:
                rows = None
            self.bar = tqdm(total=rows, unit="row", desc="estimate", unit_scale=True)
        return self

    def __call__(self, rows_so_far: int) -> None:
        if self.bar is not None:
            self.bar.update(rows_so_far - self.done)
        self.done = rows_so_far

    def __exit__(self, *exc):
        if self.bar is not None:
            self.bar.close()
        return False


def _estimate_paths_problem(log: Path, out: Path, plot: Path | None) -> str | None:
    """What is wrong with the estimate command's paths, checked before any work."""
    if out.is_dir():
        return f"--out {str(out)!r} is a folder; give the CSV file to write"
    if log.exists() and out.exists() and log.resolve() == out.resolve():
        return f"--out {str(out)!r} is the input log; refusing to overwrite it"
    if plot is not None:
        if plot.suffix.lower() not in PLOT_SUFFIXES:
            return (f"--plot {str(plot)!r}: unknown image type {plot.suffix!r}; allowed: "
                    f"{list(PLOT_SUFFIXES)}")
        if plot.is_dir() or (log.exists() and plot.exists() and plot.resolve() == log.resolve()):
            return f"--plot {str(plot)!r} is a folder or the input log"
    return None


def run_estimate(log_path, out_path, plot_path=None, params=None, boom_folded=False,
                 variant="corrected", progress=True, offset_correction="off",
                 height_scale=1.0) -> int:
    """The ``estimate`` command: exit 0, or 2 with the message on stderr."""
    args = argparse.Namespace(log=log_path, out=out_path, plot=plot_path, params=params,
                              boom_folded=boom_folded, variant=variant, no_progress=not progress)
    from .offset import check_scale
    try:
        check_scale(height_scale, "--height-scale")
    except ValueError as e:
        print(f"rollover-gym estimate: error: {e}", file=sys.stderr)
        return 2
    import time

    from .logformat import LogFormatError
    from .offline import estimate_to_csv, plot_estimate
    from .ltr import MeasurementError
    from .params import ParamMaps, ParameterFileError
    problem = _estimate_paths_problem(Path(args.log), Path(args.out),
                                      Path(args.plot) if args.plot else None)
    if problem:
        print(f"rollover-gym estimate: error: {problem}", file=sys.stderr)
        return 2
    try:
        maps = ParamMaps.load(args.params)
        Path(args.out).parent.mkdir(parents=True, exist_ok=True)
        t0 = time.perf_counter()
        faulty: list = []
        state: dict = {}
        with _row_progress(Path(args.log), not args.no_progress) as bar:
            n, dropped, result = estimate_to_csv(
                args.log, args.out, maps, boom_folded=args.boom_folded, variant=args.variant,
                keep=bool(args.plot), on_chunk=bar, faulty=faulty,
                offset_correction=offset_correction, height_scale=height_scale, state=state)
        wall = time.perf_counter() - t0
    except (LogFormatError, ParameterFileError, MeasurementError) as e:
        print(f"rollover-gym estimate: error: {args.log}: {e}" if isinstance(e, MeasurementError)
              else f"rollover-gym estimate: error: {e}", file=sys.stderr)
        return 2
    log.info(f"wrote {args.out} ({n} rows, {n / max(wall, 1e-9):.0f} rows/s)")
    if offset_correction != "off":
        log.info(f"CoG-height scale learnt: {state['height_scale']:.3f} (start "
                 f"{height_scale:g}; pass it as --height-scale to the next log)")
    if dropped:        # tolerated, not hidden: the estimator ran without those channels
        log.warning("optional channels dropped out (samples): " + ", ".join(
            f"{k} {c}" for k, c in dropped.items()) + "; the estimator used its fallback "
            "for those samples")
    if faulty:         # held over, not hidden: the rows and their channels
        shown = "; ".join(f"data row {r} ({', '.join(ch) or '?'})" for r, ch in faulty[:10])
        log.warning(f"{len(faulty)} faulty row(s) (a required channel empty, non-finite, "
                    f"out of range): the last estimate held there, quality 0; {shown}"
                    + (" ..." if len(faulty) > 10 else ""))
    if args.plot:
        plot_estimate(result, Path(args.plot))
        log.info(f"wrote {args.plot}")
    return 0
