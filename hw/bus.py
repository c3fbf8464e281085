"""The motor bus: twelve MIT-style drivers and the IMU over one or more python-can buses.

Per exchange (one control tick): drain what arrived since the last one (late replies, IMU
frames, error frames), send every motor its command, then collect replies until all motors
answered or ``reply_timeout`` passed. Replies are demultiplexed by byte 0 (motor id). Nothing
that arrives on the bus raises out of an exchange: misses, late, malformed and foreign frames,
driver error codes and bus errors are counted per motor (``MotorBus.stats``) and reported as
``faults`` strings on the readings.

The protocol code (``hw.protocol``) never sees a bus; this module never sees joint space.
"""

from __future__ import annotations

import queue
from collections import deque
import threading
import time
from dataclasses import dataclass, field

import can
import numpy as np

from hound_deploy.robot import JOINT_NAMES
from hw import protocol
from hw.config import HardwareConfig
from hw.imu_frames import ImuDecoder, ImuSample, imu_ids

FIELDS_PER_MOTOR = ("replies", "misses", "late", "malformed", "driver_errors", "bus_errors", "send_failures")


class MotorBusError(RuntimeError):
    """The bus could not be opened, or motors did not answer at start-up (names them)."""


@dataclass
class MotorReadings:
    """Motor-space state after an exchange, arrays (12,) in JOINT_NAMES order."""

    position: np.ndarray  # rad
    velocity: np.ndarray  # rad/s
    torque: np.ndarray  # N·m
    temperature: np.ndarray  # °C, NaN unknown
    error: np.ndarray  # driver error code, -1 unknown
    fresh: np.ndarray  # bool: replied in this exchange
    stale: np.ndarray  # bool: missed miss_budget exchanges in a row
    latency: np.ndarray  # s, request -> reply, NaN if no reply
    imu: ImuSample | None
    imu_age: float  # s since the last complete IMU sample (inf if none)
    stamp: float  # time.monotonic() at the end of the exchange
    faults: list[str] = field(default_factory=list)
    bus_error: bool = False  # error frames, receive or send failures during this exchange


class FrameLog:
    """Thread-safe raw-frame recorder (e.g. ``can.CanutilsLogWriter`` for a candump .log)."""

    def __init__(self, writer: can.Listener) -> None:
        self.writer = writer
        self._lock = threading.Lock()

    def __call__(self, msg: can.Message, channel: str) -> None:
        if msg.channel is None:
            msg.channel = channel
        with self._lock:
            self.writer.on_message_received(msg)

    def close(self) -> None:
        with self._lock:
            self.writer.stop()


class _Reader(threading.Thread):
    """Moves received frames of one bus into the shared queue with a monotonic receive time."""

    def __init__(self, index: int, bus: can.BusABC, out: queue.SimpleQueue, channel: str,
                 frame_log: FrameLog | None) -> None:
        super().__init__(daemon=True, name=f"can-reader-{index}")
        self.index, self.bus, self.out = index, bus, out
        self.channel, self.frame_log = channel, frame_log
        self.running = True

    def run(self) -> None:
        while self.running:
            try:
                msg = self.bus.recv(timeout=0.05)
            except (can.CanError, OSError, ValueError) as e:  # a broken bus is reported, not raised
                self.out.put((self.index, time.monotonic(), e))
                time.sleep(0.01)
                continue
            if msg is not None:
                self.out.put((self.index, time.monotonic(), msg))
                if self.frame_log is not None:
                    self.frame_log(msg, self.channel)


