# Figures 6 and 7: an impulsive torque on the pendulum joint (alpha, then beta) for 1 ms at 0.2 s,
# responses for a list of magnitudes and the largest recoverable magnitude by bisection.
# NOTES item 5: with Table 1 the paper's mN m values barely move the pendulum; expect limits
# hundreds of times larger. Limits are reported as peak torque (N m) and angular impulse (N m s).
kind: impulse
base_config: ../default.yaml
# RK4 at 0.5 ms (the impulse covers 2 whole steps, so its angular impulse is exact): max angles agree
# with dt = 0.1 ms to 0.01 deg near the limits, at a fifth of the cost; 1 ms is not enough.
config_overrides: [simulation.dt_s=5.0e-4, simulation.control_period_s=5.0e-4]
controllers: [sosmc, lqg]
axes: [alpha, beta]
duration_s: 1.0
magnitudes_mNm: [3.5, 7.5, 10.0, 100.0, 300.0, 600.0]   # the paper's 3.5, 7.5, 10 and our range
bisection:
  low: 0.0
  high: 20000.0          # 20 N m for 1 ms: far beyond any controller here
  tolerance: 2.0         # mN m
  points_per_round: 24   # one batched call per controller and round evaluates them all
chunk_size: 256
seeds_per_value: 1
seed: 0
