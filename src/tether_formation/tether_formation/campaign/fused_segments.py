"""A dispersed flight with the world estimator in compiled blocks.

Stepped from Python, a period of a campaign's estimating flight is a handful of compiled
calls and their bookkeeping: the measurement, the filter's prediction and update, the
law in the world just estimated, the truth model's tension errors and one step of the
world. Between replans none of it depends on Python's decisions, so :class:`FusedSegments`
runs ``_BLOCK`` periods at a time as one compiled ``mapaccum``; the noise of the world is
drawn beforehand from the world's own generators, in the order the stepwise flight draws
it, so a sample keeps its draws.

A block stops, and the stepwise flight takes over at that period, wherever the stepwise
flight would decide something: the halt guard's watch zone, a step the adaptive
integrator would split, a degenerate triangle, a filter that loses its finite estimate.
A state past the simulator's limits ends the flight there, as a step of its own would.
"""

from __future__ import annotations

import casadi as ca
import numpy as np

from ..control.control_law import SINGULAR_DETERMINANT
from ..control.fused_flight import padded, tracker_period
from ..control.gain_schedule import AUGMENTED_SIZE
from ..control.halt_guard import watch_expression
from ..control.tracking import PlanTracker
from ..dynamics.compiled import CompiledFunction
from ..dynamics.integrator import dopri54_step, HeldTensionIntegrator, WorldIntegrator
from ..dynamics.model import model_world, parametric_dynamics, STATE_SIZE
from ..dynamics.safety import PhysicalLimits, state_violations
from ..estimation.world_estimator import law_world_expression, LONGEST_GAP, PARAMETER_SIZE
from ..world.simulated_world import SimulatedWorld

# Control periods per compiled call: a block that stops early has computed the rest in
# vain, and a flight stops at every replan.
_BLOCK = 32
_GAIN_SIZE = 3 * AUGMENTED_SIZE
_SIZE = STATE_SIZE + PARAMETER_SIZE
_BLOCKS: dict[tuple, CompiledFunction] = {}


def _fused_block(tracker: PlanTracker, world: SimulatedWorld) -> CompiledFunction:
    """``_BLOCK`` periods of the estimating flight, compiled once per kind of flight."""
    law, integrator = tracker.law, world.integrator
    key = (tuple(np.asarray(law.model.mu).tolist()), law.closed, integrator.rel_tol,
           integrator.abs_tol, tracker.saturation)
    if key in _BLOCKS:
        return _BLOCKS[key]
    cycle = tracker.estimator.filter.cycle_function.function
    sym = ca.SX.sym
    # Carried from period to period.
    x, mean, cov = sym('x', STATE_SIZE), sym('mean', _SIZE), sym('covariance', _SIZE ** 2)
    z, pending, valid, last = sym('z', 3), sym('pending', 3), sym('valid'), sym('last', 3)
    # Of each period: the plan's, and the noise drawn for it.
    lam_c, x_ref, gain = sym('lambda_c', 3), sym('x_ref', STATE_SIZE), sym('gain', _GAIN_SIZE)
    dtau, h_est = sym('dtau'), sym('h_estimate')
    seen_noise, tension_noise = sym('measurement_noise', STATE_SIZE), sym('tension_noise', 3)
    # The same every period.
    k1, k2, lo, hi, h = sym('k1', 3), sym('k2', 3), sym('u_min'), sym('u_max'), sym('h')
    r, q_state = sym('r', STATE_SIZE), sym('q_state', STATE_SIZE)
    q_param, fraction, floor = sym('q_param', PARAMETER_SIZE), sym('fraction'), sym('floor')
    scale, bias, noise = sym('scale', 3), sym('bias', 3), sym('noise')
    ratio, mu_true = sym('unit_ratio'), sym('mu_true', 3)
    watched, terms = sym('watched'), sym('watch_terms', 3)  # the guard's, if any

    # The measurement and the filter, as WorldEstimator.observe takes it.
    seen = x + seen_noise
    mean_next, cov_next, _ = cycle(mean, ca.reshape(cov, _SIZE, _SIZE), last, h_est, seen,
                                   r, q_state, q_param, fraction, floor)
    law_world = law_world_expression(mean_next[STATE_SIZE:])
    clipped, _, det, length_error, saturated, z_now = tracker_period(
        tracker, seen, lam_c, k1, k2, lo, hi, x_ref, gain, z, pending, valid, dtau, law_world)
    watch = watched * watch_expression(seen, terms, law.closed)
    # The truth model: the tension errors of ActuationErrors, then the world's own step.
    u = clipped * ratio
    applied = ca.fmax((1.0 + scale) * u + bias + noise * ca.fabs(u) * tension_noise, 0.0)
    xs, v = sym('xs', STATE_SIZE), sym('v', 6)
    dynamics = ca.Function('truth_dynamics', [xs, v],
                           [parametric_dynamics()(xs, v[0:3], v[3:6])])
    rk = dopri54_step(dynamics, law.model.lengths, integrator.rel_tol, integrator.abs_tol,
                      'truth_dopri54_step').function
    x_next, error, lengths, _ = rk(x, ca.vertcat(applied, mu_true), h)
    period = ca.Function(
        'fused_estimating_period',
        [x, mean, cov, z, pending, valid, last, lam_c, x_ref, gain, dtau, h_est, seen_noise,
         tension_noise, k1, k2, lo, hi, h, r, q_state, q_param, fraction, floor, scale, bias,
         noise, ratio, mu_true, watched, terms],
        [x_next, mean_next, ca.reshape(cov_next, _SIZE ** 2, 1), z_now, length_error,
         1.0 - saturated, clipped, error, det, saturated, watch, lengths, applied])
    name = f'fused_estimating_{"closed" if law.closed else "open"}'
    _BLOCKS[key] = CompiledFunction(period.mapaccum(name, _BLOCK, 7))
    return _BLOCKS[key]


