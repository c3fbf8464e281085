"""The robot in 3D: every geom of the MJCF bodies, posed by MuJoCo forward kinematics.

Geoms of the same shape, size and colour share one batched mesh (one instance per geom), so a
pose update is two messages per shape (positions, orientations) rather than two per body. The
base stays above the origin (x = y = 0) at the measured height with the IMU orientation; the
ground is a grid at z = 0. Arrows from the trunk show the commanded and the estimated planar
velocity (world frame, 0.5 m per m/s); spheres around the feet are green in contact, grey in
swing.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np
import viser

from hound_deploy import robot
from hound_deploy.rotations import quat_mul, yaw

ARROW_SCALE = 0.5  # m per m/s
CONTACT_RGB = np.array([(40, 200, 80), (170, 170, 170)], dtype=np.uint8)  # contact, swing
DEFAULT_HEIGHT = float(robot.NOMINAL_QPOS[2])


# --- geometry (geom-local frames, MuJoCo conventions: cylinders and capsules along z) ---------
def _lathe(profile: np.ndarray, segments: int = 20) -> tuple[np.ndarray, np.ndarray]:
    """Revolve (m, 2) points (r, z), bottom to top, about z: vertices (m·k, 3), faces outward."""
    a = np.linspace(0.0, 2 * np.pi, segments, endpoint=False)
    r, z = profile[:, :1], profile[:, 1:]
    v = np.stack([r * np.cos(a), r * np.sin(a), np.broadcast_to(z, (len(profile), segments))], axis=-1)
    j, i = np.meshgrid(np.arange(len(profile) - 1), np.arange(segments), indexing="ij")
    v00, v01 = j * segments + i, j * segments + (i + 1) % segments
    v10, v11 = v00 + segments, v01 + segments
    faces = np.concatenate([np.stack([v00, v01, v11], -1).reshape(-1, 3), np.stack([v00, v11, v10], -1).reshape(-1, 3)])
    return v.reshape(-1, 3), faces


def _arc(radius: float, z0: float, lo: float, hi: float, n: int = 6) -> np.ndarray:
    th = np.linspace(lo, hi, n)
    return np.stack([radius * np.cos(th), z0 + radius * np.sin(th)], axis=1)


def geom_mesh(kind: int, size: np.ndarray) -> tuple[np.ndarray, np.ndarray] | None:
    """Triangle mesh of a MuJoCo primitive geom in its own frame, or None (planes, meshes...)."""
    G = mujoco.mjtGeom
    r, h = float(size[0]), float(size[1])
    if kind == G.mjGEOM_BOX:
        c = np.array(np.meshgrid([-1, 1], [-1, 1], [-1, 1], indexing="ij")).reshape(3, -1).T * size
        f = [(0, 1, 3), (0, 3, 2), (4, 6, 7), (4, 7, 5), (0, 4, 5), (0, 5, 1),
             (2, 3, 7), (2, 7, 6), (0, 2, 6), (0, 6, 4), (1, 5, 7), (1, 7, 3)]
        return c, np.array(f)
    if kind in (G.mjGEOM_SPHERE, G.mjGEOM_ELLIPSOID):
        v, f = _lathe(_arc(1.0, 0.0, -np.pi / 2, np.pi / 2, 10))
        return v * (size if kind == G.mjGEOM_ELLIPSOID else r), f
    if kind == G.mjGEOM_CAPSULE:
        return _lathe(np.concatenate([_arc(r, -h, -np.pi / 2, 0.0), _arc(r, h, 0.0, np.pi / 2)]))
    if kind == G.mjGEOM_CYLINDER:
        return _lathe(np.array([(0, -h), (r, -h), (r, -h), (r, h), (r, h), (0, h)], dtype=float))
    return None


@dataclass
class _Group:
    handle: viser.BatchedMeshHandle
    geoms: np.ndarray  # geom ids drawn by this batched mesh


GROUND_SIZE = 6.0
"""[m] side of the ground grid."""
GROUND_SECTION = 1.0
"""[m] the grid's section lines: it is shifted modulo this to show travel."""
MAX_GROUND_STEP = 1.0
"""[s] a longer gap between two drawn rows is a jump (a replay's seek), not travel."""


