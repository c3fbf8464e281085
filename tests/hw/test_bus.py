"""hw.CanRobot and hw.MotorBus against the simulated HOUND, on every available interface."""

import time

import can
import numpy as np
import pytest

from hound_deploy import robot
from hound_deploy.interface import JointCommand
from hw import protocol
from hw.bus import MotorBusError, MotorStartupError
from hw.can_robot import CanRobot
from hw.config import PROBE_HORIZON, load_config
from tests.hw.conftest import EMULATED_MISS_SHARE, TIMING, eventually, make_config, start_sim

KP = np.tile([300.0, 300.0, 400.0], 4)
KD = np.tile([6.0, 6.0, 8.0], 4)


def _config(can_channel):
    return make_config(*can_channel)


def _run(r: CanRobot, command: JointCommand, ticks: int):
    period = TIMING[r.config.interface]["period"]
    t0 = time.monotonic()
    for k in range(ticks):
        r.write(command)
        time.sleep(max(0.0, t0 + (k + 1) * period - time.monotonic()))
    return r.read()


@pytest.fixture
def rig(can_channel):
    """A started CanRobot talking to a simulated HOUND on a test stand (fixed base)."""
    cfg = _config(can_channel)
    sim = start_sim(cfg)
    r = CanRobot(cfg)
    try:
        r.start()
        yield r, sim
    finally:
        r.stop()
        sim.close()


def test_moves_all_twelve_joints_to_targets(rig, can_channel):
    r, sim = rig
    target = robot.NOMINAL_POSE + np.tile([0.25, -0.35, 0.45], 4) * np.repeat([1, -1, 1, -1], 3)
    s = _run(r, JointCommand(q=target, kp=KP, kd=KD), 150)
    np.testing.assert_allclose(s.q, target, atol=0.03)  # gravity sag on the stand
    # what came back through the frames and the transmission is the simulator's truth,
    # to the replies' quantisation (16-bit position over 25 rad, times the coupling)
    # (in-process only: a remote truth query takes longer than the drivers' watchdog, and the
    # emulated VM can stall a few exchanges at any moment)
    # (a loaded host can stall the loop past the drivers' 25 ms watchdog, and a limp leg moves between
    # the reply and the truth query: one of ten readings agreeing is the codec's and transmission's proof)
    if can_channel[0] == "virtual":
        errors = []
        for _ in range(10):
            s = _run(r, JointCommand(q=target, kp=KP, kd=KD), 1)
            errors.append(np.abs(s.q - sim.status()["q"]).max())
        assert min(errors) < 3e-3, errors
        assert not s.motor_stale.any()
    np.testing.assert_allclose(s.quat_wxyz, [1, 0, 0, 0], atol=1e-3)
    np.testing.assert_allclose(s.accel, [0, 0, 9.81], atol=0.05)  # the stand holds the trunk
    h = r.health()
    allowed = 0.05 if can_channel[0] == "virtual" else EMULATED_MISS_SHARE  # the emulated VM misses some
    assert sum(m["misses"] for m in h["motors"].values()) <= allowed * 12 * 150
    assert h["bus"]["imu_samples"] > 50 and h["bus"]["imu_malformed"] == 0
    assert h["latency_ms"]["p50"] is not None


def test_frames_handled_in_the_slack_are_judged_by_their_arrival(rig, can_channel):
    """``idle()`` (the loop's slack) handles the replies that have arrived; the next ``read`` counts
    them fresh, judged by their receive time, though they were handled after the reply deadline."""
    r, sim = rig
    timeout = r.config.reply_timeout
    command = JointCommand(q=robot.NOMINAL_POSE.copy(), kp=KP, kd=KD)
    fresh = 0
    for _ in range(20):
        r.write(command)
        sent = time.monotonic()
        time.sleep(1.5 * timeout)  # past the reply deadline
        r.idle()
        assert r.bus.pending and r.bus.imu_stamp > sent  # IMU frames handled, replies not yet collected
        s = r.read()
        fresh += int(s.motor_fresh.sum())
    allowed = 0.05 if can_channel[0] == "virtual" else EMULATED_MISS_SHARE  # the emulated VM misses some
    assert fresh >= (1 - allowed) * 12 * 20
    assert r.health()["latency_ms"]["p50"] < timeout * 1e3


