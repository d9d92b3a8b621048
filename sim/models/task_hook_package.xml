<!-- Hook package (4.3): lift the package by both sides and hang its handle on the wall hook. -->
<geom name="wall" type="box" size="0.4 0.01 0.3" pos="0 0.31 0.3" friction="0.5" rgba="0.8 0.8 0.75 1"/>
<body name="hook" pos="0 0.3 0.25">
  <!-- A free body damped to a standstill, as in the authors' file: effectively fixed. -->
  <joint name="hook_joint" type="free" damping="1e9" armature="0.001"/>
  <geom name="hook" type="cylinder" size="0.006 0.1" euler="1.3 0 0" friction="0.01" solref="0.01 1" rgba="0.3 0.3 0.3 1"/>
  <geom name="pin-hook" class="pin" type="cylinder" size="0.005 0.075" euler="1.3 0 0"/>
</body>
<body name="package" pos="0 0.07 0">
  <freejoint name="package_joint"/>
  <geom name="package-1" type="box" size="0.05 0.015 0.05" pos="0 -0.01 0.05" density="500" friction="0.5" rgba="0.75 0.55 0.35 1"/>
  <geom name="package-2" type="box" size="0.005 0.005 0.015" pos="-0.015 -0.01 0.115" friction="0.01" solref="0.01 1" rgba="0.2 0.2 0.2 1"/>
  <geom name="package-3" type="box" size="0.005 0.005 0.015" pos="0.015 -0.01 0.115" friction="0.01" solref="0.01 1" rgba="0.2 0.2 0.2 1"/>
  <geom name="package-4" type="box" size="0.02 0.005 0.005" pos="0 -0.01 0.125" friction="0.01" solref="0.01 1" rgba="0.2 0.2 0.2 1"/>
  <geom name="pin-package" class="pin" type="box" size="0.01 0.003 0.01" pos="0 -0.01 0.11" mass="0"/>
</body>
