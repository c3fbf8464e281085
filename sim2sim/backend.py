"""The ``sim`` robot backend (``hound-deploy --hw sim``): the simulated HOUND in a process of its
own (``SimProcess``), answering on socket-pair CAN links as the robot's drivers answer on CAN."""

from __future__ import annotations

import dataclasses

from hound_deploy.backends import OpenedRobot, RobotBackend, RobotOptions
from hound_deploy.errors import HoundInputError
from hw.can_robot import CanRobot
from hw.config import HardwareConfig, load_config
from sim2sim.actuator_params import load_params
from sim2sim.bus_robot import validate_fault
from sim2sim.sim_process import SimProcess

SIM_CHANNEL = "hound-sim"
SIM_REPLY_TIMEOUT = 0.004
"""s: the simulated drivers answer from a Python process sharing this machine's CPUs."""
SIM_MISS_BUDGET = 10
"""Misses in a row (100 ms) before a simulated motor counts as lost."""
SIM_IMU_STALE_S = 0.05


def simulated_config(config: HardwareConfig, channel: str = SIM_CHANNEL) -> HardwareConfig:
    """``config`` for the simulated robot: one socket-pair link, with the roomier reply timeout,
    miss budget and IMU stale limit a simulator on shared CPUs needs (the robot's file keeps its own)."""
    sim = config.with_channels([channel], "socketpair")
    return dataclasses.replace(sim, reply_timeout=max(config.reply_timeout, SIM_REPLY_TIMEOUT),
                               miss_budget=max(config.miss_budget, SIM_MISS_BUDGET),
                               imu=dataclasses.replace(sim.imu, stale_after=max(sim.imu.stale_after, SIM_IMU_STALE_S)))


class SimBackend(RobotBackend):
    config: HardwareConfig
    simulated = True

    def prepare(self, options: RobotOptions) -> None:
        for at, spec in options.sim_faults:
            try:
                validate_fault(spec)
            except ValueError as e:
                raise HoundInputError(f"--sim-fault {spec}@{at:g}: {e}") from None
        if options.sim_params is not None:
            load_params(options.sim_params)  # checked here: bad input before anything starts
        self.options = options
        self.config = simulated_config(load_config(options.config_path))

    def open(self, can_log: str | None = None) -> OpenedRobot:
        o = self.options
        sim = SimProcess(self.config.channels, o.config_path, fixed_base=o.sim_fixed_base, params_path=o.sim_params,
                         stance=o.sim_stance, start_timeout=o.start_timeout).start()
        try:
            robot = CanRobot(self.config, buses=sim.buses, can_log=can_log, start_timeout=o.start_timeout)
        except BaseException:
            sim.stop()
            raise
        return OpenedRobot(robot, truth=sim.truth, processes=(sim.pid,), apply_fault=sim.apply_fault, close=sim.stop)
