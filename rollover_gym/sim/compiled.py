"""The compiled physics step (issue 15.1): the bridge from :class:`SprayerSim` to the C
kernel ``rollover_gym.sim._substep`` (``rollover_gym/sim/_substep.c``).

The kernel runs the arithmetic of the tyres (:mod:`.tyres`), the joint forces
(:meth:`ChassisMixin._spring_forces <.chassis.ChassisMixin._spring_forces>`, with the slant
torque of :mod:`.boom`) and the active levelling's valve, and makes the same PyBullet calls
from C. The Python methods are the reference: the kernel mirrors them operation for
operation and tests/test_substep_c.py checks whole episodes bit for bit. The extension is
optional at install (no C compiler: the Python path runs, with the same results).

The constants are copied into the kernel when the masses or joints are (re)configured
(:meth:`KernelMixin._sync_kernel`); the state stays in the simulator's lists.
"""

from __future__ import annotations

import math

import pybullet as pb

from ..params import G_MPS2
from .boom import SLANT_COMPLIANCE_ZETA, SLANT_GYRO_KD, SLANT_GYRO_KP
from .chassis import BOOM_SERVO, DRIVE_KI, DRIVE_KP, STEER_2ZW, STEER_W2
from .patches import pack_patches
from .truth import SimulationDivergedError
from .tyres import NORMAL_UPDATE_M, RAY_ABOVE_M, RAY_BELOW_M
from .world import GROUND_GROUP

try:                        # optional at install (setuptools' optional extension)
    from . import _substep as _compiled
except ImportError:         # pragma: no cover - exercised where no compiler was found
    _compiled = None

SLANT_MODES = {"locked": 0.0, "passive": 1.0, "active": 2.0}


def compiled_available() -> bool:
    """Whether the C extension was built (``pip install`` with a C compiler)."""
    return _compiled is not None


