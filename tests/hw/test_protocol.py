"""Tests of hw.protocol (MIT-style motor frames) and hw.imu_frames (HOUND IMU frames)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from hw.imu_frames import (
    ACCEL_LSB,
    ACCEL_RANGE,
    GYRO_LSB,
    GYRO_RANGE,
    QUAT_SCALE,
    STATUS_SATURATED,
    STATUS_VALID,
    ImuDecoder,
    ImuSample,
    ImuSampleLost,
    encode_imu,
)
from hw.protocol import (
    ENTER_MOTOR_MODE,
    EXIT_MOTOR_MODE,
    FIELDS,
    SET_ZERO,
    ClampCounter,
    MotorRange,
    ProtocolError,
    RangeTable,
    decode_command,
    decode_commands,
    decode_replies,
    decode_reply,
    encode_command,
    encode_commands,
    encode_replies,
    encode_reply,
    float_to_uint,
    is_special_frame,
    quantisation_step,
    uint_to_float,
)

DEFAULT = MotorRange()
HOUND = MotorRange(p_min=-4 * math.pi, p_max=4 * math.pi, v_min=-30, v_max=30,
                   kp_min=0, kp_max=1000, kd_min=0, kd_max=50, t_min=-150, t_max=150)
ODD = MotorRange(p_min=-1.0, p_max=3.0, v_min=-10, v_max=40, kp_min=5, kp_max=50,
                 kd_min=0.5, kd_max=2.5, t_min=-48, t_max=12)
RANGES = [DEFAULT, HOUND, ODD]

N = 4000


def _random_commands(gen: np.random.Generator, table: RangeTable, n: int) -> np.ndarray:
    """(n, 5) values strictly inside the ranges, except the all-max corner (never hit)."""
    return gen.uniform(table.lo, table.hi, size=(n, 5))


# --------------------------------------------------------------------------- mapping


def test_float_uint_mapping_formula():
    # u = int((x - lo) * (2^n - 1) / (hi - lo)), truncation
    assert float_to_uint(0.0, -12.5, 12.5, 16) == 32767  # 12.5*65535/25 = 32767.5 -> 32767
    assert float_to_uint(12.5, -12.5, 12.5, 16) == 65535
    assert float_to_uint(-12.5, -12.5, 12.5, 16) == 0
    assert float_to_uint(99.0, -12.5, 12.5, 16) == 65535  # clamped
    assert float_to_uint(-99.0, -12.5, 12.5, 16) == 0
    assert uint_to_float(0, -18, 18, 12) == -18.0
    assert uint_to_float(4095, -18, 18, 12) == pytest.approx(18.0)
    u = float_to_uint(np.array([0.0, 1.0, 2.0]), 0.0, 5.0, 12)
    assert u.tolist() == [0, int(1 * 4095 / 5), int(2 * 4095 / 5)]


def test_quantisation_step_values():
    s = quantisation_step(DEFAULT)
    assert s["p"] == pytest.approx(25 / 65535)
    assert s["v"] == pytest.approx(130 / 4095)
    assert s["kp"] == pytest.approx(500 / 4095)
    assert s["kd"] == pytest.approx(5 / 4095)
    assert s["t"] == pytest.approx(36 / 4095)
    st = quantisation_step(RangeTable(RANGES))
    assert st["t"].shape == (3,)
    assert st["t"][1] == pytest.approx(300 / 4095)


# --------------------------------------------------------------------------- round trips


@pytest.mark.parametrize("rng", RANGES, ids=["default", "hound150", "odd"])
def test_command_round_trip_within_one_step(rng):
    gen = np.random.default_rng(1234)
    table = RangeTable.uniform(N, rng)
    x = _random_commands(gen, table, N)
    frames = encode_commands(*x.T, table)
    assert frames.shape == (N, 8) and frames.dtype == np.uint8
    out = np.stack(decode_commands(frames, table), axis=1)
    step = np.array([quantisation_step(rng)[f] for f in FIELDS])
    err = x - out
    # truncation: decoded value is at or below the input, by less than one step
    assert (err >= -1e-9 * step).all()
    assert (err < step * (1 + 1e-9)).all()
    assert table.clamps.total == 0


def test_command_round_trip_mixed_ranges():
    gen = np.random.default_rng(7)
    table = RangeTable([RANGES[i % 3] for i in range(12)])
    steps = quantisation_step(table)
    for _ in range(300):
        x = _random_commands(gen, table, 12)
        out = np.stack(decode_commands(encode_commands(*x.T, table), table), axis=1)
        for j, f in enumerate(FIELDS):
            assert (np.abs(x[:, j] - out[:, j]) <= steps[f] * (1 + 1e-9)).all(), f


def test_single_command_round_trip():
    data = encode_command(1.0, -2.0, 30.0, 1.5, -3.0, HOUND)
    assert isinstance(data, bytes) and len(data) == 8
    out = decode_command(data, HOUND)
    step = quantisation_step(HOUND)
    for f, a, b in zip(FIELDS, (1.0, -2.0, 30.0, 1.5, -3.0), out):
        assert abs(a - b) <= step[f], f


@pytest.mark.parametrize("rng", RANGES, ids=["default", "hound150", "odd"])
def test_reply_round_trip_within_one_step(rng):
    gen = np.random.default_rng(99)
    n = N
    table = RangeTable.uniform(n, rng)
    p = gen.uniform(rng.p_min, rng.p_max, n)
    v = gen.uniform(rng.v_min, rng.v_max, n)
    t = gen.uniform(rng.t_min, rng.t_max, n)
    ids = gen.integers(1, 13, n)
    temp = gen.uniform(-20, 300, n)
    err = gen.integers(0, 256, n)
    frames = encode_replies(ids, p, v, t, table, temperature=temp, error=err)
    assert frames.shape == (n, 8)
    step = quantisation_step(rng)
    batch = decode_replies(frames, np.full(n, 8), {i: rng for i in range(1, 13)})
    assert (batch.motor_id == ids).all()
    assert (np.abs(batch.position - p) <= step["p"]).all()
    assert (np.abs(batch.velocity - v) <= step["v"]).all()
    assert (np.abs(batch.torque - t) <= step["t"]).all()
    assert (batch.temperature == np.clip(np.rint(temp), 0, 255)).all()
    assert (batch.error == err).all()
    # scalar decoder agrees with the vectorised one
    for k in range(0, n, 397):
        r = decode_reply(frames[k].tobytes(), {int(ids[k]): rng})
        assert r.motor_id == ids[k]
        assert r.position == pytest.approx(batch.position[k])
        assert r.velocity == pytest.approx(batch.velocity[k])
        assert r.torque == pytest.approx(batch.torque[k])
        assert r.temperature == batch.temperature[k]
        assert r.error == batch.error[k]


# --------------------------------------------------------------------------- bit layout


def test_bit_layout_midpoint_by_hand():
    # default ranges, all-zero command:
    #   p  = 0   -> int(12.5 * 65535 / 25)  = int(32767.5) = 32767 = 0x7FFF
    #   v  = 0   -> int(65 * 4095 / 130)    = int(2047.5)  = 2047  = 0x7FF
    #   kp = 0   -> 0x000 ; kd = 0 -> 0x000
    #   t  = 0   -> int(18 * 4095 / 36)     = int(2047.5)  = 2047  = 0x7FF
    # b0 = p>>8 = 7F, b1 = FF, b2 = v>>4 = 7F, b3 = (v&F)<<4 | kp>>8 = F0,
    # b4 = kp&FF = 00, b5 = kd>>4 = 00, b6 = (kd&F)<<4 | t>>8 = 07, b7 = t&FF = FF
    assert encode_command(0, 0, 0, 0, 0, DEFAULT) == bytes.fromhex("7FFF7FF0000007FF")


def test_bit_layout_known_value_by_hand():
    # default ranges: p = 12.5 (max) -> 0xFFFF ; v = -65 (min) -> 0x000 ;
    # kp = 250 -> int(250 * 4095 / 500) = int(2047.5) = 0x7FF ; kd = 5 (max) -> 0xFFF ;
    # t = -18 (min) -> 0x000
    # b0 FF, b1 FF, b2 = 0>>4 = 00, b3 = 0<<4 | 0x7FF>>8 = 07, b4 = 0x7FF&FF = FF,
    # b5 = 0xFFF>>4 = FF, b6 = (0xF)<<4 | 0>>8 = F0, b7 = 00
    assert encode_command(12.5, -65, 250, 5, -18, DEFAULT) == bytes.fromhex("FFFF0007FFFFF000")


def test_bit_layout_distinct_nibbles_by_hand():
    # ranges chosen so that u = x: lo = 0, hi = 2^n - 1
    rng = MotorRange(p_min=0, p_max=65535, v_min=0, v_max=4095, kp_min=0, kp_max=4095,
                     kd_min=0, kd_max=4095, t_min=0, t_max=4095)
    # p = 0x1234, v = 0x567, kp = 0x89A, kd = 0xBCD, t = 0xEF1
    # b0 12 b1 34 b2 56 b3 7<<4|8 = 78 b4 9A b5 BC b6 D<<4|E = DE b7 F1
    data = encode_command(0x1234, 0x567, 0x89A, 0xBCD, 0xEF1, rng)
    assert data == bytes.fromhex("123456789ABCDEF1")
    assert decode_command(data, rng) == (0x1234, 0x567, 0x89A, 0xBCD, 0xEF1)


def test_reply_bit_layout_by_hand():
    # default ranges, motor 5: p = 0 -> 0x7FFF ; v = 65 -> 0xFFF ; t = -18 -> 0x000
    # b0 05, b1 7F, b2 FF, b3 = v>>4 = FF, b4 = (v&F)<<4 | t>>8 = F0, b5 = 00, b6 temp 2A (42), b7 err 03
    assert encode_reply(5, 0.0, 65.0, -18.0, DEFAULT) == bytes.fromhex("057FFFFFF000")
    assert encode_reply(5, 0.0, 65.0, -18.0, DEFAULT, temperature=42, error=3) == bytes.fromhex("057FFFFFF0002A03")
    r = decode_reply(bytes.fromhex("057FFFFFF0002A03"), {5: DEFAULT})
    assert r.motor_id == 5 and r.temperature == 42 and r.error == 3
    # replies decode at the centre of the bin the truncating encoder filled (clipped at the top)
    assert r.velocity == 65.0 and r.torque == pytest.approx(-18.0 + 0.5 * 36 / 4095)
    assert r.position == pytest.approx(32767.5 * 25 / 65535 - 12.5)


def test_reply_decoding_is_unbiased():
    """Truncating encoder + bin-centre decoder: error within half a step, mean ≈ 0 (the lower
    edge would read half a step low: −0.016 rad/s on every velocity)."""
    rng = np.random.default_rng(0)
    v = rng.uniform(-60.0, 60.0, 4000)
    frames = np.array([np.frombuffer(encode_reply(5, 0.0, x, 0.0, DEFAULT), np.uint8) for x in v])
    got = decode_replies(frames, np.full(len(v), 6), {5: DEFAULT}).velocity
    step = 130.0 / 4095
    assert np.max(np.abs(got - v)) <= 0.5 * step + 1e-12
    assert abs(np.mean(got - v)) < 0.05 * step


# --------------------------------------------------------------------------- clamping


def test_clamping_counted_per_motor_and_field():
    table = RangeTable([DEFAULT, HOUND, DEFAULT])
    counter = ClampCounter(3)
    p = np.array([20.0, 0.0, 0.0])       # motor 0: p over
    v = np.array([0.0, -100.0, 0.0])     # motor 1: v under
    kp = np.array([0.0, 0.0, -1.0])      # motor 2: kp under
    kd = np.array([0.0, 0.0, 6.0])       # motor 2: kd over
    t = np.array([0.0, 100.0, -19.0])    # motor 1: 100 inside ±150; motor 2: t under
    frames = encode_commands(p, v, kp, kd, t, table, counter)
    expected = np.zeros((3, 5), dtype=bool)
    expected[0, 0] = expected[1, 1] = expected[2, 2] = expected[2, 3] = expected[2, 4] = True
    assert (counter.last == expected).all()
    assert (counter.counts == expected).all()
    assert counter.count(2, "kd") == 1 and counter.count(1, "t") == 0
    # the clamped values pack to the limits and do not spill into neighbours
    out = decode_commands(frames, table)
    assert out[0][0] == pytest.approx(12.5)
    assert out[1][1] == pytest.approx(-30.0)
    assert out[2][2] == 0.0 and out[3][2] == pytest.approx(5.0) and out[4][2] == pytest.approx(-18.0)
    assert out[4][1] == pytest.approx(100.0, abs=quantisation_step(HOUND)["t"])
    # second call accumulates; a clean call resets `last` only
    encode_commands(p, v, kp, kd, t, table, counter)
    assert (counter.counts == 2 * expected).all()
    encode_commands(np.zeros(3), np.zeros(3), np.zeros(3), np.zeros(3), np.zeros(3), table, counter)
    assert not counter.last.any() and counter.total == 10
    assert counter.as_dict()["kd"].tolist() == [0, 0, 2]


def test_clamping_default_counter_on_table():
    table = RangeTable.uniform(2, DEFAULT)
    encode_commands([0, 0], [0, 0], [0, 0], [0, 0], [0, 50.0], table)
    assert table.clamps.count(1, "t") == 1 and table.clamps.total == 1


def test_clamp_no_spill_into_neighbour():
    # t far above range must not alter kd's nibble (the firmware mapping would spill)
    a = encode_command(0, 0, 0, 1.0, 18.0, DEFAULT)
    b = encode_command(0, 0, 0, 1.0, 1e6, DEFAULT)
    assert a == b


# --------------------------------------------------------------------------- special frames


def test_special_frame_constants():
    assert ENTER_MOTOR_MODE == bytes.fromhex("FFFFFFFFFFFFFFFC")
    assert EXIT_MOTOR_MODE == bytes.fromhex("FFFFFFFFFFFFFFFD")
    assert SET_ZERO == bytes.fromhex("FFFFFFFFFFFFFFFE")
    for f in (ENTER_MOTOR_MODE, EXIT_MOTOR_MODE, SET_ZERO):
        assert is_special_frame(f)
        assert is_special_frame(np.frombuffer(f, dtype=np.uint8))
    assert not is_special_frame(bytes.fromhex("FFFFFFFFFFFFFFFF"))
    assert not is_special_frame(bytes.fromhex("7FFF7FF0000007FF"))


def test_all_max_command_refused():
    with pytest.raises(ProtocolError, match="alias"):
        encode_command(12.5, 65, 500, 5, 18, DEFAULT)
    with pytest.raises(ProtocolError, match="alias"):
        encode_command(1e9, 1e9, 1e9, 1e9, 1e9, DEFAULT)  # clamps to all-max


@pytest.mark.parametrize("low_byte,name", [(0xFC, "enter-motor-mode"), (0xFD, "exit-motor-mode"), (0xFE, "set-zero")])
def test_special_frame_alias_refused(low_byte, name):
    rng = MotorRange(p_min=0, p_max=65535, v_min=0, v_max=4095, kp_min=0, kp_max=4095,
                     kd_min=0, kd_max=4095, t_min=0, t_max=4095)
    t_raw = 0xF00 | low_byte  # b6 low nibble F, b7 = low_byte
    with pytest.raises(ProtocolError, match=name):
        encode_command(65535, 4095, 4095, 4095, t_raw, rng)
    # with the default ranges, t just below max aliases too
    t = uint_to_float(t_raw, -18, 18, 12) + 1e-9
    with pytest.raises(ProtocolError, match=name):
        encode_command(12.5, 65, 500, 5, t, DEFAULT)


def test_alias_in_batch_names_motor_and_counts_nothing():
    table = RangeTable.uniform(3, DEFAULT)
    counter = ClampCounter(3)
    p = np.array([0.0, 0.0, 99.0])
    with pytest.raises(ProtocolError, match="motor 2"):
        encode_commands(p, [0, 0, 99], [0, 0, 999], [0, 0, 9], [0, 0, 99], table, counter)
    assert counter.total == 0


def test_decode_commands_refuses_special_frames():
    with pytest.raises(ProtocolError, match="set-zero"):
        decode_command(SET_ZERO, DEFAULT)
    with pytest.raises(ProtocolError):
        decode_command(b"\x00" * 7, DEFAULT)


# --------------------------------------------------------------------------- refusals


@pytest.mark.parametrize("field", FIELDS)
@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
def test_non_finite_refused_names_field(field, bad):
    values = {f: np.zeros(4) for f in FIELDS}
    values[field][2] = bad
    table = RangeTable.uniform(4, DEFAULT)
    with pytest.raises(ProtocolError, match=rf"motor 2 field {field}\b"):
        encode_commands(values["p"], values["v"], values["kp"], values["kd"], values["t"], table)
    assert table.clamps.total == 0


def test_shape_mismatch_refused():
    with pytest.raises(ProtocolError):
        encode_commands(np.zeros(3), np.zeros(2), np.zeros(3), np.zeros(3), np.zeros(3), RangeTable.uniform(3))
    with pytest.raises(ProtocolError):
        encode_commands(np.zeros(3), np.zeros(3), np.zeros(3), np.zeros(3), np.zeros(3), RangeTable.uniform(4))


@pytest.mark.parametrize("kwargs", [
    {"p_min": 1.0, "p_max": 1.0},
    {"t_min": 5.0, "t_max": -5.0},
    {"kd_max": math.nan},
    {"v_min": -math.inf},
])
def test_motor_range_validation(kwargs):
    with pytest.raises(ValueError):
        MotorRange(**kwargs)


# --------------------------------------------------------------------------- replies


def test_reply_lengths_6_7_8():
    ranges = {3: HOUND}
    d8 = encode_reply(3, 1.0, -2.0, 100.0, HOUND, temperature=55.4, error=9)
    assert len(d8) == 8
    d6 = encode_reply(3, 1.0, -2.0, 100.0, HOUND)
    assert len(d6) == 6 and d8[:6] == d6
    r6 = decode_reply(d6, ranges)
    assert r6.temperature is None and r6.error is None
    assert r6.torque == pytest.approx(100.0, abs=quantisation_step(HOUND)["t"])
    r7 = decode_reply(d8[:7], ranges)
    assert r7.temperature == 55.0 and r7.error is None
    r8 = decode_reply(d8, ranges)
    assert r8.temperature == 55.0 and r8.error == 9
    # vectorised: lengths per row, missing fields NaN / -1
    frames = np.zeros((3, 8), dtype=np.uint8)
    frames[0, :6] = np.frombuffer(d6, np.uint8)
    frames[1, :7] = np.frombuffer(d8[:7], np.uint8)
    frames[2] = np.frombuffer(d8, np.uint8)
    b = decode_replies(frames, [6, 7, 8], ranges)
    assert np.isnan(b.temperature[0]) and b.temperature[1] == 55 and b.temperature[2] == 55
    assert b.error.tolist() == [-1, -1, 9]


def test_temperature_clamped_to_uint8():
    d = encode_reply(1, 0, 0, 0, DEFAULT, temperature=400.0, error=0)
    assert d[6] == 255
    d = encode_reply(1, 0, 0, 0, DEFAULT, temperature=-40.0, error=0)
    assert d[6] == 0


@pytest.mark.parametrize("length", [0, 1, 5, 9, 12])
def test_reply_wrong_length_raises(length):
    with pytest.raises(ProtocolError, match="6, 7 or 8"):
        decode_reply(bytes([1] * length), {1: DEFAULT})


def test_reply_wrong_length_vectorised_raises():
    frames = np.zeros((2, 8), dtype=np.uint8)
    frames[:, 0] = 1
    with pytest.raises(ProtocolError, match="row 1"):
        decode_replies(frames, [8, 5], {1: DEFAULT})


def test_reply_unknown_id_raises():
    d = encode_reply(13, 0, 0, 0, DEFAULT)
    with pytest.raises(ProtocolError, match="unknown motor id 13"):
        decode_reply(d, {i: DEFAULT for i in range(1, 13)})
    frames = np.zeros((2, 8), dtype=np.uint8)
    frames[0, 0], frames[1, 0] = 1, 13
    with pytest.raises(ProtocolError, match="unknown motor id 13"):
        decode_replies(frames, 8, {1: DEFAULT})


def test_reply_refuses_non_finite_and_bad_ids():
    with pytest.raises(ProtocolError, match="field v"):
        encode_reply(1, 0.0, math.nan, 0.0, DEFAULT)
    with pytest.raises(ProtocolError):
        encode_reply(256, 0.0, 0.0, 0.0, DEFAULT)


# --------------------------------------------------------------------------- IMU


def _random_imu_samples(gen: np.random.Generator, n: int) -> list[ImuSample]:
    q = gen.normal(size=(n, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    g = gen.uniform(-GYRO_RANGE, GYRO_RANGE, size=(n, 3))
    a = gen.uniform(-ACCEL_RANGE, ACCEL_RANGE, size=(n, 3))
    return [ImuSample(q[i], g[i], a[i], seq=i % 256, status=STATUS_VALID) for i in range(n)]


def test_imu_round_trip_within_one_step():
    gen = np.random.default_rng(2024)
    dec = ImuDecoder()
    samples = _random_imu_samples(gen, 2000)
    for s in samples:
        frames = encode_imu(s)
        assert [fid for fid, _ in frames] == [0x700, 0x701, 0x702]
        assert all(len(d) == 8 for _, d in frames)
        assert dec.feed(*frames[0]) is None
        assert dec.feed(*frames[1]) is None
        out = dec.feed(*frames[2])
        assert out is not None
        assert out.seq == s.seq and out.status == STATUS_VALID
        # decoded quaternion is normalised; normalisation moves it by < 1 step per component
        assert np.linalg.norm(out.quat_wxyz) == pytest.approx(1.0, abs=1e-12)
        assert np.abs(out.quat_wxyz - s.quat_wxyz).max() <= QUAT_SCALE
        assert np.abs(out.gyro - s.gyro).max() <= GYRO_LSB
        assert np.abs(out.accel - s.accel).max() <= ACCEL_LSB
    assert dec.samples == 2000 and dec.missed == 0


def test_imu_accel_order_c_then_b_and_base_id():
    s = ImuSample([1, 0, 0, 0], [0.1, 0.2, 0.3], [0, 0, 9.81], seq=7)
    frames = encode_imu(s, base_id=0x120)
    assert [fid for fid, _ in frames] == [0x120, 0x121, 0x122]
    dec = ImuDecoder(base_id=0x120)
    assert dec.feed(*frames[0]) is None
    assert dec.feed(*frames[2]) is None
    out = dec.feed(*frames[1])
    assert out is not None and out.seq == 7


def test_imu_quaternion_order_wxyz_by_hand():
    # 90° about z: w = cos45 = 0.70710678, z = sin45; int16 = round(0.70710678*32767) = 23170 = 0x5A82
    s = ImuSample([math.sqrt(0.5), 0, 0, math.sqrt(0.5)], [0, 0, 0], [0, 0, 0], seq=1)
    fid, data = encode_imu(s)[0]
    assert data == bytes.fromhex("5A82" "0000" "0000" "5A82")
    s = ImuSample([0, 1, 0, 0], [0, 0, 0], [0, 0, 0], seq=1)  # x only: bytes 2-3
    assert encode_imu(s)[0][1] == bytes.fromhex("0000" "7FFF" "0000" "0000")
    # gyro/accel: x at bytes 0-1, big-endian; seq byte 6, status byte 7
    s = ImuSample([1, 0, 0, 0], [GYRO_LSB * 258, 0, -GYRO_LSB], [0, ACCEL_LSB * 1, 0], seq=0xAB, status=0x01)
    _, b = encode_imu(s)[1]
    assert b == bytes.fromhex("0102" "0000" "FFFF" "AB" "01")
    _, c = encode_imu(s)[2]
    assert c == bytes.fromhex("0000" "0001" "0000" "AB" "01")
    dec = ImuDecoder()
    for f in encode_imu(ImuSample([0.1, 0.2, 0.3, 0.4], [0, 0, 0], [0, 0, 0], seq=3)):
        out = dec.feed(*f)
    expect = np.array([0.1, 0.2, 0.3, 0.4]) / np.linalg.norm([0.1, 0.2, 0.3, 0.4])
    assert np.allclose(out.quat_wxyz, expect, atol=QUAT_SCALE)


def test_imu_sequence_mismatch_raises_and_recovers():
    dec = ImuDecoder()
    a = encode_imu(ImuSample([1, 0, 0, 0], [0, 0, 0], [0, 0, 9.8], seq=10))
    b = encode_imu(ImuSample([1, 0, 0, 0], [0, 0, 0], [0, 0, 9.8], seq=11))
    dec.feed(*a[0])
    dec.feed(*a[1])
    with pytest.raises(ProtocolError, match="sequence mismatch"):
        dec.feed(*b[2])
    assert not dec.pending
    for f in b[:2]:
        assert dec.feed(*f) is None
    out = dec.feed(*b[2])
    assert out is not None and out.seq == 11


def test_imu_incomplete_and_orphan_frames_raise():
    dec = ImuDecoder()
    a = encode_imu(ImuSample([1, 0, 0, 0], [0, 0, 0], [0, 0, 0], seq=1))
    b = encode_imu(ImuSample([1, 0, 0, 0], [0, 0, 0], [0, 0, 0], seq=2))
    # gyro/accel without a preceding quaternion
    with pytest.raises(ImuSampleLost, match="no quaternion"):
        dec.feed(*a[1])
    # lost accel: next quaternion arrives while the cycle is incomplete; new A is kept
    dec.feed(*a[0])
    dec.feed(*a[1])
    with pytest.raises(ImuSampleLost, match="incomplete"):
        dec.feed(*b[0])
    dec.feed(*b[1])
    assert dec.feed(*b[2]).seq == 2
    # duplicate gyro
    dec.feed(*a[0])
    dec.feed(*a[1])
    with pytest.raises(ImuSampleLost, match="duplicate"):
        dec.feed(*a[1])


def test_imu_short_frame_and_foreign_id_raise():
    dec = ImuDecoder()
    with pytest.raises(ProtocolError, match="8 bytes"):
        dec.feed(0x701, b"\x00" * 7)
    with pytest.raises(ProtocolError, match="not an IMU frame"):
        dec.feed(0x123, b"\x00" * 8)
    with pytest.raises(ProtocolError, match="zero quaternion"):
        dec.feed(0x700, b"\x00" * 8)
    with pytest.raises(ProtocolError) as e:  # malformed in itself, not a lost frame
        dec.feed(0x701, b"\x00" * 7)
    assert not isinstance(e.value, ImuSampleLost)


def test_imu_saturation_and_non_finite():
    s = ImuSample([1, 0, 0, 0], [100.0, 0, 0], [0, 0, -1000.0], seq=5, status=STATUS_VALID)
    frames = encode_imu(s)
    dec = ImuDecoder()
    for f in frames:
        out = dec.feed(*f)
    assert out.gyro[0] == pytest.approx(GYRO_RANGE)
    assert out.accel[2] == pytest.approx(-ACCEL_RANGE)
    assert out.status == STATUS_VALID | STATUS_SATURATED
    assert frames[1][1][7] & STATUS_SATURATED and frames[2][1][7] & STATUS_SATURATED
    with pytest.raises(ProtocolError, match="gyro"):
        encode_imu(ImuSample([1, 0, 0, 0], [math.nan, 0, 0], [0, 0, 0]))
    with pytest.raises(ProtocolError, match="accel"):
        encode_imu(ImuSample([1, 0, 0, 0], [0, 0, 0], [0, math.inf, 0]))
    with pytest.raises(ProtocolError, match="quat"):
        encode_imu(ImuSample([0, 0, 0, 0], [0, 0, 0], [0, 0, 0]))


def test_imu_missed_sequence_counted():
    dec = ImuDecoder()
    for seq in (254, 255, 2):  # 0 and 1 lost, across wrap-around
        for f in encode_imu(ImuSample([1, 0, 0, 0], [0, 0, 0], [0, 0, 0], seq=seq)):
            dec.feed(*f)
    assert dec.samples == 3 and dec.missed == 2
