# Actuator noise (paper section 4: SOSMC tolerates +-0.05 N m / +-0.05 N, LQG +-1.0 N m / +-1.0 N).
# One band value b means +- b N m on tau2 and +- b N on f5; the distribution and its resampling
# come from the base config's disturbance section (uniform, held one control period: NOTES item 9).
kind: noise
base_config: ../default.yaml
config_overrides: [simulation.dt_s=5.0e-4, simulation.control_period_s=5.0e-4]   # see impulse.yaml
controllers: [sosmc, lqg]
duration_s: 1.0
bands: [0.01, 0.02, 0.05, 0.1, 0.2, 0.5, 1.0, 2.0, 5.0]
seeds_per_value: 20                 # the same 20 noise realisations (scaled) for every band
required_success_rate: 1.0          # "tolerated": every seed stabilised, and at every smaller band
chunk_size: 512
seed: 0
