# An identification experiment on the bench rig (docs/identify.md): rig.yaml (4096-count encoders, 1 kHz,
# one sample of delay, 2 ms actuator lag) with a PRBS added to the LQG command, on a plant off
# Table 1 by known factors, so that `spatialpend identify` can be checked against the truth.
extends: rig.yaml

simulation:
  duration_s: 60.0

plant:
  friction:
    s5_viscous_Ns_m: 1.0          # viscous friction added: rig.yaml has 0.5 on the slider ...
    pendulum_viscous_Nms: 2.0e-3  # ... and 1e-5 on the pendulum joints

disturbance:
  excitation:
    kind: prbs                    # +-peak, levels held 1 / (2 f_high) = 0.1 s: more power per peak than a multisine
    tau2_Nm: 0.03
    f5_N: 1.0
    band_hz: [0.2, 5.0]
    seed: 1

plant_mismatch:                   # the plant the runs integrate; identify starts from rig.yaml's values
  factors: {pendulum_mass: 1.15, pendulum_com_distance: 0.9, m4: 1.1, m5: 1.1}
