"""What flies a plan: Eq. 22 on the commanded lengths, plus the libration feedback.

One object serves the planner's validation flight and the controller node, so that a
plan is validated with exactly the law it is flown with. It is stepped once per control
period with the time and the measured state (``command``); it keeps the integral of the
length errors across plans, frozen while a tension saturates (no wind-up).

With a world estimator (:class:`~..estimation.world_estimator.WorldEstimator`) every
measured state and every command go to it first, and the law flies in the world it
estimates: Eq. 22's ``u0`` and scaling at every step, the feedback gains of each plan
as it is set.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import casadi as ca
import numpy as np

from .control_law import check_geometry, COMPILED_LAWS, TensionLaw, WORLD_SIZE
from .fused_flight import can_fuse, fly_fused
from .gain_schedule import AUGMENTED_SIZE, cached_gain_schedule, GainSchedule, hold_state
from .halt_guard import HaltGuard
from .law_settings import ActuatorModel, FEEDBACK_MODES, LqrWeights, SATURATION_MODES
from .saturation import scaled_command
from .trajectory import LengthProfile, Reference
from ..dynamics.compiled import CompiledFunction
from ..dynamics.model import STATE_SIZE
from ..dynamics.state import wrap_angle

_NO_GAIN = np.zeros(3 * AUGMENTED_SIZE)


@dataclass(frozen=True)
class TrackingOutput:
    """One command.

    Attributes
    ----------
    tensions : numpy.ndarray
        Tensions to apply, within the limits.
    correction : numpy.ndarray
        The libration feedback's share before clipping (zero with ``none``).
    commanded, commanded_rates : numpy.ndarray
        The commanded lengths Eq. 22 used and their rates.
    saturated : numpy.ndarray
        Tethers whose tension hit a limit.
    phase : str
        'following' the plan or 'station keeping' after it.
    guarded : bool
        Whether the halt guard replaced the command.
    """

    tensions: np.ndarray
    correction: np.ndarray
    commanded: np.ndarray
    commanded_rates: np.ndarray
    saturated: np.ndarray
    phase: str
    guarded: bool = False


@dataclass(frozen=True)
class Transfer:
    """A bumpless switch between plans: what is faded out after it.

    Attributes
    ----------
    span : float
        Duration of the fade (tau).
    offset, rate_offset : numpy.ndarray
        Old minus new commanded lengths and rates at the switch.
    ref_offset : numpy.ndarray or None
        Old minus new reference state at the switch (None without feedback).
    """

    span: float
    offset: np.ndarray
    rate_offset: np.ndarray
    ref_offset: np.ndarray | None

    def active(self, tau: float) -> bool:
        """Whether plan time ``tau`` lies in the fade."""
        return 0.0 <= tau < self.span

    def lengths(self, tau: float, lengths: np.ndarray,
                rates: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Add the fading offset: a cubic Hermite from (offset, rate offset) to zero."""
        s, h = tau / self.span, self.span
        return (lengths + (2 * s**3 - 3 * s**2 + 1) * self.offset
                + (s**3 - 2 * s**2 + s) * h * self.rate_offset,
                rates + (6 * s**2 - 6 * s) / h * self.offset
                + (3 * s**2 - 4 * s + 1) * self.rate_offset)

    def reference(self, tau: float, x_ref: np.ndarray) -> np.ndarray:
        """Add the fading reference offset (smoothstep from one to zero)."""
        if self.ref_offset is None:
            return x_ref
        s = tau / self.span
        return x_ref + (2 * s**3 - 3 * s**2 + 1) * self.ref_offset


