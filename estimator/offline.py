"""Run the estimator on a recorded log (numpy only) and score it against a reference."""

from __future__ import annotations

import csv
import math
from pathlib import Path

import numpy as np

from .atomic import atomic_writer, save_figure
from .logformat import iter_log, missing_samples, read_log, write_csv_atomic, write_log
from .ltr import LTREstimator, MeasurementError
from .params import ParamMaps

OUTPUT_COLUMNS = ("t_s", "ltr_la", "ltr_lo", "roll_phi", "beta", "lateral_force",
                  "cornering_stiffness", "ltr_pred_max", "time_to_limit_s", "quality",
                  "height_scale")


def estimate_log(path, maps: ParamMaps | None = None, boom_folded: bool = False,
                 variant: str = "corrected") -> dict[str, np.ndarray]:
    """Estimate LTR over a whole log (validated first: nothing runs on a malformed file)."""
    cols = read_log(path)
    return estimate_columns(cols, maps, boom_folded, variant)


def estimate_columns(cols: dict[str, np.ndarray], maps: ParamMaps | None = None,
                     boom_folded: bool = False, variant: str = "corrected",
                     estimator: LTREstimator | None = None,
                     row_offset: int = 0, faulty: list | None = None) -> dict[str, np.ndarray]:
    """The estimate of every row; ``faulty`` (a list) collects (data row, channels) of the
    rows the estimator held over (``on_invalid="hold"``: quality 0)."""
    est = estimator or LTREstimator(maps if maps is not None else ParamMaps.load(),
                                    boom_folded=boom_folded, variant=variant)
    names = list(cols)
    n = len(cols["t_s"])
    out = {k: np.empty(n) for k in OUTPUT_COLUMNS}
    for i in range(n):
        try:
            e = est.update({k: cols[k][i] for k in names})
        except MeasurementError as err:   # name the data row (line i + 2: after the header)
            k = row_offset + i
            raise MeasurementError(f"data row {k + 1} (line {k + 2}): {err}") from None
        for k in OUTPUT_COLUMNS:
            out[k][i] = getattr(e, k)
        if e.held and faulty is not None:
            faulty.append((row_offset + i + 1, e.faults))
    for k in ("ltr_la_true", "ltr_lo_true"):
        if k in cols:
            out[k] = cols[k]
    return out


def estimate_to_csv(path, out, maps: ParamMaps | None = None, boom_folded: bool = False,
                    variant: str = "corrected", keep: bool = False, chunk_rows: int = 50_000,
                    on_chunk=None, faulty: list | None = None,
                    offset_correction: str = "off", height_scale: float = 1.0,
                    state: dict | None = None
                    ) -> tuple[int, dict[str, int], dict[str, np.ndarray] | None]:
    """Stream a log through the estimator into ``out`` (CSV, written atomically), in
    constant memory: chunks of ``chunk_rows`` rows (:func:`~.logformat.iter_log`).
    Returns (rows, dropped samples per optional channel, the whole result if ``keep``
    (for a plot) else None); ``on_chunk(rows_so_far)`` reports progress. A row whose
    required channel is empty, non-finite or out of range is a sensor fault: the
    estimator holds its last estimate (quality 0) and ``faulty`` collects (row, channels).
    ``offset_correction`` / ``height_scale``: the online CoG-height correction from the
    log's bellows columns (:mod:`estimator.offset`); its scale is the ``height_scale``
    column, and the last one ``state["height_scale"]`` (a dict given)."""
    est = LTREstimator(maps if maps is not None else ParamMaps.load(),
                       boom_folded=boom_folded, variant=variant, on_invalid="hold",
                       offset_correction=offset_correction, height_scale=height_scale)
    n, dropped, kept = 0, {}, []
    with atomic_writer(out, "w", newline="") as f:
        w = csv.writer(f)
        names = None
        for cols in iter_log(path, chunk_rows, faulty_ok=True):
            res = estimate_columns(cols, estimator=est, row_offset=n, faulty=faulty)
            if names is None:
                names = list(res)
                w.writerow(names)
            data = np.column_stack([np.where(np.isinf(res[k]), -1.0, res[k]) for k in names])
            w.writerows([repr(float(v)) for v in row] for row in data)
            for k, c in missing_samples(cols).items():
                dropped[k] = dropped.get(k, 0) + c
            n += len(cols["t_s"])
            if keep:
                kept.append(res)
            if on_chunk is not None:
                on_chunk(n)
    result = {k: np.concatenate([r[k] for r in kept]) for k in kept[0]} if keep else None
    if state is not None:
        state["height_scale"] = est.height.scale
    return n, dropped, result


def write_estimate(path, result: dict[str, np.ndarray]) -> Path:
    """Write the LTR series as CSV (atomically); infinite time-to-limit is written as -1."""
    names = list(result)
    return write_csv_atomic(path, names, [np.where(np.isinf(result[k]), -1.0, result[k])
                                          for k in names])


def score(est: np.ndarray, true: np.ndarray, dt: float, max_lag_s: float = 1.0) -> dict[str, float]:
    """RMSE, mean offset (est - true), correlation, and the lag [s] maximising it."""
    est, true = np.asarray(est, float), np.asarray(true, float)
    err = est - true
    rmse = float(np.sqrt(np.mean(err ** 2)))
    off = float(np.mean(err))
    corr = _corr(est, true)
    best, lag = corr, 0
    for k in range(1, int(max_lag_s / dt) + 1):
        c = _corr(est[k:], true[:-k])       # estimate lagging the truth by k samples
        if c > best:
            best, lag = c, k
    return {"rmse": rmse, "offset": off, "corr": corr, "lag_s": lag * dt}


def _corr(a: np.ndarray, b: np.ndarray) -> float:
    sa, sb = np.std(a), np.std(b)
    if sa < 1e-12 or sb < 1e-12:
        return math.nan
    return float(np.mean((a - a.mean()) * (b - b.mean())) / (sa * sb))


def plot_estimate(result: dict[str, np.ndarray], out_png: Path, title: str = "") -> None:
    """Estimated (blue) against true (red) LTR, like the seed's Figure 12."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(2, 1, figsize=(9, 5.5), sharex=True)
    t = result["t_s"]
    for ax, key, name in ((axes[0], "ltr_la", "LTR_La"), (axes[1], "ltr_lo", "LTR_Lo")):
        ax.plot(t, result[key], "b", lw=1.2, label=f"{name} estimated")
        if f"{key}_true" in result:
            ax.plot(t, result[f"{key}_true"], "r", lw=1.0, label=f"{name} true (strain gauges)")
        ax.set_ylabel(name)
        ax.set_ylim(-1.05, 1.05)
        ax.grid(alpha=0.3)
        ax.legend(loc="lower left", fontsize=8)
    axes[1].set_xlabel("t [s]")
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    out_png.parent.mkdir(parents=True, exist_ok=True)
    save_figure(fig, out_png, dpi=100)
    plt.close(fig)


__all__ = ["estimate_log", "estimate_columns", "write_estimate", "score", "plot_estimate",
           "write_log"]