class FusedSegments:
    """Flies the periods between replans of an estimating flight in compiled blocks.

    Parameters
    ----------
    tracker : PlanTracker
        The law flown, with its world estimator (and its guard, if any).
    world : SimulatedWorld
        The sample's world: a circular orbit, without a tension lag.
    unit_ratio : float
        Newtons per tension unit of the law over those of the world.
    limits : PhysicalLimits
        Where the world halts.
    """

    def __init__(self, tracker: PlanTracker, world: SimulatedWorld, unit_ratio: float,
                 limits: PhysicalLimits) -> None:
        self.tracker, self.world, self.unit_ratio, self.limits = (
            tracker, world, float(unit_ratio), limits)
        self.fused_periods = 0

    @staticmethod
    def applies(tracker: PlanTracker, world: SimulatedWorld) -> bool:
        """Whether a flight of ``tracker`` in ``world`` can run in these blocks."""
        return (tracker.estimator is not None and tracker.feedback == 'lqr'
                and tracker.actuator.direct and not world.settings.lagged
                and type(world.integrator) in (HeldTensionIntegrator, WorldIntegrator)
                and np.array_equal(getattr(world.integrator, 'world', model_world(
                    world.model.mu)), model_world(world.model.mu)))

    def _ready(self, tau: float) -> bool:
        """Whether the tracker's state lets the period at ``tau`` start a block."""
        tracker, estimator = self.tracker, self.tracker.estimator
        guard = tracker.guard
        return (tracker.schedule is not None and tracker.profile is not None
                and estimator.filter.mean is not None and estimator.last_command is not None
                and estimator.last_tau is not None and tau > estimator.last_tau
                and tau - estimator.last_tau <= LONGEST_GAP
                and not (guard is not None and guard.watched))

    def _inputs(self, taus: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Commanded lengths (3, n), references (8, n) and flat gains (33, n) at ``taus``.

        What the tracker's :meth:`~PlanTracker.commanded` and reference give, a transfer
        between plans included, for all the times at once.
        """
        tracker = self.tracker
        plan_tau = taus - tracker.start
        lam = tracker.commanded_lengths_many(plan_tau)
        refs, gains = tracker.schedule.at_many(plan_tau)
        blend = tracker.blend
        if blend is not None:
            for i in np.flatnonzero((plan_tau >= 0.0) & (plan_tau < blend.span)):
                lam[i] = tracker.commanded(float(plan_tau[i]))[0]
                refs[i], gains[i] = tracker.reference_at(float(plan_tau[i]))
        return lam.T, refs.T, gains.T

    def _draws(self, count: int) -> tuple[np.ndarray, np.ndarray]:
        """Draw the measurement and tension noise of ``count`` periods as a stepwise flight."""
        world = self.world
        noise = world.settings.noise
        seen = np.zeros((count, STATE_SIZE))
        if not noise.is_exact:
            seen = noise.sigmas(world.scaling) * world.measurement_rng.standard_normal(
                (count, STATE_SIZE))
        tension = np.zeros((count, 3))
        actuation = world.truth.actuation
        if actuation.noise:
            tension = world.truth.rng.standard_normal((count, 3))
        return seen, tension

    def fly(self, times: np.ndarray, k: int, stop: int, x: np.ndarray, states: np.ndarray,
            commanded: np.ndarray, tensions: np.ndarray) -> tuple[int, list[str]]:
        """Fly the periods ``k`` to at most ``stop - 1`` (command and step) from ``x``.

        Fills ``states[:, k + 1:k + 1 + done]``, and ``commanded`` and ``tensions`` of the
        periods flown, and leaves the tracker, its estimator and the world's generators as
        the stepwise flight would.

        Returns
        -------
        tuple
            The periods flown, and the simulator's reasons to halt at the state after the
            last of them (empty: none).
        """
        if stop <= k or not self._ready(float(times[k])):
            return 0, []
        tracker, world = self.tracker, self.world
        law, estimator = tracker.law, tracker.estimator
        filt = estimator.filter
        rngs = [world.measurement_rng, world.truth.rng]
        saved = [g.bit_generator.state for g in rngs]
        block = _fused_block(tracker, world)
        n_total = stop - k
        taus = np.asarray(times[k:stop], dtype=float)
        lam, refs, gains = self._inputs(taus)
        seen_noise, tension_noise = self._draws(n_total)
        dtaus = np.diff(np.concatenate([[estimator.last_tau], taus]))
        # The span of the first period counts only with an error pending.
        pending, valid, first = tracker.pending_error(float(taus[0]))
        integral_dtaus = np.concatenate([[first], np.diff(taus)])
        actuation = world.truth.actuation
        upper = law.u_max if np.isfinite(law.u_max) else 1e300
        constant = [law.k1, law.k2, [law.u_min], [upper], [tracker.period],
                    *filt.noise_inputs(), actuation.scale, actuation.bias, [actuation.noise],
                    [self.unit_ratio], world.model.mu, [float(tracker.guard is not None)],
                    np.zeros(3) if tracker.guard is None else tracker.guard.watch_terms(
                        tracker.period)]
        constant = [np.tile(np.asarray(c, dtype=float), _BLOCK) for c in constant]
        carried = [np.asarray(x, dtype=float).copy(), filt.mean.copy(),
                   filt.covariance.ravel(order='F'), tracker.integral.copy(), pending,
                   np.array([valid]), estimator.last_command.copy()]
        done, reasons = 0, []
        while done < n_total:
            n = min(_BLOCK, n_total - done)
            part = slice(done, done + n)
            out = block(*carried, *(padded(v, done, n, _BLOCK) for v in (
                lam, refs, gains, integral_dtaus[None, :], dtaus[None, :], seen_noise.T,
                tension_noise.T)), *constant)
            xs = out[0].reshape(_BLOCK, STATE_SIZE).T[:, :n]
            means = out[1].reshape(_BLOCK, _SIZE).T[:, :n]
            covs = out[2].reshape(_BLOCK, _SIZE ** 2).T[:, :n]
            errors, dets, watch = out[7][:n], out[8][:n], out[10][:n]
            lengths = out[11].reshape(_BLOCK, 3).T[:, :n]
            # Where the stepwise flight decides something, it flies that period itself.
            stops = (~(np.abs(dets) > SINGULAR_DETERMINANT) | ~(errors <= 1.0)
                     | ~np.all(np.isfinite(xs), axis=0) | ~np.all(np.isfinite(means), axis=0)
                     | ~np.all(np.isfinite(covs), axis=0) | (watch > 0.5))
            good = int(np.flatnonzero(stops)[0]) if stops.any() else n
            for j in range(good):
                violations = state_violations(world.model, xs[:, j], self.limits,
                                              lengths[:, j])
                if violations:
                    good, reasons = j + 1, violations
                    break
            if good:
                last = good - 1
                flown = slice(k + done + 1, k + done + 1 + good)
                states[:, flown] = xs[:, :good]
                commanded[:, k + done:k + done + good] = lam[:, part][:, :good]
                tensions[:, k + done:k + done + good] = out[6].reshape(_BLOCK, 3).T[:, :good]
                carried = [xs[:, last].copy(), means[:, last].copy(), covs[:, last].copy(),
                           out[3][3 * last:3 * last + 3].copy(),
                           out[4][3 * last:3 * last + 3].copy(),
                           out[5][last:last + 1].copy(),
                           out[6][3 * last:3 * last + 3].copy()]
                world.truth.applied = out[12][3 * last:3 * last + 3].copy()
                tracker.saturated_steps += int(np.sum(out[9][:good]))
                done += good
            if good < n or reasons:
                break
        self._settle(taus, done, carried, saved, rngs)
        return done, reasons

    def _settle(self, taus: np.ndarray, done: int, carried: list[np.ndarray],
                saved: list[dict], rngs: list[np.random.Generator]) -> None:
        """Leave the tracker, the estimator and the generators after ``done`` periods."""
        for generator, state in zip(rngs, saved):
            generator.bit_generator.state = state
        self._draws(done)  # the draws of the periods flown, and no more
        if not done:
            return
        tracker, estimator = self.tracker, self.tracker.estimator
        filt = estimator.filter
        size = _SIZE
        filt.mean = carried[1]
        filt.covariance = carried[2].reshape((size, size), order='F')
        filt.updates += done
        estimator.last_tau = float(taus[done - 1])
        estimator.last_command = carried[6]
        tracker.law.set_world(estimator.world())
        tracker.carry_integral(carried[3], carried[4], carried[5][0], float(taus[done - 1]))
        self.fused_periods += done
