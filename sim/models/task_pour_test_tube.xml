<!-- Pour test tube (4.4): the ball starts in tube1 (right arm); pour it into tube2 (left arm). -->
<body name="ball" pos="0.07 0 0">
  <joint name="ball_joint" type="free" armature="1.75e-6"/>
  <!-- solref 0.004 (the authors' file leaves MuJoCo's 0.02): with the default, a ball dropped
       into a tube (~1.4 m/s after 10 cm) sinks through the 1 cm bottom before the soft contact
       stops it. -->
  <geom name="ball" type="sphere" size="0.005" pos="0 0 0.04" friction="1e-5" solref="0.004 1" rgba="0.9 0.2 0.2 1"/>
</body>
<body name="tube1" pos="0.07 0 0">
  <joint name="tube1_joint" type="free" armature="1e-5"/>
  <geom name="tube1-1" type="box" size="0.015 0.0035 0.05" pos="0 0.015 0.05" friction="0.6" rgba="1 1 1 0.5"/>
  <geom name="tube1-2" type="box" size="0.015 0.0035 0.05" pos="0 -0.015 0.05" friction="0.6" rgba="1 1 1 0.5"/>
  <geom name="tube1-3" type="box" size="0.015 0.0035 0.05" pos="0.015 0 0.05" euler="0 0 1.57" friction="0.6" rgba="1 1 1 0.5"/>
  <geom name="tube1-4" type="box" size="0.015 0.0035 0.05" pos="-0.015 0 0.05" euler="0 0 1.57" friction="0.6" rgba="1 1 1 0.5"/>
  <geom name="tube1-5" type="box" size="0.02 0.02 0.005" pos="0 0 0.005" friction="0.6" rgba="1 1 1 0.5"/>
</body>
<body name="tube2" pos="-0.07 0 0">
  <joint name="tube2_joint" type="free" armature="1e-5"/>
  <geom name="tube2-1" type="box" size="0.015 0.0035 0.05" pos="0 0.015 0.05" friction="0.6" rgba="0.7 0.85 1 0.5"/>
  <geom name="tube2-2" type="box" size="0.015 0.0035 0.05" pos="0 -0.015 0.05" friction="0.6" rgba="0.7 0.85 1 0.5"/>
  <geom name="tube2-3" type="box" size="0.015 0.0035 0.05" pos="0.015 0 0.05" euler="0 0 1.57" friction="0.6" rgba="0.7 0.85 1 0.5"/>
  <geom name="tube2-4" type="box" size="0.015 0.0035 0.05" pos="-0.015 0 0.05" euler="0 0 1.57" friction="0.6" rgba="0.7 0.85 1 0.5"/>
  <geom name="tube2-5" type="box" size="0.02 0.02 0.005" pos="0 0 0.005" friction="0.6" rgba="0.7 0.85 1 0.5"/>
  <geom name="pin" class="pin" type="box" size="0.012 0.012 0.04" pos="0 0 0.045" mass="0"/>
</body>