def test_an_exchange_finished_in_the_slack_reads_the_same_with_the_newest_imu(rig, can_channel):
    """Once every reply is in, ``idle()`` works the readings out; the ``read`` at the tick then
    gives them unchanged (joint space, freshness, latency) with the IMU sample of that moment."""
    r, sim = rig
    command = JointCommand(q=robot.NOMINAL_POSE.copy(), kp=KP, kd=KD)
    finished = 0
    virtual = can_channel[0] == "virtual"
    for _ in range(20 if virtual else 60):  # the emulated VM misses a share of its replies: more tries
        if not virtual and finished >= 3:
            break
        r.write(command)
        assert r.bus.final is None
        if not eventually(lambda: (r.idle(), r.bus.final is not None)[1], timeout=10 * r.config.reply_timeout):
            continue  # a reply missing (emulated VM): this exchange is collected at the read instead
        final = r.bus.final
        assert final.imu is None  # the motor part only
        if not final.fresh.all():  # its deadline passed with a reply missing (emulated VM)
            r.read()
            continue
        expect_q = r.transmission.to_joint_position(final.position)
        stamp_before = r.bus.imu_stamp
        time.sleep(3 * r.config.imu.stale_after / 10)  # IMU frames keep coming meanwhile
        t_read = time.monotonic()
        s = r.read()
        finished += 1
        np.testing.assert_array_equal(s.q, expect_q)
        assert s.motor_fresh.all() and not s.faults and s.imu_fresh
        assert r.bus.imu_stamp > stamp_before and s.stamp >= t_read  # the IMU and the stamp of the read
        assert r.read().q is not s.q  # a second read makes new arrays
    assert finished >= (15 if virtual else 1)  # (3 of 20 in a good VM run, none of 20 in a slow one)


def test_startup_names_silent_motors(can_channel):
    cfg = _config(can_channel)
    sim = start_sim(cfg)
    try:
        sim.apply("silent=LF_knee")
        sim.apply("silent=RH_roll")
        r = CanRobot(cfg, start_timeout=0.5)
        with pytest.raises(MotorStartupError, match=r"RH_roll \(id 1\), LF_knee \(id 12\)") as failed:
            r.start()
        r.stop()
        rec = failed.value.startup  # what was sent, who answered, how fast
        assert rec["silent"] == ["RH_roll", "LF_knee"] and rec["attempts"] >= 5
        assert set(rec["reply_ms"]) == set(robot.JOINT_NAMES) - {"RH_roll", "LF_knee"}
        assert rec["enter_motor_mode_frames"] >= 12 + 2 * (rec["attempts"] - 1)  # the silent two each time
        assert eventually(lambda: not sim.status()["enabled"].any())  # start-up failure leaves motor mode off
    finally:
        sim.close()


def test_startup_needs_the_imu(can_channel):
    cfg = _config(can_channel)
    sim = start_sim(cfg)
    try:
        sim.apply("imu-stale")
        r = CanRobot(cfg, start_timeout=1.0)
        with pytest.raises(MotorStartupError, match=r"no IMU samples on .* \(ids 0x700, 0x701, 0x702\)"):
            r.start()
        assert eventually(lambda: not sim.status()["enabled"].any())  # motors off again
    finally:
        sim.close()


def _error_code_reported(h: dict, s, joint: str, code: int) -> bool:
    """Each fresh reply of ``joint`` after the fault (but one already in flight) carried ``code``,
    over most of the 50 exchanges (fewer in the emulated VM, which misses some of its own); the
    last reading holds the code, and names it as a fault when that reply arrived in time."""
    m, i = h["motors"][joint], robot.JOINT_NAMES.index(joint)
    enough = m["replies"] >= (45 if h["interface"] == "virtual" else 20)
    named = any(f"{joint} (id " in f and f"driver error code {code}" in f for f in s.faults)
    return (enough and m["driver_errors"] >= m["replies"] - 1 and s.motor_error[i] == code
            and (named or (h["interface"] != "virtual" and not s.motor_fresh[i])))


