<!-- The tabletop world: a table whose top is the plane z = 0 (the table frame is the world
     frame, metres), lights, a depth camera placed at run time, and a parallel-jaw gripper:
     a free wrist welded to a mocap target (soft, so contacts stay bounded) carrying two
     position-controlled sliding fingers with a bounded force. Objects are added in code
     (envs/scene.py) as free bodies: a visual mesh plus convex collision pieces. -->
<mujoco model="ove6d_tabletop">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="0.002" cone="elliptic" impratio="10" integrator="implicitfast"
          noslip_iterations="2" sleep_tolerance="0.005">
    <!-- Objects at rest (slower than 5 mm/s, the settle threshold, for 10 steps) sleep:
         collision and dynamics skip them until something awake touches them, so a settled
         pile costs almost nothing per step. -->
    <flag sleep="enable"/>
  </option>
  <visual>
    <global offwidth="640" offheight="480"/>
    <headlight ambient="0.35 0.35 0.35" diffuse="0.5 0.5 0.5"/>
    <map znear="0.01" zfar="50"/>
  </visual>
  <statistic extent="1" center="0 0 0"/>

  <default>
    <geom solref="0.004 1" solimp="0.95 0.99 0.001"/>
    <default class="gripper">
      <geom rgba="0.25 0.25 0.3 1" contype="2" conaffinity="1" condim="4" friction="1 0.02 0.002"/>
      <default class="pad">
        <geom rgba="0.15 0.15 0.15 1" condim="6" friction="1.5 0.05 0.005"/>
      </default>
    </default>
  </default>

  <worldbody>
    <light name="key" pos="0.6 -0.6 2.0" dir="-0.3 0.3 -1" directional="true" diffuse="0.5 0.5 0.5"/>
    <geom name="floor" type="plane" size="3 3 0.1" pos="0 0 -0.75" rgba="0.5 0.5 0.5 1"
          contype="1" conaffinity="1"/>
    <body name="table" pos="0 0 -0.025">
      <geom name="table_top" type="box" size="0.4 0.4 0.025" rgba="0.55 0.45 0.35 1"
            contype="1" conaffinity="1" condim="4" friction="0.8 0.02 0.002"/>
    </body>
    <!-- The depth camera rides a mocap body: with sleeping enabled MuJoCo computes the poses
         of static (world-attached) elements only when mjData is reset. -->
    <body name="camera_mount" mocap="true" pos="0 -1 1" xyaxes="1 0 0 0 0.7 0.7">
      <camera name="sensor"/>
    </body>

    <body name="wrist_target" mocap="true" pos="0 0 0.4"/>
    <body name="wrist" pos="0 0 0.4" gravcomp="1">
      <freejoint name="wrist"/>
      <geom name="palm" class="gripper" type="box" size="0.025 0.08 0.015" mass="0.4"/>
      <body name="finger_left" pos="0 0.066 -0.055" gravcomp="1">
        <joint name="finger_left" type="slide" axis="0 -1 0" range="0 0.064" damping="5"
               solreflimit="0.002 1"/>
        <geom name="pad_left" class="pad" type="box" size="0.012 0.006 0.04" mass="0.05"/>
      </body>
      <body name="finger_right" pos="0 -0.066 -0.055" gravcomp="1">
        <joint name="finger_right" type="slide" axis="0 1 0" range="0 0.064" damping="5"
               solreflimit="0.002 1"/>
        <geom name="pad_right" class="pad" type="box" size="0.012 0.006 0.04" mass="0.05"/>
      </body>
    </body>
  </worldbody>

  <equality>
    <weld name="wrist_to_target" body1="wrist_target" body2="wrist" solref="0.01 1"/>
  </equality>

  <actuator>
    <position name="finger_left" joint="finger_left" kp="800" forcerange="-40 40"
              ctrlrange="0 0.064"/>
    <position name="finger_right" joint="finger_right" kp="800" forcerange="-40 40"
              ctrlrange="0 0.064"/>
  </actuator>
</mujoco>
