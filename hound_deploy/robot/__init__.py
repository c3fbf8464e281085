"""The HOUND robot description: one MJCF file, loaded by MuJoCo and by Pinocchio.

Everything here is read from ``hound.xml`` (written by ``scripts/gen_hound_xml.py``); the
constants below are the project's naming contract and the loaders check the file against them.
Legs are in the paper's order RH, LH, RF, LF; joints per leg roll, hip, knee. Units: rad, N·m, kg.

The figures (nominal pose, joint limits, torque limits, mass) are read from the file with the
standard library's XML parser, so the robot's own computer imports this (and ``hw``) without
MuJoCo, which it needs only for ``--hw sim``; a test checks them against MuJoCo's reading.
"""

from __future__ import annotations

import math

import xml.etree.ElementTree as ET
from functools import lru_cache
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from hound_deploy.errors import HoundInputError

if TYPE_CHECKING:
    import mujoco

MODEL_PATH = Path(__file__).with_name("hound.xml")
"""The robot alone (trunk with a free joint, four legs, IMU site, motors, sensors)."""
SCENE_PATH = Path(__file__).with_name("scene.xml")
"""The robot on flat ground with a light: what simulations load by default."""

LEG_NAMES: tuple[str, ...] = ("RH", "LH", "RF", "LF")
JOINT_KINDS: tuple[str, ...] = ("roll", "hip", "knee")
JOINT_NAMES: tuple[str, ...] = tuple(f"{leg}_{kind}" for leg in LEG_NAMES for kind in JOINT_KINDS)
KIND_MASKS: dict[str, np.ndarray] = {k: np.array([j.endswith(f"_{k}") for j in JOINT_NAMES]) for k in JOINT_KINDS}
"""(12,) bool per joint kind: which of JOINT_NAMES are of that kind."""
FOOT_SITES: tuple[str, ...] = tuple(f"{leg}_foot" for leg in LEG_NAMES)
ROLL_BODIES: tuple[str, ...] = tuple(f"{leg}_roll_link" for leg in LEG_NAMES)
IMU_SITE = "imu"
TRUNK_BODY = "trunk"
FOOT_RADIUS = 0.039
"""Foot sphere radius [m]; foot sites sit at the sphere centres."""
FOOT_BODIES: tuple[str, ...] = tuple(f"{leg}_foot_link" for leg in LEG_NAMES)
CONTACT_FORCE_N = 1.0
"""A body is in contact when the contact force on it exceeds this [N] (``in_contact``)."""


def in_contact(cfrc_ext: np.ndarray) -> np.ndarray:
    """Contact state (...,) bool of bodies from MuJoCo's ``cfrc_ext`` rows (..., 6) (torque, force,
    after ``mj_rnePostConstraint``): the one contact definition of the trainer's privileged
    target, the simulator's truth and the evaluations."""
    return np.linalg.norm(np.asarray(cfrc_ext)[..., 3:6], axis=-1) > CONTACT_FORCE_N


class RobotModelError(HoundInputError):
    """The robot file does not match the project's naming contract."""


def load_mujoco(scene: bool = True) -> "mujoco.MjModel":
    """Load the MuJoCo model (with floor when ``scene``) and check joints, sites and actuators."""
    import mujoco

    model = mujoco.MjModel.from_xml_path(str(SCENE_PATH if scene else MODEL_PATH))
    _check_names(model)
    return model


def motor_tendon_name(joint: str) -> str:
    return f"{joint}_motor"


def add_motor_tendons(spec: "mujoco.MjSpec", matrix: np.ndarray) -> None:
    """One fixed tendon per motor, ``{joint}_motor``, whose length is row i of ``matrix`` (12, 12,
    JOINT_NAMES order) times the joint angles (the motor angle less its offset, for the
    transmission's M), and each joint's actuator moved onto its motor's tendon: what it exerts
    is then a motor torque, acting on the joints as Mᵀ τ_m."""
    import mujoco

    for i, joint in enumerate(JOINT_NAMES):
        tendon = spec.add_tendon(name=motor_tendon_name(joint))
        for j in np.flatnonzero(matrix[i]):
            tendon.wrap_joint(JOINT_NAMES[j], float(matrix[i, j]))
        act = spec.actuator(joint)
        act.trntype, act.target = mujoco.mjtTrn.mjTRN_TENDON, tendon.name