def _delay_detected(h: dict) -> bool:
    """Replies delayed by GAP of robot time. Virtual: each lands between two reply windows: missed,
    and late (or, where the host's load moved it into the next window, found out of step by a
    probe). SocketCAN (CI's VM, slowed robot, no probes): GAP is DELAY_SPAN_VM exchanges of wall
    time, so the first replies after the fault cannot be in time and each motor misses at least
    those (the later ones land in some later window, where without probes nothing tells them from
    fresh ones: late counts there depend on the VM's jitter and are not asserted)."""
    if h["interface"] == "virtual":
        return all(m["misses"] >= 35 and m["late"] + m["out_of_step"] >= 5 for m in h["motors"].values())
    return all(m["misses"] >= DELAY_SPAN_VM - 1 for m in h["motors"].values())  # (one reply already in flight)


def _delay_gap(interface: str) -> float:
    """Robot time [s] that lands a reply between two exchanges' reply windows (robot time runs at
    sim_rt of wall time: on the slowed robot the same delay spans several exchanges)."""
    t = TIMING[interface]
    return (t["reply_timeout"] + t["period"]) / 2


DELAY_SPAN_VM = int(_delay_gap("socketcan") / TIMING["socketcan"]["sim_rt"] / TIMING["socketcan"]["period"]) - 1
"""Whole exchanges the VM's delayed replies surely span (one less for exchanges stretched by its stalls)."""


@pytest.mark.parametrize("fault, check", [
    ("drop=0.3", lambda h, s: 120 <= sum(m["misses"] for m in h["motors"].values())
     and all(m["misses"] >= 3 for m in h["motors"].values())
     and (h["interface"] != "virtual" or sum(m["misses"] for m in h["motors"].values()) <= 240)),
    ("corrupt=0.3", lambda h, s: all(m["malformed"] >= 5 for m in h["motors"].values())),
    ("delay=GAP", lambda h, s: _delay_detected(h)),
    ("silent=RH_hip", lambda h, s: h["motors"]["RH_hip"]["misses"] == 50
     and (h["interface"] != "virtual" or h["motors"]["RH_knee"]["misses"] <= 3)
     and any("RH_hip (id 2): no reply" in f for f in s.faults) and not s.motor_fresh[1]),
    ("error=RF_roll:7", lambda h, s: _error_code_reported(h, s, "RF_roll", 7)),
    ("imu-stale", lambda h, s: not s.imu_fresh and any(f.startswith("imu: no complete sample") for f in s.faults)),
    ("bus-off", lambda h, s: all(m["misses"] >= 48 for m in h["motors"].values()) and not s.motor_fresh.any()),
])
def test_each_fault_is_detected_per_motor(rig, fault, check):
    r, sim = rig
    hold = JointCommand(q=robot.NOMINAL_POSE.copy(), kp=KP, kd=KD)
    _run(r, hold, 20)
    r.bus.stats = {k: np.zeros_like(v) for k, v in r.bus.stats.items()}  # count from here
    sim.apply(fault.replace("GAP", str(_delay_gap(r.config.interface))))
    s = _run(r, hold, 50)  # no exception escapes a tick
    h = r.health() | {"interface": r.config.interface}  # the emulated VM adds misses of its own
    assert check(h, s), (h["motors"], s.faults)
    sim.apply("clear")
    time.sleep(3 * r.config.reply_timeout)
    before = r.health()["motors"]
    virtual = r.config.interface == "virtual"
    # (a motor a probe found out of step is back at its next probe, up to PROBE_HORIZON + 1 exchanges
    # later; the emulated VM stalls for whole exchanges at times)
    _run(r, hold, (10 if virtual else 30) + PROBE_HORIZON + 1)
    after = r.health()["motors"]
    need = 7 if virtual else 3
    assert all(after[j]["replies"] - before[j]["replies"] >= need for j in after)  # recovers once cleared


