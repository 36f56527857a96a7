"""A worked example of plugging your own work into ``rollover-gym bench``.

    PYTHONPATH=examples rollover-gym bench --suite accident \
        --controllers driver,mpc,my_preventer:CautiousDriver \
        --estimator my_preventer:RigidLTREstimator --out out/my_bench

* ``CautiousDriver`` is a preventer: anything with ``reset(*, seed, env_info)``,
  ``act(obs, info) -> action`` and ``stats() -> dict`` (``controllers.Controller``),
  constructed as ``CautiousDriver(env)``. Here: the driver's command with the speed capped
  where the path ahead is curved (a rule of thumb, no model).
* ``RigidLTREstimator`` is an estimator scored against the simulated strain gauges: built as
  ``RigidLTREstimator(env)``, fed every step's sensor readings through
  ``update(measurement) -> {"ltr_la": ..., "ltr_lo": ...}``. Here: the classic rigid-body
  estimate LTR_La = -2 h a_y / (T g) from the lateral accelerometer, with a fixed CoG height
  (no implement-dependent parameters: what the seed's estimator improves on).
"""

from __future__ import annotations

import numpy as np

from controllers.base import TimedController
from rollover_gym.envs.actions import ActionMap
from rollover_gym.params import G_MPS2

G = G_MPS2


class CautiousDriver(TimedController):
    """The driver, but at most ``a_lat_max`` of centripetal acceleration on the curvature
    ahead: v <= sqrt(a_lat_max / |kappa|)."""

    def __init__(self, env, a_lat_max_mps2: float = 1.2):
        super().__init__(env)
        self.a_lat_max = a_lat_max_mps2
        self._ix = self.ctx.obs_index

    def _act(self, obs, info):
        a = np.asarray(info["driver_action"], dtype=float).copy()
        kappa = max(abs(obs[self._ix[k]]) for k in
                    ("curvature_now_1pm", "curvature_ahead_1pm", "curvature_far_1pm"))
        if kappa > 1e-4:
            v_cap = np.sqrt(self.a_lat_max / kappa)
            a[0] = min(a[0], self.ctx.actions.norm_speed(v_cap))
        return ActionMap.from_absolute(a, np.asarray(info["driver_action"], dtype=float),
                                       self.ctx.action_mode)


class RigidLTREstimator:
    """LTR_La = -2 h a_y / (T g), LTR_Lo = -2 h a_x / (L g) (rigid vehicle, roll centre on
    the ground, specific forces of the IMU), h fixed."""

    def __init__(self, env, cog_height_m: float = 1.9):
        self.h = cog_height_m
        mp = env.unwrapped.control_context().machine
        self.track, self.wheelbase = mp.track_m, mp.wheelbase_m

    def reset(self) -> None:
        pass

    def update(self, meas: dict) -> dict:
        # a lateral specific force to the left (+y) loads the right wheels: LTR_La < 0
        la = -2.0 * self.h * meas["acc_y_mps2"] / (self.track * G)
        lo = -2.0 * self.h * meas["acc_x_mps2"] / (self.wheelbase * G)
        return {"ltr_la": float(np.clip(la, -1, 1)), "ltr_lo": float(np.clip(lo, -1, 1))}
