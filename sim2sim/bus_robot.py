"""A simulated HOUND that answers on a CAN bus like the real one.

MuJoCo physics of the project's robot file behind twelve emulated MIT-style motor drivers and
an IMU, speaking the frames of ``hw.protocol`` / ``hw.imu_frames`` on python-can buses. As the
public firmware does, each driver

- starts disabled and answers every frame on its id, enter / exit motor mode and set-zero
  included (``hw.protocol`` cites the firmware), on the master id with its state packed *before*
  the frame is applied (6 or 8 bytes: temperature and error code); ``set_zero_dead_time`` [s]
  (default 0, as that firmware) makes a driver silent for that long after a set-zero, for a
  firmware that stores the zero in flash;
- runs τ_m = kp (p* − θ_m) + kd (v* − ω_m) + t_ff in motor space at the physics rate (1 kHz),
  clamped to its torque range; joint torques are Mᵀ τ_m through the configured transmission;
- goes limp (kp = kd = t = 0) when no command arrived for ``watchdog`` (25 ms).

Every time is simulated time: ``realtime_factor`` (< 1 in slow motion, ``hound_deploy.timebase``)
stretches on the wall the physics, the drivers' watchdog, the IMU's period and an injected reply
delay alike, so a slowed robot sends as many frames per simulated second as a real one.

The IMU sends orientation (wxyz), gyro and specific force from the model's IMU site sensors at
``imu_rate``. Faults (``SimFaults``) switch at run time: dropped, delayed and corrupted replies,
silent motors, driver error codes, a stale IMU, and bus-off.
"""

from __future__ import annotations

import heapq
import math
import select
import socket
import struct
import threading
import time
from dataclasses import dataclass, field
from typing import Callable

import can
from can.interfaces.virtual import VirtualBus
import numpy as np

from hound_deploy import timebase
from hound_deploy.errors import HoundInputError
from hound_deploy import robot
from hound_deploy.realtime import below_creator
from hw import protocol
from hw.config import HardwareConfig
from hw.socketpair_bus import SocketPairBus
from hw.imu_frames import STATUS_VALID, ImuSample, encode_imu
from sim2sim.actuator_params import ActuatorParams
from sim2sim.models import GyroLag
from sim2sim.physics import HoundPhysics

WAKE_PERIOD_S = 0.002
"""The physics thread wakes every 2 ms and runs the steps due (each wake-up of a Python thread
costs the host loop interpreter-lock time) in one MuJoCo call, the drivers inside it
(``HoundPhysics.advance``); a command takes effect at the next wake-up."""


@dataclass
class SimFaults:
    """Faults to inject; assign fields at run time (joint names, not ids)."""

    drop_rate: float = 0.0  # probability that a reply is not sent
    delay: float = 0.0  # s added before every reply
    corrupt_rate: float = 0.0  # probability that a reply is truncated to 3 bytes (malformed)
    silent: set[str] = field(default_factory=set)  # joints whose driver never answers
    error_codes: dict[str, int] = field(default_factory=dict)  # joint -> code in reply byte 7
    imu_stale: bool = False  # the IMU stops sending
    bus_off: bool = False  # nothing answers (and an error frame per command on virtual buses)

    def apply(self, spec: str) -> None:
        """Switch one fault on from text: ``drop=0.2``, ``delay=0.004`` (s), ``corrupt=0.1``,
        ``silent=RH_knee``, ``error=RH_knee:7``, ``imu-stale``, ``bus-off``, or ``clear``."""
        name, _, value = spec.strip().partition("=")
        try:
            if name in ("drop", "corrupt", "delay"):
                x = float(value)
                if not (0.0 <= x <= (1.0 if name != "delay" else 1.0)):
                    raise ValueError
                setattr(self, {"drop": "drop_rate", "corrupt": "corrupt_rate", "delay": "delay"}[name], x)
            elif name == "silent":
                self.silent.add(_joint(value))
            elif name == "error":
                joint, _, code = value.partition(":")
                c = int(code)
                if not 1 <= c <= 255:
                    raise ValueError
                self.error_codes[_joint(joint)] = c
            elif name in ("imu-stale", "bus-off") and not value:
                setattr(self, name.replace("-", "_"), True)
            elif name == "clear" and not value:
                self.__init__()
            else:
                raise ValueError
        except ValueError as e:
            detail = f": {e}" if str(e) else ""
            raise HoundInputError(f"bad fault {spec!r}{detail}; use drop=P, delay=S, corrupt=P, silent=JOINT, "
                             "error=JOINT:CODE, imu-stale, bus-off or clear") from None


