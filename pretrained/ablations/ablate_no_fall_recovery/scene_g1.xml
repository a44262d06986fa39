<!-- rgmt's G1 scene: the robot on a flat floor, with the simulation settings used across rgmt
     (physics dt 0.005 s; with decimation 4 the policy runs at 50 Hz; Newton solver, 10 iterations). -->
<mujoco model="rgmt_g1_scene">
  <include file="g1.xml"/>

  <option timestep="0.005" integrator="implicitfast" solver="Newton" iterations="10" ls_iterations="20"/>
  <size memory="10M"/>

  <statistic center="0 0 0.7" extent="1.6"/>
  <visual>
    <headlight diffuse="0.6 0.6 0.6" ambient="0.35 0.35 0.35" specular="0 0 0"/>
    <global azimuth="140" elevation="-20" offwidth="1280" offheight="720"/>
    <quality shadowsize="4096"/>
  </visual>

  <asset>
    <texture type="skybox" builtin="gradient" rgb1="0.55 0.7 0.9" rgb2="0.1 0.12 0.18" width="256" height="256"/>
    <texture type="2d" name="floor_grid" builtin="checker" mark="edge" rgb1="0.22 0.25 0.29" rgb2="0.16 0.18 0.21"
             markrgb="0.5 0.5 0.5" width="300" height="300"/>
    <material name="floor" texture="floor_grid" texuniform="true" texrepeat="4 4" reflectance="0.05"/>
  </asset>

  <worldbody>
    <light name="sun" pos="0 0 4" dir="0 0.3 -1" directional="true" castshadow="true"/>
    <!-- Foot geoms have priority 1 and use their own friction (0.6); other robot geoms touching
         the floor get condim 3 and friction 1.0 by MuJoCo's max rule (knees, hands, torso when kneeling
         or lying, so a fallen robot does not slide). -->
    <geom name="floor" type="plane" size="0 0 0.05" material="floor" condim="3" friction="1 0.005 0.0001"/>
  </worldbody>

  <!-- Bent-knee stand (rgmt.robot.g1.DEFAULT_JOINT_POS, pelvis z 0.76); ctrl holds the pose. -->
  <keyframe>
    <key name="stand"
         qpos="0 0 0.76 1 0 0 0
               -0.312 0 0 0.669 -0.363 0  -0.312 0 0 0.669 -0.363 0  0 0 0
               0.2 0.2 0 0.6 0 0 0  0.2 -0.2 0 0.6 0 0 0"
         ctrl="-0.312 0 0 0.669 -0.363 0  -0.312 0 0 0.669 -0.363 0  0 0 0
               0.2 0.2 0 0.6 0 0 0  0.2 -0.2 0 0.6 0 0 0"/>
  </keyframe>
</mujoco>
