"""The simulator's parameters: the formation, its start, the run, the truth model."""

from __future__ import annotations

from .shared import FORMATION_SPECS, LIMIT_SPECS, SIGMA_UNITS, TIMELINE_SPEC
from ..control.law_settings import MAX_DELAY_PERIODS
from ..interface.param_schema import ParamSpec

# The truth model: how the simulated world departs from the model, all off by default.
# What defines the world a run is flown in (its lag, its sensor, its start, its seed) is
# read-only, so that a run is repeated by its parameters; the actuation errors may change
# at run time, as an actuator fault would, from the next step on.
TRUTH_SPECS = (
    ParamSpec('truth.seed', 0,
              'Seed of every draw of the truth model (start, tension noise, measurement '
              'noise: one stream each); the same seed repeats a run', '',
              read_only=True, low=0, high=2 ** 31 - 1),
    ParamSpec('truth.tension_scale', [0.0, 0.0, 0.0],
              'Scale error of each applied tension: (1 + scale) times the command. '
              'Changeable at run time (an actuator fault), from the next step', 'fraction',
              low=-1.0, high=10.0, size=3),
    ParamSpec('truth.tension_bias_n', [0.0, 0.0, 0.0],
              'Bias of each applied tension, added after the scale (a negative result is '
              'applied as zero: tethers never push). Changeable at run time', 'N',
              low=-1e9, high=1e9, size=3),
    ParamSpec('truth.tension_noise', 0.0,
              'White noise on each applied tension, drawn once per control period, as a '
              'fraction of the command (1 sigma). Changeable at run time', 'fraction',
              low=0.0, high=10.0),
    ParamSpec('truth.tension_lag_s', [0.0, 0.0, 0.0],
              'First-order lag time constant of each applied tension behind its command '
              '(after scale, bias and noise), integrated with the state; 0: none. The lag '
              'starts at rest at the first command. Read-only: it is part of the '
              'integrated system', 's', read_only=True, low=0.0, high=1e6, size=3),
) + tuple(
    ParamSpec(f'truth.noise.{name}', 0.0,
              f'Measurement noise on {what} in formation/state (1 sigma, white, drawn once '
              'per state; a resent state repeats its draw). The truth goes out on '
              'formation/true_state. Read-only: a run keeps its sensor', unit,
              read_only=True, low=0.0, high=high)
    for name, what, unit, high in SIGMA_UNITS
) + tuple(
    ParamSpec(f'truth.initial_sigma.{name}', 0.0,
              f'Dispersion of the start state in {what} around the configured or planned '
              'start (1 sigma), drawn once when the run starts', unit,
              read_only=True, low=0.0, high=high)
    for name, what, unit, high in SIGMA_UNITS
)

# The elastic world (doc/world.md): off by default, read-only (it is the integrated
# system). The defaults describe a braided high-modulus line of some 1 mm.
_ELASTIC = 'truth.elastic.'
ELASTIC_SPECS = (
    ParamSpec(_ELASTIC + 'enabled', False,
              'Fly the elastic world: the satellites in three dimensions, each tether an '
              'elastic line that goes slack, paid out by a tension-controlled winch with '
              "limits. The commanded tensions are the winches' commands; formation/state "
              "reports the distances between the satellites and the tethers' angles in the "
              'orbital plane', read_only=True),
    ParamSpec(_ELASTIC + 'stiffness_n', [1e5, 1e5, 1e5],
              'Axial stiffness EA of each tether', 'N', read_only=True, low=1.0, high=1e12,
              size=3),
    ParamSpec(_ELASTIC + 'damping_s', 0.1,
              'Material damping of the lines as a retardation time (damping coefficient EA '
              'times this)', 's', read_only=True, low=0.0, high=1e4),
    ParamSpec(_ELASTIC + 'tether_mass_kg', [7.0, 7.0, 7.0],
              'Mass of each tether (0.7 kg/km over 10 km by default); constant through the '
              'run', 'kg', read_only=True, low=0.0, high=1e6, size=3),
    ParamSpec(_ELASTIC + 'elements', 1,
              'Lumped elements per tether (1: a massless line, its mass at its ends; more: '
              'beads that swing sideways)', '', read_only=True, low=1, high=50),
    ParamSpec(_ELASTIC + 'winch.max_rate_m_s', 10.0, 'Largest reel rate of each winch',
              'm/s', read_only=True, low=1e-6, high=1e4),
    ParamSpec(_ELASTIC + 'winch.max_acceleration_m_s2', 0.5,
              'Largest reel acceleration of each winch', 'm/s^2', read_only=True, low=1e-6,
              high=1e4),
    ParamSpec(_ELASTIC + 'winch.tension_time_s', 5.0,
              'Time constant with which a winch brings its tension to the command',
              's', read_only=True, low=1e-3, high=1e5),
    ParamSpec(_ELASTIC + 'winch.integral_time_s', 20.0,
              "Integral time of the winch's tension loop (4 times the tension time: "
              'critically damped)', 's', read_only=True, low=1e-3, high=1e6),
    ParamSpec(_ELASTIC + 'winch.speed_time_s', 0.5,
              "Time constant with which a winch's motor follows its reel-rate command",
              's', read_only=True, low=1e-4, high=1e4),
    ParamSpec(_ELASTIC + 'out_of_plane_m', [0.0, 0.0, 0.0],
              "Each satellite's offset from the orbital plane at the start", 'm',
              read_only=True, low=-1e6, high=1e6, size=3),
    ParamSpec(_ELASTIC + 'out_of_plane_rate_m_s', [0.0, 0.0, 0.0],
              "Each satellite's rate out of the orbital plane at the start", 'm/s',
              read_only=True, low=-1e3, high=1e3, size=3),
)

