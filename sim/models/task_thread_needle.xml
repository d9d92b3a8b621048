<!-- Thread needle (4.5): the right arm pushes the needle through the hole in the wall, the left
     arm takes it on the far side. -->
<body name="wall" pos="0 0.04 0">
  <freejoint name="wall_joint"/>
  <geom name="wall-1" type="box" size="0.05 0.1 0.01" pos="0 0 0.01" mass="100" friction="0.01" rgba="0.55 0.55 0.6 1"/>
  <geom name="wall-2" type="box" size="0.01 0.0425 0.0425" pos="0 0.0575 0.0425" mass="1" friction="0.01" rgba="0.3 0.6 0.4 1"/>
  <geom name="wall-3" type="box" size="0.01 0.0425 0.0425" pos="0 -0.0575 0.0425" mass="1" friction="0.01" rgba="0.3 0.6 0.4 1"/>
  <geom name="wall-4" type="box" size="0.01 0.015 0.0175" pos="0 0 0.0175" mass="1" friction="0.01" rgba="0.3 0.6 0.4 1"/>
  <geom name="wall-5" type="box" size="0.01 0.015 0.01" pos="0 0 0.075" mass="1" friction="0.01" rgba="0.3 0.6 0.4 1"/>
  <geom name="pin-wall" class="pin" type="box" size="0.01 0.01 0.01" pos="0 0 0.05" mass="0"/>
</body>
<body name="needle" pos="0.17 0.04 0">
  <freejoint name="needle_joint"/>
  <geom name="needle" type="box" size="0.05 0.01 0.01" pos="0 0 0.01" friction="1" solref="0.01 1" rgba="0.9 0.8 0.2 1"/>
  <geom name="pin-needle" class="pin" type="box" size="0.003 0.01 0.01" pos="0 0 0.01" mass="0"/>
</body>