@pytest.fixture
def probes(can_channel):
    """Skips (before the rig starts) where the config has no probes (conftest.TIMING)."""
    if TIMING[can_channel[0]]["probe_every"] == 0:
        pytest.skip("probes judge replies by their timing: they run on the virtual interface (conftest.TIMING)")


def test_replies_whole_exchanges_late_are_found_out_of_step(probes, rig):
    """A delay of two periods lands each reply inside the window of the exchange two later, on
    time by the clock (it was taken as fresh before the probes): each motor's probe finds its pair
    two exchanges late, and from then on its replies count as out of step, so the motor goes stale
    with that reason; once the delay is gone the next probe puts it back in step."""
    r, sim = rig
    hold = JointCommand(q=robot.NOMINAL_POSE.copy(), kp=KP, kd=KD)
    _run(r, hold, 20)
    period = TIMING[r.config.interface]["period"]
    before = r.health()["motors"]
    sim.apply(f"delay={2 * period + r.config.reply_timeout / 3}")
    s = _run(r, hold, 60)
    after = r.health()["motors"]
    fresh = {j: after[j]["replies"] - before[j]["replies"] for j in after}
    # before its first probe (every 12 exchanges), the pair's 2 exchanges and a second probe's pair
    # that confirms them (sent with the next exchange), a motor cannot know
    assert max(fresh.values()) <= r.config.probe_every + 2 * (2 + 1) + 1, fresh
    assert s.motor_stale.all() and not s.motor_fresh.any()
    virtual = r.config.interface == "virtual"
    if virtual:  # (the emulated VM's own stalls move replies out of every window at times)
        assert all(after[j]["out_of_step"] - before[j]["out_of_step"] >= 20 for j in after), after
        assert (r.bus.reply_delay == 2).all(), r.bus.reply_delay
        assert any("replies 2 exchanges late" in f for f in s.faults), s.faults
    sim.apply("clear")
    _run(r, hold, 2 * r.config.probe_every)  # each motor's next probe comes back in its own window
    s = _run(r, hold, 10)
    if virtual:  # fresh again; still stale by the share of misses in the last second, not by lateness
        # (the emulated VM misses so many replies that a probe's pair may not come back whole for a while)
        assert (r.bus.reply_delay == 0).all()
        assert s.motor_fresh.all() and not any("late" in f for f in s.faults), s.faults


def test_replies_merely_late_are_late_not_out_of_step(probes, can_channel):
    """A slow host's replies that miss their window by a little (well before the next exchange's
    send) are late by their timing; a probe's pair among them says nothing of the step, so no
    motor is judged out of step (each was, for five exchanges a probe, and went stale) and fresh
    replies count again as soon as the delay is gone."""
    import dataclasses

    cfg = dataclasses.replace(_config(can_channel), reply_timeout=0.004)
    sim = start_sim(cfg)
    r = CanRobot(cfg)
    try:
        r.start()
        hold = JointCommand(q=robot.NOMINAL_POSE.copy(), kp=KP, kd=KD)
        _run(r, hold, 10)
        before = r.health()["motors"]
        sim.apply("delay=0.008")  # past the 4 ms window, 42 ms before the next send (50 ms period:
        for _ in range(3 * r.config.probe_every):  # a loaded host's jitter stays short of the next window)
            r.write(hold)
            time.sleep(0.05)
        r.read()
        h = r.health()["motors"]
        late = sum(h[j]["late"] - before[j]["late"] for j in h)
        out = sum(h[j]["out_of_step"] - before[j]["out_of_step"] for j in h)
        assert late >= 0.5 * 12 * 3 * r.config.probe_every, h  # (a loaded host misses some more)
        assert out <= 0.05 * late, h  # (a stall of a whole window on a loaded host may mark one for a moment)
    finally:
        r.stop()
        sim.close()


