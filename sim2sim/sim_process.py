"""The simulated HOUND in a process of its own (``hound-deploy --hw sim``).

A real robot's drivers and IMU run on their own hardware. In the loop's process, the simulated
robot's threads (physics, drivers) would share the loop's interpreter lock, and every tick
would wait for it behind them, which never happens on the robot. ``SimProcess`` runs
``SimulatedHound`` in a child process (``python -m sim2sim.sim_process``), connected by:

- one ``hw.socketpair_bus.SocketPairBus`` per channel: the frames of ``hw.protocol`` and
  ``hw.imu_frames``, as on the robot's CAN;
- a control socket (seqpacket, one JSON message each): ``{"fault": SPEC}`` (a
  ``SimulatedHound.apply_fault`` spec); the child ends when it is closed (``stop``, or its
  parent gone: no orphan robot);
- the physics' truth (body velocity, height, foot contacts, roll-joint heights) in a
  ``hound_deploy.child.SharedRecord``, published at each physics wake-up and read without a round
  trip, for reports and telemetry.

    sim = SimProcess(config).start()          # config: the robot side's channels are its own
    robot = CanRobot(config, buses=sim.buses)
    ...
    sim.stop()
"""

from __future__ import annotations

import argparse
import json
import os
import socket
import subprocess
import sys
from pathlib import Path

import numpy as np

from hound_deploy import timebase
from hound_deploy.errors import HoundInitError
from hound_deploy.child import START_TIMEOUT_S, ChildError, SharedRecord, end_child, start_child
from hw.config import HardwareConfig, load_config
from hw.socketpair_bus import SocketPairBus, socket_pair

_TRUTH = (("velocity_body", 3), ("height", 1), ("contact", 4), ("roll_heights", 4))
"""The truth record's layout: (name, size), float64."""
_TRUTH_SIZE = sum(n for _, n in _TRUTH)


class SimProcessError(HoundInitError):
    """The simulated robot's process did not start or is gone (the message says why)."""


class TruthBuffer:
    """The truth as a ``SharedRecord``: written by the child's physics thread, read by the loop."""

    def __init__(self, fd: int) -> None:
        self.record = SharedRecord(fd, _TRUTH_SIZE)
        self._last: dict | None = None

    @staticmethod
    def create() -> int:
        return SharedRecord.create(_TRUTH_SIZE)

    def write(self, truth: dict) -> None:
        self.record.write(np.concatenate([np.ravel(truth[name]) for name, _ in _TRUTH]))

    def read(self) -> dict | None:
        """The latest record (the last whole one while a write never completes, e.g. its writer
        died in it), or None before the first one."""
        got = self.record.read()
        if got is None:
            return self._last
        values, out, i = got[1], {}, 0
        for name, n in _TRUTH:
            out[name] = values[i:i + n]
            i += n
        out["height"] = float(out["height"][0])
        out["contact"] = out["contact"] > 0.5
        self._last = out
        return out

    def close(self) -> None:
        self.record.close()


