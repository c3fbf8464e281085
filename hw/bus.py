"""The motor bus: twelve MIT-style drivers and the IMU over one or more python-can buses.

Per exchange (one control tick): ``send`` every motor its command; ``collect`` later (the loop:
at its next tick) takes everything that arrived since (replies, IMU frames, error frames) and
waits only for replies still missing before the reply deadline, ``reply_timeout`` after the
send. A reply counts as fresh when its receive timestamp lies between its command's send and
that deadline, so the loop never waits on the bus inside a tick, yet a reply is judged by when
it arrived, not by when it was read; ``poll`` in between (the loop's slack) handles what has
arrived so far, leaving ``collect`` the newest frames. Replies are demultiplexed by byte 0
(motor id). Nothing that arrives on the bus raises out of an exchange: misses, late, malformed
and foreign frames, driver error codes and bus errors are counted per motor (``MotorBus.stats``)
and reported as ``faults`` strings on the readings.

Frames are received in the caller's thread (``_Receiver``), not by reader threads: between
exchanges they wait in the interface's own queue (the kernel's socket buffer on SocketCAN), and
in a Python process every extra thread's wake-up (~4,000 frames/s here) would compete with the
control loop for the interpreter lock. Frame times are the interface's receive timestamps.

Replies carry no sequence number (MIT protocol), so a reply delayed by whole exchanges lands in a
later exchange's window looking on time, and from timing and counts alone it cannot be told from
an on-time reply after lost ones. A **probe** tells them apart: now and then (``probe_every``
exchanges, per motor in turn) a motor's command goes out twice, so its drivers answer twice. Both
answers in the same window: the motor is in step. The pair arriving d windows later (d ≤
``PROBE_HORIZON``), or between windows but within one reply window of the next exchange's send
(nearly a whole exchange late, so jitter lands replies in later windows): its replies are d (at
least 1) exchanges late; once a second probe, sent with the next exchange, finds the same (one pair
held up by a stall of the host's reply path says nothing yet), they count as out of step (not
fresh, so the miss budget makes the motor stale, with the reason) and it is probed every
``PROBE_HORIZON`` + 1 exchanges until a probe's pair comes back in its own window (as is a motor
whose probe's pair was lost: nothing was learnt). A pair merely late (after its window, well before
the next send: a slow or loaded host) says nothing of the step: its replies miss their windows by
their timing alone. The duplicate is the same command, so the driver's setpoint is unchanged; it
adds one frame and one reply per probe.

The protocol code (``hw.protocol``) never sees a bus; this module never sees joint space.
"""

from __future__ import annotations

import math
import select
import socket
import time
from collections import deque
from dataclasses import dataclass, field

import can
import numpy as np

from hound_deploy import timebase
from hound_deploy.child import START_TIMEOUT_S
from hound_deploy.errors import HoundInitError, HoundOperationError
from hound_deploy.interface import CONTROL_PERIOD_S
from hound_deploy.robot import JOINT_NAMES
from hw import protocol
from hw.config import PROBE_HORIZON, HardwareConfig
from hw.imu_frames import ImuDecoder, ImuSample, ImuSampleLost, imu_ids
from hw.miss_budget import MissBudget

FIELDS_PER_MOTOR = ("replies", "misses", "late", "out_of_step", "malformed", "driver_errors", "bus_errors",
                    "send_failures")



class MotorBusError(HoundOperationError):
    """The bus could not be opened or failed while running."""


class MotorStartupError(MotorBusError, HoundInitError):
    """Motors (or the IMU) did not answer at start-up: names them; ``startup`` is what was sent,
    who answered and how fast (``MotorBus.startup``)."""

    def __init__(self, message: str, startup: dict) -> None:
        super().__init__(message)
        self.startup = startup


START_ATTEMPTS_MIN = 5


