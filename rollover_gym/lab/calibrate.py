"""Virtual static test campaign (seed §2.4.1) -> the estimator's parameter maps.

For the six configurations (tank empty / half / full x boom folded / unfolded) and
several boom heights (cylinder outputs x), the machine stands on the virtual tilt table
(:meth:`SprayerSim.set_platform_tilt`) and its wheel loads are read, as the seed reads its
weighing scales:

* flat:            L_r = L (1 + LTR_Lo) / 2              (moment balance about the rear axle)
* pitched by a_p:  H = (LTR_Lo(a_p) - LTR_Lo(0)) L / (2 tan a_p)   (axle-load method)
* rolled by a_r:   the estimator's roll model at rest gives LTR_La = -(2H/T) sin(phi) and
                   k_r phi cos(phi) / (m H) = g sin(a_r), so k_r = m g H sin(a_r)/(phi cos phi)
                   with sin(phi) = -LTR_La T / (2H) (least squares over the angles)
* pitch stiffness: the same with the (corrected) pitch model.
* lean per unit LTR_La: the body's roll on its tyres (IMU roll - bellows roll - table
                   angle) and on tyres + suspension (IMU roll - table angle), per unit of
                   LTR_La (least squares through the flat point). The estimator removes it
                   from the IMU roll to leave the terrain's bank: k_r already holds the
                   compliance (it maps the table angle to LTR_La), so the lean must not be
                   counted a second time in the bank and the forcing (issue 13.1).
* inertias:        composite inertia about the CoG from the URDF's links (the "CAD model").

H(x), L_r(x), the inertias and stiffnesses are fitted as quadratics in x per
configuration; the maps go to ``estimator/data/calibration.json``.
"""

from __future__ import annotations

import json
import math
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from estimator.atomic import save_figure
from estimator.ltr import suspension_angles
from estimator.params import DEFAULT_MAPS, MAPS_VERSION, TANK_LEVELS

from ..params import G_MPS2, MachineParams
from ..sim import Command, SensorConfig, SimConfig, SprayerSim

BOOM_HEIGHTS_M = (0.5, 1.0, 1.6, 2.2, 2.7, 3.15)
ROLL_ANGLES_DEG = (3.0, 6.0)
PITCH_ANGLE_DEG = 4.0
# a tilt's settle: the full tank's slosh and the unfolded boom's slant levelling still
# swing LTR_La by +-0.005 (3 %) 10 s after a tilt, steady to 1e-4 after ~24 s; with 10 s the
# k_r points of the unfolded full tank scattered by 3 % about their fit (the estimate read
# 3-4 % low on a 25 % contour, issue 13), hence 30 s
SETTLE_S = 30.0
DAMPING_RATIO = 0.5       # roll / pitch restoring damping: "expert feedback" (seed §3.1)
POLY_DEGREE = 2


@dataclass(frozen=True)
class StaticPoint:
    tank_fill: float
    boom_folded: bool
    boom_height_m: float
    x_m: float
    m: float
    L_r: float
    H: float
    k_r: float
    k_p: float
    I: tuple[float, float, float]
    lean_tyre: float = 0.0      # [rad per unit LTR_La] body roll on the tyres
    lean_body: float = 0.0      # [rad per unit LTR_La] on the tyres and the suspension


def composite_inertia(sim: SprayerSim) -> tuple[float, float, float]:
    """(I_x, I_y, I_z) about the machine's CoG in the vehicle frame, from the URDF links."""
    p = sim.client
    mass, cog_v = sim.link_mass_and_cog()
    origin, R, _, _ = sim.base_state
    cog = origin + R @ cog_v
    total = np.zeros((3, 3))
    for link in [-1] + list(range(p.getNumJoints(sim.robot))):
        info = p.getDynamicsInfo(sim.robot, link)
        m_k, diag = info[0], np.asarray(info[2])
        if link < 0:
            pos, orn = p.getBasePositionAndOrientation(sim.robot)
        else:
            st = p.getLinkState(sim.robot, link, computeForwardKinematics=1)
            pos, orn = st[0], st[1]
        Rk = np.asarray(p.getMatrixFromQuaternion(orn)).reshape(3, 3)
        d = np.asarray(pos) - cog
        total += Rk @ np.diag(diag) @ Rk.T + m_k * (np.dot(d, d) * np.eye(3) - np.outer(d, d))
    body = R.T @ total @ R
    return float(body[0, 0]), float(body[1, 1]), float(body[2, 2])


