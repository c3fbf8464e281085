"""The gait clock against the paper's section III-B and its reported figures."""

import numpy as np
import pytest

from hound_deploy.gait import (PRESETS, GaitClock, GaitSpec, desirable_stance_range, gait_cycle, percent_of_range,
                               stance_time_range)


def test_presets_match_the_paper():
    assert PRESETS["trot"].period == 0.72 and PRESETS["trot"].offsets == (0, 0.5, 0.5, 0)  # diagonal pairs
    assert PRESETS["transverse_gallop"].period == 0.82
    assert PRESETS["transverse_gallop"].offsets == (0, 0.2, 0.5, 0.7)
    assert PRESETS["rotary_gallop"].period == 0.72 and PRESETS["rotary_gallop"].offsets == (0, 0.2, 0.7, 0.5)


def test_gait_cycle_is_the_sine_of_the_paper():
    t = np.linspace(0, 2, 201)
    T, phi = 0.72, np.array([0, 0.5, 0, 0.5])
    g = gait_cycle(np.mod(t / T, 1.0), phi)
    np.testing.assert_allclose(g, np.sin(2 * np.pi * (t[:, None] / T + phi)), atol=1e-12)


def test_clock_phase_integrates_to_t_over_T():
    clock = GaitClock(PRESETS["trot"], num_envs=3)
    cmd = np.tile([1.0, 0, 0], (3, 1))
    for _ in range(137):
        s = clock.step(0.01, cmd)
    np.testing.assert_allclose(s.phase, np.mod(1.37 / 0.72, 1.0), atol=1e-9)


def test_stance_time_range_figures():
    lo, hi = stance_time_range(0.72, -0.3)
    assert (round(lo, 2), round(hi, 2)) == (0.29, 0.43)
    assert round(float(percent_of_range(0.40, (lo, hi)))) == 79  # paper: 0.40 s at 1.26 m/s = 79 %
    lo, hi = stance_time_range(0.72, -0.6)
    assert lo == pytest.approx(0.22, abs=0.01) and hi == pytest.approx(0.50, abs=0.01)
    # The paper quotes the tripod stance against its rounded range [0.22, 0.50] s: 86 %.
    assert round(float(percent_of_range(0.46, (0.22, 0.50)))) == 86
    assert round(float(percent_of_range(0.11, (0.10, 0.19)))) == 11  # gallop at 4.67 m/s
    lo, hi = stance_time_range(1.0, -0.6)
    assert round(lo, 2) == 0.30 and round(hi, 2) == 0.70  # 30 %–70 % of T
    assert stance_time_range(0.72, 0.0) == pytest.approx((0.36, 0.36))
    with pytest.raises(ValueError):
        stance_time_range(0.72, 0.3)


def test_stance_time_range_agrees_with_the_constraint():
    """Sweep stance durations: exactly those in the range can satisfy f >= d everywhere."""
    T, d = 0.72, -0.6
    lo, hi = stance_time_range(T, d)
    t = np.linspace(0, T, 72001, endpoint=False)
    g = np.sin(2 * np.pi * t / T)
    for stance in np.linspace(0.05, 0.7, 66):
        # stance centred on g's peak (t = T/4): contact for |t - T/4| < stance/2 (mod T)
        contact = np.abs(np.mod(t - T / 4 + T / 2, T) - T / 2) < stance / 2
        f = np.where(contact, g, -g)
        assert (f.min() >= d - 1e-3) == (lo - 1e-3 <= stance <= hi + 1e-3), stance


def test_contact_constraint_and_clearance():
    clock = GaitClock(PRESETS["trot"], num_envs=1)
    cmd = np.array([[1.0, 0, 0]])
    clock.reset(phase=0.75)  # RH, LF: g = sin(1.5π) = -1 (swing enforced); LH, RF: g = +1
    s = clock.state(cmd)
    np.testing.assert_allclose(s.g, [[-1, 1, 1, -1]], atol=1e-12)
    contact = np.array([[True, True, True, False]])
    f, l = clock.constraints(s, contact, foot_height=np.array([[0.0, 0.0, 0.0, 0.10]]), terrain_max=0.02)
    np.testing.assert_allclose(f, [[-1, 1, 1, 1]], atol=1e-12)  # RH in contact where swing is enforced
    np.testing.assert_allclose(l, [[0.0 - 0.17, 0.0, 0.0, 0.10 - 0.17]], atol=1e-12)


