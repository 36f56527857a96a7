"""The lab's one drive loop on the bare simulator (no env): the pure-pursuit driver along
a route at a constant speed, the boom on a schedule. The env's loop is
:func:`controllers.run_episode`; replaying a log's commands is :mod:`.replay`."""

from __future__ import annotations

from typing import Callable

from ..envs.driver import PurePursuitDriver
from ..scenarios.route import Path
from ..sim import Command, SprayerSim, Truth


def drive_route(sim: SprayerSim, route: Path, speed_mps: float,
                boom_at: Callable[[float], float], n_steps: int,
                on_step: Callable[[Truth], None], stop_at_end: bool = False) -> None:
    """``n_steps`` control steps: read the sensors, steer, command (speed, steering, boom
    height ``boom_at(t)``), step, then ``on_step(truth)``. With ``stop_at_end`` the loop
    ends 1 m before the route's end."""
    driver = PurePursuitDriver(sim.mp, route, ctrl_dt_s=1.0 / sim.config.ctrl_hz)
    for _ in range(n_steps):
        meas = sim.read_sensors()
        steer, s = driver.steer(meas["rtk_x_m"], meas["rtk_y_m"], meas["yaw_rad"],
                                meas["speed_mps"])
        if stop_at_end and s >= route.length_m - 1.0:
            break
        on_step(sim.step(Command(speed_mps, steer, boom_at(sim.t_s))))
