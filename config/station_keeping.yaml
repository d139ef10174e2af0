# Station keeping: an equilateral triangle spinning at 2 rev/orbit, L = 10 km, 500 km
# altitude, flown for two orbits in lockstep. The controller holds the measured lengths.
# Units: SI unless the name or the comment says otherwise; spin rates in rev/orbit,
# lengths in L, tensions and gains nondimensional (tension unit m w^2 L).
/**:
  ros__parameters:
    masses_kg: [100.0, 100.0, 100.0]
    altitude_km: 500.0
    reference_length_m: 10000.0
    closed_formation: true

simulator:
  ros__parameters:
    initial:
      theta_1_deg: 0.0
      theta_rel_deg: -120.0
      spin_rates: [2.0, 2.0]
      lengths: [1.0, 1.0]
      length_rates: [0.0, 0.0]
    control_period_s: 1.0
    mode: lockstep
    # Two orbits at 500 km (2 x 5676.98 s).
    end_time_s: 11354.0
    integrator:
      rel_tol: 1.0e-10
      abs_tol: 1.0e-12

tension_controller:
  ros__parameters:
    use_sim_time: true
    k1: 100.0
    k2: 10.0
    tension_min: 0.0
    tension_max: 1000.0

recorder:
  ros__parameters:
    use_sim_time: true