def test_stand_mode():
    clock = GaitClock(PRESETS["trot"], num_envs=2)
    clock.reset(phase=0.75)
    s = clock.state(np.array([[0.1, 0.05, 0.0], [0.5, 0, 0]]))
    assert s.stand.tolist() == [True, False]
    np.testing.assert_array_equal(s.cyclic[0], [0, 0])
    assert np.abs(s.cyclic[1]).sum() > 0.5
    f, l = clock.constraints(s, np.zeros((2, 4), bool), np.zeros((2, 4)))
    np.testing.assert_array_equal(f[0], [-1, -1, -1, -1])  # stand: every lifted foot violates
    np.testing.assert_array_equal(l[0], 0)
    assert not GaitClock(PRESETS["biped"]).state(np.zeros((1, 3))).stand[0]  # biped: no stand mode


def test_rotary_gallop_heuristic():
    clock = GaitClock(PRESETS["rotary_gallop"], num_envs=3)
    period, offsets, share = clock.timing(np.array([[1.0, 0, 0], [1.75, 0, 0], [4.67, 0, 0]]))
    assert period[0] == pytest.approx(0.72) and period[1] == pytest.approx(0.72)  # continuous at 1.75 m/s
    np.testing.assert_allclose(offsets[1], [0, 0.2, 0.7, 0.5], atol=1e-12)
    t_st = 0.63 / 4.67
    assert period[2] == pytest.approx(t_st + 0.36)
    r = 0.4 * t_st / period[2]
    np.testing.assert_allclose(offsets[2], [0, r, 0.5 + r, 0.5])
    np.testing.assert_allclose(share, [0.5, 0.5, t_st / period[2]])


def _clock_stance_times(spec, vx: float, dt: float = 1e-4, seconds: float = 3.0) -> np.ndarray:
    """Durations [s] of each leg's clock stance (g >= 0) while the clock runs at forward speed vx."""
    clock = GaitClock(spec, num_envs=1)
    g = np.array([clock.step(dt, np.array([[vx, 0, 0]])).g[0] for _ in range(int(seconds / dt))])
    durations = []
    for leg in range(4):
        on = g[:, leg] >= 0
        edges = np.flatnonzero(np.diff(on.astype(int)))
        runs = np.diff(edges)[::2] if on[edges[0] + 1] else np.diff(edges)[1::2]
        durations.append(runs * dt)
    return np.concatenate(durations)


@pytest.mark.parametrize("vx", [1.26, 3.0, 4.67])
def test_gallop_stance_lasts_the_heuristics_stance_time(vx):
    t_st = 0.63 / vx if vx > 1.75 else 0.36
    np.testing.assert_allclose(_clock_stance_times(PRESETS["rotary_gallop"], vx), t_st, atol=2e-4)


def test_gallop_clock_is_continuous_across_the_switch():
    spec = PRESETS["rotary_gallop"]
    phase = np.linspace(0, 1, 1001)
    below, above = (GaitClock(spec, 1001).timing(np.tile([v, 0, 0], (1001, 1))) for v in (1.75, 1.75 + 1e-9))
    np.testing.assert_allclose(gait_cycle(phase, below[1], below[2]), gait_cycle(phase, above[1], above[2]), atol=1e-8)
    np.testing.assert_allclose(below[0], above[0], atol=1e-8)


