# The project's earlier SOSMC (the default until the printed gains were shown to work with
# flat_angle_rate): the K_a law on zeta = qa + M_pa^-1 M_pp qp (units of qa) sets the pendulum's lean,
# without its rate, slowed by lambda = 0.2 (outer poles -0.3 and -2.9 rad/s), and a stiffer inner loop
# Q1 = 400, Q3 = 40 (paper: 100, 50), the critically damped (s + 20)^2. Q2, Q4, Ka1..Ka4 as printed.
extends: default.yaml
sosmc:
  Q1: [400.0, 400.0]
  Q3: [40.0, 40.0]
  combination: flat_output
  outer_time_scale: 0.2