def test_probes_leave_lost_replies_lost(probes, rig):
    """Dropped replies are misses, not a delay: a probe whose pair is incomplete is given up, and
    motors are not judged out of step (a one-behind match after a loss would make every later
    reply stale)."""
    r, sim = rig
    hold = JointCommand(q=robot.NOMINAL_POSE.copy(), kp=KP, kd=KD)
    _run(r, hold, 10)
    sim.apply("drop=0.3")
    _run(r, hold, 60)
    h = r.health()["motors"]
    # matched one behind after each loss, nearly every later reply would be out of step; a probe
    # whose two replies both came late (a loaded host, the emulated VM) may mark a motor for a moment
    assert sum(m["out_of_step"] for m in h.values()) <= 0.05 * sum(m["replies"] for m in h.values()), h


class _HeldDrivers(can.BusABC):
    """Drivers that answer every frame at once, but those ``held(n, motor_id)`` picks in command
    exchange n (``exchange``, set by the caller): those replies go out as the motor's next frame
    comes, stamped half a reply window before it (between two windows, nearly a whole exchange
    late, where the exchanges are more than a reply window apart). ``frames`` is (exchange, motor
    id) of every frame received."""

    ANSWER_S = 1e-4  # a driver's answer time (a stamp at the send itself may round below the window's opening)

    def __init__(self, cfg, held) -> None:
        self.cfg, self.held, self.exchange = cfg, held, -1
        self.ranges = dict(zip(cfg.motor_ids.tolist(), cfg.ranges))
        self.ready, self.kept, self.frames = [], [], []
        super().__init__(channel="held")

    def _reply(self, motor_id: int, stamp: float) -> can.Message:
        data = protocol.encode_reply(motor_id, 0.0, 0.0, 0.0, self.ranges[motor_id])
        return can.Message(arbitration_id=self.cfg.master_id, data=data, is_extended_id=False, timestamp=stamp)

    def send(self, msg, timeout=None) -> None:
        now, motor = time.time(), msg.arbitration_id
        late = [k for k in self.kept if k[1] == motor and k[0] < self.exchange]  # held in an earlier exchange
        self.ready += [self._reply(motor, now - self.cfg.reply_timeout / 2) for _ in late]
        self.kept = [k for k in self.kept if k not in late]
        self.frames.append((self.exchange, motor))
        if self.held(self.exchange, motor):
            self.kept.append((self.exchange, motor))
        else:
            self.ready.append(self._reply(motor, now + self.ANSWER_S))

    def _recv_internal(self, timeout):
        if not self.ready and timeout:
            time.sleep(min(timeout, 0.001))
        return (self.ready.pop(0) if self.ready else None), False


@pytest.mark.parametrize("persistent", [False, True])
def test_one_late_probe_is_confirmed_before_a_motor_is_out_of_step(persistent):
    """A probe's pair arriving between windows, just before the next send, is what a motor nearly
    an exchange late looks like, and what one stall of a loaded host's reply path looks like too.
    The bus probes that motor again with the next exchange: back in its own window, the motor is in
    step (no reply of it ever counted out of step); late again, it is out of step by one exchange."""
    import dataclasses

    from hw.bus import MotorBus

    cfg = dataclasses.replace(make_config("virtual", "held"), reply_timeout=0.004)
    i = 5  # its first probe goes with exchange 5 (motors are probed in turn)
    motor = int(cfg.motor_ids[i])
    drivers = _HeldDrivers(cfg, lambda n, m: m == motor and (n >= i if persistent else n == i))
    bus = MotorBus(cfg, buses={"held": drivers})
    try:
        zeros = np.zeros(12)
        for n in range(i + 4):
            drivers.exchange = n
            r = bus.exchange(zeros, zeros, zeros, zeros, zeros)
            time.sleep(2 * cfg.reply_timeout)  # the loop's period: a held reply lands between the windows
        twice = [n for n in range(i + 4) if drivers.frames.count((n, motor)) == 2]
        assert twice[:2] == [i, i + 2], twice  # the first probe, and the one that confirms or clears it
        if persistent:
            assert bus.reply_delay[i] == 1 and r.stale[i], bus.reply_delay
            assert any("replies 1 exchange late" in f for f in r.faults), r.faults
        else:
            assert bus.reply_delay[i] == 0 and bus.stats["out_of_step"].sum() == 0, bus.stats
            assert r.fresh.all(), r.fresh
        assert (np.delete(bus.reply_delay, i) == 0).all()
    finally:
        drivers.shutdown()


