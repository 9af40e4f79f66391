# spatialpend default configuration: the paper's system as Table 1 prints it.
# Units are in the key names (_mm, _deg, _kg, _kgm2, _s, _Nm, _N, _mNm); inside the code all is SI.
# Readings of the paper's ambiguous parts: docs/FINDINGS.md and docs/reproducing.md.

mechanism:                 # PRRRR linkage, section 2.1 (GA result of section 2.2)
  L1_mm: 300.0             # fixed crank pivot A = (L1, 0)
  L2_mm: 100.0             # crank (actuated, theta2)
  L3_mm: 350.0             # coupler; the pendulum pivot O_j is its midpoint
  L4_mm: 200.0             # link from the slider D = (0, s5) to C
  branch: positive         # assembly with sin(theta3 - theta4) > 0: the only one that reproduces
                           # the sign pattern of the published A and B (NOTES)
  theta2_range_deg: [0.0, 360.0]   # half-open [0, 360)
  theta2_step_deg: 1.0
  s5_range_mm: [-300.0, 300.0]     # linear actuator travel
  s5_step_mm: 1.0

plant:                     # Table 1; inertias about the centres of mass
  m2_kg: 0.08783
  m3_kg: 0.22421
  m4_kg: 0.14778
  m5_kg: 0.29133           # slider, a point mass at D
  I2z_kgm2: 3.201327e-05
  I3z_kgm2: 2.87591082e-03
  I4z_kgm2: 1.8381449e-04
  pendulum_mass_kg: 0.057
  pendulum_length_mm: 400.0
  pendulum_com_distance_mm: null   # O_j to the pendulum's centre of mass; null = half the length
  pendulum_Ix_kgm2: 1.293944167e-03   # about the body x axis (alpha)
  pendulum_Iy_kgm2: 1.31014704e-03    # about the body y axis (beta)
  pendulum_Iz_kgm2: 2.300197e-05      # about the long axis
  pivot_mass_kg: 0.0       # lumped mass carried at O_j (0 in Table 1; fitted by `calibrate`)
  length_scaling: uniform_rod   # how mass and inertias follow a changed pendulum length:
                                # uniform_rod (mass ~ L, inertia ~ L^3) or constant
  gravity_m_s2: 9.81
  friction:                # in the plant only (the controllers do not know it); the paper's model has none
    theta2_viscous_Nms: 0.0      # viscous torque per crank rate
    theta2_coulomb_Nm: 0.0       # Coulomb (dry) torque on the crank, smoothed: c tanh(v / v_s)
    s5_viscous_Ns_m: 0.0         # viscous force per slider speed
    s5_coulomb_N: 0.0            # Coulomb force on the slider, smoothed the same way
    pendulum_viscous_Nms: 0.0    # viscous torque on each pendulum joint (alpha, beta)
    coulomb_velocity_scale: 1.0e-3   # v_s: rad/s on theta2, m/s on s5; tanh reaches 76 % at v_s

synthesis:                 # binary GA of section 2.2; the paper gives none of these (NOTES item 8)
                           # bounds bracket the paper's (300, 100, 350, 200) mm so it is a candidate;
                           # 8 bits give (high - low)/255 = 0.6-1.0 mm resolution
  L1_bounds_mm: [200.0, 400.0]
  L2_bounds_mm: [50.0, 200.0]
  L3_bounds_mm: [200.0, 450.0]
  L4_bounds_mm: [100.0, 300.0]
  bits_per_gene: 8         # "8-bit chromosomes": 4 genes x 8 bits = one 32-bit string
  population: 32           # with 40 generations ~600 distinct designs, ~10 s on the full grid; the best
  generations: 40          # improves < 0.01 % after generation 30 (populations evaluated, the initial one included)
  elite: 2                 # best 2 copied unchanged: the best fitness never drops
  tournament_size: 3
  crossover_rate: 0.9
  mutation_rate: 0.02      # per bit
  weight_W: 1.0            # W of eq 5: T and eta both count grid points (eta weighs each by its LCI),
                           # so W = 1 values a perfectly isotropic point like one point in the region
  region_x_range_mm: [0.0, 400.0]    # the prescribed region of eq 5 (T counts points inside): the
  region_y_range_mm: [-300.0, 300.0] # band the slider sweeps (|y| <= 300 mm) on the crank's side of the
                                     # slider axis; T then rewards a complete joint space (Figure 4)
  isotropy_unit_mm: 1.0    # eq 5's |L3/2 - L2| in mm, the paper's unit (in m the term is inert: 1.075
                           # for the paper's design); it drives the GA to L3 = 2 L2 (docs/mechanism.md)
  grid_theta2_step_deg: 1.0   # the GA evaluates eq 5 on the paper's full grid (1 deg x 1 mm);
  grid_s5_step_mm: 1.0        # coarser steps make it faster
  seed: 2

