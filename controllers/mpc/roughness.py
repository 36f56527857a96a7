"""Ground roughness as a speed-dependent tightening of the MPC's |LTR| constraint.

Why: the estimator and the MPC's prediction are quasi-static (seed §2.1 with phi_d =
phi_dd = 0). On smooth ground that is the load transfer; on bumps the truth swings far
around it and the quasi-static estimate does not see it. On ``acc_cross_slope_bumps_20pct``
(15 cm bumps, 20 % cross-slope) at 3.3 m/s the estimate stayed at -0.45 ... -0.6 while the
truth reached -1.00 and the machine tipped up; a capped driver is safe there only at
<= 1.0 m/s (boom high) or 1.5 m/s (boom low). The offset tightening (2 sigma of the
estimator-minus-model error, ``.feedback``) cannot see it either: both are
quasi-static and agree.

What the sensors do see is the body's roll and pitch *rate* (the INS angles differenced at
the control rate). Divided by the speed it is a property of the ground, the unevenness per
metre of travel: R = std(d angle / dt / v) [rad/m] over the last ``WINDOW_M`` of travel. The
dynamic part the quasi-static model misses grows faster than the speed over that ground
(the bumps excite the roll and heave modes nearer their resonance), measured as

    t_rough(k) = GAIN * R * v_k * sqrt(v_k + 0.05)     (0 at rest: standing is never tightened)

at each predicted point k of the MPC's constraint, so the optimiser picks the speed at which
the quasi-static LTR plus that term stays within the limit (do-mpc's soft constraints; a
tube whose width follows the speed). (0.05 m/s keeps the term's curvature finite at rest.)

Calibration (2026-12-17, ``python tools/roughness_calibration.py``: this simulator, seed 0,
a speed-capped driver, the monitor on the noisy INS angles as the MPC reads them; the
estimator on the maps calibrated with 30 s settles): the 95th and 99th percentiles of
|true| - |estimate| while moving (> 0.5 m/s) against the median R (after the dead band)
and speed; c = p / (R v sqrt(v + 0.05)):

| scenario @ cap | R roll [rad/m] | p95 miss LTR_La | c95 | p99 | c99 | R pitch | p95 miss LTR_Lo | c95 | p99 | c99 |
|---|---|---|---|---|---|---|---|---|---|---|
| acc_cross_slope_bumps_20pct @ 1.0 m/s | 0.0641 | 0.134 | 2.04 | 0.226 | 3.43 | 0.0413 | 0.052 | 1.22 | 0.109 | 2.56 |
| acc_cross_slope_bumps_20pct @ 2.0 m/s | 0.0692 | 0.511 | 2.64 | 0.603 | 3.12 | 0.0542 | 0.229 | 1.52 | 0.371 | 2.45 |
| acc_cross_slope_bumps_20pct @ 3.3 m/s | 0.0397 | 0.635 | 2.79 | 0.888 | 3.91 | 0.0501 | 0.415 | 1.45 | 0.463 | 1.62 |
| acc_boom_raised_turn_cross25 (3 cm bumps) | 0.0019 | 0.212 | (12.8) | 0.289 | (17.4) | 0.0026 | 0.128 | (5.5) | 0.242 | (10.4) |
| acc_field_uturn_downhill_cross30 (3 cm bumps) | 0.0151 | 0.467 | (3.1) | 0.799 | (5.3) | 0.0084 | 0.252 | (3.0) | 0.304 | (3.7) |
| acc_road_90deg_25kmh_full (asphalt) | 0.0014 | 0.258 | — | 0.366 | — | 0.0000 | 0.074 | — | 0.215 | — |
| field_sbend_12kmh_full_boom_high (3 cm bumps) | 0.0000 | 0.038 | — | 0.056 | — | 0.0057 | 0.070 | 2.01 | 0.119 | 3.42 |
| field_sbend_6kmh_full_boom_high | 0.0000 | 0.024 | — | 0.032 | — | 0.0033 | 0.008 | 1.10 | 0.013 | 1.79 |

hence GAIN = (3.9, 2.5) for (LTR_La, LTR_Lo): the 99th percentiles' largest across
1-3.3 m/s on the 15 cm bumps, one constant. It was (3.0, 1.5), the 95th's, until the maps'
recalibration made the estimate ~2 % less conservative there: then the MPC crawled on for
30 s instead of stopping, and with 5 % of the steps beyond the tightening (~30 in such a
crawl) a wheel lifted (|LTR| 1.00 at 30.65 s, 1.8 m/s, where R read low). With the 99th:
max 0.79, no event. (A term linear in v needed 3.2 at 1 m/s and 4.9 at 3.3 m/s in a first
calibration.) The
misses in brackets are the turn's own roll dynamics on nearly smooth ground, not roughness: the term is not
meant to cover them (the offset tightening and the margin do). Two things keep it off
smooth ground: the turn's share of the angle rates on a tilted plane is removed (a U-turn
across a 30 % slope swings the bank by 0.6 rad), and a dead band of 0.01 rad/m is
subtracted (asphalt with the turns of a road accident reads <= 0.006 rad/m without it, the
campaign's 3 cm bumps 0.003-0.005). On the campaign the term is <= 0.05 on LTR_Lo and 0 on
LTR_La; on the 15 cm bumps ~0.25 at 1 m/s, so the MPC (limit 0.65, the slope alone 0.5)
crawls below 1 m/s and stops where even that is too much (the capped driver stays at 0.74
at 1 m/s).
"""