def test_bus_off_error_frames_on_virtual(can_channel):
    if can_channel[0] != "virtual":
        pytest.skip("error frames cannot be sent from user space on SocketCAN")
    cfg = _config(can_channel)
    sim = start_sim(cfg)
    r = CanRobot(cfg)
    try:
        r.start()
        sim.apply("bus-off")
        s = _run(r, JointCommand(q=robot.NOMINAL_POSE.copy(), kp=KP, kd=KD), 10)
        assert r.health()["bus"]["error_frames"][cfg.buses[0].channel] >= 100
        assert any("error frame" in f for f in s.faults)
        sim.apply("clear")
    finally:
        r.stop()
        sim.close()


def test_malformed_and_foreign_frames_are_counted(rig, can_channel):
    r, sim = rig
    interface, channel = can_channel
    with can.Bus(interface=interface, channel=channel) as intruder:
        frames = [
            can.Message(arbitration_id=0, data=b"\x03\x01\x02", is_extended_id=False),  # short reply from id 3
            can.Message(arbitration_id=0, data=b"\x63" + bytes(7), is_extended_id=False),  # unknown motor id 99
            can.Message(arbitration_id=0x123, data=bytes(8), is_extended_id=False),  # foreign id
            can.Message(arbitration_id=0x701, data=bytes(8), is_extended_id=False),  # IMU frame B without A
            can.Message(arbitration_id=0x18FF0000, data=bytes(8), is_extended_id=True),  # extended id
        ]
        for _ in range(3):
            for m in frames:
                intruder.send(m)
            s = _run(r, JointCommand(q=robot.NOMINAL_POSE.copy(), kp=KP, kd=KD), 5)
    h = r.health()
    assert h["motors"]["RH_knee"]["malformed"] == 3
    assert h["bus"]["foreign_frames"] == 9
    assert h["bus"]["imu_lost"] >= 3  # a B frame without its A is what a lost A looks like
    assert not s.motor_stale.any() or can_channel[0] != "virtual"  # the emulated VM stalls now and then


def test_shutdown_damps_then_exits_motor_mode(can_channel):
    cfg = _config(can_channel)
    sim = start_sim(cfg)
    try:
        r = CanRobot(cfg, damping_kd=3.0)
        r.start()
        _run(r, JointCommand(q=robot.NOMINAL_POSE.copy(), kp=KP, kd=KD), 10)
        r.stop()
        assert eventually(lambda: not sim.status()["enabled"].any())
        sp = sim.status()["setpoint"]  # the last command each driver parsed before exit: damping
        np.testing.assert_array_equal(sp[:, 2], 0.0)
        np.testing.assert_allclose(sp[:, 3], r.transmission.gains_to_motor(np.full(12, 3.0)), atol=0.01)
    finally:
        sim.close()


def test_watchdog_goes_limp_without_commands(rig):
    """Commanded, the drivers hold torque (their replies say so); > 25 ms (simulated) without a
    command, limp. (The replies judge the first part: asked afterwards, a status may already come
    after the watchdog, e.g. in the emulated VM, where one host period is 30 ms of robot time.)"""
    r, sim = rig
    s = _run(r, JointCommand(q=robot.NOMINAL_POSE + 0.3, kp=KP, kd=KD), 20)
    assert np.abs(s.tau).max() > 1.0, s.tau
    assert eventually(lambda: np.all(sim.status()["motor_tau"] == 0.0))


