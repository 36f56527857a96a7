"""The overlay drawn on a rendered frame (Pillow): what a user watching an episode needs.

Top left, two gauges on [-1, 1]: LTR_La and LTR_Lo, the bar is the true (strain-gauge) value,
the white tick the estimator's, the red ticks the run's |LTR| limit. Top right: the four
wheel loads as bars in the wheel layout (front on top, left on the left), kN. Bottom: time,
speed, the scenario and the controller, and a red banner once an event is latched
(tip-up, rollover, boom strike).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

GOOD, WARN, BAD = (60, 200, 90), (245, 170, 30), (230, 40, 40)
PANEL = (0, 0, 0, 140)           # translucent black behind the text


@dataclass(frozen=True)
class FrameOverlay:
    """The numbers of one frame (all SI; loads in N)."""
    t_s: float
    speed_mps: float
    ltr_la_true: float
    ltr_la_est: float
    ltr_lo_true: float
    ltr_lo_est: float
    ltr_limit: float
    wheel_loads_n: tuple[float, float, float, float]   # fl, fr, rl, rr
    static_load_n: float                               # mean static wheel load (bar scale)
    events: tuple[str, ...] = ()
    label: str = ""


def _font(size: int):
    from PIL import ImageFont
    try:
        return ImageFont.load_default(size=size)
    except TypeError:                                  # Pillow < 10.1: one bitmap size
        return ImageFont.load_default()


def _ltr_colour(value: float, limit: float) -> tuple[int, int, int]:
    a = abs(value) if np.isfinite(value) else 1.0
    return GOOD if a < limit else WARN if a < 0.999 else BAD


def _gauge(draw, box, name: str, true: float, est: float, limit: float, font) -> None:
    """A horizontal [-1, 1] gauge: bar from 0 to the true value, tick at the estimate."""
    x0, y0, x1, y1 = box
    draw.text((x0, y0), name, fill=(255, 255, 255), font=font)
    gx0 = x0 + int(0.30 * (x1 - x0))
    mid = (gx0 + x1) / 2.0
    half = (x1 - gx0) / 2.0
    draw.rectangle((gx0, y0, x1, y1), outline=(200, 200, 200))
    tv = float(np.clip(true, -1, 1)) if np.isfinite(true) else 0.0
    draw.rectangle((min(mid, mid + tv * half), y0 + 2, max(mid, mid + tv * half), y1 - 2),
                   fill=_ltr_colour(true, limit))
    for lim in (-limit, limit):
        xl = mid + lim * half
        draw.line((xl, y0, xl, y1), fill=BAD, width=1)
    draw.line((mid, y0, mid, y1), fill=(160, 160, 160), width=1)
    if np.isfinite(est):
        xe = mid + float(np.clip(est, -1, 1)) * half
        draw.line((xe, y0 - 2, xe, y1 + 2), fill=(255, 255, 255), width=3)


def _wheel_bars(draw, box, loads_n, static_n: float, font) -> None:
    """Four vertical bars, placed like the wheels seen from above (front at the top)."""
    x0, y0, x1, y1 = box
    cw, ch = (x1 - x0) / 2.0, (y1 - y0) / 2.0
    full = 2.0 * max(static_n, 1.0)                 # a bar is full at twice the static load
    for i, load in enumerate(loads_n):
        col, row = i % 2, i // 2                    # fl fr / rl rr
        bx0 = x0 + col * cw + 0.30 * cw
        bx1 = bx0 + 0.30 * cw
        by1 = y0 + (row + 1) * ch - 3
        by0 = y0 + row * ch + 3
        frac = float(np.clip(load / full, 0.0, 1.0)) if np.isfinite(load) else 0.0
        colour = BAD if frac < 0.05 else WARN if frac < 0.25 else GOOD
        draw.rectangle((bx0, by0, bx1, by1), outline=(200, 200, 200))
        draw.rectangle((bx0, by1 - frac * (by1 - by0), bx1, by1), fill=colour)
        draw.text((bx1 + 2, by0), f"{load / 1000.0:.0f}", fill=(255, 255, 255), font=font)


def draw_overlay(rgb: np.ndarray, o: FrameOverlay) -> np.ndarray:
    """A copy of the frame with the overlay drawn on it."""
    from PIL import Image, ImageDraw
    h, w = rgb.shape[:2]
    img = Image.fromarray(rgb).convert("RGBA")
    layer = Image.new("RGBA", img.size, (0, 0, 0, 0))
    draw = ImageDraw.Draw(layer)
    fs = max(9, h // 26)
    font = _font(fs)
    pw, row = int(0.42 * w), fs + 6
    draw.rectangle((0, 0, pw, 3 * row + 6), fill=PANEL)
    _gauge(draw, (4, 4, pw - 6, 4 + fs), "LTR lat", o.ltr_la_true, o.ltr_la_est, o.ltr_limit, font)
    _gauge(draw, (4, 4 + row, pw - 6, 4 + row + fs), "LTR lon", o.ltr_lo_true, o.ltr_lo_est,
           o.ltr_limit, font)
    draw.text((4, 4 + 2 * row), "bar true  | tick estimate", fill=(220, 220, 220), font=font)
    bw, bh = int(0.16 * w), int(0.26 * h)
    draw.rectangle((w - bw, 0, w, bh + fs + 4), fill=PANEL)
    draw.text((w - bw + 4, 2), "wheel kN", fill=(255, 255, 255), font=font)
    _wheel_bars(draw, (w - bw, fs + 4, w, bh + fs + 4), o.wheel_loads_n, o.static_load_n, font)
    status = f"t {o.t_s:5.1f} s   {o.speed_mps * 3.6:5.1f} km/h   {o.label}"
    draw.rectangle((0, h - row - 2, w, h), fill=PANEL)
    draw.text((4, h - row), status, fill=(255, 255, 255), font=font)
    if o.events:
        text = "  ".join(e.upper().replace("_", " ") for e in o.events)
        draw.rectangle((0, h - 2 * row - 4, w, h - row - 2), fill=(200, 20, 20, 200))
        draw.text((4, h - 2 * row - 2), text, fill=(255, 255, 255), font=font)
    return np.asarray(Image.alpha_composite(img, layer).convert("RGB"))
