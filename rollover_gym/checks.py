"""Validation helpers shared by every config class: one error type, range checks that
name the field and the allowed range (never clipping), and a bounded YAML reader."""

from __future__ import annotations

import math
from typing import Any


class ParameterError(ValueError):
    """A configuration value is invalid; the message names the field and the allowed range."""


MAX_YAML_BYTES = 1_000_000      # a scenario or config file is a few kB


def read_yaml_text(path, what: str, max_bytes: int = MAX_YAML_BYTES) -> str:
    """The text of a small YAML file, read at most ``max_bytes`` (``/dev/zero`` or a
    multi-GB file is an error, not a ``MemoryError``); ``OSError`` and non-UTF-8
    content raise :class:`ParameterError` naming ``what`` and the path."""
    try:
        with open(path, "rb") as f:
            raw = f.read(max_bytes + 1)
    except OSError as e:
        raise ParameterError(f"{what} {path}: cannot read ({e.strerror})") from None
    if len(raw) > max_bytes:
        raise ParameterError(f"{what} {path}: larger than {max_bytes} bytes; not a "
                             f"{what}")
    try:
        return raw.decode("utf-8")
    except UnicodeDecodeError as e:
        raise ParameterError(f"{what} {path}: not UTF-8 text ({e.reason} at byte "
                             f"{e.start})") from None


def check_range(name: str, value: Any, lo: float | None = None, hi: float | None = None,
                *, lo_open: bool = False, hi_open: bool = False) -> float:
    """Validate that ``value`` is a finite real number in the range; return it as float.

    Raises :class:`ParameterError` (a ``ValueError``) naming ``name`` and the allowed range.
    Never clips.
    """
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ParameterError(f"{name} = {value!r} must be a number in "
                             f"{_range_text(lo, hi, lo_open, hi_open)}")
    v = float(value)
    if not math.isfinite(v):
        raise ParameterError(f"{name} = {value!r} must be finite, in "
                             f"{_range_text(lo, hi, lo_open, hi_open)}")
    if (lo is not None and (v < lo or (lo_open and v == lo))) or \
            (hi is not None and (v > hi or (hi_open and v == hi))):
        raise ParameterError(f"{name} = {v:g} is outside the allowed range "
                             f"{_range_text(lo, hi, lo_open, hi_open)}")
    return v


def _range_text(lo: float | None, hi: float | None, lo_open: bool, hi_open: bool) -> str:
    """``[lo, hi]`` with open ends as ``(`` / ``)`` and missing bounds as -inf / inf (the
    text is made only for an error: check_range runs in every env step)."""
    lo_s = "-inf" if lo is None else f"{lo:g}"
    hi_s = "inf" if hi is None else f"{hi:g}"
    return f"{'(' if lo_open else '['}{lo_s}, {hi_s}{')' if hi_open else ']'}"


def dataclass_from_mapping(cls, spec, where: str, required, defaults=None):
    """``cls(**spec)`` for a mapping read from YAML, every error a :class:`ParameterError`
    naming ``where`` (e.g. ``features[2]``): not a mapping, unknown keys (and the allowed
    ones), missing ``required`` keys, and ``cls``'s own range errors as ``where.field``.
    ``defaults`` fill keys the mapping may leave out."""
    if isinstance(spec, cls):
        return spec
    if not isinstance(spec, dict):
        raise ParameterError(f"{where} must be a mapping, got {type(spec).__name__}")
    allowed = set(cls.__dataclass_fields__)
    unknown = set(spec) - allowed
    if unknown:
        raise ParameterError(f"{where}: unknown key(s) {sorted(unknown)}; allowed: "
                             f"{sorted(allowed)}")
    missing = set(required) - set(spec)
    if missing:
        raise ParameterError(f"{where}: missing key(s) {sorted(missing)}")
    try:
        return cls(**{**(defaults or {}), **spec})
    except ParameterError as e:
        raise ParameterError(f"{where}.{e}") from None
    except TypeError as e:
        raise ParameterError(f"{where}: {e}") from None
