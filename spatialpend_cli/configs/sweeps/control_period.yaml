# On a rig: the largest control period (zero-order hold) at which each controller and design still
# recovers every disturbance of the recovery test, with no delay and with one sample of computation
# delay. Bisection on log10(period / ms); candidate periods are rounded to whole RK4 steps dt.
kind: control_period
base_config: ../default.yaml
config_overrides: []            # dt 0.1 ms (the default): periods down to 0.1 ms
controllers: [lqr, lqg, sosmc]
designs: [continuous, discrete, delay_aware]   # sosmc has no design choice: it is sampled as it is
delays_samples: [0, 1]
recovery:                       # the test: tilts on both axes and the 300 mN m, 1 ms alpha impulse
  - {alpha0_deg: 3.0}
  - {beta0_deg: 3.0}
  - {impulse_mNm: 300.0, impulse_axis: alpha}
statuses: [stabilised]
period_range_ms: [0.1, 20.0]    # the low end is checked first (a design failing there has no limit)
tolerance_decades: 0.05         # 12 % in period
points_per_round: 4
duration_s: 1.0
chunk_size: 1024                # every candidate of a round in one batched call
seed: 0
