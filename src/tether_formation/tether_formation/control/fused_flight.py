"""A validation flight in compiled blocks: the tracker and the model's step fused.

:func:`tracking.fly` steps the tracker and the integrator from Python, two compiled calls
and their bookkeeping per control period. For a flight in the model itself (a plain
:class:`HeldTensionIntegrator`, or a law in an estimated world in a
:class:`WorldIntegrator`; no bumpless transfer), everything a period does is a
function of the state, the integral of the length errors and the inputs of that period,
which do not depend on the state: the commanded lengths, the reference and the gain.
Those are precomputed for the whole flight, and ``_BLOCK`` periods at a time run as one
compiled ``mapaccum`` of Eq. 22 with its feedback, the integral's update and one
Dormand-Prince step over the period.

The adaptive integrator takes exactly that single step whenever its error estimate
accepts it, which is the rule at the control periods of the suite. A block whose estimate
rejects a step, or whose triangle degenerates, hands the flight back to the stepwise path
at that period, so the result is the stepwise flight's to rounding either way.
"""

from __future__ import annotations

from typing import Sequence

import casadi as ca
import numpy as np

from .control_law import check_geometry, SINGULAR_DETERMINANT
from .gain_schedule import AUGMENTED_SIZE
from ..dynamics.compiled import CompiledFunction
from ..dynamics.integrator import HeldTensionIntegrator, WorldIntegrator
from ..dynamics.model import STATE_SIZE, WORLD_SIZE

# Control periods per compiled call.
_BLOCK = 64
_GAIN_SIZE = 3 * AUGMENTED_SIZE
_FUSED: dict[tuple, CompiledFunction] = {}


def tracker_period(tracker, x: ca.SX, lam_c: ca.SX, k1: ca.SX, k2: ca.SX, lo: ca.SX,
                   hi: ca.SX, x_ref: ca.SX, gain: ca.SX, z: ca.SX, pending: ca.SX,
                   valid: ca.SX, dtau: ca.SX, law_world: ca.SX | None = None) -> tuple:
    """One period of :meth:`PlanTracker.command` in SX, for the compiled flights.

    The tracker's rules: the last period's length error (``pending``, counted where
    ``valid`` is one) is added to the integral ``z`` over ``dtau`` before it is used;
    without feedback the reference is the state itself and there is no gain.

    Returns
    -------
    tuple
        The tensions sent (clipped), Eq. 22's before the clip, the determinant of its
        geometry, the length error (tether 3's zero for an open formation), whether a
        tension saturated (one or zero) and the integral used.
    """
    law = tracker.law
    lqr = tracker.schedule is not None
    z_now = z + valid * pending * dtau if lqr else z
    reference = x_ref if lqr else x
    gain_now = gain if lqr else ca.SX.zeros(gain.numel())
    clipped, raw, _, det, length_error = tracker.step_function(law_world is not None).function(
        x, lam_c, k1, k2, lo, hi, reference, ca.reshape(gain_now, 3, AUGMENTED_SIZE), z_now,
        *([] if law_world is None else [law_world]))
    tethers = 3 if law.closed else 2
    saturated = ca.logic_or(raw[0] < lo, raw[0] > hi)
    for i in range(1, tethers):
        saturated = ca.logic_or(saturated, ca.logic_or(raw[i] < lo, raw[i] > hi))
    if not law.closed:
        length_error = ca.vertcat(length_error[0:2], 0.0)
    return clipped, raw, det, length_error, saturated, z_now


def padded(values: np.ndarray, start: int, count: int, block: int) -> np.ndarray:
    """Columns ``start`` to ``start + count`` of ``values``, the last repeated to ``block``.

    A compiled block of ``block`` periods takes its inputs flat, period after period; a
    last block that is not full computes its remaining periods on the last inputs, in vain.
    """
    out = np.repeat(values[:, start + count - 1:start + count], block, axis=1)
    out[:, :count] = values[:, start:start + count]
    return out.ravel(order='F')


def can_fuse(tracker, integrator) -> bool:
    """Whether a flight of ``tracker`` in ``integrator`` can run in compiled blocks.

    A law in an estimated world flies fused in a :class:`WorldIntegrator` (both worlds
    are inputs of the block), a law in its model in a :class:`HeldTensionIntegrator`.
    """
    kind = HeldTensionIntegrator if tracker.law.world is None else WorldIntegrator
    return (type(integrator) is kind and tracker.profile is not None
            and tracker.blend is None and tracker.estimator is None
            and tracker.guard is None and tracker.actuator.direct)


