"""Our plant checked against MuJoCo's, built from the same config (`spatialpend validate`, docs/validate.md).

The contract: check.run_validation(cfg, settings) returns plain data (tables, checks, a summary) and
prints nothing. mjcf.py writes the plant as a MuJoCo model (MJCF) from the resolved config and maps
states between the two layouts; mujoco_plant.py drives MuJoCo's plant: open-loop rollouts under a
held input, and the closed loop. Needs the `mujoco` extra; importing this package loads nothing.
"""

RUN_STEPS_PER_SECOND = 4.5e4
"""Per CPU, of both plants together (MuJoCo's the slower): the default validation took 8.6e5 run-steps in
9.7 s on 2 CPUs (cost.py's estimates of `validate` and of the validate sweep)."""