class RobotScene:
    """Ground, robot, command / estimate arrows and contact markers; ``update`` poses them."""

    def __init__(self, scene: viser.SceneApi, model: mujoco.MjModel | None = None) -> None:
        self.model = m = model or robot.load_mujoco(scene=False)
        self.data = mujoco.MjData(m)
        self.qpos = robot.NOMINAL_QPOS.copy()
        self._qadr = robot.qpos_indices(m)
        self._foot = np.array([m.site(s).id for s in robot.FOOT_SITES])
        self.ground = scene.add_grid("/ground", width=GROUND_SIZE, height=GROUND_SIZE, cell_size=0.25,
                                     section_size=GROUND_SECTION, plane="xy")
        self.travel = np.zeros(2)  # [m] the base's planar travel over the ground, world axes
        self._t_last: float | None = None
        mujoco.mj_kinematics(m, self.data)
        groups: dict[tuple, list[int]] = {}
        for g in range(m.ngeom):
            if m.geom_bodyid[g] == 0 or geom_mesh(int(m.geom_type[g]), m.geom_size[g]) is None:
                continue  # world geoms (the floor): the grid stands for them
            key = (int(m.geom_type[g]), *np.round(m.geom_size[g], 5), *np.round(m.geom_rgba[g], 3))
            groups.setdefault(key, []).append(g)
        self.groups: list[_Group] = []
        pos, quat = self._geom_poses()
        for n, ids in enumerate(groups.values()):
            ids_a = np.array(ids)
            v, f = geom_mesh(int(m.geom_type[ids[0]]), m.geom_size[ids[0]])
            rgb = (255 * m.geom_rgba[ids[0], :3]).astype(np.uint8)
            h = scene.add_batched_meshes_simple(f"/robot/{mujoco.mjtGeom(m.geom_type[ids[0]]).name[7:].lower()}_{n}",
                                                v.astype(np.float32), f.astype(np.uint32), batched_wxyzs=quat[ids_a],
                                                batched_positions=pos[ids_a], batched_colors=rgb, lod="off",
                                                flat_shading=m.geom_type[ids[0]] == mujoco.mjtGeom.mjGEOM_BOX)
            self.groups.append(_Group(h, ids_a))
        sv, sf = geom_mesh(mujoco.mjtGeom.mjGEOM_SPHERE, np.array([robot.FOOT_RADIUS * 1.5, 0, 0]))
        feet = self.data.site_xpos[self._foot]
        self._contact = np.zeros(4, bool)
        self.markers = scene.add_batched_meshes_simple(
            "/contacts", sv.astype(np.float32), sf.astype(np.uint32), batched_wxyzs=np.tile([1.0, 0, 0, 0], (4, 1)),
            batched_positions=feet, batched_colors=CONTACT_RGB[np.ones(4, int)], opacity=0.55, lod="off",
            cast_shadow=False)
        z = np.zeros((1, 2, 3))
        self.cmd_arrow = scene.add_arrows("/command", z, (30, 160, 60), shaft_radius=0.012, head_radius=0.03,
                                          head_length=0.06, visible=False)
        self.est_arrow = scene.add_arrows("/estimate", z, (255, 140, 0), shaft_radius=0.008, head_radius=0.022,
                                          head_length=0.05, visible=False)

    def _geom_poses(self) -> tuple[np.ndarray, np.ndarray]:
        m, d = self.model, self.data
        return d.geom_xpos.copy(), quat_mul(d.xquat[m.geom_bodyid], m.geom_quat)

    def set_pose(self, q: np.ndarray, quat_wxyz: np.ndarray, height: float) -> None:
        """Forward kinematics for joint angles (12,), base orientation (wxyz) and height [m]."""
        if np.all(np.isfinite(q)):
            self.qpos[self._qadr] = q
        if np.all(np.isfinite(quat_wxyz)) and np.linalg.norm(quat_wxyz) > 0.5:
            self.qpos[3:7] = quat_wxyz / np.linalg.norm(quat_wxyz)
        self.qpos[2] = height if np.isfinite(height) else DEFAULT_HEIGHT
        self.data.qpos[:] = self.qpos
        mujoco.mj_kinematics(self.model, self.data)

    def move_ground(self, t: float, velocity_body: np.ndarray | None) -> None:
        """The grid moves under the robot (drawn at the origin) by its planar velocity (body
        frame, turned by the heading) since the last call at ``t`` [s]: forward travel shows. A
        jump in time (a replay's seek) moves nothing."""
        dt = 0.0 if self._t_last is None else t - self._t_last
        self._t_last = t
        if velocity_body is None or not np.all(np.isfinite(velocity_body[:2])) or not 0.0 < dt < MAX_GROUND_STEP:
            return
        c, s = np.cos(yaw(self.qpos[3:7])), np.sin(yaw(self.qpos[3:7]))
        v = velocity_body
        self.travel += dt * np.array([c * v[0] - s * v[1], s * v[0] + c * v[1]])
        shift = -np.mod(self.travel, GROUND_SECTION)  # the grid repeats every section
        self.ground.position = (float(shift[0]), float(shift[1]), 0.0)

    def update(self, q: np.ndarray, quat_wxyz: np.ndarray, height: float, contact: np.ndarray,
               command: np.ndarray, velocity: np.ndarray | None, t: float | None = None) -> None:
        """Pose everything from one telemetry row at time ``t`` [s] (call inside ``server.atomic()``)."""
        self.set_pose(q, quat_wxyz, height)
        if t is not None:
            self.move_ground(t, velocity)
        pos, quat = self._geom_poses()
        for g in self.groups:
            g.handle.batched_positions = pos[g.geoms]
            g.handle.batched_wxyzs = quat[g.geoms]
        self.markers.batched_positions = self.data.site_xpos[self._foot]
        contact = np.asarray(contact, bool)
        if np.any(contact != self._contact):
            self._contact = contact
            self.markers.batched_colors = CONTACT_RGB[(~contact).astype(int)]
        top = self.data.xpos[1] + np.array([0.0, 0.0, 0.12])
        c, s = np.cos(yaw(self.qpos[3:7])), np.sin(yaw(self.qpos[3:7]))
        for handle, v in ((self.cmd_arrow, command), (self.est_arrow, velocity)):
            ok = v is not None and np.all(np.isfinite(v[:2])) and np.hypot(v[0], v[1]) > 0.02
            if ok:
                d = ARROW_SCALE * np.array([c * v[0] - s * v[1], s * v[0] + c * v[1], 0.0])
                handle.points = np.stack([top, top + d])[None].astype(np.float32)
            handle.visible = bool(ok)
