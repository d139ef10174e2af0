"""A guard against halts: a command is checked against the limits a few periods ahead.

Before a command goes out, the guard predicts with the model (in the estimated world when
there is one) what it leads to: the command held over the next control period, then Eq.
22 alone on the commanded lengths for the rest of a short horizon. If a predicted state
comes within the simulator's halt conditions (a tether at the shortest length, the
triangle within the fold margin; both with a safety factor), the guard tries other
commands within the tension limits: Eq. 22 without the libration correction, then that
with tethers slackened to their lower limit (every subset, the nearest to the command
first), then the equilibrium tensions. It sends the first that keeps the prediction
clear and counts the intervention; when none does, the command goes out unchanged and
the miss is counted.

Near the limits the motion is fast (a short tether spins up as it is reeled in), so the
prediction uses the adaptive Dormand-Prince integrator on the model's own dynamics, with
the estimated masses, scales and biases as inputs. The whole horizon is first one
compiled call taking one step a period; where the adaptive integrator would take that
step too (its error estimate accepts it, the rule at the suite's control periods) that is
the prediction, and otherwise the stepwise one from Python answers. It runs only while
the formation is in a watch zone around the limits (a tether within ``watch`` times its
guarded length, or the relative angle within ``watch`` times its guarded margin of
folding, now or at the end of the horizon at their present rates), so a flight far from
them pays a few comparisons per step.
"""

from __future__ import annotations

from dataclasses import dataclass, field
import math
from typing import Any, Mapping

import casadi as ca
import numpy as np

from .control_law import SINGULAR_DETERMINANT, SingularGeometryError, TensionLaw
from ..dynamics.compiled import CompiledFunction
from ..dynamics.geometry import relative_angle
from ..dynamics.integrator import WorldIntegrator
from ..dynamics.model import model_world, STATE_SIZE, WORLD_SIZE
from ..dynamics.safety import PhysicalLimits


@dataclass(frozen=True)
class GuardSettings:
    """What the guard keeps clear and how far ahead it looks.

    Attributes
    ----------
    limits : PhysicalLimits
        The halt conditions (the simulator's).
    horizon_steps : int
        Control periods predicted (the first with the command, the rest with Eq. 22).
    margin : float
        Safety factor on the limits: a tether is kept above ``margin * min_length`` and
        the relative angle ``margin * fold_margin`` away from folding.
    watch : float
        The prediction runs while the formation is within this factor of the guarded
        limits.
    """

    limits: PhysicalLimits = field(default_factory=PhysicalLimits)
    horizon_steps: int = 60
    margin: float = 1.5
    watch: float = 10.0

    def __post_init__(self) -> None:
        if not (isinstance(self.horizon_steps, int) and 1 <= self.horizon_steps <= 1000):
            raise ValueError(f'guard horizon_steps: expected 1..1000, got {self.horizon_steps}')
        for name in ('margin', 'watch'):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 1.0):
                raise ValueError(f'guard {name}: expected a finite factor >= 1, got {value}')


def guard_settings(values: Mapping[str, Any]) -> GuardSettings:
    """Return the settings given by the ``guard.*`` and ``limits.*`` parameter values."""
    return GuardSettings(PhysicalLimits.from_values(values), values['guard.horizon_periods'],
                         values['guard.margin'], values['guard.watch'])


def watch_expression(x: ca.SX, terms: ca.SX, closed: bool) -> ca.SX:
    """One where the state ``x`` lies in the guard's watch zone, else zero.

    ``terms`` are :meth:`HaltGuard.watch_terms`: the horizon's span, and the length and
    the angle from folding that are watched. A length and the relative angle are
    extrapolated over the span at their present rates, so that a tether reeled in fast
    is watched before it is short. The one definition of the zone: the guard evaluates
    it compiled, and a fused flight inside its blocks.
    """
    ahead, floor, zone = terms[0], terms[1], terms[2]
    l1, l2, r = x[2], x[3], x[0] - x[1]
    d1, d2, dr = x[6], x[7], x[4] - x[5]
    flag = ca.fmin(l1 + ca.fmin(d1, 0.0) * ahead, l2 + ca.fmin(d2, 0.0) * ahead) < floor
    if not closed:
        return flag
    c, sn = ca.cos(r), ca.sin(r)
    l3 = ca.sqrt(l1 ** 2 + l2 ** 2 + 2.0 * l1 * l2 * c)
    d3 = ca.if_else(l3 > 0.0, (l1 * d1 + l2 * d2 + (d1 * l2 + l1 * d2) * c
                               - l1 * l2 * sn * dr) / l3, 0.0)
    flag = ca.logic_or(flag, l3 + ca.fmin(d3, 0.0) * ahead < floor)
    rel = ca.atan2(sn, c)
    moved = rel + dr * ahead
    folding = ca.logic_or(ca.fmax(rel, moved) > -zone, ca.fmin(rel, moved) < -math.pi + zone)
    return ca.logic_or(flag, folding)