def validate_fault(spec: str) -> None:
    """Raise ValueError (naming the problem) unless ``spec`` is a fault SimulatedHound accepts."""
    name, _, value = spec.partition("=")
    if name == "tilt":
        try:
            ok = math.isfinite(float(value)) and abs(float(value)) <= 180.0
        except ValueError:
            ok = False
        if not ok:
            raise HoundInputError(f"bad fault {spec!r}: use tilt=DEGREES (a finite angle within ±180)")
    else:
        SimFaults().apply(spec)


def _joint(name: str) -> str:
    if name not in robot.JOINT_NAMES:
        raise HoundInputError(f"unknown joint {name!r}")
    return name


class SimulatedHound:
    """``HoundPhysics`` in a real-time thread plus one driver thread per bus; ``start()``/``stop()``."""

    def __init__(self, config: HardwareConfig, buses: dict[str, can.BusABC] | None = None, *,
                 interface: str | None = None, fixed_base: bool = False, reply_bytes: int = 8,
                 imu_rate: float = 500.0, seed: int = 0, realtime_factor: float | None = None,
                 set_zero_dead_time: float = 0.0, params: ActuatorParams | None = None,
                 stance: str = "quadruped") -> None:
        """``realtime_factor``: simulated seconds per wall second (default: this process's
        ``timebase.factor()``); below 1 the robot's physics runs in slow motion (a slow or emulated
        machine), and with it the drivers' watchdog, the IMU's rate and injected reply delays.
        ``set_zero_dead_time`` [s of simulated time]: how long a driver ignores every frame after
        answering a set-zero (0: none, as the public firmware). ``params``: the robot's actuator
        figures when they are not the robot file's (``sim2sim.actuator_params``: a robot whose
        figures differ, e.g. for identification), its ``reply_latency`` the drivers' own. ``stance``:
        the mode whose nominal stance it starts in (``HoundPhysics``: a biped upright on its hind legs),
        held there (``held``) until every driver holds a position (kp > 0), as a person or a hoist holds
        a robot that cannot stand limp."""
        realtime_factor = timebase.factor() if realtime_factor is None else realtime_factor
        if not realtime_factor > 0:
            raise HoundInputError(f"realtime_factor must be > 0, got {realtime_factor}")
        if not (math.isfinite(set_zero_dead_time) and set_zero_dead_time >= 0):
            raise HoundInputError(f"set_zero_dead_time must be >= 0 s, got {set_zero_dead_time}")
        self.set_zero_dead_time = set_zero_dead_time
        self.realtime_factor = realtime_factor
        self.config = config
        self.physics = HoundPhysics(config, fixed_base, drivers="mujoco", params=params,  # a wake-up: one MuJoCo call
                                    stance=stance)
        self.reply_latency = params.reply_latency if params is not None else 0.0  # s of robot time
        self._gyro_lag = GyroLag(params.gyro_lag if params is not None else 0.0)
        self._last_imu_time: float | None = None
        self.held = stance != "quadruped"
        """The trunk held still in its stance (time runs, nothing moves) until every driver holds a
        position: a biped cannot stand on limp or damped motors."""
        self.faults = SimFaults()
        self._imu_lock = threading.Lock()  # an IMU sample goes out whole, before or after a fault switches
        self.ids = config.motor_ids
        self.index_of_id = {int(i): k for k, i in enumerate(self.ids)}
        self.reply_bytes = reply_bytes
        self.imu_period = 1.0 / (imu_rate * realtime_factor)  # wall seconds
        self.steps_per_wake = max(1, int(round(WAKE_PERIOD_S / self.physics.dt)))
        self.silent_until = np.full(len(self.ids), -np.inf)
        self.commands_received = 0
        self._rng = np.random.default_rng(seed)
        self._owned = buses is None
        channels = list(dict.fromkeys(b.channel for b in config.buses))
        self.buses = buses if buses is not None else {
            ch: can.Bus(interface=interface or config.interface, channel=ch) for ch in channels}
        self._imu_bus = self.buses[config.imu.channel]
        self._threads: list[threading.Thread] = []
        self._running = False
        self.on_wake: Callable[[], None] | None = None
        """Called by the physics thread after each wake-up's steps (e.g. to publish the truth)."""

    # the drivers' state lives in the physics (shared with the lockstep robot)
    enabled = property(lambda self: self.physics.enabled)
    setpoint = property(lambda self: self.physics.setpoint)
    motor_tau = property(lambda self: self.physics.motor_tau)

    def apply_fault(self, spec: str) -> None:
        """A ``SimFaults.apply`` spec, or ``tilt=DEG``: roll the trunk by DEG degrees once."""
        name, _, value = spec.partition("=")
        if name == "tilt":
            try:
                self.physics.pending_tilt = math.radians(float(value))
            except ValueError:
                raise HoundInputError(f"bad fault {spec!r}: use tilt=DEGREES") from None
        else:
            with self._imu_lock:
                self.faults.apply(spec)

    def imu_sample(self, seq: int) -> ImuSample:
        quat, gyro, accel = self.physics.imu()
        now = self.physics.sim_time
        if self._gyro_lag.tau > 0 and self._last_imu_time is not None:  # the gyro's output filter
            gyro = self._gyro_lag(gyro[None], max(now - self._last_imu_time, 0.0))[0]
        self._last_imu_time = now
        return ImuSample(quat_wxyz=quat, gyro=gyro, accel=accel, seq=seq % 256, status=STATUS_VALID)

    def _physics_loop(self) -> None:
        """Physics in real time, ``steps_per_wake`` steps per wake-up (``WAKE_PERIOD_S``); the IMU
        sends at ``imu_rate`` from here. Started by a SCHED_FIFO loop (``hound-deploy --rt``), the
        simulated robot's threads run just below it — drivers one level, physics two (a physics
        thread catching up must not keep the drivers off their CPU) — as a real robot's own
        hardware is never delayed by the host's other work; otherwise at normal priority."""
        below_creator(2)
        n = self.steps_per_wake
        dt = n * self.physics.dt / self.realtime_factor  # wall time per wake-up
        next_t = time.monotonic()
        next_imu, seq = next_t, 0
        while self._running:
            ph = self.physics
            if self.held and ph.enabled.all() and (ph.setpoint[:, 2] > 0).all():
                self.held = False
            if self.held:
                ph.hold_still(n)
            else:
                ph.advance(n)
            if self.on_wake is not None:
                self.on_wake()
            now = time.monotonic()
            if now >= next_imu:
                next_imu = max(next_imu + self.imu_period, now - self.imu_period)
                with self._imu_lock:  # a fault switched on is in force from its apply_fault on
                    if not self.faults.imu_stale and not self.faults.bus_off:
                        for aid, data in encode_imu(self.imu_sample(seq), self.config.imu.base_id):
                            self._send(self._imu_bus, can.Message(arbitration_id=aid, data=data, is_extended_id=False))
                        seq += 1
            next_t += dt
            delay = next_t - time.monotonic()
            if delay > 0:
                time.sleep(delay)
            elif delay < -0.05:  # fell far behind (e.g. a debugger): do not try to catch up
                next_t = time.monotonic()

    # --- drivers ---------------------------------------------------------------------------
    def _send(self, bus: can.BusABC, msg: can.Message) -> None:
        try:
            bus.send(msg, timeout=0.001)
        except (can.CanError, OSError):
            pass  # a full or closed bus: the host sees a missing frame, as on a real bus

    def handle_frame(self, msg: can.Message) -> can.Message | None:
        """Driver side of one received frame: update the driver, return its reply (or None)."""
        if msg.is_error_frame or msg.is_extended_id or msg.arbitration_id not in self.index_of_id:
            return None
        if self.faults.bus_off:
            # user space cannot send error frames on SocketCAN; on virtual buses and socket pairs
            # the host sees one
            return can.Message(is_error_frame=True, arbitration_id=0x4, is_extended_id=False) \
                if isinstance(self._imu_bus, (VirtualBus, SocketPairBus)) else None
        reply = self.answer(msg.arbitration_id, bytes(msg.data))
        return None if reply is None else can.Message(arbitration_id=self.config.master_id, data=reply,
                                                      is_extended_id=False)

    def answer(self, arbitration_id: int, data: bytes) -> bytes | None:
        """A driver's reply data (6 or 8 bytes) to one standard frame on its id, or None (not a
        driver's id, a silent or bus-off driver, a frame that is not 8 bytes, a dropped reply)."""
        f = self.faults
        i = self.index_of_id.get(arbitration_id)
        if i is None or f.bus_off:
            return None
        joint = robot.JOINT_NAMES[i]
        if joint in f.silent or self.physics.sim_time < self.silent_until[i] or len(data) != 8:
            return None
        ph = self.physics
        with ph.lock:
            reply_state = (ph.motor_pos[i], ph.motor_vel[i], ph.sampled_torque(i))  # packed before parsing
            if data == protocol.ENTER_MOTOR_MODE:
                ph.enabled[i] = True
                ph.setpoint[i] = 0.0
            elif data == protocol.EXIT_MOTOR_MODE:
                ph.enabled[i] = False
            elif data == protocol.SET_ZERO:
                ph.transmission.offset[i] -= ph.motor_pos[i]  # this position reads as zero from now on,
                ph.motor_pos[i] = 0.0  # the next reply included (before the physics' next step)
                self.silent_until[i] = ph.sim_time + self.set_zero_dead_time
            else:
                ph.setpoint[i] = protocol.decode_command(data, ph.ranges[i])
            ph.last_command[i] = ph.sim_time
            self.commands_received += 1
        if self._rng.random() < f.drop_rate:
            return None
        extra = {"temperature": ph.temperature[i], "error": f.error_codes.get(joint, 0)} if self.reply_bytes == 8 else {}
        reply = protocol.encode_reply(int(self.ids[i]), *reply_state, ph.ranges[i], **extra)
        return reply[:3] if self._rng.random() < f.corrupt_rate else reply

    def _driver_loop(self, bus: can.BusABC) -> None:
        below_creator(1)
        port = _SocketcanPort(self, bus.socket) if _is_socketcan(bus) else _BusPort(self, bus)
        pending: list[tuple[float, int, object]] = []  # delayed replies
        counter = 0
        while self._running:
            timeout = 0.01 if not pending else max(0.0, pending[0][0] - time.monotonic())
            try:
                replies = port.serve(timeout)
            except (can.CanError, OSError, ValueError):
                break
            now = time.monotonic()
            while pending and pending[0][0] <= now:
                port.send(heapq.heappop(pending)[2])
            delay = self.reply_latency + self.faults.delay
            for reply in replies:
                if delay > 0:
                    counter += 1
                    heapq.heappush(pending, (now + delay / self.realtime_factor, counter, reply))
                else:
                    port.send(reply)

    # --- lifecycle -------------------------------------------------------------------------
    def start(self) -> "SimulatedHound":
        self._running = True
        self._threads = [threading.Thread(target=self._physics_loop, daemon=True, name="sim-physics")]
        self._threads += [threading.Thread(target=self._driver_loop, args=(b,), daemon=True, name=f"sim-driver-{c}")
                          for c, b in self.buses.items()]
        for t in self._threads:
            t.start()
        return self

    def stop(self) -> None:
        self._running = False
        for t in self._threads:
            t.join(timeout=1.0)
        self._threads = []
        if self._owned:
            for b in self.buses.values():
                b.shutdown()
            self._owned = False

    def __enter__(self) -> "SimulatedHound":
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()

    # --- truth, for tests and reports ------------------------------------------------------
    def joint_positions(self) -> np.ndarray:
        """True joint angles (12,) [rad], JOINT_NAMES order."""
        return self.physics.joint_positions()

    def roll_joint_heights(self) -> np.ndarray:
        return self.physics.roll_joint_heights()

    def truth(self) -> dict:
        return self.physics.truth()