def _settle(sim: SprayerSim, seconds: float):
    tr = None
    for _ in range(int(seconds * sim.config.ctrl_hz)):
        tr = sim.step(Command(0.0, 0.0, sim.boom_height_m))
    return tr


def static_point(args: tuple[float, bool, float]) -> StaticPoint:
    """The tilt-table sequence for one configuration and boom height."""
    fill, folded, h = args
    mp = MachineParams()
    cfg = SimConfig(tank_fill=fill, boom_folded=folded, boom_height_m=h, settle_s=0.0,
                    sensors=SensorConfig(noise=False))
    sim = SprayerSim(cfg)
    try:
        L, T = mp.wheelbase_m, mp.track_m
        flat = _settle(sim, SETTLE_S)
        inertia = composite_inertia(sim)
        m = flat.total_mass_kg
        L_r = L * (1.0 + flat.ltr_lo) / 2.0
        ap = math.radians(PITCH_ANGLE_DEG)
        sim.set_platform_tilt(0.0, ap)
        pitched = _settle(sim, SETTLE_S)
        H = (pitched.ltr_lo - flat.ltr_lo) * L / (2.0 * math.tan(ap))
        L_f = L - L_r
        # pitch stiffness with the corrected pitch model at rest:
        # LTR_Lo = (2/L)(-H sin phi + (L_r - L_f)/2),  k_p phi cos phi/(m H) = -g sin a_p
        sphi = ((L_r - L_f) / 2.0 - pitched.ltr_lo * L / 2.0) / H
        phi = math.asin(max(-1.0, min(1.0, sphi)))
        k_p = -m * G_MPS2 * H * math.sin(ap) / (phi * math.cos(phi))
        num = den = 0.0
        lean = _LeanFit(flat, _lean_angles(sim, 0.0, L, T))
        for a_deg in ROLL_ANGLES_DEG:
            ar = math.radians(a_deg)
            sim.set_platform_tilt(ar, 0.0)
            rolled = _settle(sim, SETTLE_S)
            phi = math.asin(max(-1.0, min(1.0, -rolled.ltr_la * T / (2.0 * H))))
            y = phi * math.cos(phi)
            num += m * G_MPS2 * H * math.sin(ar) * y
            den += y * y
            lean.add(rolled, _lean_angles(sim, ar, L, T))
        return StaticPoint(fill, folded, h, mp.cylinder_output_m(h), m, L_r, H, num / den, k_p,
                           inertia, *lean.coefficients())
    finally:
        sim.close()


def _lean_angles(sim: SprayerSim, table_rad: float, wheelbase_m: float,
                 track_m: float) -> tuple[float, float]:
    """(roll on the tyres, roll on tyres + suspension) [rad] beyond the table's angle, from
    the exact IMU roll and bellows (the estimator's own definition of the suspension roll)."""
    meas = sim.exact_measurement()
    susp_roll, _ = suspension_angles([meas[f"bellows_{c}_m"] for c in ("fl", "fr", "rl", "rr")],
                                     track_m, wheelbase_m)
    body = meas["roll_rad"] - table_rad
    return body - susp_roll, body


class _LeanFit:
    """Least squares of -lean = c LTR_La through the flat point (c >= 0: the body rolls
    towards the loaded side, LTR_La < 0 when the left is higher and the roll > 0)."""

    def __init__(self, flat, flat_angles: tuple[float, float]):
        self.ltr0, self.angles0 = flat.ltr_la, flat_angles
        self.sums = [0.0, 0.0]
        self.den = 0.0

    def add(self, rolled, angles: tuple[float, float]) -> None:
        d_ltr = rolled.ltr_la - self.ltr0
        for i in range(2):
            self.sums[i] -= (angles[i] - self.angles0[i]) * d_ltr
        self.den += d_ltr * d_ltr

    def coefficients(self) -> tuple[float, float]:
        return tuple(max(0.0, s / self.den) for s in self.sums)


def run_campaign(workers: int = 2, progress: bool = False) -> list[StaticPoint]:
    """The static points of every configuration x boom height (tqdm bar with ``progress``)."""
    from tqdm import tqdm
    jobs = [(f, fo, h) for fo in (True, False) for f in TANK_LEVELS for h in BOOM_HEIGHTS_M]
    bar = dict(total=len(jobs), disable=not progress, desc="static tests", unit="test")
    if workers <= 1:
        return [static_point(j) for j in tqdm(jobs, **bar)]
    with ProcessPoolExecutor(max_workers=workers) as ex:
        return list(tqdm(ex.map(static_point, jobs), **bar))


