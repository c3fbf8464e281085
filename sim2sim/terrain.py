"""Evaluation ground and load: steps, stairs, slopes, rough ground (MjSpec boxes) and a trunk payload.

World frame, metres: the robot starts at the origin facing +x; the floor plane is z = 0. Every
terrain geom is static, named ``terrain_*`` and collides like the floor (feet touching it count
as contacts). ``Scene`` is what ``sim2sim.physics.load_sim_model`` adds to the robot's scene.
On the command line a terrain is ``KIND[:VALUE]`` (``parse_terrain``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import mujoco
import numpy as np

from hound_deploy.errors import HoundInputError
from hound_deploy import robot

WIDTH = 3.0  # m, across y, of steps, stairs and slopes
FLOOR_CONTACT = {"contype": 1, "conaffinity": 2}  # as the scene's floor


@dataclass(frozen=True)
class Staircase:
    """``count`` steps of ``rise`` [m] each, treads ``tread`` [m] long, the first edge at x = ``start``,
    then a plateau ``landing`` [m] long. Steps (the paper's consecutive-step course) and stairs."""

    rise: float
    count: int = 3
    tread: float = 1.5
    start: float = 1.0
    landing: float = 4.0
    kind: str = "steps"  # the course's name: "steps" or "stairs"

    @property
    def label(self) -> str:
        return f"{self.kind}:{self.rise:g}"

    def edge(self, k: int) -> float:
        """x [m] of the leading edge of step k (0-based)."""
        return self.start + k * self.tread

    def blocks(self, start=None, rise=None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The course's blocks, one per step, each from its leading edge to the course's end: x from
        (..., count), x to (...,), top (..., count) [m]; ``start``/``rise`` (...,) for many courses of
        this shape (default this one's)."""
        start = np.asarray(self.start if start is None else start, float)
        rise = np.asarray(self.rise if rise is None else rise, float)
        k = np.arange(self.count)
        x_from = start[..., None] + k * self.tread
        x_to = start + self.count * self.tread + self.landing
        return x_from, x_to, (k + 1) * rise[..., None]

    def height(self, x: np.ndarray, start=None, rise=None) -> np.ndarray:
        """The course's height [m] at x (..., m) (``start``/``rise`` (...,) as ``blocks``)."""
        x_from, x_to, _ = self.blocks(start, rise)
        rise = np.asarray(self.rise if rise is None else rise, float)
        passed = (x[..., None] >= x_from[..., None, :]).sum(-1)  # edges behind x
        return np.where(x <= x_to[..., None], passed, 0) * rise[..., None]

    def __post_init__(self) -> None:
        if not (self.rise >= 0 and self.count >= 1 and self.tread > 0 and self.start > 0 and self.landing >= 0):
            raise HoundInputError(f"bad staircase {self}: rise >= 0, count >= 1, tread > 0, start > 0 needed")


COURSE_PAST = 0.1
"""[m] A step course is crossed when every roll joint (hip module) is this far past its last edge
(the Max-Height scenario's success, ``sim2sim.steps``; the step curriculum's, ``trainer.env``)."""


def steps(rise: float, start: float = 1.0) -> Staircase:
    """The paper's consecutive-step course: three steps of ``rise`` [m], treads longer than the robot."""
    return Staircase(rise=rise, count=3, tread=1.5, start=start)


def stairs(rise: float = 0.15) -> Staircase:
    """A flight of ten stairs, 0.30 m treads."""
    return Staircase(rise=rise, count=10, tread=0.30, start=1.0, kind="stairs")


@dataclass(frozen=True)
class Slope:
    """A ramp rising at ``angle_deg`` over ``length`` [m] along +x from x = ``start``, then a plateau."""

    angle_deg: float
    length: float = 4.0
    start: float = 1.0
    landing: float = 4.0

    @property
    def label(self) -> str:
        return f"slope:{self.angle_deg:g}"

    def __post_init__(self) -> None:
        if not (0 <= self.angle_deg < 45 and self.length > 0 and self.start > 0):
            raise HoundInputError(f"bad slope {self}: angle in [0, 45) deg, length > 0, start > 0 needed")


@dataclass(frozen=True)
class Rough:
    """Rough ground: a grid of square cells ``cell`` [m] with tops at random heights in
    [0, ``height``] over ``extent`` [m] around the origin, flat within ``clear`` [m] of the start."""

    height: float = 0.04
    cell: float = 0.3
    extent: float = 6.0
    clear: float = 0.6
    seed: int = 0

    @property
    def label(self) -> str:
        return f"rough:{self.height:g}"

    def __post_init__(self) -> None:
        if not (0 <= self.height <= 0.3 and self.cell > 0 and self.extent > self.clear >= 0):
            raise HoundInputError(f"bad rough ground {self}: height in [0, 0.3] m, cell > 0, extent > clear >= 0")


Terrain = Staircase | Slope | Rough


@dataclass(frozen=True)
class Scene:
    """What the evaluation adds to the flat scene: ``terrain`` (None: flat) and a ``payload`` [kg]
    fixed to the trunk ``payload_height`` [m] above its origin (a 0.3 × 0.2 × 0.1 m box's inertia)."""

    terrain: Terrain | None = None
    payload: float = 0.0
    payload_height: float = 0.1

    @property
    def terrain_label(self) -> str:
        """The terrain as ``parse_terrain`` reads it."""
        return "flat" if self.terrain is None else self.terrain.label

    def __post_init__(self) -> None:
        if not (math.isfinite(self.payload) and 0 <= self.payload <= 50):
            raise HoundInputError(f"payload must be 0..50 kg, got {self.payload}")


def parse_terrain(text: str) -> Terrain | None:
    """``flat``, ``steps:RISE``, ``stairs:RISE``, ``slope:DEG``, ``rough:HEIGHT`` (metres / degrees)."""
    kind, _, value = text.strip().partition(":")
    makers = {"steps": steps, "stairs": stairs, "slope": Slope, "rough": Rough}
    if kind == "flat" and not value:
        return None
    if kind not in makers:
        raise HoundInputError(f"unknown terrain {text!r}: use flat, steps:RISE, stairs:RISE, slope:DEG or rough:HEIGHT")
    try:
        x = float(value) if value else None
    except ValueError:
        raise HoundInputError(f"bad terrain value in {text!r}: expected a number") from None
    if x is not None and not math.isfinite(x):
        raise HoundInputError(f"bad terrain value in {text!r}: must be finite")
    return makers[kind]() if x is None else makers[kind](x)


BLOCK_BASE = 0.05
"""[m] below the floor every terrain block starts: no gap under thin blocks."""


def block_box(x0, x1, top, y=0.0, half_y=WIDTH / 2) -> tuple[np.ndarray, np.ndarray]:
    """A terrain block from x0 to x1 [m] and ``BLOCK_BASE`` under the floor up to ``top``, as a
    box's (pos (..., 3), half sizes (..., 3)); arrays broadcast (many courses at once)."""
    x0, x1, top = np.broadcast_arrays(*(np.asarray(v, float) for v in (x0, x1, top)))
    pos = np.stack([(x0 + x1) / 2, np.full_like(x0, y), (top - BLOCK_BASE) / 2], axis=-1)
    size = np.stack([(x1 - x0) / 2, np.full_like(x0, half_y), (top + BLOCK_BASE) / 2], axis=-1)
    return pos, size


def staircase_geoms(model: mujoco.MjModel) -> np.ndarray:
    """The geom ids of a scene's staircase blocks (``terrain_step{k}``), in step order."""
    ids = []
    while (g := mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, f"terrain_step{len(ids)}")) >= 0:
        ids.append(g)
    return np.array(ids, dtype=int)


def add_to_spec(spec: mujoco.MjSpec, scene: Scene) -> None:
    """Add the scene's terrain geoms to the world body and its payload to the trunk."""
    t = scene.terrain
    box = mujoco.mjtGeom.mjGEOM_BOX
    world = spec.worldbody
    floor_friction = list(spec.geom("floor").friction) if t is not None else None  # terrain needs the floor

    def block(name: str, x0: float, x1: float, top: float, y: float = 0.0, half_y: float = WIDTH / 2) -> None:
        pos, size = block_box(x0, x1, top, y, half_y)
        world.add_geom(name=name, type=box, size=size.tolist(), pos=pos.tolist(), friction=floor_friction,
                       rgba=[0.55, 0.5, 0.45, 1], **FLOOR_CONTACT)

    if isinstance(t, Staircase):
        x_from, x_to, tops = t.blocks()
        for k in range(t.count):
            if t.rise > 0:
                block(f"terrain_step{k}", float(x_from[k]), float(x_to), float(tops[k]))
    elif isinstance(t, Slope):
        a = math.radians(t.angle_deg)
        thick = 0.1
        top_z = t.length * math.sin(a)
        x_end = t.start + t.length * math.cos(a)
        # the ramp: a box whose top face runs from (start, 0) to (x_end, top_z)
        cx = (t.start + x_end) / 2 + thick / 2 * math.sin(a)
        cz = top_z / 2 - thick / 2 * math.cos(a)
        world.add_geom(name="terrain_ramp", type=box, size=[t.length / 2, WIDTH / 2, thick / 2], pos=[cx, 0, cz],
                       euler=[0, -a, 0], friction=floor_friction, rgba=[0.55, 0.5, 0.45, 1], **FLOOR_CONTACT)
        if top_z > 0:
            block("terrain_landing", x_end, x_end + t.landing, top_z)
    elif isinstance(t, Rough):
        rng = np.random.default_rng(t.seed)
        n = int(math.ceil(2 * t.extent / t.cell))
        centres = -t.extent + t.cell * (np.arange(n) + 0.5)
        tops = rng.uniform(0, t.height, (n, n))
        h = t.cell / 2
        for i, x in enumerate(centres):
            for j, y in enumerate(centres):
                if max(abs(x), abs(y)) < t.clear + h or tops[i, j] <= 0:
                    continue
                block(f"terrain_rough_{i}_{j}", x - h, x + h, float(tops[i, j]), y=float(y), half_y=h)
    if scene.payload > 0:
        m = scene.payload
        sx, sy, sz = 0.3, 0.2, 0.1
        inertia = [m / 12 * (sy ** 2 + sz ** 2), m / 12 * (sx ** 2 + sz ** 2), m / 12 * (sx ** 2 + sy ** 2)]
        body = spec.body(robot.TRUNK_BODY).add_body(name="payload", pos=[0, 0, scene.payload_height], mass=m,
                                                     inertia=inertia, explicitinertial=True)
        body.add_geom(name="payload_geom", type=box, size=[sx / 2, sy / 2, sz / 2], contype=0, conaffinity=0,
                      mass=0, rgba=[0.8, 0.5, 0.2, 1])

