"""The halt guard's parameters (the controller runs it)."""

from __future__ import annotations

from .shared import LIMIT_SPECS
from ..interface.param_schema import ParamSpec

GUARD_SPECS = (
    ParamSpec('guard.enabled', False,
              'Check each command against the halt conditions (limits.*) a horizon ahead '
              'with the model, in the estimated world if there is one, and send Eq. 22 '
              'alone or a slackened variant instead when it leads to a halt; counted on '
              '/diagnostics', read_only=True),
    ParamSpec('guard.horizon_periods', 60,
              'Control periods predicted: the command held over the first, Eq. 22 on the '
              'commanded lengths after it', 'periods', read_only=True, low=1, high=1000),
    ParamSpec('guard.margin', 1.5,
              'Safety factor on limits.min_length and limits.fold_margin_deg', '',
              read_only=True, low=1.0, high=100.0),
    ParamSpec('guard.watch', 10.0,
              'The prediction runs while a length or the relative angle, now or '
              'extrapolated over the horizon, is within this factor of its guarded limit',
              '', read_only=True, low=1.0, high=1e6),
) + LIMIT_SPECS