def _fused_block(tracker, integrator) -> CompiledFunction:
    """``_BLOCK`` periods of tracker and step, compiled once per law, mode and world."""
    law = tracker.law
    feedback = tracker.schedule is not None
    worlds = law.world is not None
    key = (tuple(np.asarray(law.model.mu).tolist()), law.closed, feedback,
           tuple(np.asarray(integrator.model.mu).tolist()), integrator.rel_tol,
           integrator.abs_tol, worlds, tracker.saturation)
    if key in _FUSED:
        return _FUSED[key]
    rk = integrator._rk.function
    x, z = ca.SX.sym('x', STATE_SIZE), ca.SX.sym('z', 3)
    pending, valid = ca.SX.sym('pending', 3), ca.SX.sym('valid')
    lam_c, x_ref = ca.SX.sym('lambda_c', 3), ca.SX.sym('x_ref', STATE_SIZE)
    gain, dtau = ca.SX.sym('gain', _GAIN_SIZE), ca.SX.sym('dtau')
    k1, k2 = ca.SX.sym('k1', 3), ca.SX.sym('k2', 3)
    lo, hi, h = ca.SX.sym('u_min'), ca.SX.sym('u_max'), ca.SX.sym('h')
    # In estimated worlds: the law's and the integrator's, each an input.
    law_world, world = ca.SX.sym('law_world', WORLD_SIZE), ca.SX.sym('world', WORLD_SIZE)
    clipped, _, det, length_error, saturated, z_now = tracker_period(
        tracker, x, lam_c, k1, k2, lo, hi, x_ref, gain, z, pending, valid, dtau,
        law_world if worlds else None)
    x_next, error = rk(x, ca.vertcat(clipped, world) if worlds else clipped, h)[0:2]
    step = ca.Function('fused_period', [x, z, pending, valid, lam_c, x_ref, gain, dtau, k1,
                                        k2, lo, hi, h] + ([law_world, world] if worlds else []),
                       [x_next, z_now, length_error, 1.0 - saturated, error, det, saturated])
    name = 'fused_flight_world' if worlds else 'fused_flight'
    _FUSED[key] = CompiledFunction(step.mapaccum(name, _BLOCK, 4))
    return _FUSED[key]


def _inputs(tracker, taus: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Commanded lengths (3, K), references (8, K) and flat gains (33, K) at ``taus``.

    What :meth:`PlanTracker.commanded` and the gain schedule give at each time (without
    a transfer), for all the times at once.
    """
    plan_tau = taus - tracker.start
    lam = tracker.commanded_lengths_many(plan_tau)
    if tracker.schedule is None:
        return lam.T, np.zeros((STATE_SIZE, taus.size)), np.zeros((_GAIN_SIZE, taus.size))
    refs, gains = tracker.schedule.at_many(plan_tau)
    return lam.T, refs.T, gains.T


def fly_fused(tracker, integrator: HeldTensionIntegrator, x0: np.ndarray,
              times: Sequence[float], control_period: float, states: np.ndarray) -> int:
    """Fly as :func:`tracking.fly` does, in compiled blocks, into ``states`` (8, K).

    Leaves the tracker's integral, pending error and saturation count as the stepwise
    flight would, and the integrator's step count.

    Returns
    -------
    int
        The commands given: ``states[:, :done + 1]`` are flown, and the stepwise path
        goes on with the command at ``times[done]`` (none left when ``len(times) - 1``).

    Raises
    ------
    SingularGeometryError
        Where the stepwise flight would raise it.
    """
    taus = np.asarray(times, dtype=float)
    count = taus.size
    states[:, 0] = x0
    if count < 2:
        return 0
    block = _fused_block(tracker, integrator)
    law = tracker.law
    upper = law.u_max if np.isfinite(law.u_max) else 1e300
    lam, refs, gains = _inputs(tracker, taus[:-1])
    # The tracker's own state before the first command.
    x = np.asarray(x0, dtype=float).copy()
    z = tracker.integral.copy()
    feedback = tracker.schedule is not None
    pending, valid, first_dtau = np.zeros(3), 0.0, 0.0
    if feedback:
        pending, valid, first_dtau = tracker.pending_error(float(taus[0]))
    dtaus = np.concatenate([[first_dtau], np.diff(taus[:-1])])
    constants = [np.tile(law.k1, _BLOCK), np.tile(law.k2, _BLOCK),
                 np.full(_BLOCK, law.u_min), np.full(_BLOCK, upper),
                 np.full(_BLOCK, control_period)]
    if law.world is not None:
        constants += [np.tile(law.world, _BLOCK), np.tile(integrator.world, _BLOCK)]
    done = 0  # commands given
    while done < count - 1:
        n = min(_BLOCK, count - 1 - done)
        xs, zs, pends, valids, errors, dets, sats = block(
            x, z, pending, valid, *(padded(v, done, n, _BLOCK) for v in (
                lam, refs, gains, dtaus[None, :])), *constants)
        xs = xs.reshape(_BLOCK, STATE_SIZE).T
        # A non-finite state left to the stepwise path raises its own error there.
        bad = np.flatnonzero(~(np.abs(dets[:n]) > SINGULAR_DETERMINANT)
                             | ~(errors[:n] <= 1.0) | ~np.all(np.isfinite(xs[:, :n]), axis=0))
        good = int(bad[0]) if bad.size else n
        if good < n:
            # The first period that does not go as one step: a degenerate triangle raises
            # where the stepwise flight would, a rejected step is left to it.
            check_geometry(float(dets[good]))
        if good:
            states[:, done + 1:done + 1 + good] = xs[:, :good]
            z = zs[3 * (good - 1):3 * good].copy()
            pending = pends[3 * (good - 1):3 * good].copy()
            valid = float(valids[good - 1])
            x = xs[:, good - 1].copy()
            tracker.saturated_steps += int(np.sum(sats[:good]))
            integrator.steps_taken += good
            done += good
        if good < n:
            break
    if feedback and done:
        tracker.carry_integral(z, pending, valid, float(taus[done - 1]))
    return done
