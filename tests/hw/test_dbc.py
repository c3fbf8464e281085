"""hw/dbc/hound.dbc against hw.protocol / hw.imu_frames: cantools decodes our frames, every motor
in its own kind's ranges (the DBC is written from the config: ``hw.dbc``)."""

from __future__ import annotations


import cantools
import numpy as np
import pytest

from hw.config import load_config
from hw.dbc import SHIPPED, dbc_text
from hw.imu_frames import ACCEL_LSB, ACCEL_RANGE, GYRO_LSB, GYRO_RANGE, QUAT_SCALE, ImuSample, encode_imu
from hw.protocol import FIELDS, RangeTable, encode_commands, encode_replies, quantisation_step

CONFIG = load_config()
IDS = [int(i) for i in CONFIG.motor_ids]


@pytest.fixture(scope="module")
def db():
    return cantools.database.load_file(str(SHIPPED))


def test_the_shipped_dbc_is_the_configs():
    assert SHIPPED.read_text() == dbc_text(CONFIG), "regenerate: python -m hw.dbc -o hw/dbc/hound.dbc"


def test_dbc_messages(db):
    ids = sorted(m.frame_id for m in db.messages)
    assert ids == [CONFIG.master_id, *sorted(IDS), 0x700, 0x701, 0x702]
    for m in db.messages:
        assert not m.is_extended_frame and m.length == 8
    for mid, rng in zip(IDS, CONFIG.ranges):
        cmd = db.get_message_by_frame_id(mid)
        step = quantisation_step(rng)
        for f in FIELDS:
            s = cmd.get_signal_by_name(f)
            lo, hi = rng.bounds(f)
            assert s.byte_order == "big_endian" and not s.is_signed
            assert s.offset == pytest.approx(lo) and s.scale == pytest.approx(step[f])
            assert s.offset + s.scale * (2 ** s.length - 1) == pytest.approx(hi)
    assert len({tuple(r.bounds("t")) for r in CONFIG.ranges}) > 1  # the kinds differ: one scale would not do


def test_dbc_decodes_every_motors_commands(db):
    gen = np.random.default_rng(11)
    n = 12 * 100
    table = RangeTable([CONFIG.ranges[k % 12] for k in range(n)])
    x = gen.uniform(table.lo, table.hi, size=(n, 5))
    frames = encode_commands(*x.T, table)
    for k in range(n):
        mid, step = IDS[k % 12], quantisation_step(CONFIG.ranges[k % 12])
        data = frames[k].tobytes()
        dec = db.decode_message(mid, data)
        for j, f in enumerate(FIELDS):
            assert abs(dec[f] - x[k, j]) <= step[f] * (1 + 1e-9), (mid, f)
        assert db.encode_message(mid, dec, scaling=True, strict=False) == data  # bit positions agree


def test_dbc_decodes_hand_frame(db):
    dec = db.decode_message(IDS[2], bytes.fromhex("7FFF7FF0000007FF"))  # midpoint command
    rng, step = CONFIG.ranges[2], quantisation_step(CONFIG.ranges[2])
    assert dec["p"] == pytest.approx(0.5 * (rng.p_min + rng.p_max), abs=step["p"])
    assert dec["kp"] == 0 and dec["kd"] == 0


def test_dbc_decodes_every_motors_replies(db):
    gen = np.random.default_rng(12)
    n = 1200
    which = gen.integers(0, 12, n)
    table = RangeTable([CONFIG.ranges[i] for i in which])
    ids = np.array(IDS)[which]
    p, v, t = (gen.uniform(table.lo[:, j], table.hi[:, j]) for j in (0, 1, 4))
    temp = gen.integers(0, 120, n)
    err = gen.integers(0, 256, n)
    frames = encode_replies(ids, p, v, t, table, temperature=temp, error=err)
    for k in range(n):
        dec = db.decode_message(CONFIG.master_id, frames[k].tobytes())
        step, mid = quantisation_step(CONFIG.ranges[which[k]]), int(ids[k])
        assert dec["motor_id"] == mid
        assert abs(dec[f"p_{mid:02d}"] - p[k]) <= step["p"]
        assert abs(dec[f"v_{mid:02d}"] - v[k]) <= step["v"]
        assert abs(dec[f"t_{mid:02d}"] - t[k]) <= step["t"]
        assert dec["temperature"] == temp[k] and dec["error"] == err[k]


def test_a_config_of_its_own_gets_a_dbc_of_its_own(tmp_path):
    from hw.config import DEFAULT_CONFIG_PATH
    from hw.dbc import main

    text = DEFAULT_CONFIG_PATH.read_text().replace("base_id = 0x700", "base_id = 0x600")
    (tmp_path / "c.toml").write_text(text)
    assert main(["--config", str(tmp_path / "c.toml"), "-o", str(tmp_path / "c.dbc")]) == 0
    own = cantools.database.load_file(str(tmp_path / "c.dbc"))
    assert {0x600, 0x601, 0x602} <= {m.frame_id for m in own.messages}
    assert main(["--config", str(tmp_path / "missing.toml")]) == 2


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