class KernelMixin:
    """The compiled substep of :class:`~rollover_gym.sim.simulator.SprayerSim`.

    ``compiled_substep`` (class attribute, may be set per instance before a reset):
    ``True`` runs the C kernel where it is built, ``False`` the Python reference.
    """

    compiled_substep = True

    def _make_kernel(self) -> None:
        """A kernel for this episode's body (after the model is indexed)."""
        self._kernel = None
        if not (self.compiled_substep and _compiled is not None):
            return
        self._kernel = _compiled.Kernel(pb, self._client._client, self.robot,
                                        list(self.wheel_links), list(self.spring_joints),
                                        self._boom_centre_link, GROUND_GROUP,
                                        SimulationDivergedError)
        self._kernel_dirty = True

    def _sync_kernel(self) -> None:
        """Copy the constants into the kernel (after _configure_masses/_configure_joints)."""
        k = self._kernel
        k.configure_tyres(self._tyre_constants())
        k.configure_springs(self._spring_constants())
        k.configure_slant({"gyro_kp": SLANT_GYRO_KP, "gyro_kd": SLANT_GYRO_KD,
                           "rate_max": self.mp.boom_slant_rate_radps,
                           "range": self.mp.boom_slant_range_rad, "dt": self.dt})
        k.configure_run(self._run_constants())
        self._kernel_dirty = False

    def _tyre_constants(self) -> dict:
        m, terrain = self.mp, self.terrain
        return {
            "r_wheel": m.wheel_radius_m, "ray_above": RAY_ABOVE_M, "ray_below": RAY_BELOW_M,
            "kt": m.tyre_stiffness_npm, "ct": m.tyre_damping_nspm, "dt": self.dt,
            "normal_update_m": NORMAL_UPDATE_M, "smooth_normals": float(self._smooth_normals),
            "coefficients": [(tc.long_coeff, tc.corner_coeff, tc.mu, tc.sigma_x_m, tc.sigma_y_m,
                              tc.low_damping_s_per_m, tc.low_speed_mps)
                             for tc in self._tyre_coeffs],
            # the sum of waves and the features in C (_features.h)
            "amp": terrain._amp, "slope_x": terrain.sx, "slope_y": terrain.sy,
            "waves": terrain._waves if terrain._amp else [],
            "features": terrain.feature_pack if terrain.features else None,   # (in C)
            "patches": pack_patches(terrain.patches),   # (in C: patches.py::surface_index_at)
        }

    def _spring_constants(self) -> dict:
        m = self.mp
        (hold_w2, hold_2zw), (fold_w2, fold_2zw) = self._hold_gains, self._fold_gains
        return {
            "preload": [float(f) for f in self.bellows_preload_n],
            "bell_k": m.bellows_stiffness_npm, "bell_c": m.bellows_damping_nspm,
            "stroke": m.bellows_stroke_m,
            "arb": m.anti_roll_stiffness_nm_per_rad / (m.track_m * m.track_m),
            "bump_k": m.bump_stop_stiffness_npm, "slant_mode": SLANT_MODES[self._slant_mode],
            "roll_k": m.boom_roll_stiffness_nm_per_rad, "roll_c": m.boom_roll_damping_nms_per_rad,
            "trapeze_c": m.boom_trapeze_damping_nms_per_rad,
            "slant_range": m.boom_slant_range_rad, "roll_inertia": self._boom_roll_inertia,
            "slant_w": 2.0 * math.pi * m.boom_slant_servo_hz, "slant_zeta": SLANT_COMPLIANCE_ZETA,
            "ms": self.m_slosh, "slosh_free": float(self._slosh_free),
            "om_x": self.slosh_omega_x, "om_y": self.slosh_omega_y,
            "travel_x": self.slosh_travel_m[0], "travel_y": self.slosh_travel_m[1],
            "slosh_zeta": m.slosh_damping_ratio, "hold_w2": hold_w2, "hold_2zw": hold_2zw,
            "ml": self.m_liquid_links, "liquid_target": self._liquid_target, "g": G_MPS2,
            "fold_w2": fold_w2, "fold_2zw": fold_2zw, "fold_inertia": self._fold_inertia,
            "fold_target": self._fold_targets, "steer_inertia": self._steer_inertia,
            "steer_w2": STEER_W2, "steer_2zw": STEER_2ZW,
        }

    def _run_constants(self) -> dict:
        m = self.mp
        return {
            "steer_rate": m.steer_rate_radps, "boom_rate": m.boom_lift_rate_mps,
            "drive_tau": m.drive_time_constant_s, "accel_max": m.drive_accel_max_mps2,
            "brake_max": m.brake_decel_max_mps2, "drive_kp": DRIVE_KP, "drive_ki": DRIVE_KI,
            "drive_force_max": m.drive_force_max_n, "brake_force_max": m.brake_force_max_n,
            "wheelbase": m.wheelbase_m, "half_track": 0.5 * m.track_m,
            "boom_drop": m.boom_nozzle_drop_m, "boom_pivot_z": m.boom_pivot_z_m,
            "boom_arm_l": m.boom_arm_length_m, "level_tau": m.boom_levelling_time_constant_s,
            "level_every": float(self._level_every), "n_sub": float(self.n_sub),
            "active_levelling": float(self._slant_mode == "active"),
            "pb": pb, "client_id": self._client._client, "boom_servo": BOOM_SERVO,
            "boom_joints": [self.joint["boom_lift"], self.joint["boom_level"]],
        }

    def _run_substeps(self, cmd, first: int, last: int) -> None:
        """Physics steps ``first`` .. ``last - 1`` of a control period (``_sub_i``), with
        ``t_s`` advanced after each: in the kernel (SprayerSim._substep with its LTR trace,
        base read and levelling, mirrored in C) or in Python."""
        k = self._kernel
        if k is not None and last > first:
            if self._kernel_dirty:
                self._sync_kernel()
            k.run(self, float(cmd.speed_mps), float(cmd.steer_rad), float(cmd.boom_height_m),
                  first, last - first)
            return
        for i in range(first, last):
            self._sub_i = i
            self._substep(cmd)
            self.t_s += self.dt

    def _compiled_forces(self) -> None:
        """The tyre and joint forces of one physics step through the kernel (applied)."""
        if self._kernel_dirty:
            self._sync_kernel()
        k = self._kernel
        v = k.tyres(self._drive_force_per_wheel(), self._loads, self._lifts, self._ex, self._ey,
                    self._contact_pts, self._normal_cache, self.t_s)
        if v is not None:
            self._wheel_speed_mps = v          # what the drive's speed loop sees
        tl, tr = self._steer_targets
        self._spring_q = k.springs(self._slant_anchor, self._slant_anchor_rate, tl, tr)
