"""Gait measures on synthetic contact sequences: the footfall order."""

import numpy as np

from hound_deploy.gait import PRESETS, GaitClock
from sim2sim.metrics import clock_footfall_order, footfall_agreement


def _clock_contacts(spec, vx: float, seconds: float = 4.0, dt: float = 0.001):
    """Contacts exactly where the clock's stance is (g >= 0)."""
    clock = GaitClock(spec)
    g = np.array([clock.step(dt, np.array([[vx, 0, 0]])).g[0] for _ in range(int(seconds / dt))])
    return g >= 0, np.arange(len(g)) * dt


def test_rotary_gallop_footfall_order():
    spec = PRESETS["rotary_gallop"]
    order = clock_footfall_order(spec.offsets)
    assert order == ("RH", "RF", "LF", "LH")  # cyclic: LH, RH, RF, LF, the rotary gallop
    for vx in (1.26, 4.67):
        c, t = _clock_contacts(spec, vx)
        assert footfall_agreement(c, t, order) > 0.95
    # the transverse gallop's footfalls do not follow the rotary order
    c, t = _clock_contacts(PRESETS["transverse_gallop"], 1.0)
    assert footfall_agreement(c, t, order) < 0.7
    assert np.isnan(footfall_agreement(np.zeros((10, 4), bool), np.arange(10.0), order))