@dataclass
class MotorReadings:
    """Motor-space state after an exchange, arrays (12,) in JOINT_NAMES order."""

    position: np.ndarray  # rad
    velocity: np.ndarray  # rad/s
    torque: np.ndarray  # N·m
    temperature: np.ndarray  # °C, NaN unknown
    error: np.ndarray  # driver error code, -1 unknown
    fresh: np.ndarray  # bool: replied in this exchange
    stale: np.ndarray  # bool: missed miss_budget exchanges in a row, or over miss_share of the window
    latency: np.ndarray  # s, request -> reply, NaN if no reply
    imu: ImuSample | None
    imu_age: float  # s since the last complete IMU sample (inf if none)
    stamp: float  # robot time (timebase.now) at the end of the exchange
    faults: list[str] = field(default_factory=list)
    bus_error: bool = False  # error frames, receive or send failures during this exchange


class FrameLog:
    """Raw-frame recorder (e.g. ``can.CanutilsLogWriter`` for a candump .log).

    Recording only appends to a buffer; ``flush`` formats and writes it, so that the bus's caller
    can do that outside its deadline (the control loop does it in the slack after a tick)."""

    MAX_PENDING = 50_000  # frames (~10 s at 100 Hz): flushed on the spot beyond this

    def __init__(self, writer: can.Listener) -> None:
        self.writer = writer
        self._pending: list[tuple[can.Message, str]] = []  # recorded and flushed by the bus's caller

    def __call__(self, msg: can.Message, channel: str) -> None:
        self._pending.append((msg, channel))
        if len(self._pending) >= self.MAX_PENDING:
            self.flush()

    def flush(self) -> None:
        pending, self._pending = self._pending, []
        for msg, channel in pending:
            if msg.channel is None:
                msg.channel = channel
            self.writer.on_message_received(msg)

    def close(self) -> None:
        self.flush()
        self.writer.stop()


Received = tuple  # (bus index, receive time [s, robot time], can.Message or the receive error)


class _Receiver:
    """Frames from every bus, received in the calling thread.

    ``drain`` returns what is queued now; ``wait`` blocks until something arrives or the timeout
    passes: on the bus itself when there is one, with ``select`` over the sockets when every bus
    has a file descriptor (SocketCAN), else by polling every 0.2 ms. Receive times are the
    interface's timestamps on robot time (``hound_deploy.timebase``)."""

    MAX_DRAIN = 4096  # frames per bus per call: a flooding bus cannot hold the caller forever
    POLL_S = 2e-4
    RCVBUF_BYTES = 1 << 22  # a socket's receive buffer: about a second of this bus's traffic

    def __init__(self, buses: list[can.BusABC], channels: list[str], frame_log: FrameLog | None) -> None:
        self.buses, self.channels, self.frame_log = buses, channels, frame_log
        for b in buses:  # frames wait in the kernel between reads: room for a start-up pause
            sock = getattr(b, "socket", None)
            if isinstance(sock, socket.socket):
                for opt in (getattr(socket, "SO_RCVBUFFORCE", None), socket.SO_RCVBUF):
                    try:
                        sock.setsockopt(socket.SOL_SOCKET, opt, self.RCVBUF_BYTES)
                        break
                    except (OSError, TypeError):
                        continue
        self._fds = None
        if len(buses) > 1:
            try:
                self._fds = [b.fileno() for b in buses]
            except (NotImplementedError, OSError, AttributeError):
                self._fds = None

    def _take(self, i: int, timeout: float, out: list) -> None:
        """Receive from bus i into ``out``: the first frame waits up to ``timeout``, the rest not."""
        bus = self.buses[i]
        for _ in range(self.MAX_DRAIN):
            try:
                msg = bus.recv(timeout=timebase.wall(timeout))
            except (can.CanError, OSError, ValueError) as e:  # a broken bus is reported, not raised
                out.append((i, timebase.now(), e))
                return
            if msg is None:
                return
            # the interfaces stamp frames with time.time()
            stamp = timebase.from_epoch(msg.timestamp) if msg.timestamp else timebase.now()
            out.append((i, stamp, msg))
            if self.frame_log is not None:
                self.frame_log(msg, self.channels[i])
            timeout = 0.0

    def drain(self) -> list[Received]:
        out: list[Received] = []
        for i in range(len(self.buses)):
            self._take(i, 0.0, out)
        return out

    def wait(self, timeout: float) -> list[Received]:
        if len(self.buses) == 1:
            out: list[Received] = []
            self._take(0, max(timeout, 0.0), out)
            return out
        deadline = timebase.now() + timeout
        while True:
            if self._fds is not None:
                try:
                    ready = select.select(self._fds, [], [], timebase.wall(max(deadline - timebase.now(), 0.0)))[0]
                except (OSError, ValueError):
                    ready = self._fds
                out = []
                for i, fd in enumerate(self._fds):
                    if fd in ready:
                        self._take(i, 0.0, out)
            else:
                out = self.drain()
            remaining = deadline - timebase.now()
            if out or remaining <= 0:
                return out
            if self._fds is None:
                timebase.sleep(min(self.POLL_S, remaining))


