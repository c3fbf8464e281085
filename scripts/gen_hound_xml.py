"""Write ``hound_deploy/robot/hound.xml`` from the public HOUND figures.

The MJCF is the single robot description of the project; this script is how it was made, so a
change of a figure is one edit here and a rerun (``python scripts/gen_hound_xml.py``). The numbers
and where they come from are in ``../shared/REFERENCE.md`` §1; values marked *assumed* there are
named in ``hound_deploy/robot/README.md``.
"""

from __future__ import annotations

import math
from pathlib import Path

OUT = Path(__file__).resolve().parents[1] / "hound_deploy" / "robot" / "hound.xml"

# Leg order RH, LH, RF, LF (paper i = 1..4); (x sign, y sign) of the roll joint on the trunk.
LEGS = {"RH": (-1, -1), "LH": (-1, 1), "RF": (1, -1), "LF": (1, 1)}

TRUNK_MASS = 18.5 + 1.22  # 18.5 kg published trunk + 1.22 kg assumed electronics -> 45.0 kg total
ROLL_X, ROLL_Y = 0.349, 0.100
HIP_Y = 0.1135
THIGH, CALF, FOOT_R = 0.3279, 0.347, 0.039
NOMINAL = {"roll": 0.0, "hip": 0.65, "knee": -1.30}
RANGE = {"roll": (-math.radians(85), math.radians(85)), "hip": (-2.6, 2.6),
         "knee": (-math.radians(160), 0.0)}
ARMATURE = {"roll": 0.0143, "hip": 0.0558, "knee": 0.0561}
EFFORT = {"roll": 200.0, "hip": 200.0, "knee": 400.0}  # assumed (unofficial description)
AXIS = {"roll": "1 0 0", "hip": "0 1 0", "knee": "0 1 0"}


def leg_xml(leg: str, sx: int, sy: int) -> str:
    r = RANGE
    hip_y = sy * HIP_Y
    return f"""
    <body name="{leg}_roll_link" pos="{sx * ROLL_X} {sy * ROLL_Y} 0">
      <joint name="{leg}_roll" axis="{AXIS['roll']}" range="{r['roll'][0]:.6f} {r['roll'][1]:.6f}" armature="{ARMATURE['roll']}"/>
      <inertial pos="0 {sy * 0.06} 0" mass="4.18" diaginertia="0.012 0.010 0.010"/>
      <geom name="{leg}_roll_geom" type="cylinder" size="0.06 0.05" pos="0 {sy * 0.06} 0" euler="1.5708 0 0" class="body_col"/>
      <body name="{leg}_thigh" pos="0 {hip_y} 0">
        <joint name="{leg}_hip" axis="{AXIS['hip']}" range="{r['hip'][0]} {r['hip'][1]}" armature="{ARMATURE['hip']}"/>
        <inertial pos="0 0 -0.08" mass="1.52" diaginertia="0.0140 0.0140 0.0012"/>
        <geom name="{leg}_thigh_geom" type="capsule" fromto="0 0 -0.04 0 0 {-THIGH + 0.04}" size="0.03" class="body_col"/>
        <body name="{leg}_calf" pos="0 0 {-THIGH}">
          <joint name="{leg}_knee" axis="{AXIS['knee']}" range="{r['knee'][0]:.6f} {r['knee'][1]}" armature="{ARMATURE['knee']}"/>
          <inertial pos="0 0 -0.15" mass="0.61" diaginertia="0.0062 0.0062 0.0003"/>
          <geom name="{leg}_calf_geom" type="capsule" fromto="0 0 -0.03 0 0 {-CALF + FOOT_R + 0.01}" size="0.018" class="calf_col"/>
          <body name="{leg}_foot_link" pos="0 0 {-CALF}">
            <inertial pos="0 0 0" mass="0.01" diaginertia="6e-6 6e-6 6e-6"/>
            <geom name="{leg}_foot_geom" type="sphere" size="{FOOT_R}" class="foot_col"/>
            <site name="{leg}_foot" pos="0 0 0" size="0.01"/>
          </body>
        </body>
      </body>
    </body>"""


def actuators() -> str:
    lines = []
    for leg in LEGS:
        for j in ("roll", "hip", "knee"):
            e = EFFORT[j]
            lines.append(f'    <motor name="{leg}_{j}" joint="{leg}_{j}" ctrlrange="{-e} {e}" ctrllimited="true"/>')
    return "\n".join(lines)


def main() -> None:
    legs = "".join(leg_xml(leg, sx, sy) for leg, (sx, sy) in LEGS.items())
    nominal_q = " ".join(f"{NOMINAL[j]}" for _ in LEGS for j in ("roll", "hip", "knee"))
    xml = f"""<!-- HOUND quadruped, written by scripts/gen_hound_xml.py from public figures: do not edit by hand. -->
<mujoco model="hound">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="0.001" integrator="implicitfast"/>
  <default>
    <joint damping="0.1" frictionloss="0.0"/>
    <geom contype="2" conaffinity="1" friction="0.8 0.02 0.01" rgba="0.35 0.38 0.42 1"/>
    <default class="body_col"><geom/></default>
    <default class="calf_col"><geom rgba="0.25 0.25 0.28 1"/></default>
    <default class="foot_col"><geom condim="3" priority="1" friction="0.9 0.02 0.01" rgba="0.1 0.1 0.1 1"/></default>
  </default>
  <worldbody>
    <body name="trunk" pos="0 0 0.62">
      <freejoint name="root"/>
      <inertial pos="0 0 0" mass="{TRUNK_MASS:.2f}" diaginertia="0.2172 0.8035 0.9581"/>
      <geom name="trunk_geom" type="box" size="0.281 0.0925 0.04" class="body_col"/>
      <site name="imu" pos="0 0 0" size="0.01"/>{legs}
    </body>
  </worldbody>
  <actuator>
{actuators()}
  </actuator>
  <sensor>
    <framequat name="imu_quat" objtype="site" objname="imu"/>
    <gyro name="imu_gyro" site="imu"/>
    <accelerometer name="imu_acc" site="imu"/>
  </sensor>
  <keyframe>
    <key name="nominal" qpos="0 0 0.60 1 0 0 0 {nominal_q}"/>
  </keyframe>
</mujoco>
"""
    OUT.write_text(xml)
    print(f"wrote {OUT}")


if __name__ == "__main__":
    main()
