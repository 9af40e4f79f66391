# Effective plant parameters fitted by `spatialpend calibrate` so that our linearisation at x_e
# reproduces the paper's published A and B (section 3.2; NOTES item 1). Not Table 1: a separate,
# named parameter set. Fitted: pendulum_mass, pendulum_com_distance, pivot_mass; rms relative residual 0.65%.
extends: default.yaml
plant:
  pendulum_mass_kg: 0.12388501949468952
  pendulum_com_distance_mm: 133.243879685118
  pivot_mass_kg: 0.14591843271326865
