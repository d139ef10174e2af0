"""The world estimator's parameters (the controller runs it)."""

from __future__ import annotations

from .shared import SIGMA_UNITS
from ..interface.param_schema import ParamSpec

ESTIMATOR_SPECS = (
    ParamSpec('estimator.enabled', False,
              "Estimate the mass fractions and each tether's tension scale and bias while "
              'flying, and fly Eq. 22, the LQR gains and the replans in the estimated world; '
              'publishes formation/world_estimate (false: the model, as configured)',
              read_only=True),
    ParamSpec('estimator.mass_sigma', 0.05,
              'Prior deviation of each mass, as a fraction of the configured one (the total '
              'mass is taken as configured: the motion cannot tell it from a common tension '
              'scale)', 'fraction', read_only=True, low=0.0, high=0.5),
    ParamSpec('estimator.scale_sigma', 0.05, 'Prior deviation of each tension scale',
              'fraction', read_only=True, low=0.0, high=1.0),
    ParamSpec('estimator.bias_sigma_n', 0.001,
              'Prior deviation of each tension bias. A scale and a bias are told apart only '
              "as the tension changes: a large prior slows the scale's estimate where a "
              'plan holds a tension small', 'N', read_only=True, low=0.0, high=1e6),
    ParamSpec('estimator.tension_noise', 0.01,
              'White noise of each applied tension per control period, as a fraction of '
              'the command, that the estimator allows for', 'fraction', read_only=True,
              low=0.0, high=1.0),
    ParamSpec('estimator.scale_walk_per_orbit', 0.0025,
              'How far a tension scale (and a bias, as a fraction of its prior) may drift '
              'in one orbit (1 sigma): the estimate then follows an actuator that changes',
              'fraction', read_only=True, low=0.0, high=1.0),
    ParamSpec('estimator.tension_input', 'command',
              'What the estimator takes as the tensions of each period: command (the '
              "simulator's echo of the command it held, else the last sent), or measured "
              '(the tensions formation/state carries in its effort, the mean over the '
              'period it ends, as a load cell measures them: for a world whose tension '
              'follows its command through dynamics the estimator does not model, such as '
              'winches; the scales and biases then read the sensor, not the actuator)',
              read_only=True, choices=('command', 'measured')),
    ParamSpec('estimator.publish_period_s', 10.0,
              'Simulated time between messages on formation/world_estimate', 's',
              low=0.0, high=1e6),
) + tuple(
    ParamSpec(f'estimator.noise.{name}', 0.0,
              f'Measurement noise on {what} in formation/state that the estimator allows '
              "for (1 sigma; the units of the simulator's truth.noise.*)", unit,
              read_only=True, low=0.0, high=high)
    for name, what, unit, high in SIGMA_UNITS
)
