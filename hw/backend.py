"""The ``can`` robot backend (``hound-deploy --hw can0[,can1,...]``): HOUND's motor drivers and
IMU on real CAN channels, through python-can (SocketCAN by default)."""

from __future__ import annotations

from hound_deploy.backends import OpenedRobot, RobotBackend, RobotOptions
from hound_deploy.errors import HoundInputError
from hw.can_robot import CanRobot
from hw.config import HardwareConfig, load_config

DEFAULT_INTERFACE = "socketcan"


class CanBackend(RobotBackend):
    config: HardwareConfig

    def prepare(self, options: RobotOptions) -> None:
        if options.sim_faults:
            raise HoundInputError("--sim-fault needs --hw sim")
        self.config = load_config(options.config_path).with_channels(list(options.channels),
                                                                     options.interface or DEFAULT_INTERFACE)
        self.start_timeout = options.start_timeout

    def open(self, can_log: str | None = None) -> OpenedRobot:
        robot = CanRobot(self.config, can_log=can_log, start_timeout=self.start_timeout)
        return OpenedRobot(robot)
