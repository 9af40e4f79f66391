# spatialpend roa: the region of attraction each controller provably keeps (docs/roa.md).
# The plant, the controllers and the loop (dt, control period) come from the config (--config, --set);
# this file says how hard to look. The report's region-of-attraction section runs it as it is.
controllers: [lqr, lqg, sosmc]
samples: 20000           # N: shell samples per controller (half search, half confirm)
check_states: 1000       # M: states uniform in {V <= rho*} simulated on the compiled engine
duration_s: 1.0          # every run of the check and of the basin map
record_interval_s: 0.01  # V is compared between recorded samples this far apart (whole control periods)
confidence: 0.99         # 1 - delta of the probabilistic statement
next_level: 1.1          # counterexamples are also sought in {V <= next_level rho*}
seed: 0
basin:                   # the simulated basin map, from rest at each tilt (the initial-angle sweep's map)
  alpha0_range_deg: [-15.0, 15.0]
  beta0_range_deg: [-15.0, 15.0]
  points_per_axis: 31
