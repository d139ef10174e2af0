"""Optimal-control problem descriptions of the maneuvers (doc/model.md, the maneuvers).

A problem says what is wanted (boundary conditions, final time, cost, bounds, masses),
never how it is solved: :mod:`.transcription` turns it into a nonlinear programme.
"""

from __future__ import annotations

from dataclasses import dataclass, field
import math
from typing import Optional, Sequence

from ..dynamics.geometry import lambda_3 as third_length, relative_angle

Value = Optional[float]
# Names of the components of the 7-vector form, in order.
BOUNDARY_KEYS = ('theta_rel_deg', 'spin_rate_1', 'spin_rate_2', 'length_1', 'length_2',
                 'length_rate_1', 'length_rate_2')
# The paper's formation: three satellites of 100 kg.
PAPER_MASSES_KG = (100.0, 100.0, 100.0)
# The nominal formation in the 7-vector form: an equilateral triangle, fully deployed,
# spinning at 1 rev/orbit, lengths at rest (where spin_up starts and the guesses fill in).
NOMINAL_BOUNDARY = (-120.0, 1.0, 1.0, 1.0, 1.0, 0.0, 0.0)


@dataclass(frozen=True)
class Boundary:
    """Boundary conditions in the paper's form; ``None`` leaves a component free.

    Attributes
    ----------
    theta_rel_deg : float or None
        ``theta_1 - theta_2``, deg.
    spin_rates : pair of float or None
        ``theta_1', theta_2'`` (rev/orbit).
    lengths : pair of float or None
        ``Lambda_1, Lambda_2`` (L).
    length_rates : pair of float or None
        ``Lambda_1', Lambda_2'`` (w L).
    lambda_3 : float or None
        Length of tether 3 (L): an alternative way to fix the shape (the relative angle
        then follows from the law of cosines and must be left free).
    theta_1_deg : float or None
        Orientation of tether 1 from the local vertical; free unless a maneuver fixes it.
    """

    theta_rel_deg: Value = None
    spin_rates: tuple[Value, Value] = (None, None)
    lengths: tuple[Value, Value] = (None, None)
    length_rates: tuple[Value, Value] = (None, None)
    lambda_3: Value = None
    theta_1_deg: Value = None

    @classmethod
    def from_vector(cls, values: Sequence[Value], lambda_3: Value = None,
                    theta_1_deg: Value = None) -> 'Boundary':
        """Build from the 7-vector form.

        The vector is ``[theta_rel_deg, theta_1', theta_2', Lambda_1, Lambda_2, Lambda_1',
        Lambda_2']`` (``None`` entries free).
        """
        v = list(values)
        if len(v) != 7:
            raise ValueError(f'boundary: expected 7 values, got {len(v)}')
        return cls(v[0], (v[1], v[2]), (v[3], v[4]), (v[5], v[6]), lambda_3, theta_1_deg)

    def vector(self) -> list[Value]:
        """Return the 7-vector form (``None`` where free)."""
        return [self.theta_rel_deg, *self.spin_rates, *self.lengths, *self.length_rates]

    def as_dict(self) -> dict[str, object]:
        """JSON form: the 7-vector (null where free) with ``lambda_3`` and ``theta_1_deg``."""
        return {'vector': self.vector(), 'lambda_3': self.lambda_3,
                'theta_1_deg': self.theta_1_deg}

    @classmethod
    def from_dict(cls, data: dict) -> 'Boundary':
        """Inverse of :meth:`as_dict`."""
        return cls.from_vector(data['vector'], data.get('lambda_3'), data.get('theta_1_deg'))

    def fixed_states(self) -> dict[int, float]:
        """Return the fixed components of the state vector, by row (angles in rad).

        The state is ``[theta_1, theta_2, Lambda_1, Lambda_2, theta_1', theta_2',
        Lambda_1', Lambda_2']``; ``theta_rel_deg`` and ``lambda_3`` are conditions on two
        components and are not included.
        """
        fixed = {4: self.spin_rates[0], 5: self.spin_rates[1], 2: self.lengths[0],
                 3: self.lengths[1], 6: self.length_rates[0], 7: self.length_rates[1],
                 0: None if self.theta_1_deg is None else math.radians(self.theta_1_deg)}
        return {row: float(v) for row, v in fixed.items() if v is not None}

    def errors(self, x: Sequence[float]) -> dict[str, float]:
        """Absolute error of a state against each fixed condition.

        Keys are the condition names (``theta_rel_deg`` in deg, ``spin_rate_j`` in
        rev/orbit, ``length_j`` and ``lambda_3`` in L, ``length_rate_j`` in w L); free
        components are left out.
        """
        x = [float(v) for v in x]
        actual = {
            'theta_rel_deg': math.degrees(relative_angle(x)),
            'spin_rate_1': x[4], 'spin_rate_2': x[5], 'length_1': x[2], 'length_2': x[3],
            'length_rate_1': x[6], 'length_rate_2': x[7],
        }
        wanted = dict(zip(BOUNDARY_KEYS, self.vector()))
        out = {k: abs(actual[k] - v) for k, v in wanted.items() if v is not None}
        if self.lambda_3 is not None:
            out['lambda_3'] = abs(third_length(x[2], x[3], x[0] - x[1]) - self.lambda_3)
        return out

    def problems(self, where: str) -> list[str]:
        """Reasons these conditions are contradictory or impossible (empty if fine)."""
        reasons = []
        for name, value in zip(BOUNDARY_KEYS, self.vector()):
            if value is not None and not math.isfinite(value):
                reasons.append(f'{where}.{name} is not finite ({value})')
        for k, lam in enumerate(self.lengths):
            if lam is not None and lam <= 0.0:
                reasons.append(f'{where}.length_{k + 1} must be > 0, got {lam}')
        if self.theta_rel_deg is not None and not -180.0 < self.theta_rel_deg < 0.0:
            reasons.append(f'{where}.theta_rel_deg must lie in (-180, 0), got '
                           f'{self.theta_rel_deg}')
        if self.lambda_3 is not None:
            if self.theta_rel_deg is not None:
                reasons.append(f'{where}: lambda_3 and theta_rel_deg both fixed '
                               '(one determines the other)')
            if self.lambda_3 <= 0.0 or not math.isfinite(self.lambda_3):
                reasons.append(f'{where}.lambda_3 must be finite and > 0')
            elif None not in self.lengths:
                a, b = self.lengths
                if not abs(a - b) < self.lambda_3 < a + b:
                    reasons.append(
                        f'{where}.lambda_3 = {self.lambda_3} cannot close a triangle with '
                        f'lengths {a} and {b}')
        return reasons