BATCH_FRAMES = 64
"""Frames a driver thread answers per wake-up at most (everything already queued, in order)."""


class _BusPort:
    """A driver thread's frames as python-can messages (virtual buses, socket pairs)."""

    def __init__(self, hound: SimulatedHound, bus: can.BusABC) -> None:
        self.hound, self.bus = hound, bus

    def serve(self, timeout: float) -> list[can.Message]:
        """Answer what is queued, waiting up to ``timeout`` [s, wall] for the first frame; the replies."""
        msg, replies = self.bus.recv(timeout=timeout), []
        for _ in range(BATCH_FRAMES):
            if msg is None:
                break
            reply = self.hound.handle_frame(msg)
            if reply is not None:
                replies.append(reply)
            try:
                msg = self.bus.recv(timeout=0.0)
            except (can.CanError, OSError, ValueError):
                msg = None
        return replies

    def send(self, reply: can.Message) -> None:
        self.hound._send(self.bus, reply)


CAN_FRAME = struct.Struct("=IB3x8s")
"""Linux's ``struct can_frame`` (linux/can.h): id with flags, length, padding, 8 data bytes."""
CAN_EFF_FLAG, CAN_RTR_FLAG, CAN_ERR_FLAG = 0x80000000, 0x40000000, 0x20000000


