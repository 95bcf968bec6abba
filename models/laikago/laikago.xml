<!--
  Laikago quadruped (Unitree), written for this project from the robot's
  published facts: trunk 13.7 kg; per leg hip 1.10 kg, thigh 1.53 kg, calf 0.24 kg;
  hip joints at x = +/-0.219 m, y = +/-0.0875 m; thigh offset 0.037 m; thigh and
  calf 0.25 m each; foot sphere radius 0.0265 m; joint ranges hip -50..60 deg,
  thigh -30..225 deg, calf -159..-35 deg; torque limits hip 20 N m, thigh and calf 55 N m.

  Every angle in this file is in radians (compiler angle="radian"), joint ranges too.
  Inertias are those of the primitive solids the geoms draw (box, cylinder, rods).

  Collision filtering (contype / conaffinity bits):
    bit 0 (1): floor and obstacle accept it  -> feet, trunk
    bit 1 (2): only the obstacle accepts it  -> shanks (a capsule from the knee to just above
               the foot, so no lower leg can pass through the box's edge: with knee spheres
               alone, found solutions swept their shanks up to 5.7 cm into the box)
  The trunk carries both bits, so a failed jump is stopped by the box and a fall by the floor.
  Visual geoms are group 1 with contype = conaffinity = 0: MJX never sees them as pairs.
