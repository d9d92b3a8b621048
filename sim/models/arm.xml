<!-- One ViperX-300s follower with its gripper and D405 wrist camera; composed once per side:
     ${side} = left | right, ${pos} / ${quat} = base placement, ${ctrl_yaw} = +-1.5708 (the
     authors' gripper_control site yaw). Bodies, joints and inertias: avaloha_facts.md 1.3-1.6. -->
<body name="${side}_base_link" pos="${pos}" quat="${quat}" childclass="vx300s">
  <inertial pos="-0.0534774 -0.000562575 0.0205961" quat="-0.00292324 0.712517 0.00480387 0.701633" mass="0.969034" diaginertia="0.0071633 0.00602451 0.00169819"/>
  <geom name="${side}_base_geom" type="box" size="0.06 0.055 0.02" pos="-0.025 0 0.02"/>
  <site name="${side}_base" pos="0 0 0"/>
  <body name="${side}_shoulder_link" pos="0 0 0.079">
    <inertial pos="0.000259233 -3.3552e-06 0.0116129" quat="-0.476119 0.476083 0.52279 0.522826" mass="0.798614" diaginertia="0.00120156 0.00113744 0.0009388"/>
    <joint name="${side}_waist" class="waist"/>
    <geom type="cylinder" size="0.045 0.03" pos="0 0 0.0"/>
    <body name="${side}_upper_arm_link" pos="0 0 0.04805">
      <inertial pos="0.0206949 4e-10 0.226459" quat="0 0.0728458 0 0.997343" mass="0.792592" diaginertia="0.00911338 0.008925 0.000759317"/>
      <joint name="${side}_shoulder" class="shoulder"/>
      <geom type="capsule" size="0.028" fromto="0 0 0.03 0.05955 0 0.28"/>
      <body name="${side}_upper_forearm_link" pos="0.05955 0 0.3">
        <inertial pos="0.105723 0 0" quat="-0.000621631 0.704724 0.0105292 0.709403" mass="0.322228" diaginertia="0.00144107 0.00134228 0.000152047"/>
        <joint name="${side}_elbow" class="elbow"/>
        <geom type="capsule" size="0.026" fromto="0.03 0 0 0.19 0 0"/>
        <body name="${side}_lower_forearm_link" pos="0.2 0 0">
          <inertial pos="0.0513477 0.00680462 0" quat="-0.702604 -0.0796724 -0.702604 0.0796724" mass="0.414823" diaginertia="0.0005911 0.000546493 0.000155707"/>
          <joint name="${side}_forearm_roll" class="forearm_roll"/>
          <geom type="capsule" size="0.022" fromto="0.01 0 0 0.08 0 0"/>
          <body name="${side}_wrist_link" pos="0.1 0 0">
            <inertial pos="0.046743 -7.6652e-06 0.010565" quat="-0.00100191 0.544586 0.0026583 0.8387" mass="0.115395" diaginertia="5.45707e-05 4.63101e-05 4.32692e-05"/>
            <joint name="${side}_wrist_angle" class="wrist_angle"/>
            <geom type="capsule" size="0.02" fromto="0.005 0 0 0.05 0 0"/>
            <body name="${side}_gripper_link" pos="0.069744 0 0">
              <inertial pos="0.0395662 -2.56311e-07 0.00400649" quat="0.62033 0.619916 -0.339682 0.339869" mass="0.251652" diaginertia="0.000689546 0.000650316 0.000468142"/>
              <joint name="${side}_wrist_rotate" class="wrist_rotate"/>
              <geom type="box" size="0.018 0.025 0.022" pos="0.012 0 0"/>
              <site name="${side}_gripper" pos="0.13 0 -0.003" group="5"/>
              <site name="${side}_gripper_control" pos="0 0 0" euler="0 0 ${ctrl_yaw}"/>
              <body name="${side}_gripper_base" pos="0.035 0 0" euler="0 1.57 -1.57">
                <inertial pos="0.000182154 -0.0341589 -0.0106026" quat="0.435286 0.557074 -0.551539 0.442718" mass="0.42158" diaginertia="0.00110438 0.000790537 0.000469727"/>
                <!-- The finger rail (12 cm) and the D405 on its mount. -->
                <geom type="box" size="0.06 0.012 0.018" pos="0 -0.012 0.012" rgba="0.2 0.2 0.22 1"/>
                <geom type="box" size="0.021 0.009 0.0125" pos="0 -0.0824748 -0.0205955" rgba="0.55 0.55 0.6 1" contype="0" conaffinity="0"/>
                <camera name="wrist_cam_${side}" pos="0 -0.0824748 -0.0095955" euler="2.70525955359 0 0" fovy="58" mode="fixed"/>
                <body name="${side}_left_finger_link" pos="0.0191 -0.0141637 0.0211727" quat="0.5 -0.5 -0.5 0.5">
                  <inertial pos="0.0143478 -0.0284791 0.0122897" quat="0.535486 0.458766 -0.450407 0.547651" mass="0.0862937" diaginertia="5.86848e-05 4.46887e-05 1.8397e-05"/>
                  <joint name="${side}_left_finger" class="finger"/>
                  <!-- Inner face at local z 0.0274, where the authors' pads sit. -->
                  <geom name="${side}_left_finger" class="finger" size="0.009 0.03 0.005" pos="0.0176 -0.064 0.0224"/>
                  <geom name="${side}_left_finger_g0" class="pad" pos="0.013 -0.0892 0.0268"/>
                  <geom name="${side}_left_finger_g1" class="pad" pos="0.0222 -0.0892 0.0268"/>
                  <geom name="${side}_left_finger_g2" class="pad" pos="0.0182 -0.0845 0.0266"/>
                </body>
                <body name="${side}_right_finger_link" pos="-0.0191 -0.0141637 0.0211727" quat="0.5 0.5 0.5 0.5">
                  <inertial pos="0.0143711 0.0284792 0.0121421" quat="0.461317 0.537615 -0.545478 0.447894" mass="0.0862932" diaginertia="5.86828e-05 4.46887e-05 1.83949e-05"/>
                  <joint name="${side}_right_finger" class="finger"/>
                  <geom name="${side}_right_finger" class="finger" size="0.009 0.03 0.005" pos="0.0176 0.064 0.0224"/>
                  <geom name="${side}_right_finger_g0" class="pad" pos="0.013 0.0892 0.0268"/>
                  <geom name="${side}_right_finger_g1" class="pad" pos="0.0222 0.0892 0.0268"/>
                  <geom name="${side}_right_finger_g2" class="pad" pos="0.0182 0.0845 0.0266"/>
                </body>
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
  <exclude body1="${side}_base_link" body2="${side}_shoulder_link"/>
  <!-- Closed, the pads cross the centreline (by design of the authors' numbers); the rail keeps
       the real fingers from meeting, so their boxes must not push each other. -->
  <exclude body1="${side}_left_finger_link" body2="${side}_right_finger_link"/>
</contact>
<equality>
  <joint joint1="${side}_right_finger" joint2="${side}_left_finger" polycoef="0 1 0 0 0"/>
</equality>
<!-- Position servos. The authors' actuatorfrcrange (2.2 rejects it) becomes forcerange on the one
     actuator of each joint, which clamps the same force. -->
<actuator>
  <position name="${side}_waist" joint="${side}_waist" kp="43" ctrlrange="-3.14158 3.14158" forcerange="-35 35"/>
  <position name="${side}_shoulder" joint="${side}_shoulder" kp="265" ctrlrange="-1.5 1.25664" forcerange="-144 144"/>
  <position name="${side}_elbow" joint="${side}_elbow" kp="227" ctrlrange="-1.76278 1.6057" forcerange="-59 59"/>
  <position name="${side}_forearm_roll" joint="${side}_forearm_roll" kp="78" ctrlrange="-1.57 1.57" forcerange="-22 22"/>
  <position name="${side}_wrist_angle" joint="${side}_wrist_angle" kp="37" ctrlrange="-1.8675 2.23402" forcerange="-35 35"/>
  <position name="${side}_wrist_rotate" joint="${side}_wrist_rotate" kp="10.4" ctrlrange="-3.14158 3.14158" forcerange="-35 35"/>
  <!-- Gripper: kp 2000, kv 124. 2.2's position actuator has no kv, so a general actuator with
       affine bias gives force = 2000 ctrl - 2000 q - 124 qdot, the same law. -->
  <general name="${side}_gripper" joint="${side}_left_finger" ctrlrange="0.002 0.037" forcerange="-35 35"
           gaintype="fixed" gainprm="2000" biastype="affine" biasprm="0 -2000 -124"/>
</actuator>
