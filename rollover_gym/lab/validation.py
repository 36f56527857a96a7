"""Virtual test procedures on the simulator: tilt table (ISO 16231-2 style) and steady turns.

These are the physics validations of the test suite and of ``docs/simulator.md``, and the
virtual static campaign (seed §2.4.1) the estimator's calibration builds on. Every
reference is independent of the simulator: closed forms from the parameter table
(:mod:`rollover_gym.massprops`) or exact statics on the simulator's own link states.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..sim.massprops import mass_and_cog
from ..sim import Command, SimConfig, SprayerSim


@dataclass(frozen=True)
class TiltPoint:
    angle_rad: float
    ltr_la: float              # simulated (wheel loads)
    ltr_rigid: float           # (2H/T) tan(theta), H and T from the parameter table
    ltr_statics: float         # exact statics with the deformed CoG and contact points
    body_roll_rad: float       # chassis roll relative to the platform (compliance)


def _hold(sim: SprayerSim) -> Command:
    return Command(0.0, 0.0, sim.boom_height_m)


def lateral_statics_ltr(sim: SprayerSim) -> float:
    """LTR implied by moment balance about the contact midline (platform frame = world).

    (F_L - F_R) T/2 = m [ (y_G - y_m) g_z' ... ]: with gravity g = (0, g_y, g_z) in the
    platform frame, sum of moments about the x axis through the midpoint of the contact
    lines at ground level gives  LTR = (2/T) [ (y_G - y_m) - z_G g_y / g_z ],
    where y_G, z_G is the machine's actual CoG (from the link states) and T, y_m come from
    the actual contact points. Lateral tyre forces act at ground level: no moment.
    """
    _, cog_vehicle = sim.link_mass_and_cog()
    origin, R, _, _ = sim.base_state
    cog = origin + R @ cog_vehicle
    cp = sim.contact_points()
    y_left = 0.5 * (cp[0, 1] + cp[2, 1])
    y_right = 0.5 * (cp[1, 1] + cp[3, 1])
    z_ground = float(cp[:, 2].mean())
    t = y_left - y_right
    y_m = 0.5 * (y_left + y_right)
    gy, gz = sim.gravity[1], sim.gravity[2]
    return (2.0 / t) * ((cog[1] - y_m) - (cog[2] - z_ground) * gy / gz)


def tilt_test(cfg: SimConfig, angles_deg, settle_s: float = 6.0) -> list[TiltPoint]:
    """Static lateral tilt: hold each angle ``settle_s`` seconds, then read the wheel loads."""
    m = cfg.machine
    _, cog = mass_and_cog(m, cfg.tank_fill, cfg.boom_height_m, cfg.boom_folded)
    out = []
    sim = SprayerSim(cfg.replace(settle_s=0.0))
    try:
        for a_deg in angles_deg:
            th = math.radians(a_deg)
            sim.set_platform_tilt(th)
            for _ in range(int(settle_s * cfg.ctrl_hz)):
                tr = sim.step(_hold(sim))
            out.append(TiltPoint(th, tr.ltr_la, -(2 * cog[2] / m.track_m) * math.tan(th),
                                 lateral_statics_ltr(sim), tr.roll_rad))
    finally:
        sim.close()
    return out


def lift_angle_deg(cfg: SimConfig, rate_deg_s: float = 0.5, start_deg: float = 15.0,
                   max_deg: float = 45.0) -> float:
    """Quasi-static tilt (``rate_deg_s``) until the uphill wheels unload (|LTR_La| >= 0.999).

    Returns the platform angle at wheel lift, interpolated within the last physics step.
    """
    sim = SprayerSim(cfg.replace(settle_s=0.0))
    try:
        th = math.radians(start_deg)
        sim.set_platform_tilt(th)
        for _ in range(int(4.0 * cfg.ctrl_hz)):        # settle at the start angle
            sim.step(_hold(sim))
        dth = math.radians(rate_deg_s) / cfg.ctrl_hz
        prev_th, prev_ltr = th, abs(sim.truth().ltr_la)
        while th < math.radians(max_deg):
            th += dth
            sim.set_platform_tilt(th)
            ltr = abs(sim.step(_hold(sim)).ltr_la)
            if ltr >= 0.999:
                f = (0.999 - prev_ltr) / max(ltr - prev_ltr, 1e-9)
                return math.degrees(prev_th + f * (th - prev_th))
            prev_th, prev_ltr = th, ltr
        return float("nan")
    finally:
        sim.close()


@dataclass(frozen=True)
class TurnResult:
    speed_mps: float
    radius_m: float            # fitted to the path
    lat_acc_mps2: float        # body-frame lateral acceleration (mean, truth)
    v2_over_r_mps2: float
    ltr_la: float              # mean simulated LTR
    max_tip_lift_m: float
    tip_up: bool


def steady_turn(cfg: SimConfig, speed_mps: float, steer_rad: float, duration_s: float = 25.0,
                measure_s: float = 8.0) -> TurnResult:
    """Drive a constant-steer circle; average over the last ``measure_s`` seconds."""
    sim = SprayerSim(cfg)
    try:
        n = int(duration_s * cfg.ctrl_hz)
        k = int(measure_s * cfg.ctrl_hz)
        xy, ay, ltr, v = [], [], [], []
        lift = 0.0
        tip = False
        for i in range(n):
            tr = sim.step(Command(speed_mps, steer_rad, sim.boom_height_m))
            tip |= tr.tip_up
            if i >= n - k:
                xy.append(tr.position_m[:2])
                ay.append(tr.lat_acc_mps2)
                ltr.append(tr.ltr_la)
                v.append(tr.speed_mps)
                lift = max(lift, float(tr.wheel_lift_m.max()))
        xy = np.array(xy)
        # algebraic circle fit (Kasa): x^2 + y^2 + D x + E y + F = 0
        A = np.c_[xy, np.ones(len(xy))]
        b = -(xy ** 2).sum(1)
        D, E, F = np.linalg.lstsq(A, b, rcond=None)[0]
        r = math.sqrt(D * D / 4 + E * E / 4 - F)
        vm = float(np.mean(v))
        return TurnResult(vm, r, float(np.mean(ay)), vm * vm / r, float(np.mean(ltr)), lift, tip)
    finally:
        sim.close()


@dataclass(frozen=True)
class Mode:
    freq_hz: float
    damping_ratio: float
    amplitude: float           # initial amplitude of this mode in the signal


def damped_modes(x: np.ndarray, dt: float, order: int = 6) -> list[Mode]:
    """Damped oscillatory modes of a free response by Prony's method.

    An AR(order) model x[n] = sum a_k x[n-k] + b fitted by least squares gives the poles z_k
    (roots of its characteristic polynomial); the complex amplitudes follow from the
    Vandermonde least squares x[n] = sum c_k z_k^n. Each conjugate pair is one mode:
    f = |arg z| / (2 pi dt), zeta = -ln|z| / |ln z|, amplitude 2|c|. Sorted by amplitude.
    """
    x = np.asarray(x, float)
    n = len(x)
    # affine AR: the constant absorbs the (unknown) equilibrium of the free response
    A = np.column_stack([x[order - k - 1:n - k - 1] for k in range(order)]
                        + [np.ones(n - order)])
    a = np.linalg.lstsq(A, x[order:], rcond=None)[0][:order]
    z = np.roots(np.r_[1.0, -a])
    V = np.column_stack([np.vander(z, n, increasing=True).T, np.ones(n)])
    c = np.linalg.lstsq(V, x.astype(complex), rcond=None)[0][:order]
    modes = []
    for zk, ck in zip(z, c):
        if zk.imag <= 1e-9:         # one of each conjugate pair; real poles are no oscillation
            continue
        s = np.log(zk) / dt
        modes.append(Mode(float(abs(s.imag) / (2 * math.pi)), float(-s.real / abs(s)),
                          float(2 * abs(ck))))
    return sorted(modes, key=lambda m_: -m_.amplitude)


def roll_release_modes(cfg: SimConfig, tilt_deg: float = 5.0, record_s: float = 8.0
                       ) -> list[Mode]:
    """Roll release test: hold the platform at ``tilt_deg``, release it to level at once,
    and identify the modes of the body roll's free response (20 Hz samples)."""
    sim = SprayerSim(cfg.replace(settle_s=0.0))
    try:
        sim.set_platform_tilt(math.radians(tilt_deg))
        for _ in range(int(5.0 * cfg.ctrl_hz)):
            sim.step(_hold(sim))
        sim.set_platform_tilt(0.0)
        roll = [sim.step(_hold(sim)).roll_rad for _ in range(int(record_s * cfg.ctrl_hz))]
    finally:
        sim.close()
    return damped_modes(np.array(roll), 1.0 / cfg.ctrl_hz)