-->
<mujoco model="laikago">
  <compiler angle="radian" autolimits="true"/>

  <default>
    <default class="laikago">
      <joint damping="0.5" armature="0.01" frictionloss="0"/>
      <geom contype="0" conaffinity="0" condim="3" friction="1.0 0.005 0.0001"/>
      <position kp="100" kv="2" inheritrange="1"/>
      <default class="visual">
        <geom group="1" contype="0" conaffinity="0" density="0" rgba="0.2 0.2 0.22 1"/>
      </default>
      <default class="foot">
        <geom type="sphere" size="0.0265" contype="1" conaffinity="0" priority="1"
              friction="1.0 0.005 0.0001" rgba="0.1 0.1 0.1 1"/>
      </default>
      <default class="shank">
        <geom type="capsule" fromto="0 0 0 0 0 -0.22" size="0.02" contype="2" conaffinity="0" group="3"
              rgba="0.8 0.3 0.3 0.5"/>
      </default>
      <default class="hip">
        <joint axis="1 0 0" range="-0.872665 1.047198"/>
      </default>
      <default class="thigh">
        <joint axis="0 1 0" range="-0.523599 3.926991"/>
      </default>
      <default class="calf">
        <joint axis="0 1 0" range="-2.775074 -0.610865"/>
      </default>
    </default>
  </default>

  <worldbody>
    <body name="trunk" pos="0 0 0.48" childclass="laikago">
      <freejoint name="root"/>
      <!-- uniform box 0.54 x 0.18 x 0.12 m of 13.7 kg -->
      <inertial pos="0 0 0" mass="13.7" diaginertia="0.05343 0.34935 0.36990"/>
      <geom name="trunk_visual" class="visual" type="box" size="0.27 0.09 0.06" rgba="0.75 0.75 0.78 1"/>
      <geom name="trunk_collision" type="capsule" fromto="-0.22 0 0 0.22 0 0" size="0.07"
            contype="3" conaffinity="0" group="3" rgba="0.3 0.6 0.9 0.3"/>
      <site name="torso" pos="0 0 0" size="0.01" rgba="1 0 0 1"/>

      <body name="FR_hip" pos="0.219 -0.0875 0">
        <inertial pos="0 0 0" mass="1.10" diaginertia="0.00111 0.001144 0.001144"/>
        <joint name="FR_hip" class="hip"/>
        <geom class="visual" type="cylinder" size="0.045 0.04" quat="0.707107 0 0.707107 0"/>
        <body name="FR_thigh" pos="0 -0.037 0">
          <inertial pos="0 0 -0.1" mass="1.53" diaginertia="0.00821 0.00821 0.000478"/>
          <joint name="FR_thigh" class="thigh"/>
          <geom class="visual" type="capsule" fromto="0 0 0 0 0 -0.25" size="0.025"/>
          <body name="FR_calf" pos="0 0 -0.25">
            <inertial pos="0 0 -0.125" mass="0.24" diaginertia="0.001263 0.001263 0.000027"/>
            <joint name="FR_calf" class="calf"/>
            <geom class="visual" type="capsule" fromto="0 0 0 0 0 -0.25" size="0.015"/>
            <geom name="FR_shank" class="shank"/>
            <geom name="FR_foot" class="foot" pos="0 0 -0.25"/>
          </body>
        </body>
      </body>

      <body name="FL_hip" pos="0.219 0.0875 0">
        <inertial pos="0 0 0" mass="1.10" diaginertia="0.00111 0.001144 0.001144"/>
        <joint name="FL_hip" class="hip"/>
        <geom class="visual" type="cylinder" size="0.045 0.04" quat="0.707107 0 0.707107 0"/>
        <body name="FL_thigh" pos="0 0.037 0">
          <inertial pos="0 0 -0.1" mass="1.53" diaginertia="0.00821 0.00821 0.000478"/>
          <joint name="FL_thigh" class="thigh"/>
          <geom class="visual" type="capsule" fromto="0 0 0 0 0 -0.25" size="0.025"/>
          <body name="FL_calf" pos="0 0 -0.25">
            <inertial pos="0 0 -0.125" mass="0.24" diaginertia="0.001263 0.001263 0.000027"/>
            <joint name="FL_calf" class="calf"/>
            <geom class="visual" type="capsule" fromto="0 0 0 0 0 -0.25" size="0.015"/>
            <geom name="FL_shank" class="shank"/>
            <geom name="FL_foot" class="foot" pos="0 0 -0.25"/>
          </body>
        </body>
      </body>

      <body name="RR_hip" pos="-0.219 -0.0875 0">
        <inertial pos="0 0 0" mass="1.10" diaginertia="0.00111 0.001144 0.001144"/>
        <joint name="RR_hip" class="hip"/>
        <geom class="visual" type="cylinder" size="0.045 0.04" quat="0.707107 0 0.707107 0"/>
        <body name="RR_thigh" pos="0 -0.037 0">
          <inertial pos="0 0 -0.1" mass="1.53" diaginertia="0.00821 0.00821 0.000478"/>
          <joint name="RR_thigh" class="thigh"/>
          <geom class="visual" type="capsule" fromto="0 0 0 0 0 -0.25" size="0.025"/>
          <body name="RR_calf" pos="0 0 -0.25">
            <inertial pos="0 0 -0.125" mass="0.24" diaginertia="0.001263 0.001263 0.000027"/>
            <joint name="RR_calf" class="calf"/>
            <geom class="visual" type="capsule" fromto="0 0 0 0 0 -0.25" size="0.015"/>
            <geom name="RR_shank" class="shank"/>
            <geom name="RR_foot" class="foot" pos="0 0 -0.25"/>
          </body>
        </body>
      </body>

      <body name="RL_hip" pos="-0.219 0.0875 0">
        <inertial pos="0 0 0" mass="1.10" diaginertia="0.00111 0.001144 0.001144"/>
        <joint name="RL_hip" class="hip"/>
        <geom class="visual" type="cylinder" size="0.045 0.04" quat="0.707107 0 0.707107 0"/>
        <body name="RL_thigh" pos="0 0.037 0">
          <inertial pos="0 0 -0.1" mass="1.53" diaginertia="0.00821 0.00821 0.000478"/>
          <joint name="RL_thigh" class="thigh"/>
          <geom class="visual" type="capsule" fromto="0 0 0 0 0 -0.25" size="0.025"/>
          <body name="RL_calf" pos="0 0 -0.25">
            <inertial pos="0 0 -0.125" mass="0.24" diaginertia="0.001263 0.001263 0.000027"/>
            <joint name="RL_calf" class="calf"/>
            <geom class="visual" type="capsule" fromto="0 0 0 0 0 -0.25" size="0.015"/>
            <geom name="RL_shank" class="shank"/>
            <geom name="RL_foot" class="foot" pos="0 0 -0.25"/>
          </body>
        </body>
      </body>
    </body>
  </worldbody>

  <!-- Position servos: kp 100 N m/rad, kv 2 N m s/rad, torque clipped to the motor limits.
       ctrlrange is inherited from the joint range (radians). -->
  <actuator>
    <position class="laikago" name="FR_hip"   joint="FR_hip"   forcerange="-20 20"/>
    <position class="laikago" name="FR_thigh" joint="FR_thigh" forcerange="-55 55"/>
    <position class="laikago" name="FR_calf"  joint="FR_calf"  forcerange="-55 55"/>
    <position class="laikago" name="FL_hip"   joint="FL_hip"   forcerange="-20 20"/>
    <position class="laikago" name="FL_thigh" joint="FL_thigh" forcerange="-55 55"/>
    <position class="laikago" name="FL_calf"  joint="FL_calf"  forcerange="-55 55"/>
    <position class="laikago" name="RR_hip"   joint="RR_hip"   forcerange="-20 20"/>
    <position class="laikago" name="RR_thigh" joint="RR_thigh" forcerange="-55 55"/>
    <position class="laikago" name="RR_calf"  joint="RR_calf"  forcerange="-55 55"/>
    <position class="laikago" name="RL_hip"   joint="RL_hip"   forcerange="-20 20"/>
    <position class="laikago" name="RL_thigh" joint="RL_thigh" forcerange="-55 55"/>
    <position class="laikago" name="RL_calf"  joint="RL_calf"  forcerange="-55 55"/>
  </actuator>
</mujoco>
