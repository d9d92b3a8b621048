<!-- Peg insertion (avaloha_facts.md 4.1): the right arm brings the peg, the left the square
     socket; stage 4 when the peg reaches the pin 2 cm inside the tube. -->
<body name="peg" pos="0.15 0 0.01">
  <freejoint name="peg_joint"/>
  <geom name="peg" type="box" size="0.06 0.01 0.01" friction="0.5" solref="0.01 1" rgba="0.85 0.25 0.2 1"/>
</body>
<body name="hole" pos="-0.15 0 0.021">
  <freejoint name="hole_joint"/>
  <geom name="hole-1" type="box" size="0.06 0.018 0.002" pos="0 0 -0.02" friction="0.5" rgba="0.2 0.45 0.85 1"/>
  <geom name="hole-2" type="box" size="0.06 0.018 0.002" pos="0 0 0.02" friction="0.5" rgba="0.2 0.45 0.85 1"/>
  <geom name="hole-3" type="box" size="0.06 0.002 0.018" pos="0 0.02 0" friction="0.5" rgba="0.2 0.45 0.85 1"/>
  <geom name="hole-4" type="box" size="0.06 0.002 0.018" pos="0 -0.02 0" friction="0.5" rgba="0.2 0.45 0.85 1"/>
  <!-- No mass override, as in the authors' file: the pin adds 0.032 kg. -->
  <geom name="pin" class="pin" type="box" size="0.04 0.01 0.01"/>
</body>
