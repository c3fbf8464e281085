<!-- HOUND on flat ground: the robot file plus a floor and a light. -->
<mujoco model="hound_scene">
  <include file="hound.xml"/>
  <worldbody>
    <light name="sun" pos="0 0 4" dir="0 0 -1" directional="true"/>
    <geom name="floor" type="plane" size="0 0 0.05" contype="1" conaffinity="2" friction="0.9 0.02 0.01" rgba="0.8 0.8 0.8 1"/>
  </worldbody>
</mujoco>
