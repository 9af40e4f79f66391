# On a rig: success rate and RMS tilt against the encoder resolution on theta2, alpha and beta at
# 1 kHz, per controller and velocity source (LQG estimates its rates itself). The rig's actuator
# ripple (configs/rig.yaml) makes the seeds differ.
kind: quantisation
base_config: ../default.yaml
config_overrides: [simulation.dt_s=5.0e-4, simulation.control_period_s=1.0e-3, disturbance.noise_tau2_Nm=0.005,
                   disturbance.noise_f5_N=0.1]   # 1 kHz, the rig's actuator ripple
controllers: [lqr, lqg, sosmc]
counts_per_rev: [256, 512, 1024, 2048, 4096, 8192, 16384, 32768, 65536]
velocity_sources: ["true", finite_difference, filtered]
design: discrete                # LQR's and the Kalman filter's, at the 1 ms period
recovery:
  - {alpha0_deg: 3.0}
  - {beta0_deg: 3.0}
statuses: [stabilised]
seeds_per_value: 2
error_from_s: 1.0                # the tilt has decayed by then: what is left is the encoders' limit cycle and the ripple
duration_s: 2.0
chunk_size: 1024
seed: 0