from __future__ import annotations

from collections import deque

import numpy as np

GAIN = (3.9, 2.5)          # LTR_La, LTR_Lo per (rad/m x (m/s)^1.5): the 99th percentiles below
SPEED_SOFTENING_MPS = 0.05
WINDOW_M = 12.0            # the rate spread's window: the last 12 m of travel (2 bumps of 6 m)
WINDOW_S = 2.0             # ... and at least the last 2 s
LAG_STEPS = 4              # the rates' difference span [control steps]
MIN_SPEED_MPS = 0.5        # rates at a lower speed are left out: the noise / v blows up
MIN_SAMPLES = 10           # fewer rates in the window than this: R is held
DEADBAND_RADPM = 0.01      # R above what smooth ground and the manoeuvres give (<= 0.006)
PRIOR_RADPM = 0.03         # R before any is measured (the 15 cm bumps read 0.03-0.055)
RECENT_M = 4.0             # the spread over the last 4 m too, if larger than the window's
# ... fading out linearly over this much travel (decision 85; it was WINDOW_M, 12 m):
# RECENT_M, the span whose spread alone already raises R where rougher ground begins.
# Over 12 m the prior (x GAIN: 0.117 of LTR_La at 1 m/s) held the MPC at a 1 m/s crawl
# for the first 12 s on a 30 % side slope whose 3 cm bumps read as smooth after 2 m
# (acc_field_uturn_downhill_cross30: not finished in 25 s; over 4 m, finished in 24.9).
# The cost: the first metres of a bump read low (a part of a wavelength), so on ground
# that reads 1.4 x the prior at 4 m, R dips to 0.56 x it at 1.5 m (tests/test_roughness);
# closed loop on the 15 cm bumps from the start (acc_cross_slope_bumps_20pct) max |LTR|
# 0.72 -> 0.74. Held in full over 4 m and then dropped (measured too): 1-2 s slower on
# most of the 59 tuning episodes and one completion fewer (docs/decisions.md 85)
PRIOR_FADE_M = RECENT_M
MAX_GAIN_R = 1.0           # bound of GAIN x R (a spike of the rates is not a wall)


