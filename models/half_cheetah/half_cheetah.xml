<!--
  Planar half-cheetah, the classic model: a 1 m torso capsule with a head, a back
  and a front leg of three hinges each (thigh, shin, foot), and a planar root
  (slide x, slide z, hinge y). Joint ranges, stiffness, damping and motor gears
  (120/90/60/120/60/30, ctrlrange +/-1) follow the classic values.

  Angles are radians (compiler angle="radian"). Masses come from the geoms (inertiafromgeom),
  density 660.885 kg/m^3 so the robot weighs 14 kg.

  Collision filtering: every body geom has contype 1, conaffinity 0; the floor
  and the obstacle accept bit 0. No self-collisions.
-->
<mujoco model="half_cheetah">
  <compiler angle="radian" autolimits="true" inertiafromgeom="true"/>

  <default>
    <default class="cheetah">
      <joint limited="true" damping="0.01" armature="0.1" stiffness="8"
             solimplimit="0 0.8 0.03" solreflimit="0.02 1"/>
      <geom type="capsule" size="0.046" density="660.885" contype="1" conaffinity="0" condim="3"
            friction="0.4 0.1 0.1" solimp="0 0.8 0.01" solref="0.02 1" rgba="0.8 0.6 0.4 1"/>
      <!-- forcerange equals the ctrlrange: it changes nothing at force_scale 1 and lets a
           curriculum scale the motors through actuator_forcerange -->
      <motor ctrlrange="-1 1" forcerange="-1 1"/>
    </default>
  </default>

  <worldbody>
    <body name="torso" pos="0 0 0.7" childclass="cheetah">
      <joint name="rootx" type="slide" axis="1 0 0" limited="false" armature="0" damping="0" stiffness="0"/>
      <joint name="rootz" type="slide" axis="0 0 1" limited="false" armature="0" damping="0" stiffness="0"/>
      <joint name="rooty" type="hinge" axis="0 1 0" limited="false" armature="0" damping="0" stiffness="0"/>
      <geom name="torso" fromto="-0.5 0 0 0.5 0 0"/>
      <geom name="head" pos="0.6 0 0.1" axisangle="0 1 0 0.87" size="0.046 0.15"/>
      <site name="torso" pos="0 0 0" size="0.01" rgba="1 0 0 1"/>
      <body name="bthigh" pos="-0.5 0 0">
        <joint name="bthigh" type="hinge" axis="0 1 0" range="-0.52 1.05" stiffness="240" damping="6"/>
        <geom name="bthigh" pos="0.1 0 -0.13" axisangle="0 1 0 -3.8" size="0.046 0.145"/>
        <body name="bshin" pos="0.16 0 -0.25">
          <joint name="bshin" type="hinge" axis="0 1 0" range="-0.785 0.785" stiffness="180" damping="4.5"/>
          <geom name="bshin" pos="-0.14 0 -0.07" axisangle="0 1 0 -2.03" size="0.046 0.15" rgba="0.9 0.6 0.6 1"/>
          <body name="bfoot" pos="-0.28 0 -0.14">
            <joint name="bfoot" type="hinge" axis="0 1 0" range="-0.4 0.785" stiffness="120" damping="3"/>
            <geom name="bfoot" pos="0.03 0 -0.097" axisangle="0 1 0 -0.27" size="0.046 0.094" rgba="0.9 0.6 0.6 1"/>
          </body>
        </body>
      </body>
      <body name="fthigh" pos="0.5 0 0">
        <joint name="fthigh" type="hinge" axis="0 1 0" range="-1 0.7" stiffness="180" damping="4.5"/>
        <geom name="fthigh" pos="-0.07 0 -0.12" axisangle="0 1 0 0.52" size="0.046 0.133"/>
        <body name="fshin" pos="-0.14 0 -0.24">
          <joint name="fshin" type="hinge" axis="0 1 0" range="-1.2 0.87" stiffness="120" damping="3"/>
          <geom name="fshin" pos="0.065 0 -0.09" axisangle="0 1 0 -0.6" size="0.046 0.106" rgba="0.9 0.6 0.6 1"/>
          <body name="ffoot" pos="0.13 0 -0.18">
            <joint name="ffoot" type="hinge" axis="0 1 0" range="-0.5 0.5" stiffness="60" damping="1.5"/>
            <geom name="ffoot" pos="0.045 0 -0.07" axisangle="0 1 0 -0.6" size="0.046 0.07" rgba="0.9 0.6 0.6 1"/>
          </body>
        </body>
      </body>
    </body>
  </worldbody>

  <actuator>
    <motor class="cheetah" name="bthigh" joint="bthigh" gear="120"/>
    <motor class="cheetah" name="bshin"  joint="bshin"  gear="90"/>
    <motor class="cheetah" name="bfoot"  joint="bfoot"  gear="60"/>
    <motor class="cheetah" name="fthigh" joint="fthigh" gear="120"/>
    <motor class="cheetah" name="fshin"  joint="fshin"  gear="60"/>
    <motor class="cheetah" name="ffoot"  joint="ffoot"  gear="30"/>
  </actuator>
</mujoco>
