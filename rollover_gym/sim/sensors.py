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
        hold = self._sensor_hold
        due = tuple(group for group in self._GROUPS
                    if group not in hold or self.t_s - hold[group][0]
                    >= 1.0 / getattr(sc, group).rate_hz - 1e-9)
        if due:
            self._resample(due, exact)
        out = dict(exact)
        for group, keys in self._GROUPS.items():
            out.update(zip(keys, hold[group][1]))
        # the boom-height sensors: the levelling controller's own samples (same sensors)
        out["boom_tip_left_m"], out["boom_tip_right_m"] = (float(v) for v in self._boom_reading)
        out["steer_rad"] = self.mp.steer_from_cylinder_rad(out["steer_cylinder_m"])
        return out

    def _resample(self, due: tuple, exact: dict) -> None:
        """New samples of the ``due`` groups: :meth:`SensorChannel.apply` of each in turn
        (bias, N(0, noise_std), resolution), with the noise of all of them from one draw of
        the generator (the same numbers: ``normal(0, s, n)`` is ``0 + s z`` on the next n
        standard normals)."""
        plan = self._sample_plans.get(due)
        if plan is None:
            plan = self._sample_plans[due] = self._sample_plan(due)
        keys, bias, std, noisy, parts = plan
        vals = np.array([exact[k] for k in keys]) + bias
        if len(noisy):
            vals[noisy] = vals[noisy] + (0.0 + std[noisy] * self.rng.standard_normal(len(noisy)))
        for sl, res in parts:
            if res > 0:
                vals[sl] = np.round(vals[sl] / res) * res
        values = vals.tolist()
        for (sl, _), group in zip(parts, due):
            self._sensor_hold[group] = (self.t_s, values[sl])

    def _sample_plan(self, due: tuple):
        """The keys, per-value bias and noise, the indices with noise and each group's
        slice and resolution of one resampling of ``due``."""
        sc = self.config.sensors
        keys, bias, std, parts = [], [], [], []
        for group in due:
            ch: SensorChannel = getattr(sc, group)
            n = len(self._GROUPS[group])
            parts.append((slice(len(keys), len(keys) + n), ch.resolution))
            keys += self._GROUPS[group]
            bias += [ch.bias] * n
            std += [ch.noise_std] * n
        std = np.array(std)
        return keys, np.array(bias), std, np.flatnonzero(std > 0), parts
