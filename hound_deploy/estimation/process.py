"""``ProcessEstimator``: any ``Estimator`` run in a process of its own, on another CPU.

The loop's tick only hands the reading over (one message) and takes the newest estimate from
shared memory; the estimator itself runs in a child process (``python -m
hound_deploy.estimation.process``), in parallel with the rest of the tick. Nothing in the tick
waits for it, so its result is **one reading behind**: ``update(state_k)`` returns the estimate of
reading k−1. The policy does not use it (its own estimator is inside the bundle); the supervisor's
height check and the telemetry see it 10 ms later than in-process.

- Readings go over an AF_UNIX seqpacket socket, in order, with resets between them; a child that
  falls behind runs only the newest reading in full; the ones it skips only propagate
  (``Estimator.propagate``: the KF's IMU prediction), so no accelerometer reading is lost.
- The estimate comes back in a ``hound_deploy.child.SharedRecord`` (a memfd under a seqlock): no
  syscall to read it.
- An estimate older than ``max_age`` [s] than the reading handed over is returned marked invalid
  ("the estimator process is behind"); the child ends when its parent closes the socket.

    est = ProcessEstimator("linear_kf").start()   # the loop runs est.update(...) as any Estimator
    ...
    est.close()
"""

from __future__ import annotations

import argparse
import json
import math
import os
import socket
import subprocess
import sys
from pathlib import Path

import numpy as np

from hound_deploy.errors import HoundInputError
from hound_deploy.child import START_TIMEOUT_S, ChildError, SharedRecord, await_child, end_child, spawn_child
from hound_deploy.estimation.base import N_LEGS, Estimate, Estimator
from hound_deploy.gait import GaitState
from hound_deploy.interface import RobotState

_UPDATE, _RESET_WITH_STATE, _RESET = 0.0, 1.0, 2.0
START_WAY_OUT = ("a slow or loaded machine: give it longer with --start-timeout S, or run the estimator inside "
                 "the loop with --no-estimator-process")

# input message (float64): kind, time (sum of dts), dt, stamp, then the reading and the gait
_IN = {"kind": 1, "time": 1, "dt": 1, "stamp": 1, "q": 12, "dq": 12, "tau": 12, "quat_wxyz": 4, "gyro": 3,
       "accel": 3, "motor_fresh": 12, "motor_stale": 12, "imu_fresh": 1,
       "gait": 1, "phase": 1, "g": N_LEGS, "stand": 1, "period": 1, "offsets": N_LEGS,
       "stance_fraction": 1}
