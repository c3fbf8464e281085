"""Typed hardware configuration: buses, motor ids, frame ranges, transmission, IMU.

Loaded from TOML (``hw/config/hound.toml`` is the default, documented there); every entry is
checked and a bad file raises ``ConfigError`` naming the entry.  Motors are named by the joint
they drive (``hound_deploy.robot.JOINT_NAMES``).
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from hound_deploy.errors import HoundInputError
from hound_deploy.robot import JOINT_KINDS, JOINT_NAMES
from hw.protocol import MotorRange, ProtocolError

DEFAULT_CONFIG_PATH = Path(__file__).with_name("config") / "hound.toml"


class ConfigError(HoundInputError):
    """A hardware configuration entry is missing or wrong."""


@dataclass(frozen=True)
class BusConfig:
    """One CAN channel and the motors on it (joint names and driver ids, same order)."""

    channel: str
    joints: tuple[str, ...]
    motor_ids: tuple[int, ...]


@dataclass(frozen=True)
class ImuConfig:
    channel: str = "can0"
    base_id: int = 0x700
    stale_after: float = 0.02  # s


@dataclass(frozen=True)
class TransmissionConfig:
    """Per-leg joint->motor coupling (3x3, [roll, hip, knee]) plus per-joint sign and offset."""

    coupling: tuple[tuple[float, ...], ...] = ((1, 0, 0), (0, 1, 0), (0, 1, 1.5))
    sign: tuple[float, ...] = (1,) * 12  # JOINT_NAMES order
    offset: tuple[float, ...] = (0.0,) * 12  # rad, JOINT_NAMES order


@dataclass(frozen=True)
class HardwareConfig:
    buses: tuple[BusConfig, ...]
    motor_range: dict[str, MotorRange]  # per joint kind
    transmission: TransmissionConfig = field(default_factory=TransmissionConfig)
    imu: ImuConfig = field(default_factory=ImuConfig)
    interface: str = "socketcan"
    master_id: int = 0
    reply_timeout: float = 0.002
    miss_budget: int = 3

    def __post_init__(self) -> None:
        joints = [j for b in self.buses for j in b.joints]
        if sorted(joints) != sorted(JOINT_NAMES):
            raise ConfigError(f"buses must drive each joint once: got {joints}")
        ids = [i for b in self.buses for i in b.motor_ids]
        if len(set(ids)) != len(ids):
            raise ConfigError(f"motor ids repeat: {ids}")
        for b in self.buses:
            if len(b.joints) != len(b.motor_ids):
                raise ConfigError(f"bus {b.channel}: {len(b.joints)} joints but {len(b.motor_ids)} motor ids")
        if any(not 1 <= i <= 0x7FF for i in ids) or not 0 <= self.master_id <= 0x7FF or self.master_id in ids:
            raise ConfigError("motor ids must be 1..0x7FF and differ from master_id")
        if self.imu.channel not in self.channels:
            raise ConfigError(f"imu channel {self.imu.channel!r} is not one of the buses {self.channels}")
        if not (self.reply_timeout > 0 and self.miss_budget >= 1):
            raise ConfigError("reply_timeout must be > 0 s and miss_budget >= 1")
        if set(self.motor_range) != set(JOINT_KINDS):
            raise ConfigError(f"motor_range needs exactly the kinds {JOINT_KINDS}")

    @property
    def channels(self) -> tuple[str, ...]:
        return tuple(b.channel for b in self.buses)

    def motor_id(self, joint: str) -> int:
        for b in self.buses:
            if joint in b.joints:
                return b.motor_ids[b.joints.index(joint)]
        raise KeyError(joint)

    @property
    def motor_ids(self) -> np.ndarray:
        """Driver ids (12,) in JOINT_NAMES order."""
        return np.array([self.motor_id(j) for j in JOINT_NAMES])

    @property
    def ranges(self) -> tuple[MotorRange, ...]:
        """Frame ranges (12,) in JOINT_NAMES order."""
        return tuple(self.motor_range[j.split("_")[1]] for j in JOINT_NAMES)

    def with_channels(self, channels: list[str] | tuple[str, ...], interface: str | None = None) -> "HardwareConfig":
        """The same robot on other channels: one name for all buses, or one per bus."""
        if len(channels) == 1:
            channels = list(channels) * len(self.buses)
        if len(channels) != len(self.buses):
            raise ConfigError(f"give 1 or {len(self.buses)} channels, got {len(channels)}")
        mapping = dict(zip(self.channels, channels))
        buses = tuple(replace(b, channel=c) for b, c in zip(self.buses, channels))
        if len(set(channels)) == 1:  # all motors on one bus
            buses = (BusConfig(channels[0], tuple(j for b in buses for j in b.joints),
                               tuple(i for b in buses for i in b.motor_ids)),)
        return replace(self, buses=buses, imu=replace(self.imu, channel=mapping[self.imu.channel]),
                       interface=interface or self.interface)


def load_config(path: str | Path | None = None) -> HardwareConfig:
    """Read a hardware TOML file (default: the shipped HOUND config)."""
    path = Path(path) if path else DEFAULT_CONFIG_PATH
    try:
        raw = tomllib.loads(path.read_text())
    except FileNotFoundError:
        raise ConfigError(f"{path}: no such config file") from None
    except tomllib.TOMLDecodeError as e:
        raise ConfigError(f"{path}: not valid TOML ({e})") from None
    try:
        return _from_dict(raw)
    except ConfigError as e:
        raise ConfigError(f"{path}: {e}") from None


def _from_dict(raw: dict[str, Any]) -> HardwareConfig:
    known = {"interface", "master_id", "reply_timeout", "miss_budget", "buses", "imu", "motor_range", "transmission"}
    if unknown := set(raw) - known:
        raise ConfigError(f"unknown entries {sorted(unknown)}")
    try:
        buses = tuple(BusConfig(str(b["channel"]), tuple(b["joints"]), tuple(int(i) for i in b["motor_ids"]))
                      for b in raw["buses"])
        ranges = {k: MotorRange(**{f: float(x) for f, x in v.items()}) for k, v in raw["motor_range"].items()}
        tr = raw.get("transmission", {})
        sign = tr.get("sign", {})
        offset = tr.get("offset", {})
        for table, name in ((sign, "sign"), (offset, "offset")):
            if bad := set(table) - set(JOINT_NAMES):
                raise ConfigError(f"transmission.{name}: unknown joints {sorted(bad)}")
        signs = tuple(float(sign.get(j, 1)) for j in JOINT_NAMES)
        if any(s not in (1.0, -1.0) for s in signs):
            raise ConfigError("transmission.sign entries must be +1 or -1")
        offsets = tuple(float(offset.get(j, 0.0)) for j in JOINT_NAMES)
        coupling = tuple(tuple(float(x) for x in row) for row in tr.get("coupling", TransmissionConfig.coupling))
        c = np.array(coupling)
        if c.shape != (3, 3) or not np.all(np.isfinite(c)) or abs(np.linalg.det(c)) < 1e-9:
            raise ConfigError("transmission.coupling must be an invertible 3x3 matrix")
        if not all(math.isfinite(o) for o in offsets):
            raise ConfigError("transmission.offset entries must be finite")
        imu = ImuConfig(**raw.get("imu", {}))
        return HardwareConfig(
            buses=buses, motor_range=ranges, transmission=TransmissionConfig(coupling, signs, offsets), imu=imu,
            interface=str(raw.get("interface", "socketcan")), master_id=int(raw.get("master_id", 0)),
            reply_timeout=float(raw.get("reply_timeout", 0.002)), miss_budget=int(raw.get("miss_budget", 3)),
        )
    except KeyError as e:
        raise ConfigError(f"missing entry {e}") from None
    except (TypeError, ProtocolError) as e:
        raise ConfigError(str(e)) from None
