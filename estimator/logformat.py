"""The sensor-log CSV format shared by the simulator (writer) and the estimator (reader).

Channels after the seed's Figure 11 (DESIGN §4), SI units, one row per sample:

=====================  =======  ============================================
column                 unit     meaning
=====================  =======  ============================================
t_s                    s        time stamp (strictly increasing)
speed_mps              m/s      longitudinal velocity at the rear axle (IMU)
acc_x_mps2             m/s^2    longitudinal specific force (IMU)
acc_y_mps2             m/s^2    lateral specific force (IMU)
acc_z_mps2             m/s^2    vertical specific force (IMU)
yaw_rate_radps         rad/s    yaw rate (IMU)
roll_rad               rad      roll angle (IMU)
pitch_rad              rad      pitch angle (IMU)
yaw_rad                rad      yaw angle (IMU)
steer_rad              rad      front steering angle (steering-cylinder wire sensor)
cylinder_output_m      m        implement (boom-lift) cylinder output x
tank_fill              -        tank level fraction 0..1
x_m, y_m               m        RTK position (optional)
vel_lat_mps            m/s      lateral velocity at the rear axle (IMU/INS, optional;
                                the corrected estimator uses it)
bellows_{fl,fr,rl,rr}_m m       air-bellows heights (optional; the corrected estimator
                                removes the body's own roll and pitch with them)
boom_tip_{left,right}_m m       boom height above the ground near each wing tip
                                (ultrasonic boom-height sensors, optional)
ltr_la_true, ...       -        optional reference channels (strain gauges / simulator)
=====================  =======  ============================================

Pure numpy + csv: the estimator must run on a log with numpy alone.
"""

from __future__ import annotations

import csv
import math
import os
from pathlib import Path

import numpy as np

from .atomic import atomic_writer

REQUIRED_COLUMNS = ("t_s", "speed_mps", "acc_x_mps2", "acc_y_mps2", "acc_z_mps2",
                    "yaw_rate_radps", "roll_rad", "pitch_rad", "yaw_rad", "steer_rad",
                    "cylinder_output_m", "tank_fill")
OPTIONAL_COLUMNS = ("x_m", "y_m", "vel_lat_mps", "bellows_fl_m", "bellows_fr_m",
                    "bellows_rl_m", "bellows_rr_m", "boom_tip_left_m", "boom_tip_right_m",
                    "ltr_la_true", "ltr_lo_true")


class LogFormatError(ValueError):
    """A log file is malformed; the message names the file, column and row."""


def write_log(path: str | os.PathLike, columns: dict[str, np.ndarray]) -> Path:
    """Write a log atomically (a temporary file renamed into place: never half-written)."""
    missing = [c for c in REQUIRED_COLUMNS if c not in columns]
    if missing:
        raise LogFormatError(f"{path}: missing column(s) {missing}")
    names = list(REQUIRED_COLUMNS) + [c for c in columns if c not in REQUIRED_COLUMNS]
    return write_csv_atomic(path, names, [columns[c] for c in names])


