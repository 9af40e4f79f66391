# Figure 10 (LQG): pendulum lengths L/2, L, 2L, 3L; the largest recoverable alpha impulse by bisection
# and the max angle at it (paper: 0.108, 0.146, 0.196, 0.295 mN m; 16, 9, 5, 3.5 deg).
kind: length
base_config: ../default.yaml
config_overrides: [simulation.dt_s=5.0e-4, simulation.control_period_s=5.0e-4]   # see impulse.yaml
controllers: [lqg]
length_factors: [0.5, 1.0, 2.0, 3.0]
scaling: uniform_rod     # mass ~ L, inertias ~ L^3; "constant" keeps them; null: plant.length_scaling
axis: alpha
duration_s: 1.0
bisection:
  low: 0.0
  high: 50000.0          # mN m (50 N m for 1 ms)
  tolerance: 5.0         # mN m
  points_per_round: 24
chunk_size: 256
seeds_per_value: 1
seed: 0
