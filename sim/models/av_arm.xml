<!-- The 7-DoF AV arm: a ViperX-300s to the forearm, then wrist_1 (pitch), wrist_2 (roll) and
     wrist_3 (the former gripper servo, camera pan) carrying the ZED Mini stereo pair.
     avaloha_facts.md 1.4 and 2. Left out entirely in the 2-arm scene. -->
<body name="middle_base_link" pos="0 -0.513 0.02" euler="0 0 1.5707" childclass="vx300s">
  <inertial pos="-0.0534774 -0.000562575 0.0205961" quat="-0.00292324 0.712517 0.00480387 0.701633" mass="0.969034" diaginertia="0.0071633 0.00602451 0.00169819"/>
  <geom name="middle_base_geom" type="box" size="0.06 0.055 0.02" pos="-0.025 0 0.02"/>
  <site name="middle_base" pos="0 0 0"/>
  <body name="middle_shoulder_link" pos="0 0 0.079">
    <inertial pos="0.000259233 -3.3552e-06 0.0116129" quat="-0.476119 0.476083 0.52279 0.522826" mass="0.798614" diaginertia="0.00120156 0.00113744 0.0009388"/>
    <joint name="middle_waist" class="waist"/>
    <geom type="cylinder" size="0.045 0.03"/>
    <body name="middle_upper_arm_link" pos="0 0 0.04805">
      <inertial pos="0.0206949 4e-10 0.226459" quat="0 0.0728458 0 0.997343" mass="0.792592" diaginertia="0.00911338 0.008925 0.000759317"/>
      <joint name="middle_shoulder" class="shoulder"/>
      <geom type="capsule" size="0.028" fromto="0 0 0.03 0.05955 0 0.28"/>
      <body name="middle_upper_forearm_link" pos="0.05955 0 0.3">
        <inertial pos="0.105723 0 0" quat="-0.000621631 0.704724 0.0105292 0.709403" mass="0.322228" diaginertia="0.00144107 0.00134228 0.000152047"/>
        <joint name="middle_elbow" class="elbow"/>
        <geom type="capsule" size="0.026" fromto="0.03 0 0 0.19 0 0"/>
        <body name="middle_lower_forearm_link" pos="0.2 0 0">
          <inertial pos="0.0513477 0.00680462 0" quat="-0.702604 -0.0796724 -0.702604 0.0796724" mass="0.414823" diaginertia="0.0005911 0.000546493 0.000155707"/>
          <joint name="middle_forearm_roll" class="forearm_roll"/>
          <geom type="capsule" size="0.022" fromto="0.01 0 0 0.08 0 0"/>
          <body name="middle_wrist_1_link" pos="0.1 0 0" quat="0.707107 0 0 0.707107">
            <inertial pos="-0.000160564 -0.0478364 0.0111147" quat="0.617602 0.344336 -0.344336 0.617602" mass="0.115395" diaginertia="4.71974e-05 4.19733e-05 3.99778e-05"/>
            <joint name="middle_wrist_1_joint" class="wrist_1"/>
            <geom type="capsule" size="0.02" fromto="0 -0.005 0 0 -0.055 0"/>
            <body name="middle_wrist_2_link" pos="-0.000161 -0.07 0">
              <inertial pos="4.3609e-07 -0.0233084 0.00568587" quat="0.49387 0.506055 -0.506055 0.49387" mass="0.1" diaginertia="4.43861e-05 3.40819e-05 2.9813e-05"/>
              <joint name="middle_wrist_2_joint" class="wrist_2"/>
              <geom type="box" size="0.018 0.02 0.02" pos="0 -0.025 0.01"/>
              <body name="vx300s_7dof_wrist_3_link" pos="0 -0.04125 0.02475" quat="0 -1 0 0">
                <inertial pos="0.00207069 0.0023562 -0.0387252" quat="0.515147 0.486564 0.506061 0.491713" mass="0.219682" diaginertia="0.000225443 0.00020587 4.89006e-05"/>
                <joint name="middle_wrist_3_joint" class="wrist_3"/>
                <geom type="cylinder" size="0.014 0.01" pos="0 0 -0.012"/>
                <!-- ZED Mini, 124.5 x 30.5 x 26.5 mm, lenses 6 cm apart looking along +y here. -->
                <geom name="middle_zed" type="box" size="0.062 0.0133 0.0153" pos="0 -0.0125 -0.04325" material="zed"/>
                <site name="middle_zed_camera_center" pos="0 0.00119254 -0.04325" quat="0 0.707107 0.707107 0"/>
                <site name="middle_zed_cam_left_frame" pos="0.03 0.00119254 -0.04325" quat="0 0.707107 0.707107 0"/>
                <site name="middle_zed_cam_right_frame" pos="-0.03 0.00119254 -0.04325" quat="0 0.707107 0.707107 0"/>
                <camera name="zed_cam_left" pos="0.03 0.00119254 -0.04325" euler="1.57079632679 0 3.14159265359" fovy="66.21"/>
                <camera name="zed_cam_right" pos="-0.03 0.00119254 -0.04325" euler="1.57079632679 0 3.14159265359" fovy="66.21"/>
              </body>
            </body>
          </body>
        </body>
      </body>
    </body>
  </body>
</body>
<!-- @TAIL -->
<contact>
  <exclude body1="middle_base_link" body2="middle_shoulder_link"/>
</contact>
<actuator>
  <position name="middle_waist" joint="middle_waist" kp="43" ctrlrange="-3.14158 3.14158" forcerange="-35 35"/>
  <position name="middle_shoulder" joint="middle_shoulder" kp="265" ctrlrange="-1.5 1.25664" forcerange="-144 144"/>
  <position name="middle_elbow" joint="middle_elbow" kp="227" ctrlrange="-1.76278 1.6057" forcerange="-59 59"/>
  <position name="middle_forearm_roll" joint="middle_forearm_roll" kp="78" ctrlrange="-1.57 1.57" forcerange="-22 22"/>
  <position name="middle_wrist_1_joint" joint="middle_wrist_1_joint" kp="37" ctrlrange="-1.8675 2.23402" forcerange="-35 35"/>
  <position name="middle_wrist_2_joint" joint="middle_wrist_2_joint" kp="10.4" ctrlrange="-3.14158 3.14158" forcerange="-35 35"/>
  <position name="middle_wrist_3_joint" joint="middle_wrist_3_joint" kp="10.4" ctrlrange="-3.14158 3.14158" forcerange="-35 35"/>
</actuator>
