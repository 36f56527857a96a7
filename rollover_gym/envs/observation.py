"""The observation layout (name, bounds, unit) and its assembly from sensors, driver,
path and estimator. The table is the one source of ``obs_names`` and the space's bounds."""

from __future__ import annotations

import math

import numpy as np
from gymnasium import spaces

from ..params import G_MPS2

OBS_MODES = ("estimator", "no_estimator", "privileged")

# (name, low, high, unit) -- the observation layout; values are clipped to the bounds
BASE_OBS = [
    ("speed_mps", -5.0, 10.0, "m/s"), ("acc_x_mps2", -30.0, 30.0, "m/s^2"),
    ("acc_y_mps2", -30.0, 30.0, "m/s^2"), ("yaw_rate_radps", -3.0, 3.0, "rad/s"),
    ("roll_rad", -1.6, 1.6, "rad"), ("pitch_rad", -1.6, 1.6, "rad"),
    ("steer_rad", -0.7, 0.7, "rad"), ("cylinder_output_m", -0.1, 1.2, "m"),
    ("driver_speed", -1.0, 1.0, "action units"), ("driver_steer", -1.0, 1.0, "action units"),
    ("driver_boom", -1.0, 1.0, "action units"),
    ("lateral_error_m", -20.0, 20.0, "m"), ("heading_error_rad", -math.pi, math.pi, "rad"),
    ("curvature_now_1pm", -0.5, 0.5, "1/m"), ("curvature_ahead_1pm", -0.5, 0.5, "1/m"),
    ("curvature_far_1pm", -0.5, 0.5, "1/m"), ("speed_intent_mps", 0.0, 10.0, "m/s"),
    ("tank_fill", 0.0, 1.0, "-"), ("boom_folded", 0.0, 1.0, "-"),
    ("boom_tip_left_m", 0.0, 5.0, "m"), ("boom_tip_right_m", 0.0, 5.0, "m"),
]
EST_OBS = [("ltr_la_est", -1.0, 1.0, "-"), ("ltr_lo_est", -1.0, 1.0, "-"),
           ("ltr_pred_max", 0.0, 1.0, "-"), ("beta_est_rad", -1.0, 1.0, "rad"),
           ("cornering_stiffness_per_weight", 0.0, 20.0, "1/rad"),
           ("time_to_limit_s", 0.0, 10.0, "s")]
TRUE_OBS = [("ltr_la_true", -1.0, 1.0, "-"), ("ltr_lo_true", -1.0, 1.0, "-")]


def observation_layout(obs_mode: str) -> list[tuple[str, float, float, str]]:
    """The rows of the observation for ``obs_mode`` (see the env's docstring table)."""
    if obs_mode not in OBS_MODES:
        raise ValueError(f"obs_mode = {obs_mode!r}; allowed: {list(OBS_MODES)}")
    layout = list(BASE_OBS)
    if obs_mode != "no_estimator":
        layout += EST_OBS
    if obs_mode == "privileged":
        layout += TRUE_OBS
    return layout


class ObservationBuilder:
    """Bounds, names and the assembly of one observation vector for an ``obs_mode``."""

    def __init__(self, obs_mode: str, horizon_s: float):
        layout = observation_layout(obs_mode)
        self.obs_mode = obs_mode
        self.horizon_s = horizon_s
        self.names = [n for n, *_ in layout]
        self.lo = np.array([lo for _, lo, _, _ in layout], np.float32)
        self.hi = np.array([hi for _, _, hi, _ in layout], np.float32)

    def space(self) -> spaces.Box:
        return spaces.Box(self.lo, self.hi, dtype=np.float32)

    def build(self, meas: dict, driver_action, path_errors, curvatures, speed_intent_mps,
              boom_folded: bool, estimate=None, total_mass_kg: float = 0.0,
              truth=None) -> np.ndarray:
        """One observation (float32, clipped to the bounds): ``path_errors`` = (lateral,
        heading), ``curvatures`` = (here, lookahead/2, lookahead), ``estimate`` the
        estimator's output and ``truth`` the simulator's (privileged mode)."""
        e_lat, e_head = path_errors
        vals = [meas["speed_mps"], meas["acc_x_mps2"], meas["acc_y_mps2"],
                meas["yaw_rate_radps"], meas["roll_rad"], meas["pitch_rad"], meas["steer_rad"],
                meas["cylinder_output_m"], *driver_action, e_lat, e_head, *curvatures,
                speed_intent_mps, meas["tank_fill"], float(boom_folded),
                meas["boom_tip_left_m"], meas["boom_tip_right_m"]]
        if self.obs_mode != "no_estimator":
            e = estimate
            mg = total_mass_kg * G_MPS2
            ttl = e.time_to_limit_s if math.isfinite(e.time_to_limit_s) else self.horizon_s
            vals += [e.ltr_la, e.ltr_lo, e.ltr_pred_max, e.beta, e.cornering_stiffness / mg,
                     min(ttl, self.horizon_s)]
        if self.obs_mode == "privileged":
            vals += [truth.ltr_la, truth.ltr_lo]
        return np.clip(np.asarray(vals, dtype=np.float32), self.lo, self.hi)
