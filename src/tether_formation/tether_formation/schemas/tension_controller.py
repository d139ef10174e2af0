"""The tension controller's parameters: the formation, the flown law, limits and waits."""

from __future__ import annotations

from .estimator import ESTIMATOR_SPECS
from .guard import GUARD_SPECS
from .shared import FORMATION_SPECS, LAW_SPECS, TIMELINE_SPEC
from ..control.law_settings import MAX_DELAY_PERIODS
from ..interface.param_schema import ParamSpec

CONTROLLER_SPECS = FORMATION_SPECS + LAW_SPECS + (
    ParamSpec('tension_min', 0.0, 'Lower tension limit (a tether cannot push)', 'm w^2 L',
              low=0.0, high=1e6),
    ParamSpec('tension_max', 1000.0, 'Upper tension limit', 'm w^2 L', low=0.0, high=1e9),
    ParamSpec('wait_for_plan', False,
              'Send no command before a plan has arrived (with libration_feedback lqr: its '
              'commanded lengths and its reference): a lockstep simulation holds its first '
              'state until then'),
    ParamSpec('state_timeout_s', 5.0,
              'Wall time without a state after which the controller reports STALE', 's',
              low=0.01, high=3600.0),
    ParamSpec('clock_lead_limit_s', 600.0,
              'A state stamped further than this ahead of /clock is not answered: either '
              '/clock is stale or the stamp is wrong (0: no check). Keep it above the '
              "simulator's control_period_s times the steps it takes per clock_period_s",
              's', low=0.0, high=1e9),
    ParamSpec('replan_wait_s', 60.0,
              'Wall time to hold a state at a replan time (plan_info next_replan_s) for the '
              'replan; then the current plan is flown on (0: never wait: free-running '
              'flights)', 's', low=0.0, high=86400.0),
    ParamSpec('replan_blend_s', 60.0,
              'Simulated time over which the differences between the old and the new '
              'commanded lengths, their rates and the reference fade out at a switch of '
              'plans, so the command stays continuous (0: switch at once)', 's',
              low=0.0, high=1e6),
    ParamSpec('tension_lag_s', [0.0, 0.0, 0.0],
              'First-order lag of each applied tension behind its command that the '
              "libration feedback is designed for (declared: the simulator's "
              "truth.tension_lag_s is the world's); 0: none", 's', read_only=True,
              low=0.0, high=1e5, size=3),
    ParamSpec('command_delay_periods', 0,
              'Control periods between the state a command answers and the period it acts '
              'over that the libration feedback is designed for (0: the next period, as in '
              "lockstep; 1: a period later; the simulator's command_age_median_periods "
              'reports what a free-running loop flies with)', 'periods', read_only=True,
              low=0, high=MAX_DELAY_PERIODS),
    ParamSpec('diagnostics_period_s', 1.0, 'Wall time between /diagnostics messages', 's',
              low=0.05, high=60.0),
    TIMELINE_SPEC,
) + ESTIMATOR_SPECS + GUARD_SPECS
