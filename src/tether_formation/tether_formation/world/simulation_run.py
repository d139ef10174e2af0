"""One simulated run, ROS-free: the world it flies, its state, its protocol and its end.

:class:`SimulationRun` owns everything a simulated run is, apart from its messages: the
world (the model itself, the fast path, or its truth model :class:`.SimulatedWorld`, on
a circular or an eccentric orbit, built in one place from :class:`RunSettings`), the true
and the published (measured) state, the applied tensions, the physical limits, the rules
of :class:`.RunProtocol` for commands, pauses and resends, the end of the run (end time,
end of the plan, halts) and its progress. The node only translates: parameters into
settings, messages into commands, and the :class:`RunListener` calls into publications,
log lines and diagnostics.

Times are integer nanoseconds of simulated time; wall times come from ``clock``.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
import math
import time
from typing import Any, Callable, Mapping, Sequence

import numpy as np

from .run_protocol import EndReason, RunProtocol, RunState, RunStatus, Tick, Verdict
from .simulated_world import SimulatedWorld, TruthSettings
from ..dynamics.integrator import HeldTensionIntegrator, OrbitIntegrator, world_integrator
from ..dynamics.model import FormationModel
from ..dynamics.safety import PhysicalLimits, state_violations, tension_violations
from ..dynamics.scaling import Scaling
from ..dynamics.state import state_from_boundary

_NS = 1_000_000_000


@dataclass(frozen=True)
class RunSettings:
    """What defines a run; fixed for its life (the run-time settings are attributes).

    Attributes
    ----------
    x0 : sequence of float
        Start state (8, nondimensional): the configured one, or a placeholder when the
        start comes with the plan.
    lockstep : bool
        Each state waits for its command (True), or the run steps on a timer.
    period_ns : int
        Control period, ns of simulated time.
    start_ns : int
        Simulated time of the first state, ns (a plan stamped with a start moves it).
    from_plan : bool
        The start state comes with the plan (the run waits for it).
    eccentricity, start_true_anomaly : float
        The orbit of the centre of mass (0: circular) and its true anomaly at the first
        state, rad.
    rel_tol, abs_tol : float
        The integrator's tolerances.
    limits : PhysicalLimits
        Where the run halts.
    truth : TruthSettings
        How the world departs from the model (all off: the model itself).
    latency_periods : int
        Free-running: the periods after its state from which a command is held
        (:class:`~.run_protocol.RunProtocol`).
    """

    x0: Sequence[float]
    lockstep: bool = True
    period_ns: int = _NS
    start_ns: int = 0
    from_plan: bool = False
    eccentricity: float = 0.0
    start_true_anomaly: float = 0.0
    rel_tol: float = 1e-10
    abs_tol: float = 1e-12
    limits: PhysicalLimits = field(default_factory=PhysicalLimits)
    truth: TruthSettings = field(default_factory=TruthSettings)
    latency_periods: int = 0

    @classmethod
    def from_parameters(cls, values: Mapping[str, Any]) -> 'RunSettings':
        """Build from the simulator's parameter values (``initial.*``, ``orbit.*``...)."""
        boundary = [values['initial.theta_rel_deg'], *values['initial.spin_rates'],
                    *values['initial.lengths'], *values['initial.length_rates']]
        return cls(
            x0=state_from_boundary(boundary, math.radians(values['initial.theta_1_deg'])),
            lockstep=values['mode'] == 'lockstep',
            period_ns=int(round(values['control_period_s'] * 1e9)),
            start_ns=int(round(values['start_time_s'] * 1e9)),
            from_plan=values['initial.source'] == 'plan',
            eccentricity=values['orbit.eccentricity'],
            start_true_anomaly=math.radians(values['orbit.start_true_anomaly_deg']),
            rel_tol=values['integrator.rel_tol'], abs_tol=values['integrator.abs_tol'],
            limits=PhysicalLimits.from_values(values),
            truth=TruthSettings.from_parameters(values),
            latency_periods=values['command_latency_periods'])


def _nothing(*args: Any, **kwargs: Any) -> None:
    """Take any report and do nothing with it."""


def _ready() -> bool:
    return True


