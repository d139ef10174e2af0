# Minimum-time despin from 3 to 1 rev/orbit while reshaping to an isosceles triangle
# with Lambda_3 = 1.5 (doc/model.md, maneuver 2).
# Units: SI where the name says so; otherwise nondimensional (lengths in L, tensions in
# m w^2 L, time tau = w t, spin rates in rev/orbit).
# The formation and the law are those of formation.yaml, the first --params-file.

planner:
  ros__parameters:
    use_sim_time: true
    maneuver: despin_reshape
    n_intervals: 100
    final_lambda_3: 1.5
    tension_bounds: [0.01, 2.0]
    min_length: 0.01
    theta_rel_bounds_deg: [-179.0, -1.0]
    search:
      starts: 6
      tau_f_guess: 1.0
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
      spin_rates: [3.0, 3.0]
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
