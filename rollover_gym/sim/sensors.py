"""The sensor suite of seed §2.3: one channel table, exact and noisy readings."""

from __future__ import annotations

import numpy as np

from .channels import MEASUREMENT_CHANNELS  # noqa: F401 (re-exported)
from .config import SensorChannel
from .frames import euler_zyx



class SensorMixin:
    """Exact and noisy sensor readings of :class:`SprayerSim` (sample-and-hold per channel)."""

    def exact_measurement(self, boom_tips: bool = True) -> dict[str, float]:
        """Noise-free sensor readings (the state the sensors measure). ``boom_tips=False``:
        the two boom-height rays are not cast (their entries NaN; :meth:`read_sensors`
        with noise replaces them by the levelling's own samples)."""
        m = self.mp
        origin, R, v, w = self._base
        roll, pitch, yaw = euler_zyx(self._platform_R @ R)   # attitude to gravity
        vb = R.T @ v
        f = R.T @ (self.axle_acc_world - self.gravity)  # specific force (what an IMU reads)
        q = self._spring_q
        bell = [m.bellows_nominal_height_m - qi for qi in q[:4]]
        steer_cyl = m.steer_cylinder_length_m(self.steer_rad)
        tips = self._boom_sensor_distances() if boom_tips else (float("nan"), float("nan"))
        return {
            "t_s": self.t_s, "speed_mps": float(vb[0]), "vel_lat_mps": float(vb[1]),
            "acc_x_mps2": float(f[0]), "acc_y_mps2": float(f[1]), "acc_z_mps2": float(f[2]),
            "yaw_rate_radps": float((R.T @ w)[2]), "roll_rad": roll, "pitch_rad": pitch,
            "yaw_rad": yaw, "rtk_x_m": float(origin[0]), "rtk_y_m": float(origin[1]),
            "rtk_z_m": float(origin[2]), "steer_cylinder_m": steer_cyl,
            "steer_rad": m.steer_from_cylinder_rad(steer_cyl),
            "cylinder_output_m": m.cylinder_output_m(self.boom_height_m),
            "bellows_fl_m": float(bell[0]), "bellows_fr_m": float(bell[1]),
            "bellows_rl_m": float(bell[2]), "bellows_rr_m": float(bell[3]),
            "tank_fill": self.tank_fill,
            "boom_tip_left_m": float(tips[0]), "boom_tip_right_m": float(tips[1]),
        }

    _GROUPS = {
        "imu_velocity": ("speed_mps", "vel_lat_mps"),
        "imu_accel": ("acc_x_mps2", "acc_y_mps2", "acc_z_mps2"),
        "imu_gyro": ("yaw_rate_radps",),
        "imu_angle": ("roll_rad", "pitch_rad", "yaw_rad"),
        "rtk_position": ("rtk_x_m", "rtk_y_m", "rtk_z_m"),
        "steer_cylinder": ("steer_cylinder_m",),
        "boom_cylinder": ("cylinder_output_m",),
        "bellows": ("bellows_fl_m", "bellows_fr_m", "bellows_rl_m", "bellows_rr_m"),
    }

    def read_sensors(self) -> dict[str, float]:
        """Sensor readings with noise, bias and sample-and-hold at each channel's rate."""
        sc = self.config.sensors
        if not sc.noise:
            return self.exact_measurement()
        exact = self.exact_measurement(boom_tips=False)   # (the rays: ~30 us per step)
        out = dict(exact)
        for group, keys in self._GROUPS.items():
            ch: SensorChannel = getattr(sc, group)
            last = self._sensor_hold.get(group)
            if last is None or self.t_s - last[0] >= 1.0 / ch.rate_hz - 1e-9:
                vals = ch.apply(np.array([exact[k] for k in keys]), self.rng)
                last = (self.t_s, vals)
                self._sensor_hold[group] = last
            for k, v in zip(keys, last[1]):
                out[k] = float(v)
        # the boom-height sensors: the levelling controller's own samples (same sensors)
        out["boom_tip_left_m"], out["boom_tip_right_m"] = (float(v) for v in self._boom_reading)
        out["steer_rad"] = self.mp.steer_from_cylinder_rad(out["steer_cylinder_m"])
        return out
