# On a rig: the largest computation delay (whole control periods between a measurement and the
# command that uses it) each controller and design tolerates at 1 kHz, by bisection on the samples.
kind: delay
base_config: ../default.yaml
config_overrides: [simulation.dt_s=5.0e-4, simulation.control_period_s=1.0e-3]   # 1 kHz; 2 RK4 steps a period (the plant is slow)
controllers: [lqr, lqg, sosmc]
designs: [continuous, discrete, delay_aware]
max_delay_samples: 40           # 40 ms
points_per_round: 4
recovery:
  - {alpha0_deg: 3.0}
  - {beta0_deg: 3.0}
  - {impulse_mNm: 300.0, impulse_axis: alpha}
statuses: [stabilised]
duration_s: 1.0
chunk_size: 1024
seed: 0
