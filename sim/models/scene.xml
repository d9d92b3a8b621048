<!-- AV-ALOHA scene for MuJoCo 2.2: compiler, physics options, defaults, table and the two static
     cameras. sim/src/model.cpp composes the full model from this file, arm.xml (once per side),
     av_arm.xml (left out in the 2-arm variant) and one task_*.xml. Numbers: shared docs
     avaloha_facts.md sections 1-3. Primitive geoms only: no meshes, cheap to render and collide. -->
<mujoco model="avaloha">
  <compiler angle="radian" autolimits="true"/>
  <!-- Euler with elliptic cones and impratio 100, as the authors' model. Their multiccd flag does not
       exist in 2.2; box-box and capsule pairs here use the analytic colliders, which need no
       multi-point CCD. -->
  <option timestep="0.002" integrator="Euler" cone="elliptic" impratio="100" noslip_iterations="3"/>
  <!-- 2.2 preallocates contact and constraint buffers; a full buffer silently drops constraints,
       so they are sized for the busiest task and overflow is treated as an error. Left alone, 2.2
       sizes its stack as about 5 njmax^2 doubles (370 MB, half a second per load); 3 M doubles
       cover the noslip solver's nefc^2 matrix up to about 700 constraint rows. -->
  <size njmax="1000" nconmax="300" nstack="3000000"/>
  <visual>
    <global offwidth="1280" offheight="960"/>
    <quality shadowsize="2048" offsamples="0"/>
    <map znear="0.05"/>
    <headlight diffuse="0.6 0.6 0.6" ambient="0.3 0.3 0.3" specular="0 0 0"/>
    <rgba haze="0.15 0.25 0.35 1"/>
  </visual>
  <statistic center="0 -0.1 0.2" extent="0.6"/>

  <default>
    <default class="vx300s">
      <joint axis="0 1 0"/>
      <site group="4"/>
      <!-- Links: visual and collision in one primitive geom (condim 6 and the authors' friction). -->
      <geom type="capsule" condim="6" friction="1 5e-3 5e-4" solref="0.01 1" rgba="0.15 0.15 0.15 1"
            contype="1" conaffinity="1" group="2"/>
      <default class="waist"><joint axis="0 0 1" range="-3.14158 3.14158" damping="5.76"/></default>
      <default class="shoulder">
        <joint range="-1.5 1.25664" armature="0.395" frictionloss="2.0" damping="20.0"/>
      </default>
      <default class="elbow">
        <joint range="-1.76278 1.6057" armature="0.383" frictionloss="1.15" damping="18.49"/>
      </default>
      <default class="forearm_roll">
        <joint axis="1 0 0" range="-1.57 1.57" armature="0.14" damping="6.78"/>
      </default>
      <default class="wrist_angle">
        <joint range="-1.8675 2.23402" armature="0.008" damping="6.28"/>
      </default>
      <default class="wrist_rotate">
        <joint axis="1 0 0" range="-3.14158 3.14158" damping="1.2"/>
      </default>
      <default class="wrist_1"><joint axis="1 0 0" range="-1.8675 2.23402" armature="0.008" damping="6.28"/></default>
      <default class="wrist_2"><joint axis="0 -1 0" range="-3.14158 3.14158" damping="1.2"/></default>
      <default class="wrist_3"><joint axis="0 0 -1" range="-3.14158 3.14158" damping="1.2"/></default>
      <!-- Finger slide: 0 .. 4.1 cm physical travel. -->
      <default class="finger">
        <joint type="slide" axis="0 0 -1" range="0 0.041" armature="0.243" damping="40"/>
        <geom type="box" rgba="0.3 0.3 0.32 1"/>
      </default>
      <default class="pad"><geom type="sphere" size="0.0006" rgba="0.8 0.2 0.2 1" group="3"/></default>
    </default>
    <!-- Success pins: detected as contacts, never in the solver (gap 100 > margin). -->
    <default class="pin"><geom gap="100" group="3" rgba="1 0 0 0.3" contype="1" conaffinity="1"/></default>
  </default>

  <asset>
    <texture name="grid" type="2d" builtin="checker" width="256" height="256" rgb1="0.52 0.50 0.46"
             rgb2="0.56 0.54 0.50"/>
    <material name="table" texture="grid" texrepeat="6 4" reflectance="0"/>
    <texture name="sky" type="skybox" builtin="gradient" rgb1="0.35 0.4 0.45" rgb2="0.1 0.12 0.15"
             width="64" height="64"/>
    <material name="frame" rgba="0.75 0.76 0.78 1"/>
    <material name="zed" rgba="0.05 0.05 0.05 1"/>
  </asset>

  <worldbody>
    <light name="top" directional="true" pos="0 1 1.5" dir="0 0 -1" diffuse="0.7 0.7 0.7" castshadow="false"/>
    <geom name="floor" type="plane" size="3 3 0.1" pos="0 0 -0.75" rgba="0.3 0.32 0.34 1" contype="0" conaffinity="0"/>
    <!-- Table top: 1.22 x 0.74 x 0.2 m collision box, top face at z = -0.0009. -->
    <geom name="table" type="box" size="0.61 0.37 0.1" pos="0 0 -0.1009" material="table"/>
    <geom name="table_leg_a" type="box" size="0.03 0.03 0.33" pos="-0.55 -0.31 -0.53" rgba="0.3 0.3 0.3 1" contype="0" conaffinity="0"/>
    <geom name="table_leg_b" type="box" size="0.03 0.03 0.33" pos="0.55 -0.31 -0.53" rgba="0.3 0.3 0.3 1" contype="0" conaffinity="0"/>
    <geom name="table_leg_c" type="box" size="0.03 0.03 0.33" pos="-0.55 0.31 -0.53" rgba="0.3 0.3 0.3 1" contype="0" conaffinity="0"/>
    <geom name="table_leg_d" type="box" size="0.03 0.03 0.33" pos="0.55 0.31 -0.53" rgba="0.3 0.3 0.3 1" contype="0" conaffinity="0"/>
    <!-- Aluminium frame carrying the overhead camera (visual: it sits outside the workspace). -->
    <geom name="frame_post_left" type="box" size="0.01 0.01 0.55" pos="-0.6 -0.36 0.5" material="frame" contype="0" conaffinity="0"/>
    <geom name="frame_post_right" type="box" size="0.01 0.01 0.55" pos="0.6 -0.36 0.5" material="frame" contype="0" conaffinity="0"/>
    <geom name="frame_top" type="box" size="0.61 0.01 0.01" pos="0 -0.36 1.05" material="frame" contype="0" conaffinity="0"/>
    <geom name="frame_arm" type="box" size="0.01 0.04 0.01" pos="0 -0.32 1.04" material="frame" contype="0" conaffinity="0"/>
    <!-- Static cameras (RealSense D405 cam_high / cam_low). -->
    <camera name="overhead_cam" pos="0 -0.303794 1.02524" quat="0.976332 0.216277 0 0" fovy="58"/>
    <camera name="worms_eye_cam" pos="0 -0.377167 0.0316055" quat="0.672659 0.739953 0 0" fovy="58"/>
    <camera name="teleoperator_pov" pos="0 -1.354 0.685" xyaxes="1 0 0 0 0.2 0.8"/>
    <!-- @ARMS -->
    <!-- @TASK -->
  </worldbody>
  <!-- @TAIL -->
</mujoco>
