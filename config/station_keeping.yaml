# Station keeping: an equilateral triangle spinning at 2 rev/orbit, L = 10 km, 500 km
# altitude, flown for two orbits in lockstep. The controller holds the measured lengths.
# Units: SI unless the name or the comment says otherwise; spin rates in rev/orbit,
# lengths in L, tensions and gains nondimensional (tension unit m w^2 L).
# The formation and the law are those of formation.yaml, the first --params-file; station
# keeping starts at time zero instead (no plan to resume).
/**:
  ros__parameters:
    start_time_s: 0.0

simulator:
  ros__parameters:
    initial:
      theta_1_deg: 0.0
      theta_rel_deg: -120.0
      spin_rates: [2.0, 2.0]
      lengths: [1.0, 1.0]
      length_rates: [0.0, 0.0]
    mode: lockstep
    # Two orbits at 500 km (2 x 5676.98 s).
    end_time_s: 11354.0
    integrator:
      rel_tol: 1.0e-10
      abs_tol: 1.0e-12

tension_controller:
  ros__parameters:
    use_sim_time: true
    tension_min: 0.0
    tension_max: 1000.0

recorder:
  ros__parameters:
    use_sim_time: true
