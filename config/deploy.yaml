# Deployment from 0.1 L to L at 2 rev/orbit in one orbit, minimum acceleration
# (doc/model.md, maneuver 3).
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
    maneuver: deploy
    n_intervals: 100
    spin_rate: 2.0
    duration_orbits: 1.0
    tension_bounds: [0.01, 100.0]
    weights: [1.0, 1.0]
    min_length: 0.01
    theta_rel_bounds_deg: [-179.0, -1.0]
    search:
      starts: 6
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
      # The orientation the planner's search chooses for this deployment (1.821 rad,
      # plan.json start_state, the mirror of a retrieval; test_integration_maneuver checks
      # it to 0.01 deg): from any other one the optimum is a different, costlier plan.
      theta_1_deg: 104.357
      theta_rel_deg: -120.0
      spin_rates: [2.0, 2.0]
      lengths: [0.1, 0.1]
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