def test_six_byte_replies(can_channel):
    cfg = _config(can_channel)
    sim = start_sim(cfg, reply_bytes=6)
    try:
        r = CanRobot(cfg)
        r.start()
        command = JointCommand(q=robot.NOMINAL_POSE.copy(), kp=KP, kd=KD)
        s = _run(r, command, 10)
        if can_channel[0] == "virtual":
            assert s.motor_fresh.sum() >= 10
        else:  # the emulated VM stalls whole exchanges at times: judge the replies of all ten, and the
            # six-byte fields on the next reading with fresh replies (a stalled exchange's has none)
            replies = sum(m["replies"] for m in r.health()["motors"].values())
            assert replies >= (1 - EMULATED_MISS_SHARE) * 12 * 10
            for _ in range(10):
                if s.motor_fresh.any():
                    break
                s = _run(r, command, 1)
            assert s.motor_fresh.any()
        assert not s.motor_stale.any() or can_channel[0] != "virtual"  # the VM may stall one past its budget
        assert np.all(s.motor_error == -1) and np.all(np.isnan(s.motor_temperature[s.motor_fresh]))
        r.stop()
    finally:
        sim.close()


def test_non_finite_command_is_refused_before_the_bus(rig):
    r, sim = rig
    # start-up's last exchange may still be in the simulator's queue (the emulated VM is slow):
    # count from when the count has stopped moving
    counts = [sim.status()["commands_received"]]
    while len(counts) < 3 or counts[-1] != counts[-3]:
        assert len(counts) < 50, f"the simulator keeps receiving commands nobody sent: {counts}"
        time.sleep(0.1)
        counts.append(sim.status()["commands_received"])
    before = counts[-1]
    q = robot.NOMINAL_POSE.copy()
    q[4] = np.nan
    with pytest.raises(protocol.ProtocolError, match="non-finite"):
        r.write(JointCommand(q=q, kp=KP, kd=KD))
    time.sleep(0.2)
    assert sim.status()["commands_received"] == before


def test_unknown_channel_or_interface():
    cfg = load_config().with_channels(["nonexistent0"], "socketcan")
    with pytest.raises(MotorBusError, match="cannot open CAN channel 'nonexistent0'"):
        CanRobot(cfg)
    cfg = load_config().with_channels(["x"], "no-such-interface")
    with pytest.raises(MotorBusError, match="no-such-interface"):
        CanRobot(cfg)


def _ask(peer: can.Bus, cfg, motor: int, data: bytes, timeout: float):
    """One frame to ``motor`` (JOINT_NAMES index) from a peer stack; its decoded reply or None."""
    mid = int(cfg.motor_ids[motor])
    peer.send(can.Message(arbitration_id=mid, data=data, is_extended_id=False))
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        m = peer.recv(timeout=0.05)
        if m is not None and m.arbitration_id == cfg.master_id and len(m.data) >= 6 and m.data[0] == mid:
            return protocol.decode_reply(bytes(m.data), {mid: cfg.ranges[motor]})
    return None


def test_peer_protocol_sequence_is_answered_like_the_firmware(can_channel):
    """A peer MIT-protocol stack's sequence against the simulated robot, frame by frame: set-zero,
    enter motor mode, commands, exit; the firmware (``hw.protocol``) answers every one on the
    master id with its state, the set-zero reply with the old position and the next with the new zero."""
    interface, channel = can_channel
    cfg = _config(can_channel)
    sim = start_sim(cfg)
    peer = can.Bus(interface=interface, channel=channel)
    wait = 0.5 if interface == "virtual" else 5.0
    knee = robot.JOINT_NAMES.index("RH_knee")
    step = protocol.quantisation_step(cfg.ranges[knee])["p"]
    try:
        zero = _ask(peer, cfg, knee, protocol.SET_ZERO, wait)
        after = _ask(peer, cfg, knee, protocol.SET_ZERO, wait)
        assert zero is not None and after is not None, "set-zero must be answered"
        assert abs(after.position) < 0.02 + step  # the new zero (a limp leg on the stand may sway a little)
        assert _ask(peer, cfg, knee, protocol.ENTER_MOTOR_MODE, wait) is not None
        assert eventually(lambda: sim.status()["enabled"][knee])
        hold = protocol.encode_command(0.0, 0.0, 20.0, 1.0, 0.0, cfg.ranges[knee])
        assert all(_ask(peer, cfg, knee, hold, wait) is not None for _ in range(5))
        assert _ask(peer, cfg, knee, protocol.EXIT_MOTOR_MODE, wait) is not None
        assert eventually(lambda: not sim.status()["enabled"][knee])
    finally:
        peer.shutdown()
        sim.close()
        if interface != "virtual":  # its RH_knee has a new zero: the next test gets a fresh robot
            from tests.hw.conftest import RemoteSim

            RemoteSim._shared.quit()
            RemoteSim._shared = None


