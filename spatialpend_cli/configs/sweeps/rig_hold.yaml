# On a rig: each controller on the bench rig of configs/rig.yaml (its sections over the base config)
# for 10 s with its actuator ripple; the report's "On a rig" table sits in this section.
kind: rig_hold
base_config: ../default.yaml
config_overrides: [simulation.dt_s=2.5e-4]   # 4 RK4 steps per 1 ms control period, 8 per 2 ms lag
controllers: [lqr, lqg, sosmc]
rig_config: rig.yaml
duration_s: 10.0
seed: 0
