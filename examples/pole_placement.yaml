# The example controller of docs/controllers.md: pole placement on the linearisation
# (examples/pole_placement.py), run from a checkout's root folder.
extends: default.yaml
simulation:
  controller: examples/pole_placement.py:PolePlacement
pole_placement:
  poles_rad_s: [-6.0, -7.0, -8.0, -9.0, -30.0, -32.0, -34.0, -36.0]
