# Cross-check of our plant against MuJoCo's, built from the same config (docs/validate.md;
# also `spatialpend validate`). The report's "Cross-check" section; skipped with a note
# where MuJoCo is not installed (pip install 'spatialpend[mujoco]').
kind: validate
base_config: ../default.yaml
controllers: [lqr, lqg, sosmc]      # the closed loops: a 3 deg tilt and a 300 mN m, 1 ms impulse each
duration_s: 1.0                     # every open-loop, forced and closed-loop run
cases: 20                           # random states, each run open loop and forced
seed: 0
