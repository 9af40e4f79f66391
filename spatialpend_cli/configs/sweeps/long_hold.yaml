# Figure 9: a 45 s hold with the same impulse at 15 s and 30 s and actuator noise throughout;
# both controllers; angles, pivot drift, and whether the pivot stays in the dexterous region.
kind: long_hold
base_config: ../default.yaml
config_overrides: [simulation.dt_s=5.0e-4, simulation.control_period_s=5.0e-4]   # see impulse.yaml
controllers: [sosmc, lqg]
duration_s: 45.0
impulse_starts_s: [15.0, 30.0]
impulse_mNm: 200.0       # just within both controllers' stabilised limits (impulse sweep: LQG about 230)
axis: alpha
noise_band: 0.02         # +- 0.02 N m on tau2 and +- 0.02 N on f5
dexterous_min_lci: 0.1   # pivot Jacobian LCI (1/condition number); 0.17 at the equilibrium
series_step_s: 0.01
chunk_size: 8
seeds_per_value: 1
seed: 0