# output record (float64); the reason follows as UTF-8 in the last REASON_BYTES
REASON_BYTES = 1024
_OUT = {"stamp": 1, "valid": 1, "height": 1, "height_kinematic": 1, "velocity_body": 3, "velocity_world": 3, "position": 3,
        "contact_probability": N_LEGS, "contact": N_LEGS, "velocity_covariance": 9, "foot_force_z": N_LEGS,
        "trust": N_LEGS, "reason_bytes": 1, "reason": REASON_BYTES // 8}


def _layout(fields: dict[str, int]) -> tuple[dict[str, slice], int]:
    out, i = {}, 0
    for name, n in fields.items():
        out[name] = slice(i, i + n)
        i += n
    return out, i


IN_SLICES, IN_SIZE = _layout(_IN)
OUT_SLICES, OUT_SIZE = _layout(_OUT)


class EstimateBuffer:
    """The estimate as a ``SharedRecord``: written by the child, read by the loop."""

    def __init__(self, fd: int) -> None:
        self.record = SharedRecord(fd, OUT_SIZE)
        self._values = np.zeros(OUT_SIZE)

    @staticmethod
    def create() -> int:
        return SharedRecord.create(OUT_SIZE)

    def write(self, e: Estimate) -> None:
        v, s = self._values, OUT_SLICES
        reason = e.reason.encode()[:REASON_BYTES]
        v[s["stamp"]], v[s["valid"]], v[s["height"]], v[s["height_kinematic"]] = \
            e.stamp, float(e.valid), e.height, e.height_kinematic
        for name in ("velocity_body", "velocity_world", "position", "contact_probability", "contact",
                     "foot_force_z", "trust"):
            v[s[name]] = getattr(e, name)
        v[s["velocity_covariance"]] = np.asarray(e.velocity_covariance).reshape(-1)
        v[s["reason_bytes"]] = len(reason)
        v[s["reason"]].view(np.uint8)[:len(reason)] = np.frombuffer(reason, dtype=np.uint8)
        self.record.write(v)

    def read(self, source: str) -> tuple[float, Estimate] | None:
        """(sequence, the newest estimate), or None before the first one or while a write is
        incomplete."""
        got = self.record.read()
        if got is None:
            return None
        seq, values = got
        s = OUT_SLICES
        n = int(values[s["reason_bytes"]][0])
        return seq, Estimate(
            stamp=float(values[s["stamp"]][0]), valid=bool(values[s["valid"]][0]),
            reason=values[s["reason"]].view(np.uint8)[:n].tobytes().decode(errors="replace"),
            velocity_body=values[s["velocity_body"]],
            velocity_world=values[s["velocity_world"]], position=values[s["position"]],
            height=float(values[s["height"]][0]), contact_probability=values[s["contact_probability"]],
            contact=values[s["contact"]] > 0.5, covariance=None,
            velocity_covariance=values[s["velocity_covariance"]].reshape(3, 3),
            foot_force_z=values[s["foot_force_z"]], trust=values[s["trust"]],
            height_kinematic=float(values[s["height_kinematic"]][0]), source=source)

    def close(self) -> None:
        self.record.close()


class ProcessEstimator(Estimator):
    """The estimator ``name`` (``ESTIMATOR_CLASSES``) with ``config`` (a TOML path or None) in a child
    process; ``update`` returns the estimate of the previous reading (see the module)."""

    WHAT = "the estimator's process"

    def __init__(self, name: str = "linear_kf", config: str | Path | None = None, max_age: float = 0.05,
                 start_timeout: float = START_TIMEOUT_S) -> None:
        """``start_timeout`` [s]: how long ``start`` waits for the child's ready message."""
        from hound_deploy.estimation import ESTIMATOR_CLASSES

        if name not in ESTIMATOR_CLASSES:
            raise HoundInputError(f"unknown estimator {name!r}; known: {sorted(ESTIMATOR_CLASSES)}")
        self.inner, self.config, self.max_age, self.start_timeout = name, config, max_age, start_timeout
        self.name = f"{name} (own process)"
        self.proc: subprocess.Popen | None = None
        self._sock: socket.socket | None = None
        self._out: EstimateBuffer | None = None
        self._msg = np.zeros(IN_SIZE)
        self._time = 0.0
        self._seq = 0.0
        self._last: Estimate | None = None
        self.dropped = 0
        """Readings not handed over (the child's socket buffer was full)."""

    @property
    def pid(self) -> int | None:
        return self.proc.pid if self.proc is not None else None

    def start(self) -> "ProcessEstimator":
        """``launch`` then ``ready``: the child, answering."""
        return self.launch().ready()

    def launch(self) -> "ProcessEstimator":
        """Start the child, not waiting for it (``ready`` does): the caller's other start-up work
        overlaps the child's imports. ``ChildError`` if it cannot start."""
        mine, theirs = socket.socketpair(socket.AF_UNIX, socket.SOCK_SEQPACKET)
        out_fd = EstimateBuffer.create()
        cmd = [sys.executable, "-m", "hound_deploy.estimation.process", "--socket-fd", str(theirs.fileno()),
               "--estimate-fd", str(out_fd), "--name", self.inner]
        if self.config is not None:
            cmd += ["--config", str(self.config)]
        self._sock, self._out = mine, EstimateBuffer(out_fd)
        try:
            self.proc = spawn_child(cmd, [theirs.fileno(), out_fd], self.WHAT)
        except ChildError:
            self.close()
            raise
        finally:
            theirs.close()
            os.close(out_fd)
        return self

    def ready(self) -> "ProcessEstimator":
        """Wait up to ``start_timeout`` for the launched child's ready message; ``ChildError``
        (a RuntimeError) naming the problem if it does not answer (the child is ended)."""
        if self.proc is None or self._sock is None:
            raise RuntimeError("ProcessEstimator.ready() before launch()")
        try:
            await_child(self.proc, self._sock, self.WHAT, timeout=self.start_timeout, way_out=START_WAY_OUT)
        except ChildError:
            self.proc = None  # ended by await_child
            self.close()
            raise
        self._sock.setblocking(False)
        return self

    # --- the Estimator interface ---------------------------------------------------------------
    def reset(self, state: RobotState | None = None) -> None:
        self._post(_RESET if state is None else _RESET_WITH_STATE, state, 0.0, None)

    def update(self, state: RobotState, dt: float, gait: GaitState | None = None) -> Estimate:
        """Hand the reading over; returns the newest estimate the child had made before (the
        previous reading's when it keeps up), invalid when older than ``max_age`` against this one."""
        e = self.latest(state.stamp)  # taken first: never this reading's own, however fast the child
        self._time += dt
        self._post(_UPDATE, state, dt, gait)
        return e

    def latest(self, now: float) -> Estimate:
        """The newest estimate; invalid if its reading is older than ``max_age`` [s] at ``now``."""
        if self._out is not None and self._out.record.sequence != self._seq:
            got = self._out.read(self.inner)
            if got is not None:
                self._seq, self._last = got
        e = self._last
        if e is None:
            z = np.zeros(3)
            return Estimate(math.nan, False, "no estimate yet from the estimator process", z, z.copy(), z.copy(),
                            math.nan, np.zeros(N_LEGS), np.zeros(N_LEGS, bool), None, np.eye(3), source=self.inner)
        if not now - e.stamp <= self.max_age:
            reason = f"estimate {now - e.stamp:.3f} s old: the estimator process is behind or gone"
            return Estimate(e.stamp, False, "; ".join(r for r in (e.reason, reason) if r), e.velocity_body,
                            e.velocity_world, e.position, e.height, e.contact_probability, e.contact, None,
                            e.velocity_covariance, e.foot_force_z, e.trust, e.source)
        return e

    def _post(self, kind: float, state: RobotState | None, dt: float, gait: GaitState | None) -> None:
        if self._sock is None:
            raise RuntimeError("ProcessEstimator used before start() or after close()")
        m, s = self._msg, IN_SLICES
        m[0], m[1], m[2] = kind, self._time, dt
        if state is not None:
            m[3] = state.stamp
            np.concatenate((state.q, state.dq, state.tau, state.quat_wxyz, state.gyro, state.accel), out=m[4:50])
            m[s["motor_fresh"]], m[s["motor_stale"]], m[s["imu_fresh"]] = \
                state.motor_fresh, state.motor_stale, float(state.imu_fresh)
        m[s["gait"]] = gait is not None
        if gait is not None:
            m[s["phase"]], m[s["g"]], m[s["stand"]] = gait.phase[0], gait.g[0], float(gait.stand[0])
            m[s["period"]], m[s["offsets"]], m[s["stance_fraction"]] = \
                gait.period[0], gait.offsets[0], gait.stance_fraction[0]
        try:
            self._sock.send(m.tobytes())
        except BlockingIOError:  # the child is far behind: this reading is skipped, the newest counts
            self.dropped += 1
        except OSError:  # the child is gone: estimates age out and are marked invalid
            self.dropped += 1

    def close(self) -> None:
        """End the child (it exits at end of input; killed if it does not) and free the buffers."""
        if self._sock is not None:
            self._sock.close()
            self._sock = None
        if self.proc is not None:
            end_child(self.proc)
            self.proc = None
        if self._out is not None:
            self._out.close()
            self._out = None


# --- the child ------------------------------------------------------------------------------
def _reading(m: np.ndarray) -> RobotState:
    s = IN_SLICES
    v = m[4:50]
    return RobotState(stamp=float(m[3]), q=v[0:12].copy(), dq=v[12:24].copy(), tau=v[24:36].copy(),
                      quat_wxyz=v[36:40].copy(), gyro=v[40:43].copy(), accel=v[43:46].copy(),
                      motor_fresh=m[s["motor_fresh"]] > 0.5, motor_stale=m[s["motor_stale"]] > 0.5,
                      motor_error=np.zeros(12, int), motor_temperature=np.full(12, np.nan),
                      imu_fresh=bool(m[s["imu_fresh"]][0]))


def _gait(m: np.ndarray) -> GaitState | None:
    s = IN_SLICES
    if not m[s["gait"]][0]:
        return None
    return GaitState(phase=m[s["phase"]].copy(), g=m[s["g"]][None].copy(), stand=m[s["stand"]] > 0.5,
                     period=m[s["period"]].copy(), offsets=m[s["offsets"]][None].copy(),
                     stance_fraction=m[s["stance_fraction"]].copy())


def _warm_up(est: Estimator) -> None:
    """Run the estimator on a standing reading, then reset it, before the child says it is ready:
    its compiled kernels load (or, the first time after an install, compile: seconds) now, not on
    the loop's first readings."""
    from hound_deploy import robot

    z = np.zeros(12)
    state = RobotState(stamp=0.0, q=robot.NOMINAL_POSE.copy(), dq=z.copy(), tau=z.copy(),
                       quat_wxyz=np.array([1.0, 0.0, 0.0, 0.0]), gyro=np.zeros(3), accel=np.array([0.0, 0.0, 9.81]),
                       motor_fresh=np.ones(12, bool), motor_stale=np.zeros(12, bool), motor_error=np.zeros(12, int),
                       motor_temperature=np.full(12, np.nan), imu_fresh=True)
    for _ in range(2):
        est.update(state, 0.01)
    est.reset()


def _child_main(argv: list[str]) -> int:
    from hound_deploy.realtime import start_in_background

    # started by a SCHED_FIFO loop: below it and below a simulated robot's threads once ready, and
    # its imports (seconds) at normal priority, overlapping the loop's other start-up
    ready = start_in_background(3)
    p = argparse.ArgumentParser(prog="python -m hound_deploy.estimation.process",
                                description="The estimator of ProcessEstimator (started by it, not by hand).")
    p.add_argument("--socket-fd", type=int, required=True)
    p.add_argument("--estimate-fd", type=int, required=True)
    p.add_argument("--name", default="linear_kf")
    p.add_argument("--config")
    args = p.parse_args(argv)
    sock = socket.socket(fileno=args.socket_fd)
    try:
        from hound_deploy.estimation import default_estimator

        est = default_estimator(args.config, args.name)
        out = EstimateBuffer(args.estimate_fd)
    except Exception as e:  # a bad config: the parent reports it
        sock.send(json.dumps({"error": f"{type(e).__name__}: {e}"}).encode())
        return 2
    _warm_up(est)
    ready()
    try:
        sock.send(b'{"ready": true}')
    except OSError:  # the parent gave up (its start-up failed): nothing to serve
        return 0
    done_time: float | None = None  # the parent's time of the last reading run
    while True:
        batch = [sock.recv(IN_SIZE * 8)]
        if not batch[0]:
            return 0
        sock.setblocking(False)
        try:
            while True:  # whatever else is queued: behind, only the newest reading runs
                batch.append(sock.recv(IN_SIZE * 8))
                if not batch[-1]:
                    return 0
        except BlockingIOError:
            pass
        finally:
            sock.setblocking(True)
        for i, raw in enumerate(batch):
            m = np.frombuffer(raw, dtype=np.float64)
            kind = m[0]
            if kind == _UPDATE:
                dt = float(m[2]) if done_time is None else float(m[1]) - done_time
                done_time = float(m[1])
                if i + 1 < len(batch) and np.frombuffer(batch[i + 1], dtype=np.float64)[0] == _UPDATE:
                    # a newer reading follows: this one only propagates; what it leaves goes to the next
                    done_time -= est.propagate(_reading(m), dt)
                    continue
                try:
                    e = est.update(_reading(m), dt, _gait(m))
                except Exception as x:  # estimators never raise on bad values; anything else is reported
                    print(f"estimator process: {type(x).__name__}: {x}", file=sys.stderr, flush=True)
                    continue
                out.write(e)
            else:
                est.reset(_reading(m) if kind == _RESET_WITH_STATE else None)
                done_time = float(m[1])  # the next reading's dt counts from here


if __name__ == "__main__":
    sys.exit(_child_main(sys.argv[1:]))