# The compiled watch zone, per openness.
_WATCHES: dict[bool, CompiledFunction] = {}


class HaltGuard:
    """Checks commands a few periods ahead and replaces those that lead to a halt.

    Parameters
    ----------
    law : TensionLaw
        Eq. 22 as flown (its model, gains, limits and estimated world).
    settings : GuardSettings
        The limits and the horizon.
    """

    def __init__(self, law: TensionLaw, settings: GuardSettings = GuardSettings()) -> None:
        self.law, self.settings = law, settings
        # Coarser than a world's: a prediction only needs to tell a halt from none.
        self._integrator = WorldIntegrator(law.model, rel_tol=1e-8, abs_tol=1e-10,
                                           name='guard_dopri54_step')
        self._compiled: CompiledFunction | None = None
        self.counts = {'guard_checks': 0, 'guard_interventions': 0, 'guard_misses': 0}
        self.last_reason = ''
        self.watched = False  # the last answer of watching()
        limits = settings.limits
        self._floor = settings.margin * limits.min_length
        self._fold = settings.margin * limits.fold_margin_rad

    def _world(self) -> np.ndarray:
        law = self.law
        return law.world if law.world is not None else model_world(law.model.mu)

    def watch_terms(self, period: float) -> np.ndarray:
        """Return what :func:`watch_expression` takes besides the state, for ``period``.

        The horizon's span, and the length and the angle from folding within which the
        formation is watched.
        """
        s = self.settings
        return np.array([s.horizon_steps * period, s.watch * self._floor, s.watch * self._fold])

    def watching(self, x: np.ndarray, period: float) -> bool:
        """Whether ``x`` lies in the watch zone (:func:`watch_expression`), kept in ``watched``.

        Checked at every command, so compiled (once per openness).
        """
        closed = self.settings.limits.closed
        if closed not in _WATCHES:
            xs, terms = ca.SX.sym('x', STATE_SIZE), ca.SX.sym('terms', 3)
            _WATCHES[closed] = CompiledFunction(ca.Function(
                'guard_watch_' + ('closed' if closed else 'open'), [xs, terms],
                [watch_expression(xs, terms, closed)]))
        self.watched = bool(_WATCHES[closed](x, self.watch_terms(period))[0] > 0.5)
        return self.watched

    def _horizon(self) -> CompiledFunction:
        """Return the whole prediction as one compiled call, one step of Dormand-Prince a period.

        ``(x, lam_c (3, H), first (1, H), command (3, H), k1, k2, lo, hi, world, h) ->
        (states (8, H), step errors (H), lengths (3, H), determinants (H))``: period ``k``
        holds ``command`` where ``first`` is one and Eq. 22 on ``lam_c[:, k]`` otherwise.
        """
        if self._compiled is None:
            law, steps = self.law, self.settings.horizon_steps
            x, lam_c = ca.SX.sym('x', STATE_SIZE), ca.SX.sym('lambda_c', 3)
            first, given = ca.SX.sym('first'), ca.SX.sym('command', 3)
            k1, k2 = ca.SX.sym('k1', 3), ca.SX.sym('k2', 3)
            lo, hi, h = ca.SX.sym('u_min'), ca.SX.sym('u_max'), ca.SX.sym('h')
            world = ca.SX.sym('world', WORLD_SIZE)
            raw, _, det, _, _ = law.symbolic(x, lam_c, k1, k2, world=world)
            clipped = ca.fmin(ca.fmax(raw, lo), hi)
            if not law.closed:
                clipped = ca.vertcat(clipped[0:2], 0.0)
            command = ca.if_else(first, given, clipped)
            x_next, error, lengths, _ = self._integrator._rk.function(
                x, ca.vertcat(command, world), h)
            period = ca.Function('guard_period', [x, lam_c, first, given, k1, k2, lo, hi,
                                                  world, h], [x_next, error, lengths, det])
            self._compiled = CompiledFunction(period.mapaccum(
                f'guard_horizon_{"closed" if law.closed else "open"}_{steps}', steps, 1))
        return self._compiled

    def _predicted(self, x: np.ndarray, u: np.ndarray, lam_c: np.ndarray,
                   dlam_c: np.ndarray, period: float) -> tuple[np.ndarray, np.ndarray] | None:
        """Return the states and lengths over the horizon from one compiled call (8, H), (3, H).

        None where that call is not the adaptive prediction: a period its error estimate
        would split, a degenerate triangle, a non-finite state (the stepwise prediction
        then answers, with its reasons).
        """
        law, steps = self.law, self.settings.horizon_steps
        upper = law.u_max if np.isfinite(law.u_max) else 1e300
        ahead = np.arange(steps) * period
        first = np.zeros(steps)
        first[0] = 1.0
        world = self._integrator.world
        states, errors, lengths, dets = self._horizon()(
            x, (lam_c[:, None] + dlam_c[:, None] * ahead).ravel(order='F'), first,
            np.tile(u, steps), np.tile(law.k1, steps), np.tile(law.k2, steps),
            np.full(steps, law.u_min), np.full(steps, upper), np.tile(world, steps),
            np.full(steps, period))
        states = states.reshape((steps, STATE_SIZE)).T
        if not (np.all(errors <= 1.0) and np.all(np.isfinite(states))
                and np.all(np.abs(dets[1:]) > SINGULAR_DETERMINANT)):
            return None
        return states, lengths.reshape((steps, 3)).T

    def violation(self, x: np.ndarray, u: np.ndarray, lam_c: np.ndarray,
                  dlam_c: np.ndarray, period: float) -> str:
        """Why ``u`` at ``x`` leads into the guarded limits within the horizon, or ''."""
        law, s = self.law, self.settings
        self._integrator.world = self._world()
        count = 3 if s.limits.closed else 2
        predicted = self._predicted(np.asarray(x, dtype=float), np.asarray(u, dtype=float),
                                    lam_c, dlam_c, period)
        if predicted is not None:
            return self._first_violation(*predicted, count)
        xk, command = np.asarray(x, dtype=float), np.asarray(u, dtype=float)
        for k in range(s.horizon_steps):
            try:
                if k > 0:
                    command = law.evaluate(xk, lam_c + k * period * dlam_c).tensions
                xk, lam, _ = self._integrator.step_observed(xk, command, period)
            except (RuntimeError, SingularGeometryError) as exc:
                return f'the prediction fails {k + 1} periods ahead ({exc})'
            shortest = float(np.min(lam[:count]))
            if not shortest > self._floor:
                j = int(np.argmin(lam[:count]))
                return (f'tether_{j + 1} predicted at {shortest:.4g} L {k + 1} periods '
                        f'ahead (kept above {self._floor:.4g} L)')
            if s.limits.closed:
                rel = relative_angle(xk)
                if not (-math.pi + self._fold < rel < -self._fold):
                    return (f'the triangle predicted within {math.degrees(self._fold):.3g} '
                            f'deg of folding {k + 1} periods ahead')
        return ''

    def _first_violation(self, states: np.ndarray, lengths: np.ndarray, count: int) -> str:
        """Return the stepwise prediction's reason for the first period that crosses, or ''."""
        s = self.settings
        short = ~(np.min(lengths[:count], axis=0) > self._floor)
        crossed = short.copy()
        if s.limits.closed:
            rel = np.remainder(states[0] - states[1] + math.pi, 2.0 * math.pi) - math.pi
            crossed |= ~((-math.pi + self._fold < rel) & (rel < -self._fold))
        hits = np.flatnonzero(crossed)
        if hits.size == 0:
            return ''
        k = int(hits[0])
        if short[k]:
            j = int(np.argmin(lengths[:count, k]))
            return (f'tether_{j + 1} predicted at {lengths[j, k]:.4g} L {k + 1} periods '
                    f'ahead (kept above {self._floor:.4g} L)')
        return (f'the triangle predicted within {math.degrees(self._fold):.3g} '
                f'deg of folding {k + 1} periods ahead')

    def choose(self, x: np.ndarray, u: np.ndarray, plain: np.ndarray, lam_c: np.ndarray,
               dlam_c: np.ndarray, period: float) -> tuple[np.ndarray, bool]:
        """Return the command to send for ``u`` and whether it was replaced.

        Parameters
        ----------
        x : numpy.ndarray
            The measured state.
        u : numpy.ndarray
            The command as computed.
        plain : numpy.ndarray
            Eq. 22 without the libration correction at ``x`` (within the limits).
        lam_c, dlam_c : numpy.ndarray
            The commanded lengths and rates now (held at their rate over the horizon).
        period : float
            The control period (tau).
        """
        if not self.watching(x, period):
            return u, False
        self.counts['guard_checks'] += 1
        reason = self.violation(x, u, lam_c, dlam_c, period)
        if not reason:
            return u, False
        law = self.law
        count = 3 if law.closed else 2
        # Eq. 22 alone, then with tethers slackened to the lower limit: every subset,
        # the nearest to the command first.
        slackened = []
        for mask in range(1, 2 ** count):
            lowered = plain.copy()
            for k in range(count):
                if mask >> k & 1:
                    lowered[k] = law.u_min
            slackened.append(lowered)
        slackened.sort(key=lambda c: float(np.sum((c - u) ** 2)))
        candidates = [plain] + slackened
        world = self._world()
        try:
            u0 = law.applied_equilibria(x[:, None], law.world)[:, 0]
            candidates.append(np.clip((u0 - world[6:9]) / world[3:6], law.u_min, law.u_max))
        except SingularGeometryError:  # a degenerate triangle has no equilibrium
            pass
        for candidate in candidates:
            if not self.violation(x, candidate, lam_c, dlam_c, period):
                self.counts['guard_interventions'] += 1
                self.last_reason = reason
                return candidate, True
        self.counts['guard_misses'] += 1
        self.last_reason = reason + '; no command within the limits avoids it'
        return u, False