workspace:                 # Figures 3 and 4 over the mechanism's input grid
  near_singular_lci: 0.02  # LCI < 0.02 (kappa > 50): the pivot nearly loses a direction (NOTES item 7);
                           # the Jacobian is in SI (m/rad, m/m), so the LCI scale has a 1 m reference
  near_singular_loop_sin: 0.1   # |sin(theta3 - theta4)| < 0.1: passive rates amplified > 10x near the
                                # loop's tangent assembly (never on the paper's grid: min 0.48)
  density_bin_mm: 5.0      # square bins of the pivot density map

equilibrium:               # x_e, read as theta2 = 90 deg, s5 = 0, pendulum upright (NOTES)
  theta2_deg: 90.0
  s5_mm: 0.0
  alpha_deg: 0.0
  beta_deg: 0.0

lqr:                       # Q = diag(1, 1, 1, 1, 1, 1, rho, rho), R = gamma I (NOTES item 3)
  rho: 0.75
  gamma: 0.015
  state_weight_scales: [1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0]   # Q's diagonal entries times these (x's order:
                           # theta2, s5, alpha, beta, then their rates); ones: the paper's Q
  input_weight_scales: [1.0, 1.0]   # R's diagonal (tau2, f5) times these; `spatialpend tune` searches both
  design: continuous       # continuous (the paper's lqr) | discrete (control.dlqr on the zero-order-hold
                           # model at simulation.control_period_s) | delay_aware (discrete, the model
                           # augmented with the sensors.delay_samples held commands)

kalman:
  noise_model: input       # input: generalised-force noise (actuators through B, pendulum joints);
                           # full: G = I, Q_se = Q, R_se = gamma I (the paper's words, NOTES 4 and 11)
  process_noise_tau2_Nm: 0.05        # input model: Q_se = diag(std^2) of the actuator noise ...
  process_noise_f5_N: 0.05
  process_noise_pendulum_Nm: 0.01    # ... and of torque noise on the pendulum joints, where impulses enter
                                     # (0: noise through B alone; its filter is slow, docs/controllers.md)
  measurement_noise_angle_deg: 0.05  # ... and R_se = diag(std^2) of the measurement noise (NOTES 4)
  measurement_noise_s5_mm: 0.05
  initial_estimate: measured   # x_hat(0): measured positions, zero rates; or equilibrium (x_e)
  design: continuous       # continuous (filter ODE, eq 22) | discrete (filter form at the control period:
                           # predict with the applied command, correct with y_k; control/discrete.py)

sosmc:                     # twisting gains of section 3.1 (diagonals), all as printed
  Q1: [100.0, 100.0]
  Q2: [6.0, 6.0]
  Q3: [50.0, 50.0]
  Q4: [0.4, 0.2]
  Ka1: [17.5, 17.5]
  Ka2: [4.2, 4.2]
  Ka3: [15.0, 15.0]
  Ka4: [0.9, 0.9]
  combination: flat_angle_rate  # K_a law on the flat output z (pendulum-angle units, z'' = qp) sets the lean and
                           # its rate for eq 15 (docs/controllers.md); flat_output: K_a law on zeta = qa + M_pa^-1 M_pp qp sets
                           # the lean (configs/sosmc_flat_output.yaml); actuated_outer: outer loop on (theta2, s5);
                           # pendulum_only: eq 15 alone; switching: eq 13 near upright, eq 15 otherwise (the last two fail, NOTES 10)
  outer_time_scale: 1.0    # lambda: the K_a loop's poles times this (1: the gains as printed)
  switch_angle_deg: 2.0    # switching only
  singular_tolerance: 1.0e-3   # near-singular M_pa / M_pp: the run ends as left_workspace