@dataclass
class _Pending:
    """A sent exchange whose replies are being collected."""

    motors: np.ndarray  # motor indices asked
    sent_at: np.ndarray  # (12,) send time per motor (robot time) [s], NaN if not sent
    deadline: float  # robot time [s]: replies stamped later are late
    faults: list[str]
    bus_error: bool = False  # a send or receive failure, or an error frame, during the exchange
    replies: dict[int, tuple[float, bytes]] = field(default_factory=dict)  # motor index -> the last reply
    counts: np.ndarray = field(default_factory=lambda: np.zeros(len(JOINT_NAMES), dtype=np.int64))  # replies in window
    probed: np.ndarray | None = None  # (12,) bool: command sent twice (a probe); None: not a command exchange


class MotorBus:
    """Exchanges commands and replies with the 12 drivers; reads the IMU frames."""

    def __init__(self, config: HardwareConfig, buses: dict[str, can.BusABC] | None = None,
                 frame_log: FrameLog | None = None) -> None:
        self.config = config
        self.frame_log = frame_log
        self.ids = config.motor_ids
        self._all_motors = np.arange(len(self.ids))  # (12,) JOINT_NAMES order, for a send to all
        self._all_motors.setflags(write=False)
        self.ranges = protocol.RangeTable(config.ranges)
        self.ranges_by_id = {int(i): r for i, r in zip(self.ids, config.ranges)}
        self._reply_ranges = protocol.ReplyRanges(self.ranges_by_id)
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
        self._motor_bus = [self._bus_list[b] for b in self.bus_of_motor]  # per motor, for sending
        self._motor_channel = [self.channels[b] for b in self.bus_of_motor]
        self._motor_ids = [int(i) for i in self.ids]
        self._imu_bus = self.channels.index(config.imu.channel)
        self._imu_ids = set(imu_ids(config.imu.base_id))
        self.imu_decoder = ImuDecoder(config.imu.base_id)
        self.imu: ImuSample | None = None
        self.imu_stamp = -np.inf
        self.clamps = protocol.ClampCounter(len(self.ids))
        self.stats = {k: np.zeros(len(self.ids), dtype=np.int64) for k in FIELDS_PER_MOTOR}
        self.bus_stats = {"foreign_frames": 0, "imu_malformed": 0, "imu_lost": 0, "imu_samples": 0,
                          "error_frames": np.zeros(len(self.channels), dtype=np.int64)}
        self.misses = MissBudget(len(self.ids), config.miss_budget, config.miss_window, config.miss_share)
        self.latencies: deque[float] = deque(maxlen=360_000)  # s, worst motor per exchange (1 h at 100 Hz)
        self.exchanges = 0  # command exchanges sent
        self.reply_delay = np.zeros(len(self.ids), dtype=np.int64)  # exchanges late, as the last probe found
        self._probe_age = np.full(len(self.ids), -1)  # windows since a probe whose pair is awaited, -1: none
        self._next_probe = np.arange(len(self.ids)) % max(config.probe_every, 1)  # exchange number
        self._late_in_probe = np.zeros(len(self.ids), dtype=np.int64)  # late replies since the motor's probe
        self._probe_sent = np.zeros(len(self.ids), dtype=np.int64)  # exchange number of the motor's last probe
        self._probe_sent_at = np.full(len(self.ids), np.nan)  # robot time [s] of the motor's last probe
        self._suspect = np.zeros(len(self.ids), dtype=bool)  # one probe found it late: the next one confirms
        self._last_command_at = math.nan  # robot time [s] of the last command exchange's send
        self._command_interval = CONTROL_PERIOD_S  # s between the last two command exchanges' sends
        self._rx = _Receiver(self._bus_list, self.channels, frame_log)
        self._pending: _Pending | None = None
        self._last = None
        self._final: MotorReadings | None = None  # the pending exchange's readings, finished in the slack
        self._closed = False
        self.startup: dict | None = None
        """What ``start`` sent, who answered and how fast (None before it)."""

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
        frames = np.ascontiguousarray(frames, dtype=np.uint8)
        data, width = frames.tobytes(), frames.shape[1]
        log = self.frame_log
        for k, i in enumerate(motors.tolist()):
            msg = can.Message(arbitration_id=self._motor_ids[i], data=data[k * width:(k + 1) * width],
                              is_extended_id=False, is_rx=False, timestamp=time.time(), check=False)
            # the window opens before the send: a driver that answers at once (a simulated one of higher
            # priority, preempting this thread inside send) stamps its reply before send returns
            at = timebase.now()
            try:
                self._motor_bus[i].send(msg, timeout=0.001)
                if math.isnan(sent_at[i]):  # not for a probe's second frame: its window opens at the first
                    sent_at[i] = at
                if log is not None:
                    log(msg, self._motor_channel[i])
            except (can.CanError, OSError) as e:
                self.stats["send_failures"][i] += 1
                self._send_error = f"{self._motor_channel[i]}: {e}"
        return sent_at

    # --- receiving ---------------------------------------------------------------------------
    def _handle(self, item, faults: list[str]) -> bool:
        """Handle one received item; True when it was a bus failure (receive error, error frame)."""
        bus_index, stamp, msg = item
        if isinstance(msg, Exception):
            self.stats["bus_errors"][self.bus_of_motor == bus_index] += 1
            faults.append(f"bus {self.channels[bus_index]}: receive failed ({msg})")
            return True
        if msg.is_error_frame:
            self.bus_stats["error_frames"][bus_index] += 1
            self.stats["bus_errors"][self.bus_of_motor == bus_index] += 1
            faults.append(f"bus {self.channels[bus_index]}: error frame")
            return True
        if msg.is_extended_id or msg.is_remote_frame:
            self.bus_stats["foreign_frames"] += 1
            return False
        aid = msg.arbitration_id
        if aid in self._imu_ids and bus_index == self._imu_bus:
            try:
                sample = self.imu_decoder.feed(aid, bytes(msg.data))
            except ImuSampleLost:  # a frame of the cycle went missing
                self.bus_stats["imu_lost"] += 1
                return False
            except protocol.ProtocolError:
                self.bus_stats["imu_malformed"] += 1
                return False
            if sample is not None:
                self.imu, self.imu_stamp = sample, stamp
                self.bus_stats["imu_samples"] += 1
            return False
        if aid != self.config.master_id:
            self.bus_stats["foreign_frames"] += 1
            return False
        data = bytes(msg.data)
        idx = self.index_of_id[data[0]] if data else -1
        if idx < 0 or len(data) not in (6, 7, 8):
            if idx >= 0:
                self.stats["malformed"][idx] += 1
            else:
                self.bus_stats["foreign_frames"] += 1
            return False
        p = self._pending
        if p is None or not p.sent_at[idx] <= stamp <= p.deadline:  # outside its window (NaN: not asked)
            self.stats["late"][idx] += 1
            if p is not None and p.probed is not None and self._after_probe_window(p, idx, stamp):
                self._late_in_probe[idx] += 1
            return False
        p.counts[idx] += 1
        if p.counts[idx] > (1 + bool(p.probed[idx]) if p.probed is not None else 1):  # more than asked: late ones
            self.stats["late"][idx] += 1
        p.replies[int(idx)] = (stamp, data)
        return False

    def _after_probe_window(self, p: _Pending, idx: int, stamp: float) -> bool:
        """A late reply of motor idx arrived between its probe's window and the next exchange's
        send (``p`` the exchange being collected; none but the probe's can be that late and no
        later), within one reply window of that send: nearly a whole exchange late, so that
        jitter lands the motor's replies in later windows. A reply late by less only misses its
        window (a slow or loaded host), which its timing says already: no sign of being out of step."""
        if p.probed[idx]:
            after, next_send = stamp > p.deadline, self._probe_sent_at[idx] + self._command_interval
        else:
            after = self._probe_sent[idx] == self.exchanges - 2 and self._probe_age[idx] >= 0 and stamp < p.sent_at[idx]
            next_send = p.sent_at[idx]
        return after and stamp > next_send - self.config.reply_timeout

    @property
    def final(self) -> MotorReadings | None:
        """The pending exchange's motor readings once ``poll`` found them final, else None."""
        return self._final

    @property
    def pending(self) -> bool:
        """An exchange was sent and its readings not yet collected."""
        return self._pending is not None

    def send_frames(self, frames: np.ndarray, motors: np.ndarray | None = None, timeout: float | None = None,
                    probe: bool = False) -> None:
        """Send (k, 8) frames to motors (default: all 12 in order); ``collect`` returns the
        replies that arrive within ``timeout`` (default ``reply_timeout``). An exchange not yet
        collected is collected first. ``probe``: a command exchange to all 12, whose motors due
        for a probe get their frame twice (module docstring)."""
        if self._pending is not None:
            self.collect()
        motors = self._all_motors if motors is None else np.asarray(motors)
        timeout = self.config.reply_timeout if timeout is None else timeout
        probed = None
        if probe:
            n = self.exchanges
            probed = (self.config.probe_every > 0) & (self._next_probe <= n) & (self._probe_age < 0)
            self._next_probe[probed] = n + self.config.probe_every
            self._late_in_probe[probed] = 0
            self._probe_sent[probed] = n
            self.exchanges += 1
            if probed.any():
                twice = np.flatnonzero(probed)
                motors, frames = np.concatenate([motors, twice]), np.concatenate([frames, frames[twice]])
        self._send_error = None
        if probe:
            now = timebase.now()
            if math.isfinite(self._last_command_at):
                self._command_interval = now - self._last_command_at
            self._last_command_at = now
        sent_at = self._send(motors, frames)
        if probe:
            self._probe_sent_at[probed] = sent_at[probed]
        faults = [f"bus {self._send_error}"] if self._send_error else []
        self._pending = _Pending(motors, sent_at, timebase.now() + timeout, faults, bus_error=bool(faults),
                                 probed=probed)

    def poll(self) -> None:
        """Handle the frames queued now (replies into the exchange being collected, IMU samples)
        without waiting, so that the next ``collect`` has only the latest frames left; the
        loop calls it in its slack. Once every reply is in (or the reply deadline has passed),
        the exchange's motor readings are final and are worked out here, not in ``collect``.
        Nothing happens when no exchange is pending."""
        p = self._pending
        if p is not None:
            for item in self._rx.drain():
                p.bus_error |= self._handle(item, p.faults)
            if self._final is None and (self._complete(p) or timebase.now() > p.deadline):
                self._final = self._readings(p)

    @staticmethod
    def _complete(p: _Pending) -> bool:
        """Every motor asked (and sent to) has replied, a probed one twice."""
        if p.probed is not None and (p.counts[p.probed] < 2).any():
            return False
        return len(p.replies) == np.count_nonzero(np.isfinite(p.sent_at))

    def collect(self) -> MotorReadings:
        """Readings of the last send: what arrived since, then waiting for replies still missing
        until its deadline (no wait once the deadline passed). The IMU sample is the latest."""
        p = self._pending or _Pending(np.empty(0, dtype=np.intp), np.full(len(self.ids), np.nan), -np.inf, [])
        for item in self._rx.drain():
            p.bus_error |= self._handle(item, p.faults)
        r, self._final = self._final, None
        if r is None:
            while not self._complete(p):
                remaining = p.deadline - timebase.now()
                if remaining <= 0:
                    break
                for item in self._rx.wait(remaining):
                    p.bus_error |= self._handle(item, p.faults)
            r = self._readings(p)
        self._pending = None
        return self._stamped(r, p.bus_error)

    def exchange_frames(self, frames: np.ndarray, motors: np.ndarray | None = None,
                        timeout: float | None = None) -> MotorReadings:
        """Send (k, 8) frames to motors (default: all 12 in order) and collect their replies."""
        self.send_frames(frames, motors, timeout)
        return self.collect()

    def _judge_step(self, p: _Pending) -> np.ndarray:
        """Update the probes from a command exchange's reply counts; (12,) bool: the motor replied,
        but its replies answer an earlier exchange (out of step)."""
        age, delay = self._probe_age, self.reply_delay
        waiting = age >= 0
        age[waiting] += 1
        pair = waiting & (p.counts >= 2)  # a probe's pair in a later window: that many exchanges late
        in_step = p.probed & (p.counts >= 2)
        age[p.probed & ~in_step] = 0
        waiting = (age >= 0) & ~pair
        came_late = waiting & (self._late_in_probe >= 2)  # the pair arrived between windows
        given_up = waiting & ~came_late & (age > PROBE_HORIZON)  # its pair lost, or later than the horizon
        found = pair | came_late
        # one late pair may be a stall of the host's reply path: a motor is out of step once a second
        # probe in a row (sent with the next exchange) finds it late too, or while it already is
        confirmed = found & (self._suspect | (delay > 0))
        delay[confirmed & pair] = age[confirmed & pair]
        delay[confirmed & came_late] = np.maximum(age[confirmed & came_late], 1)
        delay[in_step] = 0
        first = found & ~confirmed
        self._suspect[in_step | given_up | confirmed] = False
        self._suspect[first] = True
        done = found | given_up
        age[done] = -1
        self._next_probe[first] = self.exchanges  # the next command exchange probes it again
        # out of step, or nothing learnt (the pair lost): probe again once none of its replies can be in flight
        again = (done & (delay > 0)) | given_up
        self._next_probe[again] = self._probe_sent[again] + PROBE_HORIZON + 1
        return (p.counts > 0) & (delay > 0)

    def _readings(self, p: _Pending) -> MotorReadings:
        """The motor part of an exchange's readings (``_stamped`` adds the IMU)."""
        motors, sent_at, replies, faults = p.motors, p.sent_at, p.replies, p.faults
        n = len(self.ids)
        last = self._last
        if last is not None:
            pos, vel, tau = last.position.copy(), last.velocity.copy(), last.torque.copy()
            temp, err = last.temperature.copy(), last.error.copy()
        else:
            pos, vel, tau, temp = np.full(n, np.nan), np.full(n, np.nan), np.full(n, np.nan), np.full(n, np.nan)
            err = np.full(n, -1)
        latency = np.full(n, np.nan)
        fresh = np.zeros(n, dtype=bool)
        if replies:
            idx = np.fromiter(replies, dtype=np.intp, count=len(replies))
            stamps, datas = zip(*replies.values())
            frames = np.frombuffer(b"".join(d.ljust(8, b"\0") for d in datas), dtype=np.uint8).reshape(-1, 8)
            batch = protocol.decode_replies(frames, [len(d) for d in datas], self._reply_ranges)
            pos[idx], vel[idx], tau[idx] = batch.position, batch.velocity, batch.torque
            temp[idx] = batch.temperature
            err[idx] = batch.error
            latency[idx] = np.array(stamps) - sent_at[idx]
            fresh[idx] = True
        behind = self._judge_step(p) if p.probed is not None else np.zeros(n, dtype=bool)
        fresh &= ~behind
        latency[behind] = np.nan
        self.stats["out_of_step"] += behind
        if fresh.any():
            self.latencies.append(float(latency[fresh].max()))
        asked = np.zeros(n, dtype=bool)
        asked[motors] = True
        missed = asked & ~fresh
        self.stats["replies"] += fresh
        self.stats["misses"] += missed
        in_row, lossy = self.misses.update(missed, fresh)
        bad_code = fresh & (err > 0)
        self.stats["driver_errors"] += bad_code
        stale = in_row | lossy
        if stale.any():
            faults.extend(self._stale_reason(i, in_row[i]) for i in np.flatnonzero(stale))
        if bad_code.any():
            faults.extend(f"motor {JOINT_NAMES[i]} (id {self.ids[i]}): driver error code {err[i]}"
                          for i in np.flatnonzero(bad_code))
        self._last = MotorReadings(pos, vel, tau, temp, err, fresh, stale, latency, None, math.inf, math.nan, faults)
        return self._last

    def _stale_reason(self, i: int, in_row: bool) -> str:
        """Why motor i counts as stale (one fault line)."""
        motor = f"motor {JOINT_NAMES[i]} (id {self.ids[i]})"
        if self.reply_delay[i] > 0:
            d = self.reply_delay[i]
            return (f"{motor}: replies {d} exchange{'s' if d > 1 else ''} late (a probe's two replies came after its "
                    f"window), none fresh for {self.misses.consecutive[i]} exchanges")
        if in_row:
            return f"{motor}: no reply for {self.misses.consecutive[i]} exchanges"
        return f"{motor}: {self.misses.in_window[i]} of the last {self.misses.window} replies missing"

    def _stamped(self, r: MotorReadings, bus_error: bool) -> MotorReadings:
        """``r`` with the latest IMU sample and its age, stamped now."""
        now = timebase.now()
        imu_age = now - self.imu_stamp
        faults = r.faults
        if imu_age > self.config.imu.stale_after:
            faults = faults + [f"imu: no complete sample for {imu_age:.3f} s"]
        return MotorReadings(r.position, r.velocity, r.torque, r.temperature, r.error, r.fresh, r.stale, r.latency,
                             self.imu, imu_age, now, faults, bus_error)

    # --- commands ----------------------------------------------------------------------------
    def send(self, p, v, kp, kd, t, timeout: float | None = None) -> None:
        """Send one command per motor in motor space: arrays (12,) in JOINT_NAMES order; clamps
        counted. ``collect`` returns the replies."""
        self.send_frames(protocol.encode_commands(p, v, kp, kd, t, self.ranges, clamps=self.clamps), timeout=timeout,
                         probe=True)

    def exchange(self, p, v, kp, kd, t, timeout: float | None = None) -> MotorReadings:
        """``send`` then ``collect``."""
        self.send(p, v, kp, kd, t, timeout)
        return self.collect()

    def special(self, frame: bytes, motors: np.ndarray | None = None, timeout: float = 0.01) -> MotorReadings:
        """Send a special frame (enter/exit motor mode, set zero) to the given motors (default all)."""
        motors = np.arange(len(self.ids)) if motors is None else np.asarray(motors)
        frames = np.tile(np.frombuffer(frame, dtype=np.uint8), (len(motors), 1))
        return self.exchange_frames(frames, motors, timeout=timeout)

    def start(self, budget: float = START_TIMEOUT_S, first_wait: float | None = None) -> MotorReadings:
        """Enter motor mode and confirm every motor answers; ``MotorStartupError`` names the silent ones.

        Motors that did not answer are asked again, each wait twice the last (from ``first_wait``,
        default 5 reply deadlines, at least 50 ms), at least ``START_ATTEMPTS_MIN`` times and
        until ``budget`` [s] has passed. ``startup`` records it: frames sent, attempts, the reply
        time of each motor that answered [ms], the silent ones, the late replies; a machine or bus
        slower than the config's deadline is named in the error, or in ``startup["warning"]``."""
        wait = max(0.05, 5 * self.config.reply_timeout) if first_wait is None else first_wait
        n = len(self.ids)
        answered = np.zeros(n, dtype=bool)
        reply_ms = np.full(n, np.nan)
        late0 = self.stats["late"].copy()
        rec = self.startup = {"budget_s": budget, "first_wait_s": wait, "reply_deadline_ms": 1e3 * self.config.reply_timeout,
                              "enter_motor_mode_frames": 0, "attempts": 0}
        t0 = timebase.now()
        r = None
        while not answered.all():
            if rec["attempts"] >= START_ATTEMPTS_MIN and timebase.now() - t0 >= budget:
                break
            asked = np.flatnonzero(~answered)
            r = self.special(protocol.ENTER_MOTOR_MODE, asked, timeout=wait)
            rec["enter_motor_mode_frames"] += len(asked)
            rec["attempts"] += 1
            new = r.fresh & ~answered
            reply_ms[new] = 1e3 * r.latency[new]
            answered |= r.fresh
            wait = min(2 * wait, max(0.05, budget - (timebase.now() - t0)))
        late = self.stats["late"] - late0
        rec.update({"seconds": timebase.now() - t0,
                    "reply_ms": {JOINT_NAMES[i]: round(float(reply_ms[i]), 3) for i in np.flatnonzero(answered)},
                    "silent": [JOINT_NAMES[i] for i in np.flatnonzero(~answered)],
                    "late_replies": {JOINT_NAMES[i]: int(late[i]) for i in np.flatnonzero(late)}})
        slowest = float(np.nanmax(reply_ms)) if answered.any() else math.nan
        if slowest > 1e3 * self.config.reply_timeout:
            rec["warning"] = (f"the drivers answered enter-motor-mode in up to {slowest:.1f} ms, beyond the "
                              f"config's {1e3 * self.config.reply_timeout:.1f} ms reply deadline: this machine or "
                              "bus is slower than the config's timing (against a simulated robot: run both in slow "
                              "motion, HOUND_REALTIME_FACTOR; on a robot: raise reply_timeout and miss_budget in a "
                              "copy of the config, --config; README: 'On a slow machine')")
        if answered.all():
            self.misses.reset()
            return r
        silent = [f"{JOINT_NAMES[i]} (id {self.ids[i]})" for i in np.flatnonzero(~answered)]
        self.special(protocol.EXIT_MOTOR_MODE, timeout=min(wait, 0.05))
        why = (f"; {int(late.sum())} replies came after their window: this machine or bus answers slower than the "
               f"config's timing (--start-timeout S waits longer; README: 'On a slow machine')") if late.any() else ""
        raise MotorStartupError(f"motors did not answer enter-motor-mode on {self.channels} within "
                                f"{rec['seconds']:.1f} s ({rec['attempts']} tries): {', '.join(silent)}{why}", rec)

    def wait_imu(self, timeout: float) -> bool:
        """Process incoming frames until a fresh IMU sample arrived (True) or ``timeout`` s passed."""
        deadline = timebase.now() + timeout
        faults: list[str] = []
        while self.imu is None or timebase.now() - self.imu_stamp > self.config.imu.stale_after:
            remaining = deadline - timebase.now()
            if remaining <= 0:
                return False
            for item in self._rx.wait(remaining):
                self._handle(item, faults)
        return True

    def shutdown(self, kd: np.ndarray | float = 1.0, damp_time: float = 0.1, period: float = CONTROL_PERIOD_S) -> None:
        """Damp (kp = 0, kd > 0) for ``damp_time``, exit motor mode, stop readers, close owned buses."""
        if self._closed:
            return
        zeros = np.zeros(len(self.ids))
        kd = np.broadcast_to(np.asarray(kd, float), zeros.shape)
        try:
            for _ in range(max(1, int(round(damp_time / period)))):
                t0 = timebase.now()
                self.exchange(zeros, zeros, zeros, kd, zeros)
                timebase.sleep(period - (timebase.now() - t0))
            self.special(protocol.EXIT_MOTOR_MODE)
        finally:
            self.close()

    def flush_log(self) -> None:
        """Write the frames recorded so far to the frame log (call it outside deadlines)."""
        if self.frame_log is not None:
            self.frame_log.flush()

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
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
                    "imu_lost": self.bus_stats["imu_lost"], "imu_samples": self.bus_stats["imu_samples"],
                    "error_frames": dict(zip(self.channels, map(int, self.bus_stats["error_frames"])))},
            "latency_ms": {q: float(np.percentile(lat, p)) if len(lat) else None
                           for q, p in (("p50", 50), ("p99", 99), ("max", 100))},
        }