class PlanTracker:
    """Eq. 22 with optional LQR libration feedback, for one plan at a time.

    Parameters
    ----------
    law : TensionLaw
        Eq. 22 (model, gains k1 and k2, tension limits).
    feedback : str
        'none' (Eq. 22 alone, as in the paper) or 'lqr'.
    weights : LqrWeights
        Weights of the libration feedback.
    estimator : WorldEstimator, optional
        Estimates the world from the states and commands; None: the law flies the model.
    guard : HaltGuard, optional
        Checks each command a few periods ahead against the halt conditions; None: none.
    actuator : ActuatorModel
        The lag and delay between a command and the formation that the feedback is
        designed for; the tracker keeps the state they add (the applied tensions as its
        commands make them, the command waiting to act) from its own commands.
    saturation : str
        What a correction that would push a tension past a limit becomes
        (:mod:`.saturation`): 'scale', shortened as a whole, or 'clip', each tension
        clipped on its own.
    """

    def __init__(self, law: TensionLaw, feedback: str = 'lqr',
                 weights: LqrWeights = LqrWeights(), estimator=None,
                 guard: HaltGuard | None = None,
                 actuator: ActuatorModel = ActuatorModel(),
                 saturation: str = 'clip') -> None:
        self.law = law
        self.estimator = estimator
        self.guard = guard
        self.actuator = actuator
        # The actuator's state: the lagged command as modelled (command units), the last
        # commands (the delay's and one more, at least two) with their times and reference
        # commands (applied units).
        self._lagged: np.ndarray | None = None
        self._commands: list[tuple[float, np.ndarray, np.ndarray]] = []
        self._actuator_tau: float | None = None
        self.period: float | None = None  # the control period (tau), from the plan
        self.saturation = ''  # set_feedback validates it and compiles the step for it
        self.set_feedback(feedback, weights, saturation)
        self.profile: LengthProfile | None = None
        self.schedule: GainSchedule | None = None
        self.hold_lengths: np.ndarray | None = None
        self.start = 0.0
        self.blend: Transfer | None = None
        self.integral = np.zeros(3)
        self.saturated_steps = 0
        self._last_tau: float | None = None
        self._pending: np.ndarray | None = None

    def set_feedback(self, feedback: str, weights: LqrWeights,
                     saturation: str | None = None) -> None:
        """Choose the mode and weights (gains follow at the next :meth:`set_plan`).

        ``saturation``: what a saturating correction becomes (None: unchanged).
        """
        if feedback not in FEEDBACK_MODES:
            raise ValueError(f'libration_feedback: {feedback!r} is not one of '
                             f'{list(FEEDBACK_MODES)}')
        if saturation is not None and saturation not in SATURATION_MODES:
            raise ValueError(f'lqr.saturation: {saturation!r} is not one of '
                             f'{list(SATURATION_MODES)}')
        self.feedback, self.weights = feedback, weights
        if saturation is not None and saturation != self.saturation:
            self.saturation = saturation
            self._step = self._build_step()
            self._steps: dict[tuple[bool, int], CompiledFunction] = {}

    def _build_step(self, with_world: bool = False, extra: int = 0) -> CompiledFunction:
        """Eq. 22 plus the correction from a gain and an error, as one compiled call.

        ``with_world``: in an estimated world, its last input. ``extra``: the size of the
        actuator's state in the gain (then its error and a feedforward follow ``z``). Kept
        per model and kind, as the law's own step.
        """
        law = self.law
        key = ('tracking', tuple(np.asarray(law.model.mu).tolist()), law.closed, with_world,
               extra, self.saturation)
        if key not in COMPILED_LAWS:
            COMPILED_LAWS[key] = self._generate_step(with_world, extra)
        return COMPILED_LAWS[key]

    def _generate_step(self, with_world: bool, extra: int) -> CompiledFunction:
        x, x_ref = ca.SX.sym('x', STATE_SIZE), ca.SX.sym('x_ref', STATE_SIZE)
        lam_c = ca.SX.sym('lambda_c', 3)
        k1, k2 = ca.SX.sym('k1', 3), ca.SX.sym('k2', 3)
        gain = ca.SX.sym('gain', 3, AUGMENTED_SIZE + extra)
        z = ca.SX.sym('z', 3)
        lo, hi = ca.SX.sym('u_min'), ca.SX.sym('u_max')
        err = x - x_ref
        # Angles may differ by whole turns between the plan and the flight.
        err[0:2] = ca.atan2(ca.sin(err[0:2]), ca.cos(err[0:2]))
        actuated = []
        if extra:
            act, ff = ca.SX.sym('actuator_error', extra), ca.SX.sym('feedforward', 3)
            correction = ff - ca.mtimes(gain, ca.vertcat(err, act, z))
            actuated = [act, ff]
        else:
            correction = -ca.mtimes(gain, ca.vertcat(err, z))
        world = ca.SX.sym('world', WORLD_SIZE) if with_world else None
        raw, _, det, lam, _ = self.law.symbolic(x, lam_c, k1, k2, correction, world)
        if self.saturation == 'scale':
            plain = self.law.symbolic(x, lam_c, k1, k2, None, world)[0]
            clipped = scaled_command(plain, raw, lo, hi, 3 if self.law.closed else 2)
        else:
            clipped = ca.fmin(ca.fmax(raw, lo), hi)
        if not self.law.closed:
            clipped = ca.vertcat(clipped[0:2], 0.0)
        length_error = lam - self.law.model.lengths(x_ref)[0]
        name = ('eq22_tracking_closed' if self.law.closed else 'eq22_tracking_open') + (
            '_world' if with_world else '') + (f'_actuated_{extra}' if extra else '') + (
            '_scaled' if self.saturation == 'scale' else '')
        inputs = [x, lam_c, k1, k2, lo, hi, x_ref, gain, z] + actuated + (
            [world] if with_world else [])
        # Eq. 22 with and without the correction share their terms: evaluate them once.
        return CompiledFunction(ca.Function(
            name, inputs, [clipped, raw, correction, det, length_error], {'cse': True}))

    def step_function(self, with_world: bool = False, extra: int = 0) -> CompiledFunction:
        """Return the compiled step of :meth:`_build_step` of a kind (built once)."""
        if not with_world and not extra:
            return self._step
        key = (with_world, extra)
        if key not in self._steps:
            self._steps[key] = self._build_step(*key)
        return self._steps[key]

    # ------------------------------------------------------------------ the world
    def observe(self, tau: float, x: np.ndarray) -> None:
        """Take the state measured at ``tau``: the actuator's model and the estimator follow.

        Behind a declared lag or delay the estimator is given the command that acted over
        the period just ended (its mean through the lag), not the last one sent.
        """
        acting = None if self.actuator.direct else self._advance_actuator(tau)
        if self.estimator is None:
            return
        if acting is not None:
            self.estimator.sent(acting)
        self.estimator.observe(tau, x)
        self.law.set_world(self.estimator.world())

    def sent(self, tau: float, tensions: np.ndarray,
             reference: np.ndarray | None = None) -> None:
        """Take the tensions commanded at the state of ``tau`` (with their reference, if any)."""
        if not self.actuator.direct:
            self._record_command(tau, tensions, reference)
        elif self.estimator is not None:
            self.estimator.sent(tensions)

    def held(self, tau: float, tensions: np.ndarray) -> None:
        """Take the world's echo of the command it held over the period ending at ``tau``.

        The estimator flies its periods on the echoes. Behind a declared lag the modelled
        mean through the lag stays its input (an echo is the command, not what the lag
        made of it).
        """
        if self.estimator is not None and not self.actuator.lagged:
            self.estimator.held(tau, tensions)

    def measured(self, tau: float, tensions: np.ndarray) -> None:
        """Take the tensions measured over the period ending at ``tau``.

        The estimator flies that period on them, in place of any command, echoed or
        modelled through a lag: they are what acted.
        """
        if self.estimator is not None:
            self.estimator.held(tau, tensions)

    # ------------------------------------------------------------------ plans
    def set_plan(self, start: float, profile: LengthProfile, reference: Reference | None,
                 hold_step: float, blend: float = 0.0,
                 hold_start: np.ndarray | None = None) -> float:
        """Fly a new plan from now on.

        Parameters
        ----------
        start : float
            Time (tau) of the plan's first point.
        profile : LengthProfile
            Commanded lengths (L) against tau.
        reference : Reference or None
            The optimal trajectory on the plan's grid; needed for the LQR and for holding
            the final state afterwards (without it the final commanded lengths are held
            and the feedback is off).
        hold_step : float
            Control period (tau) for the hold gains.
        blend : float
            Bumpless transfer from the plan in force (tau; 0: switch at once). The
            differences between the old and the new commanded lengths, their rates and
            the reference at ``start`` are added to the new ones and faded out over this
            time along cubics, so the command stays continuous through the switch.
        hold_start : numpy.ndarray, optional
            Where the gains' hold iteration starts (see :func:`compute_gain_schedule`);
            default: the hold of the plan in force, whose end a next plan (a replan)
            nearly shares. A first plan starts it from the stage weight.

        Returns
        -------
        float
            Wall time of the gain computation, s (0 without feedback; for gains
            computed before for the same reference, the time they took then).
        """
        schedule = None
        hold = None
        if reference is not None:
            if self.feedback == 'lqr':
                if hold_start is None and self.schedule is not None:
                    hold_start = self.schedule.hold_cost
                schedule = cached_gain_schedule(self.law, reference, self.weights, hold_step,
                                                self.actuator, hold_start)
            hold, _ = self.law.model.length_state(hold_state(reference.states[:, -1]))
        transfer = None
        if blend > 0.0 and self.profile is not None:
            old, old_rates, _ = self.commanded(start - self.start)
            new, new_rates = profile.sample(0.0)
            offset, rate_offset = old - new, old_rates - new_rates
            # Tether 3 of an open formation has no commanded length.
            offset[~np.isfinite(offset)] = 0.0
            rate_offset[~np.isfinite(rate_offset)] = 0.0
            ref_offset = None
            if self.schedule is not None and schedule is not None:
                # The reference moves with the commanded lengths, or the feedback would
                # fight Eq. 22 through the transfer.
                ref_offset = self.reference_at(start - self.start)[0] - schedule.at(0.0)[0]
                ref_offset[0:2] = wrap_angle(ref_offset[0:2])
            transfer = Transfer(float(blend), offset, rate_offset, ref_offset)
        # The integral carries over: a model error does not change with the plan.
        self.period = hold_step
        self.start, self.profile, self.schedule, self.hold_lengths, self.blend = \
            start, profile, schedule, hold, transfer
        return schedule.compute_time_s if schedule is not None else 0.0

    def reset(self) -> None:
        """Forget the plan in force and the integral: the next plan is a first one."""
        self.integral = np.zeros(3)
        self._last_tau = self._pending = None
        self.profile = self.schedule = self.hold_lengths = self.blend = None
        self.saturated_steps = 0

    # ------------------------------------------------------------------ stepping
    def commanded(self, tau: float) -> tuple[np.ndarray, np.ndarray, str]:
        """Commanded lengths and rates at plan time ``tau`` (from its start), and the phase."""
        profile = self.profile
        if tau >= profile.duration:
            lengths, rates, phase = self._held_lengths().copy(), np.zeros(3), 'station keeping'
        else:
            lengths, rates = profile.sample(tau)
            phase = 'following'
        if self.blend is not None and self.blend.active(tau):
            lengths, rates = self.blend.lengths(tau, lengths, rates)
        return lengths, rates, phase

    def commanded_lengths_many(self, plan_tau: np.ndarray) -> np.ndarray:
        """:meth:`commanded`'s lengths at each of the plan times ``plan_tau`` (K, 3).

        Without a transfer in progress (the caller's to check); the same values to the bit.
        """
        lengths = self.profile.sample_many(plan_tau)[0]
        held = plan_tau >= self.profile.duration
        if held.any():
            lengths[held] = self._held_lengths()
        return lengths

    def _held_lengths(self) -> np.ndarray:
        """Return the lengths held after the plan: its final state's, else its last command."""
        return self.profile.final_lengths if self.hold_lengths is None else self.hold_lengths

    def reference_at(self, plan_tau: float) -> tuple[np.ndarray, np.ndarray]:
        """Return the reference state (with a transfer's fading offset) and flat gain."""
        x_ref, gain = self.schedule.at(plan_tau, flat=True)
        if self.blend is not None and self.blend.active(plan_tau):
            x_ref = self.blend.reference(plan_tau, x_ref)
        return x_ref, gain

    def command(self, tau: float, x: np.ndarray) -> TrackingOutput:
        """Tensions for the measured state ``x`` at time ``tau`` (a plan must be set).

        Raises
        ------
        SingularGeometryError
            If the triangle is (nearly) degenerate.
        """
        self.observe(tau, x)
        plan_tau = tau - self.start
        lam_c, dlam_c, phase = self.commanded(plan_tau)
        law = self.law
        upper = law.u_max if np.isfinite(law.u_max) else 1e300
        schedule = self.schedule
        if schedule is None:
            x_ref, gain = x, _NO_GAIN
        else:
            x_ref, gain = self.reference_at(plan_tau)
            self._accumulate(tau)
        args = [x, lam_c, law.k1, law.k2, law.u_min, upper, x_ref, gain, self.integral]
        extra = 0
        if schedule is not None and not schedule.actuator.direct:
            errors, feedforward, reference_command = self._actuator_errors(tau, plan_tau)
            args += [errors, feedforward]
            extra = errors.size
        step = self.step_function(law.world is not None, extra)
        if law.world is not None:
            args.append(law.world)
        clipped, raw, correction, det, length_error = step(*args)
        check_geometry(float(det[0]))
        saturated = (raw < law.u_min) | (raw > law.u_max)
        if not law.closed:
            saturated[2] = False
        any_saturated = bool(saturated.any())
        if any_saturated:
            self.saturated_steps += 1
        guarded = False
        if self.guard is not None:
            clipped, guarded = self._guarded(x, clipped, raw, correction, lam_c, dlam_c)
        self.sent(tau, clipped, reference_command if extra else None)
        if schedule is not None:
            # A replaced command is not the law's: its error is not integrated either.
            self._hold_error(length_error, any_saturated or guarded)
        return TrackingOutput(clipped, correction, lam_c, dlam_c, saturated, phase, guarded)

    # ------------------------------------------------------------------ the actuator
    def _applied_units(self, command: np.ndarray) -> np.ndarray:
        world = self.law.world
        return command if world is None else world[3:6] * command + world[6:9]

    def _advance_actuator(self, tau: float) -> np.ndarray | None:
        """Carry the modelled lagged command to ``tau`` (once per new time).

        Returns the command that acted over the period just ended, its mean through the
        lag (command units), or None before any command and for a time seen before.
        """
        last = self._actuator_tau
        if last is not None and tau <= last:
            return None
        self._actuator_tau = tau
        if last is None or not self._commands:
            return None
        delay = self.actuator.delay_periods
        acting = self._commands[-1 - delay] if len(self._commands) > delay else self._commands[0]
        command, h = acting[1], tau - last
        lag = np.asarray(self.actuator.lag)
        lagged = lag > 0.0
        tau_lag = np.where(lagged, lag, 1.0)
        decay = np.where(lagged, np.exp(-h / tau_lag), 0.0)
        start = self._lagged
        mean = np.where(lagged, command + (start - command) * tau_lag / h * (1.0 - decay),
                        command)
        self._lagged = command + (start - command) * decay
        return mean

    def _actuator_errors(self, tau: float,
                         plan_tau: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Return the actuator's state errors, the feedforward and the reference command."""
        self._advance_actuator(tau)
        tension, command = self.schedule.actuator_reference(plan_tau)
        parts = []
        if self.actuator.lagged:
            parts.append(np.zeros(3) if self._lagged is None
                         else self._applied_units(self._lagged) - tension)
        delay = self.actuator.delay_periods
        if delay:
            waiting = [c for c in self._commands if c[0] < tau][-delay:]
            parts.extend(np.zeros(3) for _ in range(delay - len(waiting)))
            parts.extend(np.zeros(3) if c[2] is None else self._applied_units(c[1]) - c[2]
                         for c in waiting)
        return np.concatenate(parts), command - tension, command

    def _record_command(self, tau: float, command: np.ndarray,
                        reference: np.ndarray | None) -> None:
        """Keep a command sent (command units) with its reference; a resend replaces it."""
        entry = (tau, np.array(command, dtype=float), reference)
        if self._commands and self._commands[-1][0] == tau:
            self._commands[-1] = entry
        else:  # the commands waiting and the one acting
            self._commands = self._commands[-max(1, self.actuator.delay_periods):] + [entry]
        if self._lagged is None:  # the lag starts at rest at the first command
            self._lagged = entry[1].copy()

    def _guarded(self, x: np.ndarray, clipped: np.ndarray, raw: np.ndarray,
                 correction: np.ndarray, lam_c: np.ndarray,
                 dlam_c: np.ndarray) -> tuple[np.ndarray, bool]:
        """Return the halt guard's choice for a command (Eq. 22 alone its first fallback)."""
        if not self.guard.watching(x, self.period):  # most periods: nothing to prepare
            return clipped, False
        law = self.law
        scale = 1.0 if law.world is None else law.world[3:6]
        plain = np.clip(raw - correction / scale, law.u_min, law.u_max)
        if not law.closed:
            plain[2] = 0.0
        rates = np.where(np.isfinite(dlam_c), dlam_c, 0.0)
        lengths = np.where(np.isfinite(lam_c), lam_c, law.model.length_state(x)[0])
        return self.guard.choose(x, clipped, plain, lengths, rates, self.period)

    def _accumulate(self, tau: float) -> None:
        """Add the last period's length error, over its length, before it is used.

        As in the recursion that made the gains, the error at the start of each period
        counts over the whole period. A state answered twice (a resend) adds nothing the
        second time, so that it gets the same command.
        """
        if self._last_tau is not None and self._pending is not None and tau > self._last_tau:
            self.integral = self.integral + self._pending * (tau - self._last_tau)
            self._pending = None
        if self._last_tau is None or tau > self._last_tau:
            self._last_tau = tau

    def pending_error(self, tau: float) -> tuple[np.ndarray, float, float]:
        """Return what :meth:`_accumulate` adds at ``tau``: the error, one if it does, the span.

        For a compiled flight that carries the integral itself (zeros, zero and zero: none).
        """
        if self._pending is not None and self._last_tau is not None and tau > self._last_tau:
            return self._pending.copy(), 1.0, tau - self._last_tau
        return np.zeros(3), 0.0, 0.0

    def carry_integral(self, integral: np.ndarray, pending: np.ndarray, valid: float,
                       tau: float) -> None:
        """Take the integral a compiled flight carried to the period at ``tau``.

        ``pending``: that period's length error, held for the next (if ``valid``).
        """
        self.integral = integral
        self._pending = pending if valid else None
        self._last_tau = float(tau)

    def _hold_error(self, error: np.ndarray, saturated: bool) -> None:
        """Keep this period's length error for the next step; none while saturated.

        A saturated step adds nothing: the correction could not act, and integrating
        anyway would wind it up.
        """
        if not self.law.closed:
            error = np.array([error[0], error[1], 0.0])
        self._pending = None if saturated else error


def fly(tracker: PlanTracker, integrator, x0: np.ndarray, times: Sequence[float],
        control_period: float, fused: bool = True) -> np.ndarray:
    """Fly ``tracker`` on the exact dynamics, one command per control period.

    Parameters
    ----------
    tracker : PlanTracker
        With its plan set.
    integrator : HeldTensionIntegrator
        The dynamics of the world flown in.
    x0 : numpy.ndarray
        Initial state.
    times : sequence of float
        The command times (tau), ``control_period`` apart.
    control_period : float
        Zero-order hold of the tensions (tau).
    fused : bool
        Fly in compiled blocks where :mod:`.fused_flight` can (the same flight to
        rounding); False steps every period from Python.

    Returns
    -------
    numpy.ndarray
        States at ``times`` (8, K).
    """
    states = np.empty((STATE_SIZE, len(times)))
    states[:, 0] = x0
    done = 0
    if fused and can_fuse(tracker, integrator):
        done = fly_fused(tracker, integrator, x0, times, control_period, states)
    x = states[:, done].copy()
    for k in range(done, len(times) - 1):
        x = integrator.step(x, tracker.command(times[k], x).tensions, control_period)
        states[:, k + 1] = x
    return states
