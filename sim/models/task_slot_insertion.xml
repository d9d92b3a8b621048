<!-- Slot insertion (4.2): both arms lift the stick and lower it into the heavy slot. -->
<body name="slot" pos="0 0.12 0">
  <freejoint name="slot_joint"/>
  <geom name="slot-1" type="box" size="0.1 0.015 0.02" pos="0 0.032 0.02" mass="50" friction="0.05" rgba="0.25 0.5 0.8 1"/>
  <geom name="slot-2" type="box" size="0.1 0.015 0.02" pos="0 -0.032 0.02" mass="50" friction="0.05" rgba="0.25 0.5 0.8 1"/>
  <geom name="pin-slot" class="pin" type="box" size="0.07 0.015 0.005" pos="0 0 0.01" mass="0"/>
</body>
<body name="stick" pos="0 -0.05 0">
  <freejoint name="stick_joint"/>
  <geom name="stick" type="box" size="0.17 0.013 0.02" pos="0 0 0.02" rgba="0.85 0.6 0.2 1"/>
  <geom name="pin-stick" class="pin" type="box" size="0.02 0.013 0.005" pos="0 0 0.01" mass="0"/>
</body>