SIMULATOR_SPECS = FORMATION_SPECS + (
    ParamSpec('initial.source', 'config',
              'Start from the initial.* parameters (config) or from the first point of the '
              'plan on formation/reference (plan; the run waits for it)',
              read_only=True, choices=('config', 'plan')),
    ParamSpec('initial.theta_1_deg', 0.0, 'Initial angle of tether 1 from the local vertical',
              'deg', read_only=True, low=-360.0, high=360.0),
    ParamSpec('initial.theta_rel_deg', -120.0, 'Initial theta_1 - theta_2 (-120: equilateral)',
              'deg', read_only=True, low=-179.0, high=-1.0),
    ParamSpec('initial.spin_rates', [2.0, 2.0],
              "Initial theta_1', theta_2' relative to the orbital frame", 'rev/orbit',
              read_only=True, low=-100.0, high=100.0, size=2),
    ParamSpec('initial.lengths', [1.0, 1.0], 'Initial Lambda_1, Lambda_2', 'L',
              read_only=True, low=1e-3, high=100.0, size=2),
    ParamSpec('initial.length_rates', [0.0, 0.0], "Initial Lambda_1', Lambda_2'", 'w L',
              read_only=True, low=-100.0, high=100.0, size=2),
    ParamSpec('start_time_s', 0.0,
              'Simulated time of the first state. With initial.source plan, a plan stamped '
              'with a start time (not zero) starts the run at that time instead', 's',
              read_only=True, low=0.0, high=1e9),
    ParamSpec('control_period_s', 1.0, 'Simulated time between states (tensions held)', 's',
              read_only=True, low=1e-3, high=3600.0),
    ParamSpec('mode', 'lockstep', 'Wait for each command (lockstep) or run on a wall timer',
              read_only=True, choices=('lockstep', 'free_running')),
    ParamSpec('real_time_factor', 100.0, 'Simulated seconds per wall second (free_running)',
              '', low=1e-3, high=1e6),
    ParamSpec('command_latency_periods', 0,
              'free_running: a command answering the state at t is held from the step that '
              'begins at t + command_latency_periods control periods (at once if it arrives '
              'later), so that the loop flies a fixed delay the controller can be designed '
              'for (its command_delay_periods); 0: from the tick after it arrives. Must be 0 '
              'in lockstep', 'periods', read_only=True, low=0, high=MAX_DELAY_PERIODS),
    ParamSpec('command_timeout_s', 10.0,
              'free_running: the longest simulated time a command is held. Past it the run '
              'pauses (time stands still, the state is published again every '
              'lockstep_resend_s) until a command answers the current state; 0: hold '
              'commands for ever', 's', low=0.0, high=1e9),
    ParamSpec('end_time_s', 0.0, 'Simulated time at which the run ends; 0 runs until stopped',
              's', low=0.0, high=1e9),
    ParamSpec('stop_after_plan', False,
              'End the run settle_orbits after the end of the plan on formation/reference '
              '(instead of at end_time_s)'),
    ParamSpec('settle_orbits', 0.0,
              'Station keeping after the plan before the run ends (stop_after_plan), in '
              'orbits at altitude_km', 'orbits', low=0.0, high=1000.0),
    ParamSpec('integrator.rel_tol', 1e-10, 'Dormand-Prince 5(4) relative error tolerance', '',
              read_only=True, low=1e-14, high=1e-3),
    ParamSpec('integrator.abs_tol', 1e-12, 'Dormand-Prince 5(4) absolute error tolerance', '',
              read_only=True, low=1e-16, high=1e-3),
    # The simulated world's orbit (the planner and the controller assume a circular one).
    ParamSpec('orbit.eccentricity', 0.0,
              'Eccentricity of the orbit of the centre of mass in the simulated world; '
              'altitude_km then sets the semi-major axis and time is scaled by the mean '
              'motion. 0: the circular model exactly', '', read_only=True, low=0.0, high=0.9),
    ParamSpec('orbit.start_true_anomaly_deg', 0.0,
              'True anomaly of the centre of mass at the first state (0: perigee)', 'deg',
              read_only=True, low=-360.0, high=360.0),
    *LIMIT_SPECS,
    ParamSpec('marker_period_s', 0.1,
              'Wall time between formation/satellites messages (viewers need no more)', 's',
              low=0.01, high=60.0),
    ParamSpec('clock_period_s', 0.005,
              'Shortest wall time between /clock messages (0: every step). Every state is '
              'stamped exactly; /clock only drives the clocks of use_sim_time nodes, and '
              'skipping it between steps saves a DDS write per step', 's', low=0.0, high=1.0),
    ParamSpec('lockstep_resend_s', 0.5,
              'Wall time after which an unanswered state is published again (lockstep, and '
              'free_running while paused)', 's',
              read_only=True, low=0.002, high=60.0),
    ParamSpec('diagnostics_period_s', 1.0, 'Wall time between /diagnostics messages', 's',
              low=0.05, high=60.0),
    ParamSpec('start_after_subscribers', 1,
              'The run starts (first state published) once formation/state has this many '
              'subscribers: the controller, plus any recorder that must see every state',
              '', read_only=True, low=0, high=100),
    ParamSpec('start_after_status_subscribers', 0,
              'The run also waits for this many subscribers of formation/run_status: a '
              'supervisor or recorder that must see the run start and end (a short run can '
              'be over before a late-discovered listener is matched)',
              '', read_only=True, low=0, high=100),
    ParamSpec('shutdown_at_end', True,
              'Exit when the run ends (status 0 at end_time, 1 after a physical violation)'),
    TIMELINE_SPEC,
) + TRUTH_SPECS + ELASTIC_SPECS
