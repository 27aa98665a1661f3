<!--
  Qolo scene: floor, lights and cameras around the robot-only model (menagerie style).
  sim/world.py loads this file with MjSpec and adds pedestrians, static obstacles and the LIDAR ring.
-->
<mujoco model="qolo_scene">
  <include file="qolo.xml"/>

  <statistic center="0 0 0.5" extent="6"/>

  <visual>
    <headlight diffuse="0.6 0.6 0.6" ambient="0.3 0.3 0.3" specular="0 0 0"/>
    <global azimuth="120" elevation="-25" offwidth="1280" offheight="960"/>
    <quality shadowsize="2048"/>
  </visual>

  <asset>
    <texture name="skybox" type="skybox" builtin="gradient" rgb1="0.3 0.5 0.7" rgb2="0 0 0"
             width="512" height="3072"/>
    <texture name="groundplane" type="2d" builtin="checker" mark="edge" rgb1="0.2 0.3 0.4"
             rgb2="0.1 0.2 0.3" markrgb="0.8 0.8 0.8" width="300" height="300"/>
    <material name="groundplane" texture="groundplane" texuniform="true" texrepeat="1 1"
              reflectance="0.0"/>
    <material name="pedestrian" rgba="0.95 0.75 0.2 1"/>
    <material name="target" rgba="0.1 0.8 0.2 1"/>
    <material name="obstacle" rgba="0.55 0.35 0.3 1"/>
  </asset>

  <worldbody>
    <light name="sun" pos="0 0 8" dir="0 0 -1" directional="true"/>
    <geom name="floor" type="plane" size="0 0 0.05" material="groundplane" group="2"
          contype="1" conaffinity="1" friction="1.0 0.005 0.0001"/>
    <camera name="top" pos="0 0 14" xyaxes="1 0 0 0 1 0" fovy="60"/>
  </worldbody>
</mujoco>