@dataclass(frozen=True)
class ManeuverProblem:
    """One maneuver as an optimal-control problem in nondimensional units.

    Attributes
    ----------
    name : str
        Label used in reports.
    masses : tuple of 3 floats
        Satellite masses (only their ratios matter).
    start, end : Boundary
        Conditions at ``tau = 0`` and ``tau = tau_f``.
    final_time : float or None
        Fixed ``tau_f``, or None for a free final time.
    cost : str
        ``'min_time'`` (J = tau_f) or ``'acceleration'``
        (J = integral of W1 (theta_1''^2 + theta_2''^2) + W2 (sum of Lambda_j''^2)).
    weights : pair of float
        ``(W1, W2)`` of the acceleration cost.
    tension_bounds : pair of float
        Bounds on every tension, ``0 <= lower < upper``.
    min_length : float
        Path constraint on every tether length.
    theta_rel_bounds_deg : pair of float
        Path constraint on ``theta_1 - theta_2``: keeps the triangle from folding.
    final_time_bounds : pair of float
        Search range of a free final time.
    closed : bool
        Closed triangle (False: open V formation, ``u_3 = 0``).
    n_intervals : int
        Collocation intervals of the final (refined) solve.
    """

    name: str
    masses: tuple[float, float, float] = PAPER_MASSES_KG
    start: Boundary = field(default_factory=Boundary)
    end: Boundary = field(default_factory=Boundary)
    final_time: Value = None
    cost: str = 'min_time'
    weights: tuple[float, float] = (1.0, 1.0)
    tension_bounds: tuple[float, float] = (0.01, 2.0)
    min_length: float = 0.01
    theta_rel_bounds_deg: tuple[float, float] = (-179.0, -1.0)
    final_time_bounds: tuple[float, float] = (0.05, 50.0)
    closed: bool = True
    n_intervals: int = 100

    def problems(self) -> list[str]:
        """Reasons the problem is malformed or contradictory (empty when it is fine)."""
        reasons = self.start.problems('start') + self.end.problems('end')
        if self.cost not in ('min_time', 'acceleration'):
            reasons.append(f"cost must be 'min_time' or 'acceleration', got {self.cost!r}")
        if self.cost == 'min_time' and self.final_time is not None:
            reasons.append('cost min_time needs a free final time (final_time given)')
        if self.final_time is not None and not (
                math.isfinite(self.final_time) and self.final_time > 0.0):
            reasons.append(f'final_time must be finite and > 0, got {self.final_time}')
        lo, hi = self.final_time_bounds
        if not 0.0 < lo < hi:
            reasons.append(f'final_time_bounds must satisfy 0 < lower < upper, got {lo}, {hi}')
        u_lo, u_hi = self.tension_bounds
        if not (math.isfinite(u_lo) and 0.0 <= u_lo < u_hi):
            reasons.append(
                f'tension_bounds must satisfy 0 <= lower < upper, got {u_lo}, {u_hi}')
        if any(w < 0.0 or not math.isfinite(w) for w in self.weights):
            reasons.append(f'weights must be finite and >= 0, got {self.weights}')
        a, b = self.theta_rel_bounds_deg
        if not -180.0 <= a < b <= 0.0:
            reasons.append(f'theta_rel_bounds_deg must satisfy -180 <= lower < upper <= 0, '
                           f'got {a}, {b}')
        if not 0.0 < self.min_length < 1.0:
            reasons.append(f'min_length must lie in (0, 1), got {self.min_length}')
        if not 4 <= self.n_intervals <= 5000:
            reasons.append(f'n_intervals must lie in [4, 5000], got {self.n_intervals}')
        if len(self.masses) != 3 or any(m <= 0.0 or not math.isfinite(m) for m in self.masses):
            reasons.append(f'masses must be three finite values > 0, got {self.masses}')
        for where, bnd in (('start', self.start), ('end', self.end)):
            for k, lam in enumerate(bnd.lengths):
                if lam is not None and lam < self.min_length:
                    reasons.append(f'{where}.length_{k + 1} = {lam} is below min_length '
                                   f'{self.min_length}')
            rel = bnd.theta_rel_deg
            if rel is not None and not a <= rel <= b:
                reasons.append(f'{where}.theta_rel_deg = {rel} is outside '
                               f'theta_rel_bounds_deg [{a}, {b}]')
        return reasons
