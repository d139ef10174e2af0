# Minimum-time spin-up from 1 to 3 rev/orbit, equilateral, tensions in [0.01, 2]
# (doc/model.md, maneuver 1; the paper's optimum is tau_f = 1.503).
# Units: SI where the name says so; otherwise nondimensional (lengths in L, tensions in
# m w^2 L, time tau = w t, spin rates in rev/orbit).
/**:
  ros__parameters:
    masses_kg: [100.0, 100.0, 100.0]
    altitude_km: 500.0
    reference_length_m: 10000.0
    closed_formation: true
    # Simulated time at which the run and its plan start (simulator and planner). Not
    # zero: a plan stamped zero starts at whatever state its controller sees next, so a
    # controller restarted mid-maneuver could not resume it at the right point.
    start_time_s: 1.0
    # The law plans are made, validated and flown with: Eq. 22 (the paper's gains) and
    # the libration feedback (lqr; none: Eq. 22 alone). The lqr.* weights keep their
    # defaults (README, parameters).
    k1: 100.0
    k2: 10.0
    libration_feedback: lqr
    # Simulated time between states: the simulator steps with it, the planner samples
    # and validates its plans with it.
    control_period_s: 1.0

planner:
  ros__parameters:
    use_sim_time: true
    maneuver: spin_up
    n_intervals: 100
    tension_bounds: [0.01, 2.0]
    min_length: 0.01
    theta_rel_bounds_deg: [-179.0, -1.0]
    search:
      starts: 6
      tau_f_guess: 1.5
      coarse_intervals: 40
    validation:
      tolerance: 0.02

# How scripts/run_maneuver.sh flies this file: the plan, then station keeping for
# settle_orbits. initial.* is the maneuver's start, used with --start measured (the
# planner then plans from the simulator's held first state); with --start plan the
# simulator starts from the plan's first state instead.
simulator:
  ros__parameters:
    initial:
      theta_1_deg: 0.0
      theta_rel_deg: -120.0
      spin_rates: [1.0, 1.0]
      lengths: [1.0, 1.0]
      length_rates: [0.0, 0.0]
    mode: lockstep
    settle_orbits: 0.25

tension_controller:
  ros__parameters:
    use_sim_time: true
    tension_min: 0.0
    tension_max: 1000.0

recorder:
  ros__parameters:
    use_sim_time: true
