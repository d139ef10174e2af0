"""What a plan was made and validated for, carried with it (formation/plan_info).

A plan's commanded lengths are Eq. 22 inverted with particular gains, sampled on a
particular control period, and validated with a particular libration feedback. The
planner publishes these figures beside each plan; a controller compares them with its
own and reports a difference instead of assuming there is none.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, fields
import math
from typing import Sequence

from .law_settings import FEEDBACK_MODES, LqrWeights, SATURATION_MODES

# Relative difference below which two figures are the same (they cross DDS as doubles).
_SAME = 1e-9


@dataclass(frozen=True)
class PlanContract:
    """The figures a plan was made for.

    Attributes
    ----------
    start_time_s : float
        Simulated start of the plan (its stamp; 0: at the controller's next state).
    k1, k2 : float
        Eq. 22 gains the commanded lengths were inverted and validated with.
    control_period_s : float
        Control period of the samples and of the validation flight.
    libration_feedback : str
        Feedback the plan was validated with ('none' or 'lqr').
    weights : LqrWeights
        The weights of that feedback.
    validation_error : float
        Largest state error of the validation flight with that feedback.
    validation_error_eq22 : float
        The same with Eq. 22 alone (NaN if that flight broke down).
    next_replan_s : float
        Simulated time of the planner's next replan (0: none scheduled).
    saturation : str
        What that feedback's correction became where it saturated ('clip' or 'scale').
    """

    start_time_s: float
    k1: float
    k2: float
    control_period_s: float
    libration_feedback: str
    weights: LqrWeights
    validation_error: float
    validation_error_eq22: float
    next_replan_s: float = 0.0
    saturation: str = 'clip'

    def labelled_values(self) -> tuple[list[str], list[float]]:
        """Return the labels and values of the message form (all doubles)."""
        pairs = [('start_time_s', self.start_time_s), ('k1', self.k1), ('k2', self.k2),
                 ('control_period_s', self.control_period_s),
                 ('libration_feedback', float(FEEDBACK_MODES.index(self.libration_feedback))),
                 *((f'lqr.{k}', v) for k, v in asdict(self.weights).items()),
                 ('validation_error', self.validation_error),
                 ('validation_error_eq22', self.validation_error_eq22),
                 ('next_replan_s', self.next_replan_s),
                 ('lqr.saturation', float(SATURATION_MODES.index(self.saturation)))]
        return [p[0] for p in pairs], [float(p[1]) for p in pairs]

    @classmethod
    def from_labelled_values(cls, labels: Sequence[str],
                             values: Sequence[float]) -> 'PlanContract':
        """Inverse of :meth:`labelled_values`.

        Raises
        ------
        ValueError
            For a missing label, a size mismatch or an unknown feedback code.
        """
        if len(labels) != len(values):
            raise ValueError(f'{len(labels)} labels for {len(values)} values')
        data = dict(zip(labels, (float(v) for v in values)))
        try:
            weights = LqrWeights(**{f.name: data[f'lqr.{f.name}'] for f in fields(LqrWeights)})
            code = int(data['libration_feedback'])
            if not 0 <= code < len(FEEDBACK_MODES):
                raise ValueError(f'libration_feedback code {code} is unknown')
            cut = int(data.get('lqr.saturation', 0.0))
            if not 0 <= cut < len(SATURATION_MODES):
                raise ValueError(f'lqr.saturation code {cut} is unknown')
            return cls(data['start_time_s'], data['k1'], data['k2'],
                       data['control_period_s'], FEEDBACK_MODES[code], weights,
                       data['validation_error'], data['validation_error_eq22'],
                       data.get('next_replan_s', 0.0), SATURATION_MODES[cut])
        except KeyError as exc:
            raise ValueError(f'plan_info lacks {exc.args[0]!r}') from exc

    def differences(self, k1: float, k2: float, control_period_s: float | None,
                    feedback: str, weights: LqrWeights,
                    saturation: str | None = None) -> list[str]:
        """How the law about to fly this plan differs from the one it was made for.

        ``saturation``: the feedback's, compared when given.
        """
        out = []

        def differ(a: float, b: float) -> bool:
            return not math.isclose(a, b, rel_tol=_SAME, abs_tol=0.0)

        if differ(self.k1, k1) or differ(self.k2, k2):
            out.append(f'k1, k2 = {k1:g}, {k2:g} (plan made for {self.k1:g}, {self.k2:g})')
        if control_period_s is not None and differ(self.control_period_s, control_period_s):
            out.append(f'control period {control_period_s:g} s (plan sampled and validated '
                       f'at {self.control_period_s:g} s)')
        if feedback != self.libration_feedback:
            out.append(f'libration_feedback {feedback} (plan validated with '
                       f'{self.libration_feedback})')
        elif feedback == 'lqr' and weights != self.weights:
            changed = [f.name for f in fields(LqrWeights)
                       if differ(getattr(weights, f.name), getattr(self.weights, f.name))]
            if changed:
                out.append(f'lqr weights {", ".join(changed)} differ from the validated ones')
        if feedback == 'lqr' == self.libration_feedback and saturation is not None \
                and saturation != self.saturation:
            out.append(f'lqr.saturation {saturation} (plan validated with {self.saturation})')
        return out
