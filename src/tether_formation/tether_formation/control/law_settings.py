"""What a plan is flown with, as light data: Eq. 22's reference gains and the feedback.

The tension law (control_law), its libration feedback (gain_schedule, tracking) and the
parameter schemas all take these from here; nothing here needs CasADi.
"""

from __future__ import annotations

from dataclasses import dataclass, fields
import math
import operator
from typing import Any, Mapping

# The paper's gains of Eq. 22 (u per unit of Lambda - Lambda_c, and of Lambda').
REFERENCE_K1 = 100.0
REFERENCE_K2 = 10.0
# Libration feedback on top of Eq. 22: none (the paper) or a time-varying LQR correction.
FEEDBACK_MODES = ('none', 'lqr')
# What a correction that would push a tension past a limit becomes (control.saturation).
SATURATION_MODES = ('clip', 'scale')


@dataclass(frozen=True)
class LqrWeights:
    """Weights of the libration feedback (nondimensional state and tension units).

    Attributes
    ----------
    relative_angle : float
        On the error of ``theta_1 - theta_2`` (per rad^2).
    orientation : float
        On the error of the mean orientation ``(theta_1 + theta_2) / 2`` (per rad^2);
        the end conditions leave it free, so by default it is not held.
    spin_rate : float
        On each libration-rate error ``theta_j'`` (per (rev/orbit)^2).
    length : float
        On each of the three tether length errors (per L^2).
    length_rate : float
        On each tether length-rate error (per (w L)^2).
    length_integral : float
        On each integrated length error (per (L tau)^2).
    tension : float
        On each tension correction (per (m w^2 L)^2).
    applied_tension : float
        On each applied tension's error behind a declared lag (per (m w^2 L)^2); unused
        without a lag.
    """

    relative_angle: float = 10.0
    orientation: float = 0.0
    spin_rate: float = 100.0
    length: float = 100.0
    length_rate: float = 1.0
    length_integral: float = 100.0
    tension: float = 0.1
    applied_tension: float = 100.0

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            if not (math.isfinite(value) and value >= 0.0):
                raise ValueError(f'lqr weight {f.name} must be finite and >= 0, got {value}')
        if self.tension <= 0.0:
            raise ValueError(f'lqr weight tension must be > 0, got {self.tension}')


# Each period of delay adds three states to the design; a loop later than this is not one
# a feedback should be designed for.
MAX_DELAY_PERIODS = 10
# The fixed delay of a free-running flight, in control periods: at 500 times real time
# with a busy loop on each core of a 2-core machine, 97 % of the commands arrive within it.
FREE_RUNNING_DELAY_PERIODS = 8


@dataclass(frozen=True)
class ActuatorModel:
    """What lies between a command and the tension it becomes, as the feedback is designed.

    Attributes
    ----------
    lag : tuple of float
        First-order lag time constant of each tether's applied tension behind its
        command (nondimensional time; 0: none).
    delay_periods : int
        Whole control periods between the state a command answers and the period it is
        applied over (0: the next period, as in lockstep; at most
        :data:`MAX_DELAY_PERIODS`).
    """

    lag: tuple[float, float, float] = (0.0, 0.0, 0.0)
    delay_periods: int = 0

    def __post_init__(self) -> None:
        lag = tuple(float(v) for v in self.lag)
        if len(lag) != 3 or not all(math.isfinite(v) and v >= 0.0 for v in lag):
            raise ValueError(f'tension lag: expected 3 finite time constants >= 0, got '
                             f'{list(self.lag)}')
        object.__setattr__(self, 'lag', lag)
        try:
            delay = operator.index(self.delay_periods)
        except TypeError:
            delay = -1
        if isinstance(self.delay_periods, bool) or not 0 <= delay <= MAX_DELAY_PERIODS:
            raise ValueError(f'command delay: expected a whole number of periods from 0 to '
                             f'{MAX_DELAY_PERIODS}, got {self.delay_periods}')
        object.__setattr__(self, 'delay_periods', delay)

    @property
    def direct(self) -> bool:
        """Whether a command acts at once, over the period after its state."""
        return not any(self.lag) and self.delay_periods == 0

    @property
    def lagged(self) -> bool:
        """Whether any tether's tension lags."""
        return any(self.lag)


def weights_from(values: Mapping[str, Any]) -> LqrWeights:
    """Return the LQR weights given by the ``lqr.<weight>`` entries of parameter values."""
    return LqrWeights(**{f.name: values[f'lqr.{f.name}'] for f in fields(LqrWeights)})