simulation:
  controller: lqg          # lqg | lqr | sosmc | none
  dt_s: 1.0e-4             # fixed RK4 step
  duration_s: 1.0
  control_period_s: 1.0e-4 # zero-order hold of the control law
  fall_angle_deg: 30.0     # |alpha| or |beta| beyond this: status "fell"
  settle_tolerance_deg: 0.5   # "stabilised": both angles within this ...
  settle_window_s: 0.2        # ... over the last this many seconds
  tau2_max_Nm: null        # actuator saturation; null = none (the paper states none)
  f5_max_N: null
  record_interval_s: 1.0e-3   # sampling of the written time series (rounded to whole steps dt_s)
  engine: compiled         # compiled (numba kernel, spatialpend_cli/engine) | numpy (the reference); equal to 1e-10

sensors:                   # the rig's measurement chain at each control instant (defaults: the paper's ideal)
  delay_samples: 0         # computation delay: the command computed at t_k is applied from t_k+d
  counts_per_rev: null     # encoder counts per revolution on theta2, alpha, beta (quantum 2 pi / counts); null = exact
  s5_resolution_um: null   # slider encoder resolution; null = exact
  velocity_source: "true"  # rates seen by LQR and SOSMC: "true" (the plant's) | finite_difference (backward
                           # difference of the measured positions at the control period) | filtered (that
                           # difference through a first-order low-pass); LQG estimates its own
  velocity_cutoff_hz: 100.0   # filtered only: the low-pass cut-off
  encoder_offset_deg: [0.0, 0.0, 0.0]   # theta2, alpha, beta encoders' zero error: each reads its angle + offset

actuators:                 # between the command and the effort on the plant (saturation: simulation.*_max)
  time_constant_s: 0.0     # first-order lag of the effort (motor current loop); 0 = none, else >= dt_s
  tau2_rate_max_Nm_s: null # slew-rate limit of the applied torque; null = none
  f5_rate_max_N_s: null    # ... and of the applied force

disturbance:
  alpha0_deg: 0.0          # initial pendulum tilt
  beta0_deg: 0.0
  impulse_mNm: 0.0         # impulsive torque on a pendulum joint (NOTES item 5)
  impulse_axis: alpha      # alpha | beta
  impulse_start_s: 0.2
  impulse_repeat_starts_s: []  # further start times of the same impulse (long hold, Figure 9: [30.0])
  impulse_duration_s: 1.0e-3
  noise_tau2_Nm: 0.0       # actuator noise band +- this on tau2
  noise_f5_N: 0.0          # ... and on f5
  noise_distribution: uniform   # uniform in the band (or gaussian, band = 1 sigma), held one control period
  measurement_noise_angle_deg: 0.0   # standard deviation on alpha, beta, theta2
  measurement_noise_s5_mm: 0.0
  seed: 0
  pushes: []               # further torque pulses of impulse_duration_s, each its own (signed) torques:
                           # [{start_s: 0.6, alpha_mNm: 300.0, beta_mNm: -200.0}, ...] (benchmark's pushes)
  excitation:              # identification experiments (docs/identify.md): a signal added to the command,
    kind: none             # none | prbs | chirp | multisine; held per control period, on the effort
    tau2_Nm: 0.0           # peak amplitude on tau2
    f5_N: 0.0              # ... and on f5
    band_hz: [0.2, 20.0]   # [f_low, f_high]: multisine lines, chirp sweep, PRBS level hold 1 / (2 f_high)
    start_s: 0.0
    duration_s: null       # null: to the end of the run
    seed: 0

plant_mismatch:            # the plant a run integrates: factors on the model above (plant, mechanism) by name,
                           # e.g. {L3: 0.8, pendulum_mass: 1.2}; controllers are always designed on the model.
                           # Names: pendulum_mass, pendulum_com_distance, Ipx, Ipy, Ipz (pendulum inertias),
                           # m2, m3, m4, m5, I2z, I3z, I4z (links, slider), L2, L3, L4 (the loop must close at x_e)
  factors: {}

output:
  results_dir: results
