# Figure 8: the pendulum released from an initial tilt on alpha, then on beta; the largest
# recoverable tilt by bisection (alpha upwards, beta downwards as the paper reports: 8 deg / -8 deg
# for SOSMC, 11 deg / -11 deg for LQG), and a region-of-attraction map over (alpha0, beta0).
kind: initial_angle
base_config: ../default.yaml
config_overrides: [simulation.dt_s=5.0e-4, simulation.control_period_s=5.0e-4]   # see impulse.yaml
controllers: [sosmc, lqg]
axes: [alpha, beta]
duration_s: 1.0
angles_deg: [2.0, 5.0, 8.0, 11.0]        # magnitudes, signed by directions; the paper's limits among them
directions: {alpha: 1, beta: -1}
bisection:
  low: 0.0
  high: 45.0             # deg
  tolerance: 0.05        # deg
  points_per_round: 24
roa:                     # 31 x 31 initial tilts (1 deg apart) per controller, two batched calls each
  alpha0_range_deg: [-15.0, 15.0]
  beta0_range_deg: [-15.0, 15.0]
  points_per_axis: 31
chunk_size: 512
seeds_per_value: 1
seed: 0