def _check_names(model: "mujoco.MjModel") -> None:
    import mujoco

    hinge = [model.joint(i).name for i in range(model.njnt) if model.jnt_type[i] == mujoco.mjtJoint.mjJNT_HINGE]
    if tuple(hinge) != JOINT_NAMES:
        raise RobotModelError(f"robot file joints {hinge} differ from JOINT_NAMES {list(JOINT_NAMES)}")
    actuators = tuple(model.actuator(i).name for i in range(model.nu))
    if actuators != JOINT_NAMES:
        raise RobotModelError(f"robot file actuators {list(actuators)} differ from JOINT_NAMES")
    for site in (*FOOT_SITES, IMU_SITE):
        if mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, site) < 0:
            raise RobotModelError(f"robot file has no site {site!r}")


def load_pinocchio():
    """Load the same MJCF into Pinocchio (free-flyer base from the file's free joint)."""
    import pinocchio as pin  # imported lazily: the CAN side of the project does not need it

    model = pin.buildModelFromMJCF(str(MODEL_PATH))
    names = [model.names[i] for i in range(2, model.njoints)]
    if tuple(names) != JOINT_NAMES or model.joints[1].shortname() != "JointModelFreeFlyer":
        raise RobotModelError(f"Pinocchio read joints {names} (base {model.joints[1].shortname()})")
    return model


def as_slice(index: np.ndarray) -> slice | np.ndarray:
    """The same selection as a slice when the indices are consecutive (cheaper to apply, a view)."""
    if len(index) and np.array_equal(index, np.arange(index[0], index[0] + len(index))):
        return slice(int(index[0]), int(index[0]) + len(index))
    return index


def qpos_indices(model: "mujoco.MjModel", names: tuple[str, ...] = JOINT_NAMES) -> np.ndarray:
    """MuJoCo ``qpos`` addresses of the named hinge joints, in the given order."""
    return np.array([model.jnt_qposadr[model.joint(n).id] for n in names], dtype=np.intp)


def dof_indices(model: "mujoco.MjModel", names: tuple[str, ...] = JOINT_NAMES) -> np.ndarray:
    """MuJoCo ``qvel``/``qfrc`` addresses of the named hinge joints, in the given order."""
    return np.array([model.jnt_dofadr[model.joint(n).id] for n in names], dtype=np.intp)


def actuator_indices(model: "mujoco.MjModel", names: tuple[str, ...] = JOINT_NAMES) -> np.ndarray:
    """MuJoCo actuator ids of the motors named like the joints, in the given order."""
    return np.array([model.actuator(n).id for n in names], dtype=np.intp)


def _floats(text: str) -> np.ndarray:
    return np.array([float(v) for v in text.split()])


