"""Typed hardware configuration: buses, motor ids, frame ranges, transmission, IMU.

Loaded from TOML (``hw/config/hound.toml`` is the default, documented there); every entry is
checked and a bad file raises ``ConfigError`` naming the entry.  Motors are named by the joint
they drive (``hound_deploy.robot.JOINT_NAMES``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from hound_deploy.errors import HoundInputError
from hound_deploy.userfiles import finite_number, read_toml
from hound_deploy.robot import JOINT_KINDS, JOINT_NAMES
from hw.protocol import MotorRange, ProtocolError

DEFAULT_CONFIG_PATH = Path(__file__).with_name("config") / "hound.toml"


class ConfigError(HoundInputError):
    """A hardware configuration entry is missing or wrong."""


MAX_REPLY_TIMEOUT_S = 1.0
"""The longest reply deadline or IMU stale limit a config may set [s] (test benches under
emulation need ~0.1 s; a robot's loop needs less than its control period, which hound-deploy checks)."""


PROBE_HORIZON = 4
"""Exchanges after a probe within which its second reply is looked for: replies up to this many
exchanges late are found (40 ms at 100 Hz, beyond the drivers' 25 ms watchdog)."""


def _integer(x: Any, name: str) -> int:
    """An integer id or count from TOML (not a bool, a fraction or a string)."""
    if isinstance(x, bool) or not isinstance(x, int):
        raise ConfigError(f"{name} must be an integer, got {x!r}")
    return x


def _real(x: Any, name: str) -> float:
    """A finite number from TOML (not a bool or a string)."""
    return finite_number(x, name, ConfigError)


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
    miss_window: int = 100
    """Exchanges over which a motor's share of missing replies is judged (1 s at 100 Hz)."""
    miss_share: float = 0.2
    """A motor missing more than this share of the replies of the last ``miss_window`` exchanges
    counts as stale, whether or not the misses came in a row."""
    probe_every: int = 12
    """Command exchanges between two probes of one motor (its command sent twice, to find replies
    that come whole exchanges late: ``hw.bus``); 0: no probes."""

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
        if not (isinstance(self.reply_timeout, (int, float)) and 0 < self.reply_timeout <= MAX_REPLY_TIMEOUT_S):
            raise ConfigError(f"reply_timeout must be in (0, {MAX_REPLY_TIMEOUT_S:g}] s, got {self.reply_timeout!r}")
        if not (isinstance(self.miss_budget, int) and self.miss_budget >= 1):
            raise ConfigError(f"miss_budget must be an integer >= 1, got {self.miss_budget!r}")
        if not (isinstance(self.miss_window, int) and self.miss_window >= 1
                and isinstance(self.miss_share, (int, float)) and 0 < self.miss_share < 1):
            raise ConfigError(f"miss_window must be an integer >= 1 and miss_share in (0, 1), got "
                              f"{self.miss_window!r}, {self.miss_share!r}")
        if not (isinstance(self.probe_every, int) and (self.probe_every == 0 or self.probe_every > PROBE_HORIZON)):
            raise ConfigError(f"probe_every must be 0 (no probes) or an integer > {PROBE_HORIZON} (a probe's replies "
                              f"are looked for over {PROBE_HORIZON} exchanges), got {self.probe_every!r}")
        imu_ids = range(self.imu.base_id, self.imu.base_id + 3) if isinstance(self.imu.base_id, int) else range(0)
        if not imu_ids or not (1 <= imu_ids[0] and imu_ids[-1] <= 0x7FF):
            raise ConfigError(f"imu.base_id must be an integer id with base_id + 2 <= 0x7FF, got {self.imu.base_id!r}")
        if clash := sorted(set(imu_ids) & (set(ids) | {self.master_id})):
            raise ConfigError(f"imu ids {[hex(i) for i in imu_ids]} collide with motor or master ids {clash}")
        if not (isinstance(self.imu.stale_after, (int, float)) and 0 < self.imu.stale_after <= MAX_REPLY_TIMEOUT_S):
            raise ConfigError(f"imu.stale_after must be in (0, {MAX_REPLY_TIMEOUT_S:g}] s, got {self.imu.stale_after!r}")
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
    raw = read_toml(path, ConfigError, "config file")
    try:
        return _from_dict(raw)
    except ConfigError as e:
        raise ConfigError(f"{path}: {e}") from None


def _from_dict(raw: dict[str, Any]) -> HardwareConfig:
    known = {"interface", "master_id", "reply_timeout", "miss_budget", "miss_window", "miss_share", "probe_every", "buses", "imu",
             "motor_range", "transmission"}
    if unknown := set(raw) - known:
        raise ConfigError(f"unknown entries {sorted(unknown)}")
    try:
        buses = tuple(BusConfig(str(b["channel"]), tuple(b["joints"]),
                                tuple(_integer(i, f"buses[{k}].motor_ids") for i in b["motor_ids"]))
                      for k, b in enumerate(raw["buses"]))
        ranges = {k: MotorRange(**{f: _real(x, f"motor_range.{k}.{f}") for f, x in v.items()})
                  for k, v in raw["motor_range"].items()}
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
        imu_raw = dict(raw.get("imu", {}))
        if bad := set(imu_raw) - {"channel", "base_id", "stale_after"}:
            raise ConfigError(f"imu: unknown entries {sorted(bad)}")
        imu = ImuConfig(channel=str(imu_raw.get("channel", ImuConfig.channel)),
                        base_id=_integer(imu_raw.get("base_id", ImuConfig.base_id), "imu.base_id"),
                        stale_after=_real(imu_raw.get("stale_after", ImuConfig.stale_after), "imu.stale_after"))
        return HardwareConfig(
            buses=buses, motor_range=ranges, transmission=TransmissionConfig(coupling, signs, offsets), imu=imu,
            interface=str(raw.get("interface", "socketcan")), master_id=_integer(raw.get("master_id", 0), "master_id"),
            reply_timeout=_real(raw.get("reply_timeout", 0.002), "reply_timeout"),
            miss_budget=_integer(raw.get("miss_budget", 3), "miss_budget"),
            miss_window=_integer(raw.get("miss_window", HardwareConfig.miss_window), "miss_window"),
            miss_share=_real(raw.get("miss_share", HardwareConfig.miss_share), "miss_share"),
            probe_every=_integer(raw.get("probe_every", HardwareConfig.probe_every), "probe_every"),
        )
    except KeyError as e:
        raise ConfigError(f"missing entry {e}") from None
    except (TypeError, ValueError, ProtocolError) as e:
        if isinstance(e, ConfigError):
            raise
        raise ConfigError(str(e)) from None