class MotorBus:
    """Exchanges commands and replies with the 12 drivers; reads the IMU frames."""

    def __init__(self, config: HardwareConfig, buses: dict[str, can.BusABC] | None = None,
                 frame_log: FrameLog | None = None) -> None:
        self.config = config
        self.frame_log = frame_log
        self.ids = config.motor_ids
        self.ranges = protocol.RangeTable(config.ranges)
        self.ranges_by_id = {int(i): r for i, r in zip(self.ids, config.ranges)}
        self.index_of_id = np.full(2048, -1, dtype=np.intp)
        self.index_of_id[self.ids] = np.arange(len(self.ids))
        self.channels = list(dict.fromkeys(b.channel for b in config.buses))
        self._owned = buses is None
        self.buses = buses if buses is not None else self._open(config)
        missing = [c for c in self.channels if c not in self.buses]
        if missing:
            raise MotorBusError(f"no bus given for channels {missing}")
        self._bus_list = [self.buses[c] for c in self.channels]
        joint_channel = {j: b.channel for b in config.buses for j in b.joints}
        self.bus_of_motor = np.array([self.channels.index(joint_channel[j]) for j in JOINT_NAMES])
        self._imu_bus = self.channels.index(config.imu.channel)
        self._imu_ids = set(imu_ids(config.imu.base_id))
        self.imu_decoder = ImuDecoder(config.imu.base_id)
        self.imu: ImuSample | None = None
        self.imu_stamp = -np.inf
        self.clamps = protocol.ClampCounter(len(self.ids))
        self.stats = {k: np.zeros(len(self.ids), dtype=np.int64) for k in FIELDS_PER_MOTOR}
        self.bus_stats = {"foreign_frames": 0, "imu_malformed": 0, "imu_samples": 0,
                          "error_frames": np.zeros(len(self.channels), dtype=np.int64)}
        self.consecutive_misses = np.zeros(len(self.ids), dtype=np.int64)
        self.latencies: deque[float] = deque(maxlen=360_000)  # s, worst motor per exchange (1 h at 100 Hz)
        self._rx: queue.SimpleQueue = queue.SimpleQueue()
        self._readers = [_Reader(i, b, self._rx, self.channels[i], frame_log) for i, b in enumerate(self._bus_list)]
        for r in self._readers:
            r.start()
        self._last = None
        self._closed = False

    @staticmethod
    def _open(config: HardwareConfig) -> dict[str, can.BusABC]:
        opened: dict[str, can.BusABC] = {}
        for ch in dict.fromkeys(b.channel for b in config.buses):
            try:
                opened[ch] = can.Bus(interface=config.interface, channel=ch)
            except (can.CanError, OSError, ValueError, ImportError, NotImplementedError) as e:
                for b in opened.values():
                    b.shutdown()
                raise MotorBusError(f"cannot open CAN channel {ch!r} on interface {config.interface!r}: {e}") from None
        return opened

    # --- sending -----------------------------------------------------------------------------
    def _send(self, motors: np.ndarray, frames: np.ndarray) -> np.ndarray:
        """Send frames[k] to motor motors[k]; returns the send time per motor (NaN if failed)."""
        sent_at = np.full(len(self.ids), np.nan)
        for k, i in enumerate(motors):
            msg = can.Message(arbitration_id=int(self.ids[i]), data=bytes(frames[k]), is_extended_id=False,
                              timestamp=time.time())
            try:
                self._bus_list[self.bus_of_motor[i]].send(msg, timeout=0.001)
                sent_at[i] = time.monotonic()
                if self.frame_log is not None:
                    self.frame_log(msg, self.channels[self.bus_of_motor[i]])
            except (can.CanError, OSError) as e:
                self.stats["send_failures"][i] += 1
                self._send_error = f"{self.channels[self.bus_of_motor[i]]}: {e}"
        return sent_at

    # --- receiving ---------------------------------------------------------------------------
    def _handle(self, item, replies: dict[int, tuple[float, bytes]] | None, faults: list[str]) -> None:
        bus_index, stamp, msg = item
        if isinstance(msg, Exception):
            self.stats["bus_errors"][self.bus_of_motor == bus_index] += 1
            faults.append(f"bus {self.channels[bus_index]}: receive failed ({msg})")
            return
        if msg.is_error_frame:
            self.bus_stats["error_frames"][bus_index] += 1
            self.stats["bus_errors"][self.bus_of_motor == bus_index] += 1
            faults.append(f"bus {self.channels[bus_index]}: error frame")
            return
        if msg.is_extended_id or msg.is_remote_frame:
            self.bus_stats["foreign_frames"] += 1
            return
        aid = msg.arbitration_id
        if aid in self._imu_ids and bus_index == self._imu_bus:
            try:
                sample = self.imu_decoder.feed(aid, bytes(msg.data))
            except protocol.ProtocolError:
                self.bus_stats["imu_malformed"] += 1
                return
            if sample is not None:
                self.imu, self.imu_stamp = sample, stamp
                self.bus_stats["imu_samples"] += 1
            return
        if aid != self.config.master_id:
            self.bus_stats["foreign_frames"] += 1
            return
        data = bytes(msg.data)
        idx = self.index_of_id[data[0]] if data else -1
        if idx < 0 or len(data) not in (6, 7, 8):
            if idx >= 0:
                self.stats["malformed"][idx] += 1
            else:
                self.bus_stats["foreign_frames"] += 1
            return
        if replies is None:  # arrived between exchanges: a late reply
            self.stats["late"][idx] += 1
        else:
            if idx in replies:  # a second reply in one exchange: the first was late
                self.stats["late"][idx] += 1
            replies[int(idx)] = (stamp, data)

    def exchange_frames(self, frames: np.ndarray, motors: np.ndarray | None = None,
                        timeout: float | None = None) -> MotorReadings:
        """Send (k, 8) frames to motors (default: all 12 in order) and collect their replies."""
        motors = np.arange(len(self.ids)) if motors is None else np.asarray(motors)
        timeout = self.config.reply_timeout if timeout is None else timeout
        faults: list[str] = []
        self._send_error = None
        while True:  # drain: late replies, IMU frames, error frames
            try:
                self._handle(self._rx.get_nowait(), None, faults)
            except queue.Empty:
                break
        sent_at = self._send(motors, frames)
        if self._send_error:
            faults.append(f"bus {self._send_error}")
        replies: dict[int, tuple[float, bytes]] = {}
        expected = set(int(i) for i in motors if np.isfinite(sent_at[i]))
        deadline = time.monotonic() + timeout
        while not expected.issubset(replies):
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                break
            try:
                self._handle(self._rx.get(timeout=remaining), replies, faults)
            except queue.Empty:
                break
        return self._readings(motors, sent_at, replies, faults)

    def _readings(self, motors, sent_at, replies, faults) -> MotorReadings:
        n = len(self.ids)
        last = self._last
        pos = last.position.copy() if last else np.full(n, np.nan)
        vel = last.velocity.copy() if last else np.full(n, np.nan)
        tau = last.torque.copy() if last else np.full(n, np.nan)
        temp = last.temperature.copy() if last else np.full(n, np.nan)
        err = last.error.copy() if last else np.full(n, -1)
        latency = np.full(n, np.nan)
        fresh = np.zeros(n, dtype=bool)
        if replies:
            idx = np.fromiter(replies, dtype=np.intp)
            frames = np.zeros((len(idx), 8), dtype=np.uint8)
            lengths = np.empty(len(idx), dtype=np.int64)
            for k, i in enumerate(idx):
                data = replies[i][1]
                frames[k, :len(data)] = np.frombuffer(data, dtype=np.uint8)
                lengths[k] = len(data)
            batch = protocol.decode_replies(frames, lengths, self.ranges_by_id)
            pos[idx], vel[idx], tau[idx] = batch.position, batch.velocity, batch.torque
            temp[idx] = batch.temperature
            err[idx] = batch.error
            latency[idx] = np.array([replies[i][0] for i in idx]) - sent_at[idx]
            fresh[idx] = True
            self.latencies.append(float(np.nanmax(latency)))
        asked = np.zeros(n, dtype=bool)
        asked[motors] = True
        missed = asked & ~fresh
        self.stats["replies"][fresh] += 1
        self.stats["misses"][missed] += 1
        self.consecutive_misses[missed] += 1
        self.consecutive_misses[fresh] = 0
        bad_code = fresh & (err > 0)
        self.stats["driver_errors"][bad_code] += 1
        stale = self.consecutive_misses >= self.config.miss_budget
        for i in np.flatnonzero(stale):
            faults.append(f"motor {JOINT_NAMES[i]} (id {self.ids[i]}): no reply for {self.consecutive_misses[i]} exchanges")
        for i in np.flatnonzero(bad_code):
            faults.append(f"motor {JOINT_NAMES[i]} (id {self.ids[i]}): driver error code {err[i]}")
        now = time.monotonic()
        imu_age = now - self.imu_stamp
        if imu_age > self.config.imu.stale_after:
            faults.append(f"imu: no complete sample for {imu_age:.3f} s")
        bus_error = any(f.startswith("bus ") for f in faults)
        self._last = MotorReadings(pos, vel, tau, temp, err, fresh, stale, latency, self.imu, imu_age, now, faults,
                                   bus_error)
        return self._last

    # --- commands ----------------------------------------------------------------------------
    def exchange(self, p, v, kp, kd, t, timeout: float | None = None) -> MotorReadings:
        """One tick in motor space: arrays (12,) in JOINT_NAMES order; clamps counted."""
        frames = protocol.encode_commands(p, v, kp, kd, t, self.ranges, clamps=self.clamps)
        return self.exchange_frames(frames, timeout=timeout)

    def special(self, frame: bytes, motors: np.ndarray | None = None, timeout: float = 0.01) -> MotorReadings:
        """Send a special frame (enter/exit motor mode, set zero) to the given motors (default all)."""
        motors = np.arange(len(self.ids)) if motors is None else np.asarray(motors)
        frames = np.tile(np.frombuffer(frame, dtype=np.uint8), (len(motors), 1))
        return self.exchange_frames(frames, motors, timeout=timeout)

    def start(self, attempts: int = 5, timeout: float | None = None) -> MotorReadings:
        """Enter motor mode and confirm every motor answers; MotorBusError names the silent ones.

        Motors that did not answer are asked again, up to ``attempts`` times, each waiting
        ``timeout`` (default: 5 reply deadlines, at least 50 ms)."""
        timeout = max(0.05, 5 * self.config.reply_timeout) if timeout is None else timeout
        answered = np.zeros(len(self.ids), dtype=bool)
        for _ in range(attempts):
            r = self.special(protocol.ENTER_MOTOR_MODE, np.flatnonzero(~answered), timeout=timeout)
            answered |= r.fresh
            if answered.all():
                self.consecutive_misses[:] = 0
                return r
        silent = [f"{JOINT_NAMES[i]} (id {self.ids[i]})" for i in np.flatnonzero(~answered)]
        self.special(protocol.EXIT_MOTOR_MODE, timeout=timeout)
        raise MotorBusError(f"motors did not answer enter-motor-mode on {self.channels}: {', '.join(silent)}")

    def wait_imu(self, timeout: float) -> bool:
        """Process incoming frames until a fresh IMU sample arrived (True) or ``timeout`` s passed."""
        deadline = time.monotonic() + timeout
        faults: list[str] = []
        while self.imu is None or time.monotonic() - self.imu_stamp > self.config.imu.stale_after:
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                return False
            try:
                self._handle(self._rx.get(timeout=remaining), None, faults)
            except queue.Empty:
                return False
        return True

    def shutdown(self, kd: np.ndarray | float = 1.0, damp_time: float = 0.1, period: float = 0.01) -> None:
        """Damp (kp = 0, kd > 0) for ``damp_time``, exit motor mode, stop readers, close owned buses."""
        if self._closed:
            return
        zeros = np.zeros(len(self.ids))
        kd = np.broadcast_to(np.asarray(kd, float), zeros.shape)
        try:
            for _ in range(max(1, int(round(damp_time / period)))):
                t0 = time.monotonic()
                self.exchange(zeros, zeros, zeros, kd, zeros)
                time.sleep(max(0.0, period - (time.monotonic() - t0)))
            self.special(protocol.EXIT_MOTOR_MODE)
        finally:
            self.close()

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        for r in self._readers:
            r.running = False
        for r in self._readers:
            r.join(timeout=0.5)
        if self._owned:
            for b in self.buses.values():
                b.shutdown()
        if self.frame_log is not None:
            self.frame_log.close()

    def report(self) -> dict:
        """Per-motor counters by joint name, bus counters and reply latency percentiles [ms]."""
        lat = np.array(self.latencies) * 1e3
        per_motor = {j: {k: int(v[i]) for k, v in self.stats.items()} | {"clamps": int(self.clamps.counts[i].sum())}
                     for i, j in enumerate(JOINT_NAMES)}
        return {
            "motors": per_motor,
            "bus": {"foreign_frames": self.bus_stats["foreign_frames"], "imu_malformed": self.bus_stats["imu_malformed"],
                    "imu_samples": self.bus_stats["imu_samples"],
                    "error_frames": dict(zip(self.channels, map(int, self.bus_stats["error_frames"])))},
            "latency_ms": {q: float(np.percentile(lat, p)) if len(lat) else None
                           for q, p in (("p50", 50), ("p99", 99), ("max", 100))},
        }
