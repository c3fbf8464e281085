"""Bus-load arithmetic against REFERENCE.md §2's figures."""

import pytest

from hw.busload import frame_bits, motor_bus_load


def test_frame_bits():
    assert frame_bits(8) == 111 and frame_bits(8, worst_case_stuffing=True) == 135
    with pytest.raises(ValueError):
        frame_bits(9)


def test_twelve_motors_on_one_bus():
    load = motor_bus_load(100, 12)  # 2.5–3.2 ms per cycle at 1 Mbit/s: 25–32 % at 100 Hz
    assert load.percent_min == pytest.approx(26.6, abs=0.1) and load.percent_max == pytest.approx(32.4, abs=0.1)
    assert motor_bus_load(500, 6).percent_max < 100 < motor_bus_load(500, 12).percent_min  # 500 Hz: >= 2 buses
    assert motor_bus_load(1000, 3).percent_max < 100 < motor_bus_load(1000, 6).percent_max  # 1 kHz: 4 buses


def test_probes_add_one_exchange_per_motor_every_probe_every_ticks():
    plain, probed = motor_bus_load(100, 12), motor_bus_load(100, 12, probe_every=12)
    assert probed.frames_per_s == plain.frames_per_s + 2 * 100  # 12 motors, each one extra exchange per 12 ticks
    assert probed.percent_max == pytest.approx(plain.percent_max * 13 / 12)
