"""The CAN description (DBC) of a hardware config, written from the config itself.

Every motor's command frame is a message of its own id, scaled by the field ranges of its joint
kind (``motor_range.<kind>`` in the config); the replies share the master id and are multiplexed
on byte 0 (the answering motor's id), each motor's p, v, t with its own kind's scale; the IMU's
three frames sit at its configured base id. So cantools, SavvyCAN or a vendor tool decode every
frame within one quantisation step of ``hw.protocol``.

    python -m hw.dbc [--config hound.toml] [-o hw/dbc/hound.dbc]

The shipped ``hw/dbc/hound.dbc`` is this module's output for the shipped config (a test checks).
Note for readers of decoded traffic: the special frames ``FF FF FF FF FF FF FF FC/FD/FE``
(enter / exit motor mode, set zero) are not commands, yet a DBC tool shows them as commands with
every field at its maximum.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from hound_deploy.errors import HoundError
from hound_deploy.robot import JOINT_NAMES
from hw.config import HardwareConfig, load_config
from hw.imu_frames import (
    ACCEL_LSB,
    ACCEL_RANGE,
    GYRO_LSB,
    GYRO_RANGE,
    QUAT_SCALE,
    imu_ids,
)
from hw.protocol import BITS, MotorRange, quantisation_step

SHIPPED = Path(__file__).with_name("dbc") / "hound.dbc"
UNITS = {"p": "rad", "v": "rad/s", "kp": "Nm/rad", "kd": "Nm.s/rad", "t": "Nm"}
COMMAND_START = {"p": 7, "v": 23, "kp": 27, "kd": 47, "t": 51}
"""Start bits (Motorola order) of the command fields: p 16, v 12, kp 12, kd 12, t 12 bits."""
REPLY_START = {"p": 15, "v": 31, "t": 35}
SPECIAL_FRAMES = ("FF FF FF FF FF FF FF FC/FD/FE are the special frames enter / exit motor mode and set zero, "
                  "which a DBC tool shows as commands with every field at its maximum")


def _signal(name: str, start: int, bits: int, rng: MotorRange, field: str, receiver: str, mux: str = "") -> str:
    lo, hi = rng.bounds(field)
    step = quantisation_step(rng)[field]
    return f" SG_ {name}{mux} : {start}|{bits}@0+ ({step!r},{lo!r}) [{lo:g}|{hi:g}] \"{UNITS[field]}\" {receiver}"


def dbc_text(config: HardwareConfig) -> str:
    """The DBC of ``config``: commands per motor id, multiplexed replies, the IMU frames."""
    ids, ranges = [int(i) for i in config.motor_ids], config.ranges
    out = ['VERSION "HOUND 2"', "", "NS_ :", "\tCM_", "\tBA_DEF_", "\tBA_", "\tVAL_", "\tBA_DEF_DEF_", "", "BS_:", "",
           "BU_: HOST MOTOR IMU", ""]
    comments = []
    for joint, mid, rng in zip(JOINT_NAMES, ids, ranges):
        out.append(f"BO_ {mid} MOTOR_CMD_{mid:02d}_{joint}: 8 HOST")
        out += [_signal(f, COMMAND_START[f], BITS[f], rng, f, "MOTOR") for f in ("p", "v", "kp", "kd", "t")]
        out.append("")
        comments.append(f'CM_ BO_ {mid} "Command to {joint} (motor id {mid}), motor space, its kind\'s ranges '
                        f'(p {rng.p_min:g}..{rng.p_max:g} rad, t {rng.t_min:g}..{rng.t_max:g} Nm). {SPECIAL_FRAMES}.";')
    out.append(f"BO_ {config.master_id} MOTOR_REPLY: 8 MOTOR")
    out.append(" SG_ motor_id M : 7|8@0+ (1,0) [0|255] \"\" HOST")
    for mid, rng in zip(ids, ranges):
        out += [_signal(f"{f}_{mid:02d}", REPLY_START[f], 16 if f == "p" else 12, rng, f, "HOST", f" m{mid}")
                for f in ("p", "v", "t")]
    out += [' SG_ temperature : 55|8@0+ (1,0) [0|255] "degC" HOST', ' SG_ error : 63|8@0+ (1,0) [0|255] "" HOST', ""]
    comments.append(f'CM_ BO_ {config.master_id} "Replies of every motor on the master id, multiplexed on motor_id '
                    '(byte 0): p_NN, v_NN, t_NN are motor NN\'s, in its kind\'s ranges. Older drivers send 6 bytes '
                    '(no temperature / error), some 7.";')
    quat, gyro, accel = imu_ids(config.imu.base_id)
    out.append(f"BO_ {quat} IMU_QUAT: 8 IMU")
    out += [f" SG_ quat_{c} : {7 + 16 * i}|16@0- ({QUAT_SCALE!r},0) [-1|1] \"\" HOST" for i, c in enumerate("wxyz")]
    out.append("")
    for fid, name, lsb, full, unit in ((gyro, "gyro", GYRO_LSB, GYRO_RANGE, "rad/s"),
                                       (accel, "accel", ACCEL_LSB, ACCEL_RANGE, "m/s^2")):
        out.append(f"BO_ {fid} IMU_{name.upper()}: 8 IMU")
        out += [f" SG_ {name}_{c} : {7 + 16 * i}|16@0- ({lsb!r},0) [{-full!r}|{full!r}] \"{unit}\" HOST"
                for i, c in enumerate("xyz")]
        out += [' SG_ seq : 55|8@0+ (1,0) [0|255] "" HOST', ' SG_ status : 63|8@0+ (1,0) [0|255] "" HOST', ""]
        comments.append(f'CM_ SG_ {fid} seq "Sample counter (wraps 255 to 0); equal in GYRO and ACCEL of one sample.";')
        comments.append(f'CM_ SG_ {fid} status "Bit0 valid, bit1 saturated, bit2 stale, bit3 self-test fail.";')
    comments.append(f'CM_ BO_ {quat} "IMU orientation quaternion w x y z, int16 big-endian, scale 1/32767; belongs to '
                    'the GYRO / ACCEL pair that follows (hw/imu_frames.py).";')
    return "\n".join(out + [""] + comments) + "\n"


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m hw.dbc", description="Write the DBC of a hardware config.")
    p.add_argument("--config", help="hardware TOML (default: the shipped hw/config/hound.toml)")
    p.add_argument("-o", "--output", default=None, help="DBC path (default: print it)")
    args = p.parse_args(argv)
    try:
        text = dbc_text(load_config(args.config))
    except HoundError as e:
        print(f"hw.dbc: {e}", file=sys.stderr)
        return 2
    if args.output:
        Path(args.output).write_text(text)
        print(f"wrote {args.output}")
    else:
        sys.stdout.write(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