@dataclass
class RunListener:
    """What a run tells its host, one callable each; by default nothing is done.

    Attributes
    ----------
    publish : callable
        Publish the current state (:attr:`SimulationRun.published` and the truth).
    status : callable
        Report a change of the run's state, given its :class:`.RunStatus`.
    info : callable
        Log an informational line.
    error : callable
        Report an error line; ``kind=`` groups the lines a log throttles together.
    ended : callable
        The run is over: exit status 0 (finished) or 1 (halted), and the message.
    listeners_ready : callable
        Whether the run's listeners have subscribed (the first state waits for them).
    """

    publish: Callable[[], None] = _nothing
    status: Callable[[RunStatus], None] = _nothing
    info: Callable[[str], None] = _nothing
    error: Callable[..., None] = _nothing
    ended: Callable[[int, str], None] = _nothing
    listeners_ready: Callable[[], bool] = _ready


class SimulationRun:
    """A simulated run from its first state to its end.

    Parameters
    ----------
    settings : RunSettings
        What defines the run.
    model : FormationModel
        The world's dynamics (the simulator's own masses).
    scaling : Scaling
        SI to nondimensional units.
    listener : RunListener, optional
        Told of every state to publish, status, log line and the end.
    clock : callable, optional
        Wall time, s (for the steps-per-second report).

    Attributes
    ----------
    end_time_ns : int
        The run finishes at this simulated time (< 0: no end time). Changeable.
    stop_after_plan : bool
        Finish at the plan's end plus :attr:`settle_ns` instead. Changeable.
    settle_ns : int
        Station keeping after the plan, ns; taken when the plan arrives. Changeable.
    command_timeout_ns : int
        Free-running: the longest a command is held (0: for ever). Changeable.
    rejected : int
        Malformed commands and plans, counted by the host that parses them.

    Raises
    ------
    ValueError
        For truth settings the world does not model (a lag on an eccentric orbit).
    """

    def __init__(self, settings: RunSettings, model: FormationModel, scaling: Scaling,
                 listener: RunListener | None = None,
                 clock: Callable[[], float] = time.monotonic) -> None:
        self.settings = settings
        self.model, self.scaling = model, scaling
        self.listener = listener if listener is not None else RunListener()
        self.clock = clock
        self.dt = scaling.to_tau(settings.period_ns * 1e-9)
        self.world: SimulatedWorld | None = None
        self._build(settings.truth, settings.start_true_anomaly, settings.truth.is_model)
        self.x = np.array(settings.x0, dtype=float)
        self.lengths = model.length_state(self.x)
        self.applied = np.zeros(3)
        self.flown: np.ndarray | None = None  # the command held over the last step
        # The published (measured) state and its lengths; None: the true one.
        self.measured: tuple[np.ndarray, tuple[np.ndarray, np.ndarray]] | None = None
        self.protocol: RunProtocol[np.ndarray] = RunProtocol(
            settings.lockstep, settings.period_ns, settings.start_ns, settings.from_plan,
            on_change=self.listener.status, latency_periods=settings.latency_periods)
        self.end_time_ns = -1
        self.stop_after_plan = False
        self.settle_ns = 0
        self.command_timeout_ns = 0
        self.rejected = 0
        self.plan_end_ns: int | None = None
        self.halt_reason = ''
        self.final_answered = False  # a command answered the final state
        self.wall_start: float | None = None
        self._next_progress = 0.1

    def configure(self, values: Mapping[str, Any]) -> None:
        """Take the parameters that may change at run time (their values by name).

        They are ``end_time_s``, ``stop_after_plan``, ``settle_orbits`` (taken when the
        plan arrives) and ``command_timeout_s``.
        """
        end_s = values['end_time_s']
        self.end_time_ns = int(round(end_s * 1e9)) if end_s > 0.0 else -1
        self.stop_after_plan = bool(values['stop_after_plan'])
        self.settle_ns = int(round(values['settle_orbits'] * self.scaling.orbit_period_s * 1e9))
        self.command_timeout_ns = int(round(values['command_timeout_s'] * 1e9))

    def _build(self, truth: TruthSettings, true_anomaly: float, model_path: bool) -> None:
        """Build the world flown from here on, from ``true_anomaly`` on its orbit."""
        s = self.settings
        if model_path:
            self.world = None
            self.integrator = world_integrator(self.model, s.eccentricity, true_anomaly,
                                               s.rel_tol, s.abs_tol)
            self._stepper: HeldTensionIntegrator | SimulatedWorld = self.integrator
        else:
            self.world = SimulatedWorld(truth, self.model, self.scaling, s.rel_tol, s.abs_tol,
                                        s.eccentricity, true_anomaly,
                                        closed=s.limits.closed)
            self.integrator = self.world.integrator
            self._stepper = self.world

    # ------------------------------------------------------------------ state
    @property
    def time_ns(self) -> int:
        """Simulated time of the current state, ns."""
        return self.protocol.time_ns

    @property
    def epoch_ns(self) -> int:
        """Simulated time of the first state, ns."""
        return self.protocol.epoch_ns

    @property
    def step_index(self) -> int:
        """Integration steps taken."""
        return self.protocol.step_index

    @property
    def state(self) -> RunState:
        """State of the run."""
        return self.protocol.state

    @property
    def counts(self) -> dict[str, int]:
        """Counters of refused commands, resends, late steps and timeouts."""
        return {'rejected': self.rejected, **self.protocol.counts}

    @property
    def published(self) -> tuple[np.ndarray, tuple[np.ndarray, np.ndarray]]:
        """The state that goes out on the state topic and its lengths (measured or true)."""
        return self.measured if self.measured is not None else (self.x, self.lengths)

    @property
    def true_anomaly(self) -> float:
        """True anomaly of the centre of mass at the current state, rad (not wrapped)."""
        if isinstance(self.integrator, OrbitIntegrator):
            return self.integrator.true_anomaly  # integrated with the state
        return self.settings.start_true_anomaly + self.scaling.to_tau(
            (self.time_ns - self.epoch_ns) * 1e-9)

    @property
    def end_ns(self) -> int:
        """Simulated time at which the run finishes, ns (< 0: not known, or none)."""
        if self.stop_after_plan:
            return -1 if self.plan_end_ns is None else self.plan_end_ns
        return self.end_time_ns

    @property
    def progress(self) -> float | None:
        """Fraction of the run's simulated time flown (None while its end is unknown)."""
        end_ns = self.end_ns
        if end_ns <= self.epoch_ns:
            return None
        return (self.time_ns - self.epoch_ns) / (end_ns - self.epoch_ns)

    @property
    def wall_s(self) -> float:
        """Wall time since the first command, s (0 before it)."""
        return 0.0 if self.wall_start is None else self.clock() - self.wall_start

    def truth_summary(self) -> str:
        """Return what of the truth model is on, for people ('off': the model)."""
        if self.world is None:
            return 'off'
        s = self.world.settings
        parts = [f'{name} {value}' for name, value in (
            ('tension scale', [float(v) for v in s.tension_scale]),
            ('bias N', [float(v) for v in s.tension_bias_n]),
            ('tension noise', s.tension_noise),
            ('lag s', [float(v) for v in s.tension_lag_s]))
            if np.any(np.asarray(value) != 0.0)]
        if not s.noise.is_exact:
            parts.append('measurement noise (formation/true_state has the truth)')
        if not s.initial_sigma.is_exact:
            parts.append('dispersed start')
        if s.elastic is not None:
            e = s.elastic
            parts.append(f'elastic tethers (EA {list(e.stiffness_n)} N, {e.elements} '
                         f'element(s), {list(e.tether_mass_kg)} kg) on winches, out of '
                         f'the plane {list(e.out_of_plane_m)} m')
        return ', '.join(parts) + f', seed {s.seed}'

    def summary(self) -> tuple[str, str] | None:
        """Return the level and message /diagnostics shows now (None: keep the last)."""
        if self.state == RunState.WAITING_FOR_PLAN:
            return 'OK', 'waiting for the plan on formation/reference'
        if self.state == RunState.WAITING:
            return 'OK', 'waiting for the first tension command'
        if self.state == RunState.RUNNING:
            return 'OK', 'running'
        if self.state == RunState.PAUSED:
            return 'WARN', f'paused at {self.time_ns * 1e-9:.3f} s: command timeout'
        return None  # ended: the end's own message stays

    def report(self) -> dict[str, Any]:
        """Return the run's values as /diagnostics shows them (SI units, angles in deg)."""
        elapsed_s = (self.time_ns - self.epoch_ns) * 1e-9
        wall, counts = self.wall_s, self.counts
        return {
            'run_state': self.state.value,
            'mode': 'lockstep' if self.settings.lockstep else 'free_running',
            'sim_time_s': self.time_ns * 1e-9, 'steps': self.step_index,
            'orbits': elapsed_s / self.scaling.orbit_period_s,
            'achieved_real_time_factor': elapsed_s / wall if wall > 0.0 else 0.0,
            **{f'{kind}_commands': counts[kind]
               for kind in ('rejected', 'stale', 'duplicate', 'future')},
            'state_resends': counts['resends'],
            'late_command_steps': counts['late_command_steps'],
            **self._command_age_report(),
            'command_timeouts': counts['command_timeouts'],
            'applied_tensions_n': self.scaling.to_newtons(self.applied),
            'truth_model': self.truth_summary(),
            'halt_reason': self.halt_reason,
            'true_anomaly_deg': math.degrees(self.true_anomaly) % 360.0,
            **({} if self.world is None or self.world.elastic is None
               else {f'elastic.{k}': v for k, v in self.world.elastic.extremes().items()}),
        }

    def _command_age_report(self) -> dict[str, float]:
        """Free-running: the age of the command each step flew, in control periods.

        The median and the largest over the steps so far (0: every command on time), the
        delay the loop was flown with; nothing in lockstep, where it is 0 by rule.
        """
        ages = self.protocol.command_ages
        if not ages:
            return {}
        values = np.repeat(np.array(list(ages), dtype=float), list(ages.values()))
        return {'command_age_median_periods': float(np.median(values)),
                'command_age_max_periods': float(values.max())}

    def describe(self) -> str:
        """Return what the run flies and waits for, for its first log line."""
        world = 'the world is the model' if self.world is None else \
            f'truth model on: {self.truth_summary()}'
        awaited = 'the plan on formation/reference' if self.settings.from_plan else \
            'tension commands'
        return f'{world}; waiting for {awaited}'

    # ------------------------------------------------------------------ start
    def begin(self) -> None:
        """Report the first status; without a plan to wait for, start at once."""
        self.listener.status(self.protocol.status())
        if not self.settings.from_plan:
            self._start()

    def _start(self) -> None:
        """Check the initial state and publish it once the listeners are there."""
        if self.world is not None:
            self.x = self.world.start(self.x)
        self.lengths = self.model.length_state(self.x)
        self._measure()
        initial = state_violations(self.model, self.x, self.settings.limits)
        if initial:
            self._halt('initial state inadmissible: ' + '; '.join(initial),
                       EndReason.INITIAL_STATE)
        elif self.listener.listeners_ready():
            self.listener.publish()

    def plan_arrived(self, x0: np.ndarray, duration_ns: int, start_ns: int | None) -> None:
        """Take a plan: its end (with :attr:`stop_after_plan`) and, if awaited, its start.

        Parameters
        ----------
        x0 : numpy.ndarray
            The plan's first state.
        duration_ns : int
            Its duration, ns.
        start_ns : int or None
            Its simulated start, ns (None: with the run, or now if the run is under way).
        """
        if self.state.ended:
            return
        begin_ns = self.time_ns if start_ns is None else start_ns
        if self.stop_after_plan:
            self.plan_end_ns = begin_ns + duration_ns + self.settle_ns
            self.listener.info(
                f'plan of {duration_ns * 1e-9:.1f} s starting at {begin_ns * 1e-9:.3f} s; '
                f'the run ends at {self.plan_end_ns * 1e-9:.3f} s')
        if self.state == RunState.WAITING_FOR_PLAN:
            self.x = np.array(x0, dtype=float)
            self.protocol.plan_arrived(start_ns)
            self.listener.info(f'initial state from the plan: {np.round(x0, 6).tolist()}')
            self._start()

    # ------------------------------------------------------------------ commands
    def arrived(self, cmd_ns: int) -> bool:
        """Whether the run looks at a command stamped ``cmd_ns`` now.

        After the end, an answer to the final state is noted (:attr:`final_answered`):
        it shows that the final state was delivered.
        """
        if self.protocol.accepting:
            return True
        if self.state.ended and cmd_ns == self.time_ns:
            self.final_answered = True
        return False

    def command(self, cmd_ns: int, u: np.ndarray) -> Verdict:
        """Apply the rules of the run to tensions ``u`` (nondimensional) stamped ``cmd_ns``.

        A lockstep command that answers the current state is flown at once; a
        free-running one is held for :meth:`tick`. A tether commanded to push halts the
        run.
        """
        verdict = self.protocol.classify(cmd_ns)
        if verdict == Verdict.FUTURE:
            self.listener.error(
                f'rejected tension command stamped {cmd_ns * 1e-9:.3f} s, after the '
                f'current state at {self.time_ns * 1e-9:.3f} s', kind='future')
        if verdict != Verdict.ACCEPTED:
            return verdict  # stale and duplicate commands are only counted
        push = tension_violations(u)
        if push:
            self._halt('; '.join(push), EndReason.TENSION_VIOLATION)
            return verdict
        was = self.protocol.state
        entered, step = self.protocol.accept(cmd_ns, u)
        if entered == RunState.RUNNING and was == RunState.WAITING:
            self.wall_start = self.clock()
        elif entered == RunState.RUNNING:
            self.listener.info(f'command at {cmd_ns * 1e-9:.3f} s: the run goes on')
        if step:
            self.step(u)
        return verdict

    def tick(self) -> Tick:
        """Do what one free-running timer tick does: step, pause or repeat the state."""
        tick = self.protocol.tick(self.command_timeout_ns)
        if tick == Tick.PAUSE:
            self.listener.error(
                f'command timeout: the latest command answers '
                f'{self.protocol.command_age_ns * 1e-9:.3f} s ago (command_timeout_s '
                f'{self.command_timeout_ns * 1e-9}); paused at {self.time_ns * 1e-9:.3f} s '
                'until a command answers this state', kind='timeout')
        elif tick == Tick.STEP:
            self.step(self.protocol.held)
        elif tick == Tick.REPEAT and self.listener.listeners_ready():
            self.listener.publish()  # time stands still until the first command
        return tick

    def resend_due(self, idle_s: float, resend_s: float) -> bool:
        """Whether the state unanswered for ``idle_s`` of wall time goes out again."""
        return self.protocol.resend_due(idle_s, resend_s, self.listener.listeners_ready())

    # ------------------------------------------------------------------ the world
    def set_actuation(self, tension_scale: Sequence[float], tension_bias_n: Sequence[float],
                      tension_noise: float) -> None:
        """Change the actuation errors from the next step on.

        A run on the model from here on flies its truth model, on the same orbit from
        the current true anomaly.
        """
        if self.world is not None:
            self.world.set_actuation(tension_scale, tension_bias_n, tension_noise)
            return
        truth = replace(self.settings.truth, tension_scale=tuple(tension_scale),
                        tension_bias_n=tuple(tension_bias_n),
                        tension_noise=float(tension_noise))
        self._build(truth, self.true_anomaly, model_path=False)

    def _measure(self) -> None:
        """Draw the measurement of the current state (once per state: resends repeat it)."""
        if self.world is not None and self.world.noisy:
            x = self.world.measure(self.x)
            self.measured = (x, self.model.length_state(x))

    def step(self, u: np.ndarray) -> None:
        """Integrate one period with tensions ``u`` held; then check, publish and end."""
        try:
            x_next, lam, dlam = self._stepper.step_observed(self.x, u, self.dt)
        except RuntimeError as exc:
            self._halt(f'integration failed: {exc}', EndReason.INTEGRATION_FAILED)
            return
        self.x, self.lengths = x_next, (lam, dlam)
        self.flown = np.array(u, dtype=float)
        if self.world is None:
            self.applied = np.array(u, dtype=float)
        else:
            self.applied = self.world.applied.copy()
            self._measure()
        self.protocol.stepped()
        violations = state_violations(self.model, self.x, self.settings.limits, lam)
        if violations:
            self._halt('; '.join(violations), EndReason.STATE_VIOLATION)
            return
        end_ns = self.end_ns
        finished = self.protocol.finish_if_due(
            end_ns, EndReason.PLAN_END if self.stop_after_plan else EndReason.END_TIME)
        self._report_progress(end_ns)
        self.listener.publish()
        if finished:
            wall = self.wall_s
            rate = self.step_index / wall if wall > 0.0 else 0.0
            self.listener.ended(0, f'run complete at {self.time_ns * 1e-9:.3f} s: '
                                   f'{self.step_index} steps in {wall:.3f} s wall '
                                   f'({rate:.1f} steps/s)')

    def _report_progress(self, end_ns: int) -> None:
        """Log each tenth of the run's simulated time, and its end."""
        if end_ns <= self.epoch_ns:
            return
        elapsed_ns = self.time_ns - self.epoch_ns
        fraction = elapsed_ns / (end_ns - self.epoch_ns)
        if fraction >= self._next_progress or self.state == RunState.FINISHED:
            orbits = elapsed_ns * 1e-9 / self.scaling.orbit_period_s
            total = (end_ns - self.epoch_ns) * 1e-9 / self.scaling.orbit_period_s
            self.listener.info(
                f'simulated {orbits:.3f} of {total:.3f} orbits ({100.0 * fraction:.0f} %), '
                f'{self.step_index} steps')
            while self._next_progress <= fraction:
                self._next_progress += 0.1

    def _halt(self, reason: str, why: EndReason) -> None:
        self.halt_reason = reason
        self.protocol.halt(why)
        self.listener.error(f'run stopped at {self.time_ns * 1e-9:.3f} s: {reason}')
        self.listener.publish()
        self.listener.ended(1, f'halted: {reason}')