@lru_cache(maxsize=1)
def _figures() -> dict[str, np.ndarray]:
    """The file's figures, read as MuJoCo reads them (radian angles, a free joint then the hinges
    in file order in ``qpos``); ``RobotModelError`` if the file is not laid out so."""
    root = ET.parse(MODEL_PATH).getroot()
    if root.find("compiler") is None or root.find("compiler").get("angle") != "radian":
        raise RobotModelError(f"{MODEL_PATH.name}: expected <compiler angle=\"radian\">")
    hinges = {j.get("name"): j for j in root.iter("joint") if j.get("name")}
    order = [j.get("name") for j in root.iter("joint") if j.get("name")]
    if sorted(order) != sorted(JOINT_NAMES) or root.find(".//freejoint") is None:
        raise RobotModelError(f"{MODEL_PATH.name}: joints {order} are not a free joint and {list(JOINT_NAMES)}")
    key = next((k for k in root.iter("key") if k.get("name") == "nominal"), None)
    if key is None:
        raise RobotModelError(f"{MODEL_PATH.name}: no <key name=\"nominal\">")
    qpos = _floats(key.get("qpos"))
    address = {name: 7 + i for i, name in enumerate(order)}
    motors = {m.get("joint"): _floats(m.get("ctrlrange")) for m in root.iter("motor")}
    ranges = np.array([_floats(hinges[n].get("range")) for n in JOINT_NAMES])
    return {
        "nominal": qpos[[address[n] for n in JOINT_NAMES]],
        "nominal_qpos": qpos,
        "lower": ranges[:, 0],
        "upper": ranges[:, 1],
        "effort": np.array([motors[n][1] for n in JOINT_NAMES]),
        "mass": np.array(sum(float(i.get("mass")) for i in root.iter("inertial"))),
    }


def _frozen(a: np.ndarray) -> np.ndarray:
    a = a.copy()
    a.setflags(write=False)
    return a


NOMINAL_POSE: np.ndarray = _frozen(_figures()["nominal"])
"""Nominal quadruped joint pose (12,) [rad], JOINT_NAMES order (the file's ``nominal`` key)."""
NOMINAL_QPOS: np.ndarray = _frozen(_figures()["nominal_qpos"])
"""Full MuJoCo qpos (19,) of the nominal standing key: base xyz, quaternion wxyz, joints."""
BIPED_HIP_TURN = math.pi / 2
"""[rad] the biped posture's hips, turned from the nominal quadruped pose: with the trunk pitched
90° nose up (``training_contract.NOMINAL_ORIENTATION["biped"]``) the hind legs then point down
along the trunk and the front legs fold along it (ASSUMED: the paper gives no joint angles)."""
BIPED_POSE: np.ndarray = _frozen(NOMINAL_POSE + np.tile([0.0, BIPED_HIP_TURN, 0.0], 4))
"""Nominal biped joint pose (12,) [rad], JOINT_NAMES order."""
NOMINAL_POSES: dict[str, np.ndarray] = {"quadruped": NOMINAL_POSE, "biped": BIPED_POSE}
"""The nominal posture of each mode (the mode names of ``training_contract.MODES``)."""
JOINT_LOWER: np.ndarray = _frozen(_figures()["lower"])
JOINT_UPPER: np.ndarray = _frozen(_figures()["upper"])
EFFORT_LIMIT: np.ndarray = _frozen(_figures()["effort"])
"""Joint torque limits [N·m] (assumed values, see README); the motor region refines them."""
TOTAL_MASS: float = float(_figures()["mass"])


def nominal_qpos(mode: str, model: "mujoco.MjModel", clearance: float = 0.0) -> np.ndarray:
    """qpos (model.nq,) of a mode's nominal stance in ``model`` (any model holding the robot
    file, with a scene or not): its posture (``NOMINAL_POSES``) and trunk orientation
    (``training_contract.NOMINAL_ORIENTATION``), heading +x, at the origin, the lowest foot
    ``clearance`` [m] above z = 0; every other joint at the model's reference. Training's episodes
    start from it; so does a lockstep run of a biped bundle."""
    import mujoco

    from hound_deploy.training_contract import NOMINAL_ORIENTATION

    d = mujoco.MjData(model)
    free = int(model.jnt_qposadr[model.body_jntadr[model.body(TRUNK_BODY).id]])
    d.qpos[free:free + 3] = 0.0
    d.qpos[free + 3:free + 7] = NOMINAL_ORIENTATION[mode]
    d.qpos[qpos_indices(model)] = NOMINAL_POSES[mode]
    mujoco.mj_kinematics(model, d)
    d.qpos[free + 2] = -d.site_xpos[[model.site(s).id for s in FOOT_SITES], 2].min() + FOOT_RADIUS + clearance
    return d.qpos.copy()
