"""The plant, from first principles: the PRRRR linkage and the spatial pendulum on its universal joint.

The contract: small pure functions on arrays, SI units inside, the state ordering written once
(dynamics.STATE_NAMES: x = [theta2, s5, alpha, beta, theta2_dot, s5_dot, alpha_dot, beta_dot],
inputs u = [tau2, f5], outputs y = [theta2, s5, alpha, beta]), each docstring naming the paper's
equations. kinematics.py (section 2.1, eqs 1-4: the loop closure, its Jacobian and condition index),
synthesis.py (section 2.2, eq 5: the GA), dynamics.py (section 2.3: M(q) q'' + C(q, q') = Q, from the sympy derivation of
_derive_dynamics.py, generated into _dynamics_generated.py) with its numba form beside it
(dynamics_compiled.py: the same generated code, one state at a time, for the compiled loop),
linearize.py (section 3.2: A, B at x_e and the calibrated parameter set), regressor.py (the dynamics
linear in the inertial parameters, for identify) and paper.py (every number transcribed from the
paper). Nothing here knows a controller, a rig or a run.
"""
