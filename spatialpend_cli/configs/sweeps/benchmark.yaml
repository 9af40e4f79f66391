# Robustness scorecard (`spatialpend benchmark`): every controller is designed on the base config's
# model (plant, mechanism) and meets plants, sensors and actuators that are not that model.
# Task: from a 3 deg tilt on alpha and beta together, hold the pendulum for 3 s; a run succeeds when
# its status is `stabilised` (within simulation.settle_tolerance_deg over the last settle_window_s).
# A category's score is the fraction of its levels that succeed (a level with several seeds: more
# than half of them); the overall score is the mean of the category scores.
kind: benchmark
base_config: ../default.yaml
# RK4 and the zero-order hold at 0.5 ms, as the sweeps (configs/sweeps/impulse.yaml); LQR/LQG need a
# control period of 0.5 ms or less (their crank-rate pole, docs/FINDINGS.md).
config_overrides: [simulation.dt_s=5.0e-4, simulation.control_period_s=5.0e-4]
controllers: [lqr, lqg, sosmc]
duration_s: 3.0
tilt_deg: 3.0
categories: [model_parameters, measurement_noise, actuator_noise, actuator_lag, delay, random_pushes]
seed: 0
chunk_size: 1024          # mixed batches: every controller and category of a chunk in one batched call

model_parameters:         # one at a time, the plant's parameter times each factor (plant_mismatch)
  parameters: [pendulum_mass, pendulum_com_distance, Ipx, Ipy, Ipz, m2, m3, m4, m5, I2z, I3z, I4z, L2, L3, L4]
  factor_range: [0.75, 1.25]
  levels: 21              # factors 0.75, 0.775, ..., 1.25; link lengths whose loop cannot close at x_e are not run

measurement_noise:        # Gaussian, std from 0 to the maximum in `levels` even steps, held one control period
  max_angle_std_deg: 2.0  # on theta2, alpha, beta: 40x the Kalman filter's design value (0.05 deg)
  max_s5_std_mm: 2.0
  levels: 21
  seeds: 10

actuator_noise:           # Gaussian on tau2 and f5, std from 0 to the maximum, held one control period
  max_tau2_std_Nm: 2.0    # the paper's noise study goes to a +-1.0 band (LQG); uniform +-1 has std 0.58
  max_f5_std_N: 2.0
  levels: 21
  seeds: 10

actuator_lag:             # first-order lag of the effort behind the command (actuators.time_constant_s)
  max_time_constant_ms: 20.0   # 0, 1, ..., 20 ms; the designs do not know it
  levels: 21

delay:                    # computation delay, whole control periods (sensors.delay_samples)
  max_delay_ms: 20.0      # 0, 1, ..., 20 ms (0, 2, ..., 40 periods of 0.5 ms); continuous designs do not know it
  levels: 21

random_pushes:            # `runs` runs, each with `pulses_per_run` pulses lasting disturbance.impulse_duration_s (1 ms)
  runs: 50
  pulses_per_run: 3
  # Each pulse: torque on alpha and on beta, each uniform in +- max_torque_mNm. The paper's section 4
  # impulses (3.5-10 mN m) move our Table 1 pendulum by about 0.01 deg (NOTES item 5); our impulse
  # sweep's limits for one 1 ms pulse on alpha are 569 (LQG) to 1331 (SOSMC) mN m (docs/FINDINGS.md),
  # so pulses up to 1000 mN m (1 mN m s) span what is recoverable on this plant.
  max_torque_mNm: 1000.0
  start_window_s: [0.5, 2.0]   # start times uniform in here: 1 s left to settle after the last

monte_carlo: null         # `--monte-carlo N --spread 0.1,0.2,0.3` runs the Monte Carlo study instead:
                          # every parameter above drawn jointly (Latin hypercube, factor in 1 +- spread)

quick:                    # what `--quick` keeps
  levels: 5
  seeds: 3
  push_runs: 10
  monte_carlo_runs: 50
