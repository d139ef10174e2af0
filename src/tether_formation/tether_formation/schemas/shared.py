"""The parameters several executables share: the formation, the flown law, the timeline.

The formation block is shared by the simulator, the controller, the planner and the
recorder, the law block by the controller and the planner; a parameter file states them
once under ``/**``.
"""

from __future__ import annotations

from typing import Sequence

from ..control.law_settings import (FEEDBACK_MODES, LqrWeights, REFERENCE_K1, REFERENCE_K2,
                                    SATURATION_MODES)
from ..interface.param_schema import ParamSpec
from ..planning.problem import PAPER_MASSES_KG


# The components of a state's noise: name, what it applies to, unit, upper bound.
SIGMA_UNITS = (('angle_deg', 'theta_1 and theta_2', 'deg', 10.0),
               ('rate_deg_s', "theta_1' and theta_2'", 'deg/s', 10.0),
               ('length_m', 'Lambda_1 and Lambda_2 (tether 3 follows from the geometry)',
                'm', 1e6),
               ('length_rate_m_s', "Lambda_1' and Lambda_2'", 'm/s', 1e3))


# Where a run halts: the simulator stops there, the controller's halt guard keeps clear.
LIMIT_SPECS = (
    ParamSpec('limits.min_length', 1e-3,
              'Shortest admissible tether length; shorter stops the run', 'L',
              read_only=True, low=1e-6, high=1.0),
    ParamSpec('limits.fold_margin_deg', 0.5,
              'Stop when theta_1 - theta_2 is this close to 0 or -180 deg', 'deg',
              read_only=True, low=0.0, high=30.0),
)


def _positive_masses(value: Sequence[float]) -> str | None:
    return None if all(v > 0.0 for v in value) else 'every mass must be > 0'


FORMATION_SPECS = (
    ParamSpec('masses_kg', list(PAPER_MASSES_KG), 'Masses of satellites 1, 2, 3', 'kg',
              read_only=True, low=1e-6, high=1e9, size=3, check=_positive_masses),
    ParamSpec('altitude_km', 500.0, 'Altitude of the circular orbit of the centre of mass',
              'km', read_only=True, low=100.0, high=100000.0),
    ParamSpec('reference_length_m', 10000.0,
              'Reference tether length L (fully deployed); Lambda = l / L', 'm',
              read_only=True, low=1.0, high=1e8),
    ParamSpec('closed_formation', True,
              'Closed triangle (three tethers); false: open V formation with u_3 = 0',
              read_only=True),
)


_WEIGHT_DOCS = {
    'relative_angle': ('LQR weight on the theta_1 - theta_2 error', '1/rad^2'),
    'orientation': ('LQR weight on the mean orientation error (the end conditions leave it '
                    'free)', '1/rad^2'),
    'spin_rate': ("LQR weight on each libration-rate error theta_j'", '1/(rev/orbit)^2'),
    'length': ('LQR weight on each tether length error', '1/L^2'),
    'length_rate': ('LQR weight on each tether length-rate error', '1/(w L)^2'),
    'length_integral': ('LQR weight on each integrated length error (integral action: no '
                        'steady length offset under a model error)', '1/(L tau)^2'),
    'tension': ('LQR weight on each tension correction', '1/(m w^2 L)^2'),
    'applied_tension': ('LQR weight on each applied tension error behind a declared '
                        'tension lag (tension_lag_s; unused without one)', '1/(m w^2 L)^2'),
}
_DEFAULT_WEIGHTS = LqrWeights()

# The law a plan is flown with: the controller flies it, the planner inverts and validates
# plans with it. config/formation.yaml states them once, under /**, for both.
LAW_SPECS = (
    ParamSpec('k1', REFERENCE_K1,
              'Eq. 22 length gain (u per unit of Lambda - Lambda_c); the planner inverts and '
              'validates plans with it', 'nondimensional', low=1e-6, high=1e6),
    ParamSpec('k2', REFERENCE_K2,
              "Eq. 22 length-rate gain (u per unit of Lambda'); the planner inverts and "
              'validates plans with it', 'nondimensional', low=0.0, high=1e6),
    ParamSpec('libration_feedback', 'lqr',
              'none: Eq. 22 alone, as in the paper; lqr: plus a time-varying LQR correction '
              'on the full state error against formation/reference, with integral action on '
              'the lengths (gains from the linearised model along the plan)',
              choices=FEEDBACK_MODES),
    ParamSpec('lqr.saturation', 'clip',
              'What an LQR correction that would push a tension past tension_min or '
              'tension_max becomes: clip, each tension clipped on its own; scale, the whole '
              'correction shortened (its direction kept) until the tensions Eq. 22 alone keeps '
              'within the limits stay within them', choices=SATURATION_MODES),
) + tuple(
    ParamSpec(f'lqr.{name}', getattr(_DEFAULT_WEIGHTS, name), text, unit,
              low=1e-9 if name == 'tension' else 0.0, high=1e9)
    for name, (text, unit) in _WEIGHT_DOCS.items())


# The simulator and the controller mark when each state and command comes and goes
# (records.step_timeline), to split a lockstep step's time between DDS and the nodes.
TIMELINE_SPEC = ParamSpec(
    'timeline_file', '',
    'Write the monotonic times at which each state and command arrived and left to this '
    '.npz file at exit (bench/step_split splits each lockstep step with the files of '
    'both nodes); empty: off', read_only=True)
