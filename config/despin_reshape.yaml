# Minimum-time despin from 3 to 1 rev/orbit while reshaping to an isosceles triangle
# with Lambda_3 = 1.5 (SPEC.md maneuver 2).
# Units: SI where the name says so; otherwise nondimensional (lengths in L, tensions in
# m w^2 L, time tau = w t, spin rates in rev/orbit).
/**:
  ros__parameters:
    masses_kg: [100.0, 100.0, 100.0]
    altitude_km: 500.0
    reference_length_m: 10000.0
    closed_formation: true
    k1: 100.0
    k2: 10.0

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
      control_period_s: 1.0
      tolerance: 0.02
