<!--
  Qolo: a compact differential-drive standing wheelchair (EPFL LASA / CrowdBot).
  Robot-only model in mujoco_menagerie style; assets/scene.xml adds floor, light and cameras.

  Frames follow REP-103: x forward, y left, z up. The body frame "base_link" sits on the ground
  below the midpoint of the driven-wheel axle.
  Public parameters (DESIGN §3, USERS.md): wheel radius 0.152 m, track 0.548 m, mass ≈ 53 kg
  (≈ 120 kg with a user), footprint capsule front centre +0.05 m, rear centre −0.50 m, radius 0.40 m,
  front LIDAR at x +0.035 m, h 0.465 m; rear LIDAR at x −0.516 m, h 0.363 m, yawed 180°.

  Collision bits (contype / conaffinity):
    floor 1/1; wheels and castors 1/1 (floor only);
    footprint 2/12 (pedestrians and static obstacles);
    low body 0/16 (static obstacles lower than the capsule axis only);
    pedestrians 4/2, static obstacles 8/2 and low ones 24/2 are added by sim/world.py.
  The footprint capsule's lowest point is 0.15 m above the floor and its reach shrinks below its
  axis (z 0.55 m), so a low obstacle would pass under it.  The low body fills that space: the
  footprint's outline from 1 cm above the floor up to the capsule axis, enclosing the wheels,
  castors and base.  It touches only obstacles lower than the capsule axis; a taller one meets the
  capsule's full outline, alone as before, and the floor and pedestrians never touch it.
  Obstacles lower than 2 cm are refused by sim/config.py (Qolo rolls over them).
  Geom groups: 1 = robot visual, 3 = robot collision. LIDAR rays see group 0 only,
  so the robot never sees itself.
