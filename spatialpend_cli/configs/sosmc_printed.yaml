# SOSMC with every gain exactly as printed in section 3.1 (Q1 = 100, Q2 = 6, Q3 = 50, Q4 = (0.4, 0.2),
# Ka1..Ka4 = 17.5, 4.2, 15, 0.9, no time scaling), combined as flat_angle_rate: the K_a twisting law on
# the flat output z (pendulum-angle units, z'' = qp linearised) sets the pendulum's lean and its rate
# for the Q twisting law of eq 15 (docs/controllers.md, control/sosmc.py). These are also the default's values;
# this file pins them should the default change.
extends: default.yaml
simulation:
  controller: sosmc
sosmc:
  Q1: [100.0, 100.0]
  Q2: [6.0, 6.0]
  Q3: [50.0, 50.0]
  Q4: [0.4, 0.2]
  Ka1: [17.5, 17.5]
  Ka2: [4.2, 4.2]
  Ka3: [15.0, 15.0]
  Ka4: [0.9, 0.9]
  combination: flat_angle_rate
  outer_time_scale: 1.0
