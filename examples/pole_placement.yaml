# The example controller of docs/own-controller.md: pole placement on the linearisation
# (examples/pole_placement.py), run from a checkout's root folder.
extends: default.yaml
simulation:
  controller: examples/pole_placement.py:PolePlacement
pole_placement:
  poles_rad_s: [-1.0, -1.2, -3.0, -3.5, -5.0, -6.0, -25.0, -30.0]