def test_set_zero_dead_time_is_a_property_of_the_simulated_driver():
    from sim2sim.bus_robot import SimulatedHound

    cfg = make_config("virtual", "dead-time")
    sim = SimulatedHound(cfg, fixed_base=True, set_zero_dead_time=0.3).start()
    peer = can.Bus(interface="virtual", channel="dead-time")
    try:
        assert _ask(peer, cfg, 0, protocol.SET_ZERO, 0.5) is not None  # answered, then silent
        assert _ask(peer, cfg, 0, protocol.ENTER_MOTOR_MODE, 0.05) is None
        assert eventually(lambda: _ask(peer, cfg, 0, protocol.ENTER_MOTOR_MODE, 0.05) is not None)
    finally:
        peer.shutdown()
        sim.stop()
    with pytest.raises(ValueError, match="set_zero_dead_time"):
        SimulatedHound(cfg, set_zero_dead_time=-1)


def test_candump_log_marks_the_direction_of_each_frame(tmp_path):
    """The loop's candump .log: frames it sent are ' T' (transmitted), frames it received ' R'."""
    cfg = make_config("virtual", "direction")
    sim = start_sim(cfg)
    log = tmp_path / "run.can.log"
    r = CanRobot(cfg, can_log=str(log))
    try:
        r.start()
        _run(r, JointCommand(q=robot.NOMINAL_POSE, kp=KP, kd=KD), 10)
    finally:
        r.stop()
        sim.close()
    msgs = list(can.LogReader(str(log)))
    ids = set(map(int, cfg.motor_ids))
    sent = [m for m in msgs if m.arbitration_id in ids]
    received = [m for m in msgs if m.arbitration_id == cfg.master_id]
    assert len(sent) >= 12 * 10 and len(received) >= 12 * 5
    assert not any(m.is_rx for m in sent) and all(m.is_rx for m in received)
    assert " T\n" in log.read_text() and " R\n" in log.read_text()


class _InstantDrivers(can.BusABC):
    """Drivers that answer inside ``send``, before it returns (as a simulated robot of higher
    priority does when it preempts the sender on its CPU): each reply stamped at once, then the
    sender held up 2 ms."""

    def __init__(self, cfg) -> None:
        self.cfg, self.queue = cfg, []
        self.ranges = dict(zip(cfg.motor_ids.tolist(), cfg.ranges))
        super().__init__(channel="instant")

    def send(self, msg, timeout=None) -> None:
        data = protocol.encode_reply(msg.arbitration_id, 0.0, 0.0, 0.0, self.ranges[msg.arbitration_id])
        self.queue.append(can.Message(arbitration_id=self.cfg.master_id, data=data, is_extended_id=False,
                                      timestamp=time.time()))
        time.sleep(0.002)

    def _recv_internal(self, timeout):
        if not self.queue and timeout:
            time.sleep(min(timeout, 0.001))
        return (self.queue.pop(0) if self.queue else None), False


def test_a_reply_stamped_before_its_send_returned_is_in_time():
    """The reply window opens before the send: a reply that a driver sent while the command's
    send had not yet returned is fresh, not late (nor a motor that never answers at start-up)."""
    from hw.bus import MotorBus

    cfg = make_config("virtual", "instant")
    drivers = _InstantDrivers(cfg)
    bus = MotorBus(cfg, buses={"instant": drivers})
    try:
        zeros = np.zeros(12)
        r = bus.exchange(zeros, zeros, zeros, zeros, zeros)
        assert r.fresh.all() and bus.stats["late"].sum() == 0, bus.stats
        assert (r.latency >= 0).all()
    finally:
        drivers.shutdown()
