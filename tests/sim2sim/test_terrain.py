"""Terrain and payload scenes: the ground is where the dataclasses say, feet on it are contacts."""

import math

import mujoco
import numpy as np
import pytest

from hound_deploy import robot
from hw.config import load_config
from sim2sim.physics import HoundPhysics, load_sim_model
from sim2sim.terrain import Rough, Scene, Slope, parse_terrain, stairs, steps


def ground_height(model: mujoco.MjModel, x: float, y: float = 1.2) -> float:
    """Height of the static ground under (x, y), by a ray from 5 m (y beside the robot)."""
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    geomid = np.zeros(1, np.int32)
    dist = mujoco.mj_ray(model, data, np.array([x, y, 5.0]), np.array([0.0, 0.0, -1.0]), None, 1, -1, geomid)
    return 5.0 - dist


def test_steps_and_stairs_rise_where_the_dataclass_says():
    course = steps(0.12, start=1.3)
    m = load_sim_model(scene=Scene(course))
    assert ground_height(m, 1.2) == pytest.approx(0.0, abs=1e-9)
    for k in range(3):
        assert ground_height(m, course.edge(k) + 0.05) == pytest.approx(0.12 * (k + 1), abs=1e-9)
    assert ground_height(m, course.edge(2) + course.tread + 2.0) == pytest.approx(0.36, abs=1e-9)  # landing
    s = stairs(0.15)
    m = load_sim_model(scene=Scene(s))
    assert [round(ground_height(m, s.edge(k) + 0.1), 6) for k in range(s.count)] == \
        [round(0.15 * (k + 1), 6) for k in range(s.count)]


def test_slope_surface_follows_its_angle():
    sl = Slope(angle_deg=15.0, length=3.0, start=1.0)
    m = load_sim_model(scene=Scene(sl))
    a = math.radians(15.0)
    for x in (1.2, 2.0, 3.5):
        assert ground_height(m, x) == pytest.approx((x - 1.0) * math.tan(a), abs=1e-6)
    assert ground_height(m, 1.0 + 3.0 * math.cos(a) + 1.0) == pytest.approx(3.0 * math.sin(a), abs=1e-6)


def test_rough_ground_heights_are_bounded_and_the_start_is_clear():
    r = Rough(height=0.05, cell=0.3, extent=3.0, clear=0.6, seed=3)
    m = load_sim_model(scene=Scene(r))
    h = np.array([ground_height(m, x, y) for x in np.linspace(-2.9, 2.9, 12) for y in (-2.0, 1.5, 2.5)])
    assert h.min() >= 0 and h.max() <= 0.05 + 1e-9 and h.std() > 0.005  # uneven, within bounds
    assert ground_height(m, 0.3, 0.3) == pytest.approx(0.0, abs=1e-9)
    again = load_sim_model(scene=Scene(r))
    assert np.array_equal(m.geom_size, again.geom_size)  # seeded: the same ground


def test_payload_adds_its_mass_to_the_trunk():
    plain = load_sim_model()
    loaded = load_sim_model(scene=Scene(payload=7.5))
    trunk = robot.TRUNK_BODY
    assert loaded.body_subtreemass[loaded.body(trunk).id] == pytest.approx(
        plain.body_subtreemass[plain.body(trunk).id] + 7.5)


def test_feet_resting_on_a_step_are_contacts():
    ph = HoundPhysics(load_config(), scene=Scene(steps(0.1, start=1.0)))
    ph.data.qpos[0] = 1.75  # over the first step's tread (1.0 .. 2.5 m)
    ph.data.qpos[2] += 0.1
    mujoco.mj_forward(ph.model, ph.data)
    for _ in range(300):  # drivers off: the robot settles onto the step
        ph.step()
    assert ph.foot_contacts().all()
    feet = ph.data.geom_xpos[[ph.model.geom(f"{leg}_foot_geom").id for leg in robot.LEG_NAMES], 2]
    assert np.all(np.abs(feet - (0.1 + robot.FOOT_RADIUS)) < 0.01)


@pytest.mark.parametrize("text, ok", [("flat", True), ("steps:0.2", True), ("stairs:0.15", True), ("slope:10", True),
                                      ("rough:0.04", True), ("rough", True), ("lava", False), ("slope:steep", False),
                                      ("slope:80", False), ("rough:nan", False)])
def test_parse_terrain(text, ok):
    if ok:
        t = parse_terrain(text)
        assert t is None if text == "flat" else t.label.split(":")[0] == text.split(":")[0]
    else:
        with pytest.raises(ValueError):
            parse_terrain(text)