class RoughnessMonitor:
    """``update(roll_rad, pitch_rad, speed_mps)`` once per control step returns the MPC's
    parameter ``rough`` = GAIN x R for (LTR_La, LTR_Lo), bounded by MAX_GAIN_R.

    The rates are differences over ``LAG_STEPS`` control steps (0.2 s at 20 Hz: the bumps'
    0.5-1 Hz pass with < 10 % loss, the angle sensor's white noise is divided by 4), and
    the variance that noise alone gives, 2 angle_noise_std^2 / (LAG_STEPS dt)^2, is
    subtracted (the INS angles' 0.002 rad alone would read as 0.014 rad/s of roll rate,
    more than the campaign's 3 cm bumps give at 12 km/h)."""

    prior_fades_unmeasured = True   # False: the design before decision 89 (held at a crawl)

    def __init__(self, ctrl_dt_s: float, gain=GAIN, angle_noise_std: float = 0.0):
        self.dt = float(ctrl_dt_s)
        self.gain = np.asarray(gain, dtype=float)
        self.min_len = LAG_STEPS + max(MIN_SAMPLES, int(round(WINDOW_S / self.dt)))
        self.noise_var = 2.0 * float(angle_noise_std) ** 2 / (LAG_STEPS * self.dt) ** 2
        self.reset()

    def reset(self) -> None:
        self._angles: deque[tuple[float, float]] = deque()
        self._turned = np.zeros(2)    # the turn's integrated share of roll and pitch
        self._speeds: deque[float] = deque()
        self._window_m = 0.0          # the distance the kept samples span
        self._travel_m = 0.0
        # ground not yet measured is taken as rough: PRIOR_RADPM, fading out over the first
        # PRIOR_FADE_M of travel as the window fills (the first metres are driven with care)
        self.roughness_radpm = np.full(2, PRIOR_RADPM)
        self._measured_radpm = np.zeros(2)    # the last R measured (0: none yet)
        self.gain_r = np.minimum(self.gain * self.roughness_radpm, MAX_GAIN_R)

    def _push(self, roll_rad: float, pitch_rad: float, speed_mps: float,
              yaw_rate_radps: float) -> None:
        """Keep the samples of the last WINDOW_M of travel (at least WINDOW_S): the angles
        less what turning on the local plane gives them, d(alpha_r, alpha_p)/dpsi =
        (alpha_p, -alpha_r) (``estimator.models.bank_after_yaw`` at small angles), so that
        a U-turn across a slope is not read as uneven ground."""
        r = float(yaw_rate_radps) * self.dt
        self._turned += (float(pitch_rad) * r, -float(roll_rad) * r)
        self._angles.append((float(roll_rad) - self._turned[0],
                             float(pitch_rad) - self._turned[1]))
        self._speeds.append(abs(float(speed_mps)))
        self._window_m += self._speeds[-1] * self.dt
        self._travel_m += self._speeds[-1] * self.dt
        while (len(self._speeds) > self.min_len
               and self._window_m - self._speeds[0] * self.dt >= WINDOW_M):
            self._window_m -= self._speeds.popleft() * self.dt
            self._angles.popleft()

    def update(self, roll_rad: float, pitch_rad: float, speed_mps: float,
               yaw_rate_radps: float = 0.0) -> np.ndarray:
        self._push(roll_rad, pitch_rad, speed_mps, yaw_rate_radps)
        measured = self._measured()
        if measured is not None:
            self._measured_radpm = measured
        # the prior fades with the travel whether or not rates were measured (decision 89):
        # held while fewer than MIN_SAMPLES rates were taken at >= MIN_SPEED_MPS, it kept a
        # machine that it held below that speed at a crawl for good (a 30 % side slope,
        # 0.55 of LTR_La at rest: 0.32 m/s for 25 s, acc_field_uturn_downhill_cross30)
        prior = PRIOR_RADPM * max(0.0, 1.0 - self._travel_m / PRIOR_FADE_M)
        if measured is not None or self.prior_fades_unmeasured:
            self.roughness_radpm = np.maximum(self._measured_radpm, prior)
        self.gain_r = np.minimum(self.gain * self.roughness_radpm, MAX_GAIN_R)
        return self.gain_r

    def _measured(self) -> np.ndarray | None:
        """R [rad/m] (roll, pitch) of the window's rates at speed less the dead band; None
        with fewer than MIN_SAMPLES of them (R is then held, its prior still fading)."""
        if len(self._angles) <= LAG_STEPS + MIN_SAMPLES:
            return None
        a, v = np.asarray(self._angles), np.asarray(self._speeds)
        rates = (a[LAG_STEPS:] - a[:-LAG_STEPS]) / (LAG_STEPS * self.dt)
        # each rate over the mean speed of its own span: a window that brakes from
        # 2 m/s to a crawl does not divide the fast part's rates by the slow speed
        v_span = 0.5 * (v[LAG_STEPS:] + v[:-LAG_STEPS])
        ok = v_span >= MIN_SPEED_MPS
        if ok.sum() < MIN_SAMPLES:
            return None
        per_m, v_ok = rates[ok] / v_span[ok, None], v_span[ok]
        # the whole window, and its last RECENT_M: rougher ground ahead is seen
        # within a few metres, not diluted by the smoother 12 m behind
        recent = np.cumsum(v_ok[::-1] * self.dt)[::-1] <= RECENT_M
        spread = self._spread(per_m, v_ok)
        if recent.sum() >= MIN_SAMPLES:
            spread = np.maximum(spread, self._spread(per_m[recent], v_ok[recent]))
        return np.maximum(spread - DEADBAND_RADPM, 0.0)

    def _spread(self, per_m: np.ndarray, v_mps: np.ndarray) -> np.ndarray:
        """std of the per-metre rates (roll, pitch), less the sensor noise's share."""
        centred = per_m - per_m.mean(axis=0)
        noise = self.noise_var * np.mean(1.0 / v_mps ** 2)
        return np.sqrt(np.maximum(np.mean(centred ** 2, axis=0) - noise, 0.0))


def angle_noise_std(env) -> float:
    """The env's INS angle noise [rad] (0 with ``sensors.noise`` off): the MPC knows its
    sensors' data sheet, as it knows the machine's."""
    sensors = env.unwrapped.cfg.sensors
    return float(sensors.imu_angle.noise_std) if sensors.noise else 0.0
