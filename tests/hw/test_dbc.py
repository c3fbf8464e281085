"""hw/dbc/hound.dbc against hw.protocol / hw.imu_frames: cantools decodes our frames."""

from __future__ import annotations

from pathlib import Path

import cantools
import numpy as np
import pytest

from hw.imu_frames import ACCEL_LSB, ACCEL_RANGE, GYRO_LSB, GYRO_RANGE, QUAT_SCALE, ImuSample, encode_imu
from hw.protocol import FIELDS, MotorRange, RangeTable, encode_commands, encode_replies, quantisation_step

REPO = Path(__file__).resolve().parents[2]
DBC_PATH = REPO / "hw" / "dbc" / "hound.dbc"
DEFAULT = MotorRange()
STEP = quantisation_step(DEFAULT)


@pytest.fixture(scope="module")
def db():
    return cantools.database.load_file(str(DBC_PATH))


def test_dbc_messages(db):
    ids = sorted(m.frame_id for m in db.messages)
    assert ids == [0, *range(1, 13), 0x700, 0x701, 0x702]
    for m in db.messages:
        assert not m.is_extended_frame and m.length == 8
    cmd = db.get_message_by_frame_id(1)
    for f in FIELDS:
        s = cmd.get_signal_by_name(f)
        lo, hi = DEFAULT.bounds(f)
        assert s.byte_order == "big_endian" and not s.is_signed
        assert s.offset == pytest.approx(lo) and s.scale == pytest.approx(STEP[f])
        assert s.offset + s.scale * (2 ** s.length - 1) == pytest.approx(hi)


def test_dbc_decodes_commands_all_motor_ids(db):
    gen = np.random.default_rng(11)
    n = 12 * 200
    table = RangeTable.uniform(n, DEFAULT)
    x = gen.uniform(table.lo, table.hi, size=(n, 5))
    frames = encode_commands(*x.T, table)
    for k in range(n):
        mid = 1 + k % 12
        data = frames[k].tobytes()
        dec = db.decode_message(mid, data)
        for j, f in enumerate(FIELDS):
            assert abs(dec[f] - x[k, j]) <= STEP[f] * (1 + 1e-9), (mid, f)
        # bit positions agree both ways: cantools re-encodes to the same bytes
        assert db.encode_message(mid, dec, scaling=True, strict=False) == data


def test_dbc_decodes_hand_frame(db):
    dec = db.decode_message(3, bytes.fromhex("7FFF7FF0000007FF"))  # midpoint command
    assert dec["p"] == pytest.approx(0.0, abs=STEP["p"])
    assert dec["v"] == pytest.approx(0.0, abs=STEP["v"])
    assert dec["kp"] == 0 and dec["kd"] == 0
    assert dec["t"] == pytest.approx(0.0, abs=STEP["t"])


def test_dbc_decodes_replies(db):
    gen = np.random.default_rng(12)
    n = 1000
    table = RangeTable.uniform(n, DEFAULT)
    ids = gen.integers(1, 13, n)
    p = gen.uniform(-12.5, 12.5, n)
    v = gen.uniform(-65, 65, n)
    t = gen.uniform(-18, 18, n)
    temp = gen.integers(0, 120, n)
    err = gen.integers(0, 256, n)
    frames = encode_replies(ids, p, v, t, table, temperature=temp, error=err)
    for k in range(n):
        data = frames[k].tobytes()
        dec = db.decode_message(0, data)
        assert dec["motor_id"] == ids[k]
        assert abs(dec["p"] - p[k]) <= STEP["p"]
        assert abs(dec["v"] - v[k]) <= STEP["v"]
        assert abs(dec["t"] - t[k]) <= STEP["t"]
        assert dec["temperature"] == temp[k] and dec["error"] == err[k]
        assert db.encode_message(0, dec, scaling=True, strict=False) == data


def test_dbc_decodes_imu(db):
    gen = np.random.default_rng(13)
    for i in range(500):
        q = gen.normal(size=4)
        q /= np.linalg.norm(q)
        g = gen.uniform(-GYRO_RANGE, GYRO_RANGE, 3)
        a = gen.uniform(-ACCEL_RANGE, ACCEL_RANGE, 3)
        s = ImuSample(q, g, a, seq=i % 256, status=1 | (i & 4))
        (ia, da), (ib, db_), (ic, dc) = encode_imu(s)
        qa = db.decode_message(ia, da)
        gb = db.decode_message(ib, db_)
        ac = db.decode_message(ic, dc)
        assert np.abs(np.array([qa[f"quat_{c}"] for c in "wxyz"]) - q).max() <= QUAT_SCALE
        assert np.abs(np.array([gb[f"gyro_{c}"] for c in "xyz"]) - g).max() <= GYRO_LSB
        assert np.abs(np.array([ac[f"accel_{c}"] for c in "xyz"]) - a).max() <= ACCEL_LSB
        assert gb["seq"] == ac["seq"] == i % 256
        assert gb["status"] == ac["status"] == s.status
        for fid, data, dec in ((ia, da, qa), (ib, db_, gb), (ic, dc, ac)):
            assert db.encode_message(fid, dec, scaling=True, strict=False) == data
