<!-- HOUND quadruped, written by scripts/gen_hound_xml.py from public figures: do not edit by hand. -->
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
      <inertial pos="0 0 0" mass="19.72" diaginertia="0.2172 0.8035 0.9581"/>
      <geom name="trunk_geom" type="box" size="0.281 0.0925 0.04" class="body_col"/>
      <site name="imu" pos="0 0 0" size="0.01"/>
    <body name="RH_roll_link" pos="-0.349 -0.1 0">
      <joint name="RH_roll" axis="1 0 0" range="-1.483530 1.483530" armature="0.0143"/>
      <inertial pos="0 -0.06 0" mass="4.18" diaginertia="0.012 0.010 0.010"/>
      <geom name="RH_roll_geom" type="cylinder" size="0.06 0.05" pos="0 -0.06 0" euler="1.5708 0 0" class="body_col"/>
      <body name="RH_thigh" pos="0 -0.1135 0">
        <joint name="RH_hip" axis="0 1 0" range="-2.6 2.6" armature="0.0558"/>
        <inertial pos="0 0 -0.08" mass="1.52" diaginertia="0.0140 0.0140 0.0012"/>
        <geom name="RH_thigh_geom" type="capsule" fromto="0 0 -0.04 0 0 -0.28790000000000004" size="0.03" class="body_col"/>
        <body name="RH_calf" pos="0 0 -0.3279">
          <joint name="RH_knee" axis="0 1 0" range="-2.792527 0.0" armature="0.0561"/>
          <inertial pos="0 0 -0.15" mass="0.61" diaginertia="0.0062 0.0062 0.0003"/>
          <geom name="RH_calf_geom" type="capsule" fromto="0 0 -0.03 0 0 -0.298" size="0.018" class="calf_col"/>
          <body name="RH_foot_link" pos="0 0 -0.347">
            <inertial pos="0 0 0" mass="0.01" diaginertia="6e-6 6e-6 6e-6"/>
            <geom name="RH_foot_geom" type="sphere" size="0.039" class="foot_col"/>
            <site name="RH_foot" pos="0 0 0" size="0.01"/>
          </body>
        </body>
      </body>
    </body>
    <body name="LH_roll_link" pos="-0.349 0.1 0">
      <joint name="LH_roll" axis="1 0 0" range="-1.483530 1.483530" armature="0.0143"/>
      <inertial pos="0 0.06 0" mass="4.18" diaginertia="0.012 0.010 0.010"/>
      <geom name="LH_roll_geom" type="cylinder" size="0.06 0.05" pos="0 0.06 0" euler="1.5708 0 0" class="body_col"/>
      <body name="LH_thigh" pos="0 0.1135 0">
        <joint name="LH_hip" axis="0 1 0" range="-2.6 2.6" armature="0.0558"/>
        <inertial pos="0 0 -0.08" mass="1.52" diaginertia="0.0140 0.0140 0.0012"/>
        <geom name="LH_thigh_geom" type="capsule" fromto="0 0 -0.04 0 0 -0.28790000000000004" size="0.03" class="body_col"/>
        <body name="LH_calf" pos="0 0 -0.3279">
          <joint name="LH_knee" axis="0 1 0" range="-2.792527 0.0" armature="0.0561"/>
          <inertial pos="0 0 -0.15" mass="0.61" diaginertia="0.0062 0.0062 0.0003"/>
          <geom name="LH_calf_geom" type="capsule" fromto="0 0 -0.03 0 0 -0.298" size="0.018" class="calf_col"/>
          <body name="LH_foot_link" pos="0 0 -0.347">
            <inertial pos="0 0 0" mass="0.01" diaginertia="6e-6 6e-6 6e-6"/>
            <geom name="LH_foot_geom" type="sphere" size="0.039" class="foot_col"/>
            <site name="LH_foot" pos="0 0 0" size="0.01"/>
          </body>
        </body>
      </body>
    </body>
    <body name="RF_roll_link" pos="0.349 -0.1 0">
      <joint name="RF_roll" axis="1 0 0" range="-1.483530 1.483530" armature="0.0143"/>
      <inertial pos="0 -0.06 0" mass="4.18" diaginertia="0.012 0.010 0.010"/>
      <geom name="RF_roll_geom" type="cylinder" size="0.06 0.05" pos="0 -0.06 0" euler="1.5708 0 0" class="body_col"/>
      <body name="RF_thigh" pos="0 -0.1135 0">
        <joint name="RF_hip" axis="0 1 0" range="-2.6 2.6" armature="0.0558"/>
        <inertial pos="0 0 -0.08" mass="1.52" diaginertia="0.0140 0.0140 0.0012"/>
        <geom name="RF_thigh_geom" type="capsule" fromto="0 0 -0.04 0 0 -0.28790000000000004" size="0.03" class="body_col"/>
        <body name="RF_calf" pos="0 0 -0.3279">
          <joint name="RF_knee" axis="0 1 0" range="-2.792527 0.0" armature="0.0561"/>
          <inertial pos="0 0 -0.15" mass="0.61" diaginertia="0.0062 0.0062 0.0003"/>
          <geom name="RF_calf_geom" type="capsule" fromto="0 0 -0.03 0 0 -0.298" size="0.018" class="calf_col"/>
          <body name="RF_foot_link" pos="0 0 -0.347">
            <inertial pos="0 0 0" mass="0.01" diaginertia="6e-6 6e-6 6e-6"/>
            <geom name="RF_foot_geom" type="sphere" size="0.039" class="foot_col"/>
            <site name="RF_foot" pos="0 0 0" size="0.01"/>
          </body>
        </body>
      </body>
    </body>
    <body name="LF_roll_link" pos="0.349 0.1 0">
      <joint name="LF_roll" axis="1 0 0" range="-1.483530 1.483530" armature="0.0143"/>
      <inertial pos="0 0.06 0" mass="4.18" diaginertia="0.012 0.010 0.010"/>
      <geom name="LF_roll_geom" type="cylinder" size="0.06 0.05" pos="0 0.06 0" euler="1.5708 0 0" class="body_col"/>
      <body name="LF_thigh" pos="0 0.1135 0">
        <joint name="LF_hip" axis="0 1 0" range="-2.6 2.6" armature="0.0558"/>
        <inertial pos="0 0 -0.08" mass="1.52" diaginertia="0.0140 0.0140 0.0012"/>
        <geom name="LF_thigh_geom" type="capsule" fromto="0 0 -0.04 0 0 -0.28790000000000004" size="0.03" class="body_col"/>
        <body name="LF_calf" pos="0 0 -0.3279">
          <joint name="LF_knee" axis="0 1 0" range="-2.792527 0.0" armature="0.0561"/>
          <inertial pos="0 0 -0.15" mass="0.61" diaginertia="0.0062 0.0062 0.0003"/>
          <geom name="LF_calf_geom" type="capsule" fromto="0 0 -0.03 0 0 -0.298" size="0.018" class="calf_col"/>
          <body name="LF_foot_link" pos="0 0 -0.347">
            <inertial pos="0 0 0" mass="0.01" diaginertia="6e-6 6e-6 6e-6"/>
            <geom name="LF_foot_geom" type="sphere" size="0.039" class="foot_col"/>
            <site name="LF_foot" pos="0 0 0" size="0.01"/>
          </body>
        </body>
      </body>
    </body>
    </body>
  </worldbody>
  <actuator>
    <motor name="RH_roll" joint="RH_roll" ctrlrange="-200.0 200.0" ctrllimited="true"/>
    <motor name="RH_hip" joint="RH_hip" ctrlrange="-200.0 200.0" ctrllimited="true"/>
    <motor name="RH_knee" joint="RH_knee" ctrlrange="-400.0 400.0" ctrllimited="true"/>
    <motor name="LH_roll" joint="LH_roll" ctrlrange="-200.0 200.0" ctrllimited="true"/>
    <motor name="LH_hip" joint="LH_hip" ctrlrange="-200.0 200.0" ctrllimited="true"/>
    <motor name="LH_knee" joint="LH_knee" ctrlrange="-400.0 400.0" ctrllimited="true"/>
    <motor name="RF_roll" joint="RF_roll" ctrlrange="-200.0 200.0" ctrllimited="true"/>
    <motor name="RF_hip" joint="RF_hip" ctrlrange="-200.0 200.0" ctrllimited="true"/>
    <motor name="RF_knee" joint="RF_knee" ctrlrange="-400.0 400.0" ctrllimited="true"/>
    <motor name="LF_roll" joint="LF_roll" ctrlrange="-200.0 200.0" ctrllimited="true"/>
    <motor name="LF_hip" joint="LF_hip" ctrlrange="-200.0 200.0" ctrllimited="true"/>
    <motor name="LF_knee" joint="LF_knee" ctrlrange="-400.0 400.0" ctrllimited="true"/>
  </actuator>
  <sensor>
    <framequat name="imu_quat" objtype="site" objname="imu"/>
    <gyro name="imu_gyro" site="imu"/>
    <accelerometer name="imu_acc" site="imu"/>
  </sensor>
  <keyframe>
    <key name="nominal" qpos="0 0 0.60 1 0 0 0 0.0 0.65 -1.3 0.0 0.65 -1.3 0.0 0.65 -1.3 0.0 0.65 -1.3"/>
  </keyframe>
</mujoco>