def _is_socketcan(bus: can.BusABC) -> bool:
    sock = getattr(bus, "socket", None)
    return isinstance(sock, socket.socket) and sock.family == getattr(socket, "AF_CAN", -1)


class _SocketcanPort:
    """A driver thread's frames straight off its SocketCAN socket (``CAN_FRAME``), with no python-can
    message per frame: on an emulated machine python-can's receive and send per frame took the
    replies past their deadline. Only classic standard data frames reach the drivers; error frames
    are the kernel's, never answered (and user space cannot send them: bus-off is silence)."""

    def __init__(self, hound: SimulatedHound, sock: socket.socket) -> None:
        self.hound, self.sock = hound, sock
        self.master = hound.config.master_id

    def serve(self, timeout: float) -> list[bytes]:
        """Answer what is queued, waiting up to ``timeout`` [s, wall] for the first frame; the replies."""
        if not select.select([self.sock], [], [], timeout)[0]:
            return []
        replies = []
        for _ in range(BATCH_FRAMES):
            try:
                raw = self.sock.recv(CAN_FRAME.size, socket.MSG_DONTWAIT)
            except BlockingIOError:
                break
            if len(raw) != CAN_FRAME.size:
                continue
            can_id, length, data = CAN_FRAME.unpack(raw)
            if can_id & (CAN_EFF_FLAG | CAN_RTR_FLAG | CAN_ERR_FLAG):
                continue
            reply = self.hound.answer(can_id, data[:length])
            if reply is not None:
                replies.append(CAN_FRAME.pack(self.master, len(reply), reply))
        return replies

    def send(self, frame: bytes) -> None:
        try:
            self.sock.send(frame, socket.MSG_DONTWAIT)
        except OSError:
            pass  # a full or closed bus: the host sees a missing frame, as on a real bus