def write_csv_atomic(path: str | os.PathLike, names: list[str], columns) -> Path:
    """A numeric CSV written to a temporary file and renamed into place (never half
    written, never through a link: :mod:`estimator.atomic`); floats as ``repr`` so that
    reading them back is exact."""
    data = np.column_stack([np.asarray(c, dtype=float) for c in columns])
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with atomic_writer(path, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(names)
        for row in data:
            w.writerow([repr(float(v)) for v in row])
    return path


def missing_samples(cols: dict[str, np.ndarray]) -> dict[str, int]:
    """Per optional column, the number of samples that dropped out (NaN)."""
    return {k: int(np.sum(np.isnan(v))) for k, v in cols.items()
            if k not in REQUIRED_COLUMNS and np.isnan(v).any()}


def read_log(path: str | os.PathLike) -> dict[str, np.ndarray]:
    """Read and validate a log; raises :class:`LogFormatError` naming column and row.

    Required columns must be finite numbers; an optional channel may drop out (an empty
    cell, ``nan`` or ``inf``: stored as NaN, see :func:`missing_samples`): the estimator
    then works without that channel for those samples. For logs too large for memory,
    :func:`iter_log` yields the same columns chunk by chunk."""
    chunks = list(iter_log(path))
    return {k: np.concatenate([c[k] for c in chunks]) for k in chunks[0]}


def iter_log(path: str | os.PathLike, chunk_rows: int = 50_000, faulty_ok: bool = False):
    """The validated log in chunks of at most ``chunk_rows`` rows (dicts of column
    arrays), in constant memory; the same checks and messages as :func:`read_log`, row
    numbers counted over the whole file, time stamps checked across chunks. With
    ``faulty_ok`` an empty or non-finite cell of a required channel other than ``t_s`` is
    a sensor fault, stored as NaN (the estimator holds over it, issue 13), not an error."""
    path = Path(path)
    try:
        f = open(path, newline="", encoding="utf-8")
    except OSError as e:
        raise LogFormatError(f"{path}: cannot read ({e.strerror})") from None
    with f:
        reader = csv.reader(f)
        try:
            header = [h.strip() for h in next(reader, [])]
            if not header:
                raise LogFormatError(f"{path}: empty file (expected a header row)")
            _check_header(path, header)
            optional = [h not in REQUIRED_COLUMNS or (faulty_ok and h != "t_s")
                        for h in header]
            t_prev, line, n_rows = None, 1, 0
            buf: list[list[float]] = []
            for row in reader:
                line += 1
                buf.append(_parse_row(path, header, optional, row, line))
                if len(buf) >= chunk_rows:
                    t_prev = _check_time(path, buf, line - len(buf) + 1, t_prev, header)
                    n_rows += len(buf)
                    yield _columns(header, buf)
                    buf = []
        except (UnicodeDecodeError, csv.Error) as e:
            raise LogFormatError(f"{path}: not a UTF-8 CSV text file ({e})") from None
        if buf:
            _check_time(path, buf, line - len(buf) + 1, t_prev, header)
            n_rows += len(buf)
            yield _columns(header, buf)
        if n_rows == 0:
            raise LogFormatError(f"{path}: no data rows")


def _check_header(path, header: list[str]) -> None:
    dup = sorted({h for h in header if header.count(h) > 1})
    if dup:
        raise LogFormatError(f"{path}: duplicated column(s) {dup} in the header")
    missing = [c for c in REQUIRED_COLUMNS if c not in header]
    if missing:
        raise LogFormatError(f"{path}: missing column(s) {missing}")


def _parse_row(path, header, optional, row, line: int) -> list[float]:
    if len(row) != len(header):
        raise LogFormatError(f"{path}: row {line} has {len(row)} fields, header has "
                             f"{len(header)}")
    out = []
    for j, cell in enumerate(row):
        if optional[j] and cell.strip() == "":
            out.append(math.nan)           # a sensor dropout: an empty optional cell
            continue
        try:
            v = float(cell)
        except ValueError:
            raise LogFormatError(f"{path}: column {header[j]!r}, row {line}: {cell!r} is "
                                 "not a number") from None
        if not math.isfinite(v):
            if not optional[j]:
                raise LogFormatError(f"{path}: column {header[j]!r}, row {line}: non-finite "
                                     f"value {cell!r}")
            v = math.nan                   # optional channels may drop out (NaN burst)
        out.append(v)
    return out


def _check_time(path, buf, first_line: int, t_prev, header) -> float:
    t = np.array([r[header.index("t_s")] for r in buf])
    if t_prev is not None:
        t = np.r_[t_prev, t]
        first_line -= 1
    bad = np.nonzero(np.diff(t) <= 0)[0]
    if len(bad):
        raise LogFormatError(f"{path}: column 't_s', row {first_line + bad[0] + 1}: time "
                             f"stamp {t[bad[0] + 1]!r} is not after {t[bad[0]]!r}")
    return float(t[-1])


def _columns(header, buf) -> dict[str, np.ndarray]:
    arr = np.array(buf, dtype=float).reshape(len(buf), len(header))
    return {h: arr[:, j].copy() for j, h in enumerate(header)}
