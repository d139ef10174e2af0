# A general reconfiguration (doc/model.md, maneuver 5): here, shrink an equilateral
# triangle spinning at 2 rev/orbit to 0.6 L and spin it up to 3 rev/orbit in half an orbit.
# start / end: [theta_rel_deg, spin 1, spin 2, Lambda 1, Lambda 2, rate 1, rate 2];
# .nan leaves a component free. final_time <= 0 makes the final time free.
# Units: SI where the name says so; otherwise nondimensional (lengths in L, tensions in
# m w^2 L, time tau = w t, spin rates in rev/orbit).
# The formation and the law are those of formation.yaml, the first --params-file.

planner:
  ros__parameters:
    use_sim_time: true
    maneuver: reconfigure
    n_intervals: 100
    start: [-120.0, 2.0, 2.0, 1.0, 1.0, 0.0, 0.0]
    end: [-120.0, 3.0, 3.0, 0.6, 0.6, 0.0, 0.0]
    cost: acceleration
    final_time: 3.141592653589793
    tension_bounds: [0.01, 100.0]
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
      theta_1_deg: 0.0
      theta_rel_deg: -120.0
      spin_rates: [2.0, 2.0]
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