class SimProcess:
    """``SimulatedHound`` in a child process on socket-pair links; ``start()`` / ``stop()``.

    The robot side reads the same hardware config (``config_path``) with its channels renamed
    to ``channels``' names. ``buses``: this process's end of each link, by channel name."""

    def __init__(self, channels: list[str] | tuple[str, ...], config_path: str | Path | None = None, *,
                 seed: int = 0, reply_bytes: int = 8, fixed_base: bool = False,
                 params_path: str | Path | None = None, stance: str = "quadruped",
                 start_timeout: float = START_TIMEOUT_S) -> None:
        """``params_path``: an actuator params file the robot plays (``sim2sim.actuator_params``;
        checked by the caller). ``stance``: the mode whose nominal stance the robot starts in. ``start_timeout`` [s]: how long ``start`` waits for the child's robot
        to answer."""
        self.channels = list(channels)
        self.start_timeout = start_timeout
        self.config_path = config_path
        self.seed, self.reply_bytes, self.fixed_base = seed, reply_bytes, fixed_base
        self.params_path = params_path
        self.stance = stance
        self.buses: dict[str, SocketPairBus] = {}
        self.proc: subprocess.Popen | None = None
        self._control: socket.socket | None = None
        self._truth: TruthBuffer | None = None

    @property
    def pid(self) -> int | None:
        return self.proc.pid if self.proc is not None else None

    def start(self) -> "SimProcess":
        """Start the child and wait until its robot answers (``SimProcessError`` if it does not)."""
        ends = {ch: socket_pair() for ch in self.channels}
        control, child_control = socket.socketpair(socket.AF_UNIX, socket.SOCK_SEQPACKET)
        truth_fd = TruthBuffer.create()
        child_fds = [s.fileno() for _, s in ends.values()] + [child_control.fileno(), truth_fd]
        cmd = [sys.executable, "-m", "sim2sim.sim_process", "--control-fd", str(child_control.fileno()),
               "--truth-fd", str(truth_fd), "--seed", str(self.seed), "--reply-bytes", str(self.reply_bytes),
               "--realtime-factor", repr(timebase.factor())]  # the parent's time line, slow motion or not
        cmd += [f"--bus={ch}:{s.fileno()}" for ch, (_, s) in ends.items()]
        if self.config_path is not None:
            cmd += ["--config", str(self.config_path)]
        if self.fixed_base:
            cmd.append("--fixed-base")
        if self.params_path is not None:
            cmd += ["--params", str(self.params_path)]
        cmd += ["--stance", self.stance]
        self._control, self._truth = control, TruthBuffer(truth_fd)
        self.buses = {ch: SocketPairBus(ch, sock=s) for ch, (s, _) in ends.items()}
        try:
            self.proc = start_child(cmd, child_fds, control, "the simulated robot", timeout=self.start_timeout,
                                    way_out="a slow or loaded machine: give it longer with --start-timeout S")
        except ChildError as e:
            self.stop()
            raise SimProcessError(str(e)) from None
        finally:
            for _, s in ends.values():
                s.close()
            child_control.close()
            os.close(truth_fd)
        return self

    def apply_fault(self, spec: str) -> None:
        """Switch a fault on in the robot (a ``SimulatedHound.apply_fault`` spec, checked by
        ``bus_robot.validate_fault`` beforehand): sent, not waited for, so a caller between
        ticks never waits on the other process. A spec the robot refuses is printed by it."""
        self._send({"fault": spec})

    def _send(self, msg: dict) -> None:
        try:
            self._control.send(json.dumps(msg).encode())
        except OSError as e:
            raise SimProcessError(f"the simulated robot's process is gone ({e})") from None

    def truth(self) -> dict:
        """The physics' latest truth: ``velocity_body`` (3,) [m/s, body frame, over the ground],
        ``height`` [m], ``contact`` (4,) bool and ``roll_heights`` (4,) [m], LEG_NAMES order."""
        out = self._truth.read() if self._truth is not None else None
        if out is None:
            raise SimProcessError("no truth from the simulated robot yet")
        return out

    def stop(self) -> None:
        """Stop the robot: its control socket closed (the child stops and ends; killed if it does
        not), then this side's buses."""
        if self._control is not None:
            self._control.close()
            self._control = None
        if self.proc is not None:
            end_child(self.proc)
            self.proc = None
        for b in self.buses.values():
            b.shutdown()
        self.buses = {}
        if self._truth is not None:
            self._truth.close()
            self._truth = None

    def __enter__(self) -> "SimProcess":
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()


# --- the child ------------------------------------------------------------------------------
def _child_main(argv: list[str]) -> int:
    p = argparse.ArgumentParser(prog="python -m sim2sim.sim_process",
                                description="The simulated HOUND of SimProcess (started by it, not by hand).")
    p.add_argument("--bus", action="append", required=True, metavar="CHANNEL:FD")
    p.add_argument("--control-fd", type=int, required=True)
    p.add_argument("--truth-fd", type=int, required=True)
    p.add_argument("--config")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--reply-bytes", type=int, choices=(6, 8), default=8)
    p.add_argument("--fixed-base", action="store_true")
    p.add_argument("--params")
    p.add_argument("--stance", default="quadruped")
    p.add_argument("--realtime-factor", type=float, default=1.0)
    args = p.parse_args(argv)
    control = socket.socket(fileno=args.control_fd)

    def answer(msg: dict) -> None:
        control.send(json.dumps(msg).encode())

    try:
        from sim2sim.actuator_params import load_params
        from sim2sim.bus_robot import SimulatedHound

        links = [b.rpartition(":") for b in args.bus]
        buses = {ch: SocketPairBus(ch, fd=int(fd)) for ch, _, fd in links}
        config: HardwareConfig = load_config(args.config).with_channels(list(buses), "socketpair")
        timebase.set_factor(args.realtime_factor)
        params = load_params(args.params) if args.params else None
        sim = SimulatedHound(config, buses, fixed_base=args.fixed_base, reply_bytes=args.reply_bytes, seed=args.seed,
                             params=params, stance=args.stance)
        truth = TruthBuffer(args.truth_fd)
        truth.write(sim.truth())
        sim.on_wake = lambda: truth.write(sim.truth())
        sim.start()
    except Exception as e:  # a bad config or descriptor: the parent reports it
        answer({"error": f"{type(e).__name__}: {e}"})
        return 2
    answer({"ready": True})
    try:
        while raw := control.recv(65536):  # until the parent closes it
            msg = json.loads(raw)
            if "fault" in msg:
                try:
                    sim.apply_fault(str(msg["fault"]))
                except ValueError as e:
                    print(f"simulated robot: {e}", file=sys.stderr, flush=True)
    finally:
        sim.stop()
        for b in buses.values():
            b.shutdown()
    return 0


if __name__ == "__main__":
    sys.exit(_child_main(sys.argv[1:]))
