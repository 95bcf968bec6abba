<!--
  Half-cheetah box-jump scene: floor, one obstacle box (4 m wide, though the
  robot is planar), a visual-only green goal site, a side camera and keyframe "home".

  Timing: physics timestep 0.005 s (200 Hz); the controller sets ctrl every
  physics step, so the control rate is 200 Hz too.

  The obstacle is written at the tallest height the task allows (0.80 m);
  tasks.with_box_height resizes it at run time (top at h, bottom on the floor).
-->
<mujoco model="half_cheetah_jump">
  <include file="half_cheetah.xml"/>

  <!-- Solver options as measured for the Laikago (models/laikago/scene.xml, benchmarks/NOTES.md item 6):
       iterations 4, ls_iterations 8 is the cheapest setting whose motion matches a converged solve there.
       Not measured separately on the cheetah. -->
  <option timestep="0.005" iterations="4" ls_iterations="8" solver="Newton"
          cone="pyramidal" jacobian="dense" integrator="Euler">
    <flag eulerdamp="enable"/>
  </option>

  <visual>
    <headlight diffuse="0.6 0.6 0.6" ambient="0.3 0.3 0.3" specular="0 0 0"/>
    <global offwidth="1280" offheight="720"/>
  </visual>

  <asset>
    <texture type="skybox" builtin="gradient" rgb1="0.55 0.7 0.85" rgb2="0.95 0.95 0.95" width="256" height="256"/>
    <texture name="grid" type="2d" builtin="checker" rgb1="0.82 0.82 0.82" rgb2="0.7 0.7 0.7"
             width="256" height="256" mark="edge" markrgb="0.6 0.6 0.6"/>
    <material name="grid" texture="grid" texrepeat="8 8" reflectance="0"/>
    <material name="obstacle" rgba="0.72 0.52 0.33 1"/>
  </asset>

  <worldbody>
    <light pos="1.2 -1.5 3" dir="0 0.4 -1" directional="true" castshadow="false"/>
    <geom name="floor" type="plane" size="0 0 0.05" material="grid" contype="0" conaffinity="1"
          friction="0.8 0.1 0.1"/>
    <!-- front face at x = 0.90 m, far face at x = 1.50 m -->
    <geom name="obstacle" type="box" pos="1.2 0 0.40" size="0.30 2.0 0.40" material="obstacle"
          contype="0" conaffinity="1" friction="0.8 0.1 0.1"/>
    <site name="goal" type="sphere" pos="2.6 0 0.571" size="0.08" rgba="0.1 0.85 0.2 0.6"/>
    <!-- low side view, 8 degrees down; pictures draw the box 1.1 m wide (mjx_curriculum.render) -->
    <camera name="side" pos="1.3 -4.16 1.03" xyaxes="1 0 0 0 0.139 0.990" fovy="45"/>
  </worldbody>

  <keyframe>
    <!-- the pose the robot settles into with zero torque (torso 0.571 m above the floor) -->
    <key name="home" qpos="0 -0.1289 0.0512 0.0299 0.0643 -0.0178 -0.0535 -0.1350 -0.1261" ctrl="0 0 0 0 0 0"/>
  </keyframe>
</mujoco>
