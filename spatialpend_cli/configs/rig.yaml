# A plausible bench rig for the paper's pendulum (not the paper: its hardware is only announced).
# Each number is a typical lab / hobby component; change them to your rig's data sheets.
extends: default.yaml

plant:
  friction:
    theta2_viscous_Nms: 1.0e-4   # crank on two deep-groove ball bearings plus a brushless motor's
    theta2_coulomb_Nm: 2.0e-3    # drag: ~2 mN m breakaway (0.4 % of the 0.5 N m motor below)
    s5_viscous_Ns_m: 0.5         # recirculating-ball linear guide with a belt drive:
    s5_coulomb_N: 0.2            # ~0.2 N sliding force (carriage preload, belt idlers)
    pendulum_viscous_Nms: 1.0e-5 # the universal joint's two small ball bearings
    coulomb_velocity_scale: 1.0e-3   # 1 mrad/s, 1 mm/s: below one encoder count per control period

lqr:
  design: delay_aware      # discrete LQR for the 1 kHz sampling and the one sample of delay below

kalman:
  design: discrete         # the filter runs at the control instants (filter form)
  measurement_noise_angle_deg: 0.025   # quantisation noise of a 4096-count encoder: (360/4096)/sqrt(12) deg
  measurement_noise_s5_mm: 0.001       # 1 um encoder: 0.3 um quantisation noise, rounded up for its mounting play

simulation:
  control_period_s: 1.0e-3 # 1 kHz: a typical microcontroller / real-time PC loop
  tau2_max_Nm: 0.5         # continuous torque of a small gimbal brushless motor (e.g. a 5010-class)
  f5_max_N: 10.0           # a NEMA-17 stepper on a GT2 belt (20-tooth pulley): ~0.4 N m / 6.4 mm radius, derated

sensors:
  delay_samples: 1         # read encoders, compute, write the command in the next period (typical of a
                           # single-threaded loop with the PWM update at the period boundary)
  counts_per_rev: 4096     # 12-bit magnetic absolute encoders (AS5600 / AS5048-class) on theta2, alpha, beta
  s5_resolution_um: 1.0    # 1 um magnetic or optical linear scale on the slider
  velocity_source: filtered   # rates from the encoders: backward difference through a low-pass
  velocity_cutoff_hz: 100.0   # 100 Hz: about 10 % of the sampling rate, a common first choice

actuators:
  time_constant_s: 2.0e-3  # current loop of a hobby FOC driver (ODrive / SimpleFOC-class) plus winding L/R
  tau2_rate_max_Nm_s: null # no separate slew limit: the 2 ms lag already bounds the slew rate
  f5_rate_max_N_s: null

disturbance:
  noise_tau2_Nm: 0.005     # torque ripple / cogging of the motor, ~1 % of its rating
  noise_f5_N: 0.1          # belt and stepper ripple, ~1 % of the force limit