def test_desirable_stance_range_matches_the_paper():
    """Paper, section IV: 0.40 s is 79 % of [0.29, 0.43] s at 1.26 m/s; 0.11 s is 11 % of
    [0.10, 0.19] s at 4.67 m/s (f >= -0.3). Ours at 4.67: [0.109, 0.205] s: the forced swing lasts
    (1 - 4a) T_sw of the 0.36 s swing, so a stance may take up to T - 0.29 s; the paper's upper
    bound is 0.015 s lower and 0.11 s is 1 % of our range (see policies/README.md)."""
    spec = PRESETS["rotary_gallop"]
    lo, hi = desirable_stance_range(spec, [1.26, 0, 0])
    assert (round(lo, 2), round(hi, 2)) == (0.29, 0.43)
    assert round(float(percent_of_range(0.40, (lo, hi)))) == 79
    lo, hi = desirable_stance_range(spec, [4.67, 0, 0])
    assert lo == pytest.approx(0.10, abs=0.01) and hi == pytest.approx(0.19, abs=0.016)
    assert 0.0 < percent_of_range(0.11, (lo, hi)) < 11
    # the range brackets what the clock does: its stance time T_st lies inside
    assert lo < 0.63 / 4.67 < hi
    # the biped's clock uses the same heuristic with its own offsets
    period, offsets, share = GaitClock(PRESETS["biped"]).timing(np.array([[3.6, 0, 0]]))
    assert share[0] * period[0] == pytest.approx(0.63 / 3.6)
    np.testing.assert_allclose(offsets[0], PRESETS["biped"].offsets)


def test_heuristic_must_meet_the_period():
    with pytest.raises(ValueError, match="heuristic"):
        GaitSpec("x", 0.8, (0, 0.5, 0.5, 0), gallop_speed_threshold=1.75)


def test_tripod_and_biped():
    tri = GaitClock(PRESETS["tripod"], num_envs=1)  # LF lifted, as in the paper's experiment
    assert PRESETS["tripod"].lifted_leg == "LF"
    s = tri.state(np.array([[0.5, 0, 0]]))
    f, l = tri.constraints(s, np.array([[1, 1, 1, 1]], bool), np.array([[0, 0, 0, 0.3]]))
    assert f[0, 3] == -1.0 and l[0, 3] == pytest.approx(0.3 - 0.15)
    f, _ = tri.constraints(s, np.array([[1, 1, 1, 0]], bool), np.zeros((1, 4)))
    assert f[0, 3] == 1.0
    bi = GaitClock(PRESETS["biped"], num_envs=1)
    assert bi.active.tolist() == [True, True, False, False]
    f, l = bi.constraints(bi.state(np.array([[0.5, 0, 0]])), np.zeros((1, 4), bool), np.zeros((1, 4)))
    assert f[0, 2:].tolist() == [1.0, 1.0] and l[0, 2:].tolist() == [0.0, 0.0]


def test_bad_specs():
    with pytest.raises(ValueError, match="period"):
        GaitSpec("x", 0.0, (0, 0, 0, 0))
    with pytest.raises(ValueError, match="leg"):
        GaitSpec("x", 0.7, (0, 0, 0, 0), lifted_leg="XX")
    with pytest.raises(ValueError, match="offsets"):
        GaitSpec("x", 0.7, (0, 0, 0))
    assert GaitSpec.from_dict(PRESETS["biped"].to_dict()) == PRESETS["biped"]


def test_one_clocks_stance_remaining_in_floats_is_the_arrays_to_the_bit():
    """The estimator's per-tick float path and the batched one agree exactly, stance and swing,
    for the symmetric clock and the heuristic's warped ones."""
    from hound_deploy.gait import clock_stance_remaining, stance_remaining

    rng = np.random.default_rng(3)
    for _ in range(500):
        phase, s = float(rng.uniform(0, 1)), float(rng.choice([0.5, rng.uniform(0.15, 0.85)]))
        offsets = rng.choice([0.0, 0.2, 0.5, 0.7, float(rng.uniform(0, 1))], size=4)
        expected = stance_remaining(np.array([phase]), offsets, np.array([s]))[0]
        assert clock_stance_remaining(phase, offsets.tolist(), s) == expected.tolist()
