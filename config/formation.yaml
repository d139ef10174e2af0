# The formation every node of every run shares: masses, orbit, reference length, the law
# plans are made and flown with, the run's start time and control period. Each node gets
# this file as its first --params-file and the run's file (config/deploy.yaml, ...) as the
# second, whose entries win: a maneuver file states here only what it changes.
# scripts/run_maneuver.sh, plan.sh, sweep.sh and campaign.sh add the formation.yaml
# beside CONFIG themselves. Units: SI where the name says so; spin rates in rev/orbit,
# lengths in L, tensions and gains nondimensional (tension unit m w^2 L).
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
    # defaults (doc/parameters.md). A correction that would push a tension past its
    # bounds is shortened as a whole (scale) rather than cut tension by tension (clip):
    # it keeps its direction, and the feedback gives way instead of fighting the bound.
    k1: 100.0
    k2: 10.0
    libration_feedback: lqr
    lqr:
      saturation: scale
    # Simulated time between states: the simulator steps with it, the planner samples
    # and validates its plans with it.
    control_period_s: 1.0
# The controller flies that law in the world it estimates while flying (the masses, each
# tether's tension scale and bias), and checks each command against the halt conditions
# a minute ahead (doc/unknown_world.md). Set either false for the model as configured.
tension_controller:
  ros__parameters:
    estimator:
      enabled: true
    guard:
      enabled: true
