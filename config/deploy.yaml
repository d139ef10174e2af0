# Deployment from 0.1 L to L at 2 rev/orbit in one orbit, minimum acceleration
# (doc/model.md, maneuver 3).
# Units: SI where the name says so; otherwise nondimensional (lengths in L, tensions in
# m w^2 L, time tau = w t, spin rates in rev/orbit).
# The formation and the law are those of formation.yaml, the first --params-file.

planner:
  ros__parameters:
    use_sim_time: true
    maneuver: deploy
    n_intervals: 100
    spin_rate: 2.0
    duration_orbits: 1.0
    tension_bounds: [0.01, 100.0]
    # The lower bound grows with the spin (0.0019 at 2 rev/orbit, below 0.01: the
    # published problem; 0.0118 at 5 and 0.0301 at 8), keeping the faster maneuvers'
    # tethers far enough from slack for the feedback to act (doc/unknown_world.md).
    tension_floor_spin_fraction: 0.00047
    weights: [1.0, 1.0]
    min_length: 0.01
    theta_rel_bounds_deg: [-179.0, -1.0]
    search:
      starts: 12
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