-->
<mujoco model="qolo">
  <compiler angle="radian" autolimits="true"/>

  <option timestep="0.002" integrator="implicitfast"/>

  <default>
    <default class="qolo">
      <default class="visual">
        <geom group="1" contype="0" conaffinity="0" density="0"/>
      </default>
      <default class="collision">
        <geom group="3"/>
        <default class="wheel_collision">
          <!-- Sphere wheels: one contact point per wheel (a cylinder-plane contact gives two
               points that scrub in turns, ≈10 % yaw loss). -->
          <geom type="sphere" size="0.152" contype="1" conaffinity="1" friction="1.0 0.005 0.0001"
                condim="3" mass="2.5"/>
        </default>
        <default class="castor_collision">
          <!-- Frictionless castor: condim 1 and priority 1, or the pair's friction mixes by max. -->
          <geom type="sphere" size="0.04" contype="1" conaffinity="1" condim="1" priority="1"
                friction="0 0 0" mass="0.5"/>
        </default>
        <default class="low_body">
          <!-- The footprint's outline below the capsule axis, against low obstacles only. -->
          <geom contype="0" conaffinity="16" condim="3" density="0" friction="0.6 0.005 0.0001"
                rgba="0.2 0.6 1 0.15"/>
        </default>
        <default class="footprint">
          <geom type="capsule" size="0.40" contype="2" conaffinity="12" condim="3" density="0"
                friction="0.6 0.005 0.0001" rgba="0.2 0.6 1 0.15"/>
        </default>
      </default>
      <default class="wheel_joint">
        <joint type="hinge" axis="0 1 0" armature="0.1" damping="0.05" frictionloss="0"/>
      </default>
      <default class="wheel_drive">
        <!-- Velocity servo on the wheel: kv in N·m·s/rad, ctrl in rad/s.
             ctrlrange covers |v| ≤ 1.5 m/s plus |ω| ≤ 3 rad/s: (1.5 + 3·0.274)/0.152 ≈ 15.3 rad/s. -->
        <velocity kv="100" ctrlrange="-16 16" forcerange="-80 80"/>
      </default>
      <default class="lidar_mount">
        <site type="box" size="0.03 0.03 0.02" group="1" rgba="0.1 0.1 0.1 1"/>
      </default>
    </default>
  </default>

  <asset>
    <material name="qolo_body" rgba="0.85 0.85 0.88 1"/>
    <material name="qolo_dark" rgba="0.15 0.15 0.18 1"/>
    <material name="qolo_accent" rgba="0.9 0.35 0.1 1"/>
  </asset>

  <worldbody>
    <body name="base_link" childclass="qolo" pos="0 0 0">
      <freejoint name="root"/>
      <!-- Chassis 47 kg + wheels 2×2.5 kg + castors 2×0.5 kg = 53 kg (public figure ≈ 53 kg). -->
      <inertial pos="-0.20 0 0.45" mass="47.0" diaginertia="3.2 3.0 1.6"/>

      <!-- Visual: base plate, column, seat/backrest, knee pads, LIDAR housings. -->
      <geom name="base_plate_visual" class="visual" type="box" size="0.33 0.26 0.04"
            pos="-0.22 0 0.12" material="qolo_dark"/>
      <geom name="column_visual" class="visual" type="box" size="0.08 0.18 0.32"
            pos="-0.30 0 0.48" material="qolo_body"/>
      <geom name="seat_visual" class="visual" type="box" size="0.18 0.22 0.04"
            pos="-0.22 0 0.82" material="qolo_accent"/>
      <geom name="backrest_visual" class="visual" type="box" size="0.04 0.22 0.22"
            pos="-0.42 0 1.05" material="qolo_accent"/>
      <geom name="knee_pad_visual" class="visual" type="box" size="0.04 0.18 0.06"
            pos="0.02 0 0.62" material="qolo_dark"/>
      <geom name="front_lidar_visual" class="visual" type="cylinder" size="0.04 0.035"
            pos="0.035 0 0.465" material="qolo_dark"/>
      <geom name="rear_lidar_visual" class="visual" type="cylinder" size="0.04 0.035"
            pos="-0.516 0 0.363" material="qolo_dark"/>

      <!-- Collision footprint for people and obstacles (centre-line from x +0.05 to x −0.50). -->
      <geom name="footprint" class="footprint" fromto="0.05 0 0.55 -0.50 0 0.55"/>
      <!-- Low body: a stadium prism (two discs and a box) of the footprint's radius around the
           same centre-line, z 0.01 to 0.55 m (sim/constants.py LOW_BODY_BOTTOM_Z_M). -->
      <geom name="low_body_front" class="low_body" type="cylinder" size="0.40 0.27"
            pos="0.05 0 0.28"/>
      <geom name="low_body_middle" class="low_body" type="box" size="0.275 0.40 0.27"
            pos="-0.225 0 0.28"/>
      <geom name="low_body_rear" class="low_body" type="cylinder" size="0.40 0.27"
            pos="-0.50 0 0.28"/>

      <!-- Frictionless rear castors. -->
      <geom name="left_castor" class="castor_collision" pos="-0.50 0.20 0.04"/>
      <geom name="right_castor" class="castor_collision" pos="-0.50 -0.20 0.04"/>

      <!-- LIDAR origins. The ring of rangefinder sites is added by sim/robot.py (beam count is
           configurable); these mount sites fix position and orientation. -->
      <site name="front_lidar" class="lidar_mount" pos="0.035 0 0.465"/>
      <site name="rear_lidar" class="lidar_mount" pos="-0.516 0 0.363" euler="0 0 3.141592653589793"/>
      <site name="base_site" type="sphere" size="0.01" group="4" pos="0 0 0"/>

      <camera name="follow" mode="trackcom" pos="-4.0 -3.0 3.5" xyaxes="0.6 -0.8 0 0.45 0.34 0.83"/>
      <camera name="chase" mode="track" pos="-3.5 0 2.2" xyaxes="0 -1 0 0.45 0 0.9"/>

      <body name="left_wheel" pos="0 0.274 0.152">
        <joint name="left_wheel" class="wheel_joint"/>
        <geom name="left_wheel" class="wheel_collision"/>
        <geom name="left_wheel_visual" class="visual" type="cylinder" size="0.152 0.03"
              euler="1.5707963267948966 0 0" material="qolo_dark"/>
      </body>
      <body name="right_wheel" pos="0 -0.274 0.152">
        <joint name="right_wheel" class="wheel_joint"/>
        <geom name="right_wheel" class="wheel_collision"/>
        <geom name="right_wheel_visual" class="visual" type="cylinder" size="0.152 0.03"
              euler="1.5707963267948966 0 0" material="qolo_dark"/>
      </body>
    </body>
  </worldbody>

  <actuator>
    <velocity name="left_wheel" class="wheel_drive" joint="left_wheel"/>
    <velocity name="right_wheel" class="wheel_drive" joint="right_wheel"/>
  </actuator>

  <sensor>
    <framepos name="base_pos" objtype="site" objname="base_site"/>
    <framequat name="base_quat" objtype="site" objname="base_site"/>
    <velocimeter name="base_velocimeter" site="base_site"/>
    <gyro name="base_gyro" site="base_site"/>
    <jointvel name="left_wheel_vel" joint="left_wheel"/>
    <jointvel name="right_wheel_vel" joint="right_wheel"/>
  </sensor>
</mujoco>
