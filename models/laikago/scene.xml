<!--
  Laikago box-jump scene: floor, one obstacle box spanning 4 m of width, a
  visual-only green goal site, a side camera and the keyframe "home".

  The obstacle is written at the tallest height the task allows (0.60 m) so that
  every bound MuJoCo precomputes from it (rbound, aabb) is an upper bound;
  tasks.with_box_height resizes it at run time (top at h, bottom on the floor).
  Its contacts are stiff (solref 0.005, solimp 0.99-0.999) and win over the robot's (priority 2):
  with MuJoCo's default soft contacts a strong leg pressed into the box's edge sank up to 7.4 cm
  into it, which the search exploited; now a 0.3 m drop onto it sinks under 5 mm (tests/test_tasks.py).

  Solver options (MJX cost is dominated by the constraint solver): Newton, iterations 4,
  ls_iterations 4, pyramidal cone, dense jacobian, Euler with eulerdamp. Measured with
  benchmarks/tuning.py (error = largest qpos difference over 200 steps of calm random knots
  against float64 C MuJoCo at iterations 100; benchmarks/NOTES.md items 6 and 8):
    one H100, MJX, population 4096:
      iterations 4, ls 8: 1.44M env-steps/s, error 6.1e-5
      iterations 4, ls 4: 1.74M env-steps/s, error 6.1e-5   <- kept
      iterations 2, ls 4: 2.52M env-steps/s, error 2.4e-2   (a different motion)
    2-core CPU, MJX, population 32: iterations 1 moves qpos by 1.1, 2 by 2.2e-2, 4 by 1.2e-6.
  Fewer solver iterations are faster but change the motion.
-->
<mujoco model="laikago_jump">
  <include file="laikago.xml"/>

  <option timestep="0.002" iterations="4" ls_iterations="4" solver="Newton"
          cone="pyramidal" jacobian="dense" integrator="Euler">
    <flag eulerdamp="enable"/>
  </option>

  <visual>
    <headlight diffuse="0.6 0.6 0.6" ambient="0.3 0.3 0.3" specular="0 0 0"/>
    <global offwidth="1280" offheight="720" azimuth="90" elevation="-15"/>
  </visual>

  <asset>
    <texture type="skybox" builtin="gradient" rgb1="0.55 0.7 0.85" rgb2="0.95 0.95 0.95" width="256" height="256"/>
    <texture name="grid" type="2d" builtin="checker" rgb1="0.82 0.82 0.82" rgb2="0.7 0.7 0.7"
             width="256" height="256" mark="edge" markrgb="0.6 0.6 0.6"/>
    <material name="grid" texture="grid" texrepeat="8 8" reflectance="0"/>
    <material name="obstacle" rgba="0.72 0.52 0.33 1"/>
  </asset>

  <worldbody>
    <light pos="0.7 -1.5 3" dir="0 0.4 -1" directional="true" castshadow="false"/>
    <geom name="floor" type="plane" size="0 0 0.05" material="grid" contype="0" conaffinity="1"
          friction="1.0 0.005 0.0001"/>
    <!-- front face at x = 0.40 m, far face at x = 0.90 m; 4 m wide -->
    <geom name="obstacle" type="box" pos="0.65 0 0.30" size="0.25 2.0 0.30" material="obstacle"
          solref="0.005 1" solimp="0.99 0.999 0.001" priority="2"
          contype="0" conaffinity="3" friction="1.0 0.005 0.0001"/>
    <site name="goal" type="sphere" pos="1.45 0 0.48" size="0.06" rgba="0.1 0.85 0.2 0.6"/>
    <!-- low side view, 8 degrees down: heights read true against the box. Pictures draw the box
         1.1 m wide (mjx_curriculum.render) so that its near face hides nothing of the robot. -->
    <camera name="side" pos="0.75 -3.17 0.80" xyaxes="1 0 0 0 0.139 0.990" fovy="45"/>
  </worldbody>

  <keyframe>
    <!-- standing: thigh 0.4346 rad, calf -0.8692 rad puts the feet 0.4535 m below the hips -->
    <key name="home"
         qpos="0 0 0.48 1 0 0 0
               0 0.4346 -0.8692  0 0.4346 -0.8692  0 0.4346 -0.8692  0 0.4346 -0.8692"
         ctrl="0 0.4346 -0.8692  0 0.4346 -0.8692  0 0.4346 -0.8692  0 0.4346 -0.8692"/>
  </keyframe>
</mujoco>
