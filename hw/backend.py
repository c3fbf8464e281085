"""The ``can`` robot backend (``hound-deploy --hw can0[,can1,...]``): HOUND's motor drivers and
IMU on real CAN channels, through python-can (SocketCAN by default)."""

from __future__ import annotations

from pathlib import Path

from hound_deploy import timebase
from hound_deploy.backends import OpenedRobot, RobotBackend, RobotOptions
from hound_deploy.errors import HoundInputError
from hw.can_robot import CanRobot
from hw.config import HardwareConfig, load_config

DEFAULT_INTERFACE = "socketcan"
VIRTUAL_INTERFACES = ("virtual", "socketpair")
"""python-can interfaces with no adapter behind them (only a simulated robot can answer)."""
SYSFS_NET = Path("/sys/class/net")


def is_virtual_channel(interface: str, channel: str) -> bool:
    """True where no CAN adapter is behind ``channel``: a python-can virtual interface, or a
    SocketCAN device the kernel lists as virtual (vcan), not one on a bus such as USB or PCI."""
    if interface in VIRTUAL_INTERFACES:
        return True
    if interface != "socketcan":
        return False
    try:
        return "/devices/virtual/" in str((SYSFS_NET / channel).resolve(strict=True))
    except OSError:
        return False


class CanBackend(RobotBackend):
    config: HardwareConfig

    def prepare(self, options: RobotOptions) -> None:
        if flags := options.simulation_only():
            raise HoundInputError(f"{', '.join(flags)} needs --hw sim")
        self.config = load_config(options.config_path).with_channels(list(options.channels),
                                                                     options.interface or DEFAULT_INTERFACE)
        self.start_timeout = options.start_timeout
        real = [ch for ch in self.config.channels if not is_virtual_channel(self.config.interface, ch)]
        self.simulated = not real
        if real and timebase.factor() != 1.0:
            raise HoundInputError(f"realtime factor {timebase.factor():g}: slow motion is for a simulated robot, and "
                                  f"{', '.join(real)} ({self.config.interface}) is not a virtual channel; a robot "
                                  "runs at 1 (unset HOUND_REALTIME_FACTOR, drop --realtime-factor)")

    def open(self, can_log: str | None = None) -> OpenedRobot:
        robot = CanRobot(self.config, can_log=can_log, start_timeout=self.start_timeout)
        return OpenedRobot(robot)