def fit_maps(points: list[StaticPoint]) -> tuple[dict, list[str]]:
    """Quadratic fits in x per configuration; returns the map file content and a report."""
    mp = MachineParams()
    configs, report = [], []
    for folded in (True, False):
        for fill in TANK_LEVELS:
            pts = [q for q in points if q.boom_folded == folded and q.tank_fill == fill]
            x = np.array([q.x_m for q in pts])
            entry = {"tank_fill": fill, "boom_folded": folded, "m": float(np.mean([q.m for q in pts])),
                     "T_l": mp.track_m / 2.0, "T_r": mp.track_m / 2.0,
                     "wheelbase_m": mp.wheelbase_m, "x_range": [float(x.min()), float(x.max())],
                     "damping_ratio": DAMPING_RATIO}
            series = {"H": [q.H for q in pts], "L_r": [q.L_r for q in pts],
                      "I_x": [q.I[0] for q in pts], "I_y": [q.I[1] for q in pts],
                      "I_z": [q.I[2] for q in pts], "k_r": [q.k_r for q in pts],
                      "k_p": [q.k_p for q in pts], "lean_tyre": [q.lean_tyre for q in pts],
                      "lean_body": [q.lean_body for q in pts]}
            for name, ys in series.items():
                ys = np.array(ys)
                coef = np.polyfit(x, ys, POLY_DEGREE)
                entry[f"{name}_poly"] = [float(c) for c in coef]
                res = ys - np.polyval(coef, x)
                report.append(f"{'folded' if folded else 'unfolded':8s} tank {fill:4.0%}  {name:4s} "
                              f"range {ys.min():12.5g} .. {ys.max():12.5g}  fit residual max "
                              f"{np.abs(res).max():.3g} ({np.abs(res).max() / np.abs(ys).mean():.2%})")
            configs.append(entry)
    data = {"version": MAPS_VERSION,
            "source": "rollover-gym calibrate: virtual static campaign (seed §2.4.1) on the "
                      "simulator's tilt table",
            "boom_heights_m": list(BOOM_HEIGHTS_M), "roll_angles_deg": list(ROLL_ANGLES_DEG),
            "pitch_angle_deg": PITCH_ANGLE_DEG, "settle_s": SETTLE_S,
            "configurations": configs,
            "points": [q.__dict__ | {"I": list(q.I)} for q in points]}
    return data, report


def plot_figure10(data: dict, out_png: Path) -> None:
    """The seed's Figure 10: H and L_r against the cylinder output x for the three masses."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(11, 4.2))
    colors = {0.0: "tab:green", 0.5: "tab:orange", 1.0: "tab:blue"}
    for c in data["configurations"]:
        xs = np.linspace(*c["x_range"], 50)
        ls = "-" if not c["boom_folded"] else "--"
        label = f"{c['m'] / 1000:.1f} t, boom {'folded' if c['boom_folded'] else 'unfolded'}"
        pts = [q for q in data["points"] if q["tank_fill"] == c["tank_fill"]
               and q["boom_folded"] == c["boom_folded"]]
        for ax, key in ((axes[0], "H"), (axes[1], "L_r")):
            ax.plot(xs, np.polyval(c[f"{key}_poly"], xs), ls, color=colors[c["tank_fill"]],
                    label=label)
            ax.plot([q["x_m"] for q in pts], [q[key] for q in pts], "o",
                    color=colors[c["tank_fill"]], ms=3)
    axes[0].set_ylabel("H: CoG height above ground [m]")
    axes[1].set_ylabel("L_r: CoG ahead of the rear axle [m]")
    for ax in axes:
        ax.set_xlabel("implement cylinder output x [m]")
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=7)
    fig.suptitle("Centre of gravity vs implement cylinder output (virtual static tests; "
                 "cf. seed Figure 10)")
    fig.tight_layout()
    save_figure(fig, out_png, dpi=110)
    plt.close(fig)


def write_maps(data: dict, path: Path = DEFAULT_MAPS) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(".tmp")
    tmp.write_text(json.dumps(data, indent=1) + "\n")
    tmp.replace(path)
    return path
