"""Libration feedback: a time-varying LQR on the full state error, on top of Eq. 22.

Eq. 22 stays the inner length loop. The model is linearised along the plan with its own
CasADi derivatives, discretised with the zero-order hold of the controller (the tensions
are held over each control period), and closed with Eq. 22 sampled as the controller
samples it,

    dx_{k+1} = (Phi_k + Gamma_k G_k) dx_k + Gamma_k v_k,     G = d(Eq. 22)/dx,

then augmented with the integral of the three length errors, so that a
model error (wrong masses, hence a wrong u0) leaves no steady length offset. A backward
Riccati recursion over the plan gives the gains ``K_k`` of the correction

    v = -K_k [x - x_ref(tau_k); z],     z = integral of (Lambda - Lambda_ref) dtau.

After the plan the formation is held in the plan's final state: the lengths held, the
spin rate kept, the orientation advancing at that rate. The linearisation then depends on
the orientation only (gravity gradient), with period pi / spin, so the hold gains are the
periodic solution of the same recursion over one such period; the plan's recursion starts
from it, and the gains are continuous at the end of the plan.

The conserved angular momentum of an isotropic formation is a direction no tension can
change; the Riccati matrix grows along it while the gains, which never see it, converge.
"""

from __future__ import annotations

import bisect
from collections import OrderedDict
from dataclasses import dataclass
from functools import cached_property
import math
import time

import casadi as ca
import numpy as np

from .control_law import TensionLaw, WORLD_SIZE
from .law_settings import ActuatorModel, LqrWeights
from ..dynamics.compiled import BlockedMap, CompiledFunction
from ..dynamics.matrix_exp import expm_stack
from ..dynamics.model import parametric_dynamics, STATE_SIZE

AUGMENTED_SIZE = STATE_SIZE + 3
# Convergence of the periodic hold gains: largest change over a period, relative.
_HOLD_TOLERANCE = 1e-6
_HOLD_MAX_PERIODS = 400
_HOLD_MAX_STEPS = 200000


class Linearisation:
    """CasADi derivatives of the model and of Eq. 22, for one law (model and openness).

    ``evaluate(x, u, k1, k2)`` returns, at K reference points, ``A = f_x`` (K, 8, 8),
    ``B = f_u`` (K, 8, 3), ``G`` = d(Eq. 22)/dx (K, 3, 8) and the Jacobians of the
    lengths and of their rates (K, 3, 8) each. With ``with_world`` the model is that of
    an estimated world (:meth:`.TensionLaw.set_world`), the last input of ``evaluate``;
    ``u``, ``B`` and ``G`` are then in the tensions the world applies, in which the
    correction acts too.
    """

    def __init__(self, law: TensionLaw, with_world: bool = False) -> None:
        model = law.model
        x, u = ca.SX.sym('x', STATE_SIZE), ca.SX.sym('u', 3)
        k1, k2 = ca.SX.sym('k1', 3), ca.SX.sym('k2', 3)
        if with_world:
            world = ca.SX.sym('world', WORLD_SIZE)
            raw, _, _, lam, dlam = law.symbolic(x, ca.SX.zeros(3), k1, k2, world=world)
            raw = raw * world[3:6] + world[6:9]  # applied
            f = parametric_dynamics()(x, u, world[0:3])
            inputs = [x, u, k1, k2, world]
        else:
            raw, _, _, lam, dlam = law.symbolic(x, ca.SX.zeros(3), k1, k2)
            f = model.dynamics(x, u)
            inputs = [x, u, k1, k2]
        f_u = ca.jacobian(f, u)
        if not law.closed:
            f_u = ca.horzcat(f_u[:, 0:2], ca.SX.zeros(STATE_SIZE, 1))
        self.function = ca.Function(
            'linearisation_world' if with_world else 'linearisation', inputs,
            [ca.jacobian(f, x), f_u, ca.jacobian(raw, x), ca.jacobian(lam, x),
             ca.jacobian(dlam, x)])
        self.closed = law.closed
        self._map = BlockedMap(self.function, _LINEARISATION_BLOCK)

    def evaluate(self, x: np.ndarray, u: np.ndarray, k1: np.ndarray,
                 k2: np.ndarray, world: np.ndarray | None = None) -> tuple[np.ndarray, ...]:
        """Evaluate at the columns of ``x`` (8, K) and ``u`` (3, K) (and in ``world``)."""
        extra = () if world is None else (world,)
        return tuple(self._map(x, u, k1, k2, *extra))


# Points per compiled call of the linearisation (a plan has 1e3 to 1e4 of them).
_LINEARISATION_BLOCK = 64
_LINEARISATIONS: dict[tuple, Linearisation] = {}


def linearisation_of(law: TensionLaw, with_world: bool = False) -> Linearisation:
    """Return the (kept) linearisation of a law's model and openness (or in any world)."""
    key = ((None if with_world else tuple(np.asarray(law.model.mu).tolist())), law.closed)
    if key not in _LINEARISATIONS:
        _LINEARISATIONS[key] = Linearisation(law, with_world)
    return _LINEARISATIONS[key]


def _weights(weights: LqrWeights, closed: bool, c_len: np.ndarray,
             c_rate: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """State weight (K, 11, 11) and tension weight (3, 3) of the augmented system."""
    count = c_len.shape[0]
    tethers = np.ones(3) if closed else np.array([1.0, 1.0, 0.0])
    q = np.zeros((count, AUGMENTED_SIZE, AUGMENTED_SIZE))
    rel = np.array([1.0, -1.0])
    mean = np.array([0.5, 0.5])
    q[:, 0:2, 0:2] = (weights.relative_angle * np.outer(rel, rel)
                      + weights.orientation * np.outer(mean, mean))
    q[:, 4, 4] = q[:, 5, 5] = weights.spin_rate
    w_len = weights.length * tethers
    w_rate = weights.length_rate * tethers
    q[:, :STATE_SIZE, :STATE_SIZE] += (
        np.einsum('kji,j,kjl->kil', c_len, w_len, c_len)
        + np.einsum('kji,j,kjl->kil', c_rate, w_rate, c_rate))
    q[:, STATE_SIZE:, STATE_SIZE:] = np.diag(weights.length_integral * tethers)
    return q, weights.tension * np.eye(3)


def _discretise(a: np.ndarray, b: np.ndarray, g: np.ndarray, c_len: np.ndarray,
                steps: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Zero-order-hold transition (K, 11, 11) and input (K, 11, 3) matrices.

    Eq. 22 acts on the state at the start of each period, as the correction does; the
    integral of the length errors is accumulated as the controller does, once per period
    from the error at its start.
    """
    count = a.shape[0]
    block = np.zeros((count, STATE_SIZE + 3, STATE_SIZE + 3))
    block[:, :STATE_SIZE, :STATE_SIZE] = a
    block[:, :STATE_SIZE, STATE_SIZE:] = b
    blocks = expm_stack(block * steps[:, None, None])
    held = blocks[:, :STATE_SIZE, STATE_SIZE:]
    phi = np.zeros((count, AUGMENTED_SIZE, AUGMENTED_SIZE))
    phi[:, :STATE_SIZE, :STATE_SIZE] = blocks[:, :STATE_SIZE, :STATE_SIZE] + held @ g
    phi[:, STATE_SIZE:, :STATE_SIZE] = c_len * steps[:, None, None]
    phi[:, STATE_SIZE:, STATE_SIZE:] = np.eye(3)
    gamma = np.zeros((count, AUGMENTED_SIZE, 3))
    gamma[:, :STATE_SIZE, :] = held
    return phi, gamma


def design_size(actuator: ActuatorModel) -> int:
    """Size of the state the feedback is designed on for ``actuator``.

    ``[dx (8); applied tensions (3, with a lag); the commands waiting to act (3 per
    period of delay, the next to act first); integrals of the length errors (3)]``.
    """
    return (STATE_SIZE + 3 * actuator.lagged + 3 * actuator.delay_periods + 3)


def _discretise_actuated(a: np.ndarray, b: np.ndarray, g: np.ndarray, c_len: np.ndarray,
                         steps: np.ndarray,
                         actuator: ActuatorModel) -> tuple[np.ndarray, np.ndarray]:
    """:func:`_discretise` with the actuator between the command and the formation.

    A lag makes the applied tensions state, ``a' = (c - a) / tau``, integrated with the
    formation over the period (the command held); a tether without lag takes its
    command at once. A delay of ``d`` periods applies each command ``d`` periods after
    the next: the last ``d`` commands wait as state, the oldest acting next.
    """
    count = a.shape[0]
    lag = np.asarray(actuator.lag)
    lagged = lag > 0.0
    rate = np.where(lagged, 1.0 / np.where(lagged, lag, 1.0), 0.0)
    ns = STATE_SIZE + (3 if actuator.lagged else 0)
    block = np.zeros((count, ns + 3, ns + 3))
    block[:, :STATE_SIZE, :STATE_SIZE] = a
    if actuator.lagged:
        block[:, :STATE_SIZE, STATE_SIZE:ns] = b * lagged
        block[:, STATE_SIZE:ns, STATE_SIZE:ns] = -np.diag(rate)
        block[:, STATE_SIZE:ns, ns:] = np.diag(rate)
    block[:, :STATE_SIZE, ns:] = b * ~lagged
    blocks = expm_stack(block * steps[:, None, None])
    free, held = blocks[:, :ns, :ns], blocks[:, :ns, ns:]
    n = design_size(actuator)
    z = slice(n - 3, n)
    feedback = np.zeros((count, 3, ns))
    feedback[:, :, :STATE_SIZE] = g
    phi = np.zeros((count, n, n))
    gamma = np.zeros((count, n, 3))
    delay = actuator.delay_periods
    if delay:
        # The waiting commands, the next to act first: each period the first acts, the
        # others move up a place and the new command joins at the back.
        phi[:, :ns, :ns] = free
        phi[:, :ns, ns:ns + 3] = held
        for j in range(1, delay):
            phi[:, ns + 3 * (j - 1):ns + 3 * j, ns + 3 * j:ns + 3 * (j + 1)] = np.eye(3)
        newest = slice(ns + 3 * (delay - 1), ns + 3 * delay)
        phi[:, newest, :ns] = feedback
        gamma[:, newest, :] = np.eye(3)
    else:
        phi[:, :ns, :ns] = free + held @ feedback
        gamma[:, :ns, :] = held
    phi[:, z, :STATE_SIZE] = c_len * steps[:, None, None]
    phi[:, z, z] = np.eye(3)
    return phi, gamma


def _actuated_weights(q: np.ndarray, n: int, weights: LqrWeights,
                      actuator: ActuatorModel) -> np.ndarray:
    """Place the weights of :func:`_weights` on the actuated design's state (K, n, n).

    The applied tensions behind a lag get ``weights.applied_tension``: without it the
    feedback asks the lagging tensions for changes they cannot make in time, tethers at
    their lower limit go slack and the loop winds up.
    """
    out = np.zeros((q.shape[0], n, n))
    out[:, :STATE_SIZE, :STATE_SIZE] = q[:, :STATE_SIZE, :STATE_SIZE]
    out[:, n - 3:, n - 3:] = q[:, STATE_SIZE:, STATE_SIZE:]
    if actuator.lagged:
        lagged = (np.asarray(actuator.lag) > 0.0).astype(float)
        out[:, STATE_SIZE:STATE_SIZE + 3, STATE_SIZE:STATE_SIZE + 3] = np.diag(
            weights.applied_tension * lagged)
    return out


def _feedforward(times: np.ndarray, tensions: np.ndarray,
                 actuator: ActuatorModel) -> tuple[np.ndarray, np.ndarray]:
    """Return the command that realises the reference tensions, and its excess over them.

    Both are (3, K): the applied tension leads by the delay, and a lag is undone by its
    rate, ``c = u + tau u'`` (both at the time the command acts).
    """
    u = np.asarray(tensions, dtype=float)
    ahead = np.minimum(np.arange(u.shape[1]) + actuator.delay_periods, u.shape[1] - 1)
    rates = np.gradient(u, times, axis=1) if u.shape[1] > 1 else np.zeros_like(u)
    command = u[:, ahead] + np.asarray(actuator.lag)[:, None] * rates[:, ahead]
    return command, command - u


# Steps of the backward recursion per compiled call (it runs 1e4 to 1e5 steps per plan).
_BLOCK = 64


def _direct_structure() -> tuple[np.ndarray, np.ndarray]:
    """Return the entries of the direct design's ``Phi`` and ``Gamma`` known beforehand.

    NaN where an entry varies; elsewhere its value, the same at every step (see
    :func:`_discretise`): the formation does not see the integral, the integral takes the
    lengths (which do not depend on the rates) and itself, and a command acts on the
    formation only.
    """
    phi = np.full((AUGMENTED_SIZE, AUGMENTED_SIZE), np.nan)
    phi[:STATE_SIZE, STATE_SIZE:] = 0.0
    phi[STATE_SIZE:, 4:STATE_SIZE] = 0.0
    phi[STATE_SIZE:, STATE_SIZE:] = np.eye(3)
    gamma = np.full((AUGMENTED_SIZE, 3), np.nan)
    gamma[STATE_SIZE:, :] = 0.0
    return phi, gamma


DIRECT_STRUCTURE = _direct_structure()


def _delayed_structure(delay: int) -> tuple[np.ndarray, np.ndarray]:
    """Return the known entries of a delayed design's ``Phi`` and ``Gamma`` (no lag).

    As :func:`_direct_structure`, for :func:`_discretise_actuated`'s state: the
    formation sees only the first waiting command, each other one moves up a place
    (ones and zeros), the newest is Eq. 22's feedback of the formation and the command
    itself, and the integral is the direct design's. Most of a long delay's matrix is
    thus known, and the recursion's cost stays near the direct design's.
    """
    n = design_size(ActuatorModel(delay_periods=delay))
    z = slice(n - 3, n)
    phi = np.zeros((n, n))
    phi[:STATE_SIZE, :STATE_SIZE + 3] = np.nan
    for j in range(1, delay):
        phi[STATE_SIZE + 3 * (j - 1):STATE_SIZE + 3 * j,
            STATE_SIZE + 3 * j:STATE_SIZE + 3 * (j + 1)] = np.eye(3)
    newest = slice(STATE_SIZE + 3 * (delay - 1), STATE_SIZE + 3 * delay)
    phi[newest, :STATE_SIZE] = np.nan
    phi[z, :4] = np.nan
    phi[z, z] = np.eye(3)
    gamma = np.zeros((n, 3))
    gamma[newest] = np.eye(3)
    return phi, gamma


def design_structure(actuator: ActuatorModel) -> tuple[np.ndarray, np.ndarray] | None:
    """Return the entries of the design's ``Phi`` and ``Gamma`` known beforehand, if any.

    The direct design and a delayed one without lag have them (NaN where an entry
    varies); a lagged design is taken as dense (None).
    """
    if actuator.direct:
        return DIRECT_STRUCTURE
    if actuator.lagged:
        return None
    return _delayed_structure(actuator.delay_periods)


def _with_known(symbol: ca.SX, known: np.ndarray | None) -> ca.SX:
    """Return ``symbol`` with the known entries (not NaN in ``known``) as constants."""
    if known is None:
        return symbol
    out = ca.SX(symbol)
    for i, j in zip(*np.nonzero(~np.isnan(known))):
        out[int(i), int(j)] = float(known[i, j])
    return out


def _riccati_block(n: int = AUGMENTED_SIZE,
                   structure: tuple[np.ndarray, np.ndarray] | None = None) -> CompiledFunction:
    """``_BLOCK`` steps of the backward recursion for ``n`` states, in generated C.

    ``structure``: the entries of ``Phi`` and ``Gamma`` known to be constants (NaN
    elsewhere). The products then skip the zeros and the ones, which leaves every other
    term, in its order: the same numbers for a third less arithmetic.
    """
    p, f = ca.SX.sym('p', n, n), ca.SX.sym('phi', n, n)
    g, q = ca.SX.sym('gamma', n, 3), ca.SX.sym('q', n, n)
    r = ca.SX.sym('r', 3, 3)
    f_known, g_known = structure if structure is not None else (None, None)
    fk, gk = _with_known(f, f_known), _with_known(g, g_known)
    pg = ca.mtimes(p, gk)
    gain = ca.solve(r + ca.mtimes(gk.T, pg), ca.mtimes(pg.T, fk))
    p_new = q + ca.mtimes(fk.T, ca.mtimes(p, fk) - ca.mtimes(pg, gain))
    one = ca.Function('riccati_step', [p, f, g, q, r], [0.5 * (p_new + p_new.T), gain])
    name = 'riccati_block' if n == AUGMENTED_SIZE else f'riccati_block_{n}'
    if structure is not None:
        name += '_structured'
    return CompiledFunction(one.mapaccum(name, _BLOCK))


_RICCATI_BLOCKS: dict[tuple[int, bytes], CompiledFunction] = {}


def _block_for(n: int, known: tuple[np.ndarray, np.ndarray] | None) -> CompiledFunction:
    """Return the compiled recursion for ``n`` states and these known entries (built once)."""
    key = (n, b'' if known is None else np.concatenate([m.ravel() for m in known]).tobytes())
    if key not in _RICCATI_BLOCKS:
        _RICCATI_BLOCKS[key] = _riccati_block(n, known)
    return _RICCATI_BLOCKS[key]


def prepare_recursion(actuator: ActuatorModel) -> None:
    """Build the compiled recursion of ``actuator``'s design now (and into the disk cache).

    Its generated C takes seconds to compile (some 14 s for an 8-period delay), which a
    first flight would otherwise spend between a plan's arrival and its first command.
    """
    _block_for(design_size(actuator), design_structure(actuator))


@dataclass(frozen=True)
class _RiccatiInputs:
    """The matrices of a backward recursion, stacked as the compiled blocks read them."""

    count: int
    phi: np.ndarray
    gamma: np.ndarray
    q: np.ndarray
    r: np.ndarray
    # The design's known entries (design_structure), where they hold at every step.
    structure: tuple[np.ndarray, np.ndarray] | None = None


def _riccati_inputs(phi: np.ndarray, gamma: np.ndarray, q: np.ndarray, r: np.ndarray,
                    steps: np.ndarray,
                    structure: tuple[np.ndarray, np.ndarray] | None = None) -> _RiccatiInputs:
    """Stack K steps of the recursion, with the stage weights of each period ``Q h``, ``R h``.

    ``structure`` (:func:`design_structure`) is kept where every step has its entries.
    """
    count = phi.shape[0]
    blocks = -(-count // _BLOCK)
    padded = blocks * _BLOCK

    def stacked(a: np.ndarray) -> np.ndarray:
        # Latest step first (the recursion runs backwards), padded at the far end with
        # steps whose results are discarded; each block's matrices side by side, in the
        # column-major order the compiled function reads.
        rev = np.zeros((padded,) + a.shape[1:])
        rev[:count] = a[::-1]
        if padded > count:
            rev[count:] = a[0]
        return rev.transpose(0, 2, 1).reshape(blocks, -1)

    if structure is not None:
        f_known, g_known = structure
        f_mask, g_mask = ~np.isnan(f_known), ~np.isnan(g_known)
        if not (phi.shape[1:] == f_known.shape and gamma.shape[1:] == g_known.shape
                and np.all(phi[:, f_mask] == f_known[f_mask])
                and np.all(gamma[:, g_mask] == g_known[g_mask])):
            structure = None
    return _RiccatiInputs(count, stacked(phi), stacked(gamma),
                          stacked(q * steps[:, None, None]),
                          stacked(np.broadcast_to(r, (count, 3, 3)) * steps[:, None, None]),
                          structure)


def _riccati(inputs: _RiccatiInputs, p_end: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Backward recursion over K steps; returns the gains (K, 3, n) and P at the start.

    Per step: ``K = (R h + G' P G)^-1 G' P F`` and ``P <- Q h + F' P (F - G K)``.
    """
    n, count = p_end.shape[0], inputs.count
    block = _block_for(n, inputs.structure)
    blocks = inputs.phi.shape[0]
    padded = blocks * _BLOCK
    p = np.asarray(p_end, dtype=float).ravel(order='F')
    p_out, gain_out = [], []
    for b in range(blocks):
        ps, gs = block(p, inputs.phi[b], inputs.gamma[b], inputs.q[b], inputs.r[b])
        p = ps[-n * n:]
        p_out.append(ps)
        gain_out.append(gs)
    ps = np.concatenate(p_out).reshape(padded, n, n)[:count]
    gains = np.concatenate(gain_out).reshape(padded, n, 3)[:count].transpose(0, 2, 1)
    # Column-major blocks read back as transposes; P is symmetric.
    return gains[::-1].copy(), ps[-1].copy()


@dataclass(frozen=True)
class GainSchedule:
    """Gains and reference of the libration feedback along one plan, and after it.

    Attributes
    ----------
    times : numpy.ndarray
        Reference times, tau from the plan's start (K,).
    states, tensions : numpy.ndarray
        Reference states (8, K) and tensions (3, K).
    gains : numpy.ndarray
        ``K_k`` (K, 3, 11), applied from ``times[k]`` to ``times[k + 1]``.
    hold_state : numpy.ndarray
        The held final state (length rates zero, spin rates their mean).
    hold_period : float
        Period of the hold gains (tau; 0 when the hold is not spinning).
    hold_gains : numpy.ndarray
        Hold gains (M, 3, 11) over one period, from the end of the plan on.
    compute_time_s : float
        Wall time of the computation.
    actuator : ActuatorModel
        What the gains were designed for; with a lag or a delay the gains are (K, 3, n)
        on :func:`design_size`'s state.
    commands : numpy.ndarray or None
        With a lag or a delay: the command that realises the reference tensions (3, K).
    hold_tensions : numpy.ndarray or None
        With a lag or a delay: the tensions of the hold (M, 3), phased as its gains.
    hold_cost : numpy.ndarray or None
        The Riccati matrix at the start of the hold (n, n): the cost to go that the plan's
        recursion starts from, and where the hold of a next plan can start its iteration.
    """

    times: np.ndarray
    states: np.ndarray
    tensions: np.ndarray
    gains: np.ndarray
    hold_state: np.ndarray
    hold_period: float
    hold_gains: np.ndarray
    compute_time_s: float
    actuator: ActuatorModel = ActuatorModel()
    commands: np.ndarray | None = None
    hold_tensions: np.ndarray | None = None
    hold_cost: np.ndarray | None = None

    def actuator_reference(self, tau: float) -> tuple[np.ndarray, np.ndarray]:
        """Return the reference applied tension and command at plan time ``tau``.

        Over the plan they are interpolated on its grid; in the hold the tension is the
        hold's (phased as its gains) and the command the same.
        """
        if tau >= self.duration:
            table = self.hold_tensions
            if self.hold_period <= 0.0:
                u = table[0]
            else:
                phase = ((tau - self.duration) % self.hold_period) / self.hold_period
                u = table[min(int(phase * len(table)), len(table) - 1)]
            return u.copy(), u.copy()
        tau = max(tau, 0.0)
        times = self._flat_tables[0]
        k = bisect.bisect_right(times, tau) - 1
        s = (tau - times[k]) / (times[k + 1] - times[k])
        u = self.tensions[:, k] + s * (self.tensions[:, k + 1] - self.tensions[:, k])
        c = self.commands[:, k] + s * (self.commands[:, k + 1] - self.commands[:, k])
        return u, c

    @property
    def duration(self) -> float:
        """End of the plan, tau."""
        return float(self.times[-1])

    def hold_reference(self, tau: float) -> np.ndarray:
        """Return the held final state at plan time ``tau`` >= the plan's end."""
        x = self.hold_state.copy()
        x[0:2] += x[4:6] * (tau - self.duration)
        return x

    def at(self, tau: float, flat: bool = False) -> tuple[np.ndarray, np.ndarray]:
        """Return the reference state and gain at plan time ``tau`` (gains held per period).

        ``flat``: the gain as its 33 entries in column-major order (what the compiled
        tracker takes), instead of a (3, 11) matrix.
        """
        times, rows, plan_gains, hold_gains = self._tables(flat)
        if tau >= self.duration:
            x = self.hold_reference(tau)
            if self.hold_period <= 0.0:
                return x, hold_gains[0]
            phase = ((tau - self.duration) % self.hold_period) / self.hold_period
            return x, hold_gains[min(int(phase * len(hold_gains)), len(hold_gains) - 1)]
        tau = max(tau, 0.0)
        k = bisect.bisect_right(times, tau) - 1
        s = (tau - times[k]) / (times[k + 1] - times[k])
        return rows[k] + s * (rows[k + 1] - rows[k]), plan_gains[k]

    def at_many(self, tau: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`at` (flat gains) at each of the times ``tau`` (K,): states (K, 8), gains (K, 33).

        The same arithmetic per time, so the same values to the last bit.
        """
        times, rows, plan_gains, hold_gains = self._tables(True)
        tau = np.asarray(tau, dtype=float)
        states = np.empty((tau.size, STATE_SIZE))
        gains = np.empty((tau.size, plan_gains.shape[1]))
        after = tau >= self.duration
        for k in np.flatnonzero(after):  # the hold: rare in a flight of a plan
            states[k], gains[k] = self.at(float(tau[k]), flat=True)
        during = ~after
        t = np.maximum(tau[during], 0.0)
        grid = np.asarray(times)
        k = np.searchsorted(grid, t, side='right') - 1
        s = (t - grid[k]) / (grid[k + 1] - grid[k])
        states[during] = rows[k] + s[:, None] * (rows[k + 1] - rows[k])
        gains[during] = plan_gains[k]
        return states, gains

    def _tables(self, flat: bool) -> tuple[list[float], np.ndarray, np.ndarray, np.ndarray]:
        if flat:
            return self._flat_tables
        return self._flat_tables[0], self._flat_tables[1], self.gains, self.hold_gains

    @cached_property
    def _flat_tables(self) -> tuple[list[float], np.ndarray, np.ndarray, np.ndarray]:
        # The controller looks the reference up at every state: a list bisects fastest,
        # contiguous rows interpolate fastest, and flattened gains need no copy.
        def column_major(g: np.ndarray) -> np.ndarray:
            return np.ascontiguousarray(g.transpose(0, 2, 1).reshape(g.shape[0], -1))

        return (self.times.tolist(), np.ascontiguousarray(self.states.T),
                column_major(self.gains), column_major(self.hold_gains))


def hold_state(final: np.ndarray) -> np.ndarray:
    """Return the state held after a plan: its final lengths, mean spin, no length rates."""
    x = np.asarray(final, dtype=float).copy()
    x[4:6] = 0.5 * (x[4] + x[5])
    x[6:8] = 0.0
    return x


def compute_gain_schedule(law: TensionLaw, times: np.ndarray, states: np.ndarray,
                          tensions: np.ndarray, weights: LqrWeights,
                          hold_step: float, world: np.ndarray | None = None,
                          actuator: ActuatorModel = ActuatorModel(),
                          hold_start: np.ndarray | None = None) -> GainSchedule:
    """Gains of the libration feedback along a sampled plan and in the hold after it.

    Parameters
    ----------
    law : TensionLaw
        Eq. 22 as flown (model, gains and openness).
    times, states, tensions : numpy.ndarray
        The plan sampled on the control grid: tau (K,), states (8, K), tensions (3, K).
    weights : LqrWeights
        The LQR weights.
    hold_step : float
        Control period in the hold after the plan (tau).
    world : numpy.ndarray, optional
        An estimated world (:meth:`.TensionLaw.set_world`) to design the gains in; None:
        the model's.
    actuator : ActuatorModel
        The lag and delay between a command and the formation that the gains allow for.
    hold_start : numpy.ndarray, optional
        Where the hold's periodic Riccati iteration starts (n, n): the ``hold_cost`` of a
        plan with nearly the same end, such as the plan a replan replaces. The iteration
        converges to the same gains from any start (to its tolerance), in two periods
        instead of about a hundred from a nearby one. None, or a matrix of another
        size: the stage weight of one period.
    """
    t0 = time.perf_counter()
    n = design_size(actuator)

    def discretise(a, b, g, c_len, steps):
        if actuator.direct:
            return _discretise(a, b, g, c_len, steps)
        return _discretise_actuated(a, b, g, c_len, steps, actuator)

    def weighted(q):
        return q if actuator.direct else _actuated_weights(q, n, weights, actuator)

    lin = linearisation_of(law, world is not None)
    k1, k2 = law.k1, law.k2

    # Hold: the final state advancing at its spin rate, with the equilibrium tensions.
    x_hold = hold_state(states[:, -1])
    spin = float(x_hold[4])
    if abs(spin) > 1e-6:
        count = max(int(round(math.pi / abs(spin) / hold_step)), 1)
        period = count * hold_step
    else:
        count, period = 1, 0.0
    offsets = np.arange(count) * hold_step
    xs = np.repeat(x_hold[:, None], count, axis=1)
    xs[0:2] += x_hold[4:6, None] * offsets[None, :]
    us = law.applied_equilibria(xs, world)
    a, b, g, c_len, c_rate = lin.evaluate(xs, us, k1, k2, world)
    q, r = _weights(weights, law.closed, c_len, c_rate)
    q = weighted(q)
    steps = np.full(count, hold_step)
    phi, gamma = discretise(a, b, g, c_len, steps)
    fits = hold_start is not None and np.shape(hold_start) == (n, n)
    p = np.array(hold_start, dtype=float) if fits else q[0] * hold_step
    hold_gains = None
    structure = design_structure(actuator)
    period_inputs = _riccati_inputs(phi, gamma, q, r, steps, structure)  # the same every period
    for _ in range(min(_HOLD_MAX_PERIODS, max(_HOLD_MAX_STEPS // count, 1))):
        gains, p = _riccati(period_inputs, p)
        if hold_gains is not None:
            change = np.max(np.abs(gains - hold_gains)) / max(np.max(np.abs(gains)), 1e-300)
            if change < _HOLD_TOLERANCE:
                hold_gains = gains
                break
        hold_gains = gains

    # The plan, backwards from the hold's Riccati matrix.
    a, b, g, c_len, c_rate = lin.evaluate(states, tensions, k1, k2, world)
    q, r = _weights(weights, law.closed, c_len, c_rate)
    q = weighted(q)
    steps = np.diff(times)
    phi, gamma = discretise(a[:-1], b[:-1], g[:-1], c_len[:-1], steps)
    hold_cost = p
    gains, _ = _riccati(_riccati_inputs(phi, gamma, q[:-1], r, steps, structure), p)
    gains = np.concatenate([gains, hold_gains[:1]])
    times = np.asarray(times, dtype=float)
    if actuator.direct:
        return GainSchedule(times, np.asarray(states), np.asarray(tensions), gains, x_hold,
                            period, hold_gains, time.perf_counter() - t0, hold_cost=hold_cost)
    commands, _ = _feedforward(times, tensions, actuator)
    return GainSchedule(times, np.asarray(states), np.asarray(tensions), gains, x_hold,
                        period, hold_gains, time.perf_counter() - t0, actuator, commands,
                        np.ascontiguousarray(us.T), hold_cost)


# Schedules of the last few references flown: a plan is validated and then flown (and a
# campaign flies one plan in every sample), with the same law and weights each time.
_CACHE_SIZE = 8
_CACHE: OrderedDict[tuple, tuple[tuple[np.ndarray, ...], GainSchedule]] = OrderedDict()


def cached_gain_schedule(law: TensionLaw, reference, weights: LqrWeights,
                         hold_step: float, actuator: ActuatorModel = ActuatorModel(),
                         hold_start: np.ndarray | None = None) -> GainSchedule:
    """Return :func:`compute_gain_schedule` of a reference, computed once per law.

    Parameters
    ----------
    law : TensionLaw
        Eq. 22 as flown.
    reference : Reference
        The plan on the control grid (``times``, ``states``, ``tensions``). Its arrays are
        recognised by identity, so they must not be changed in place once flown.
    weights : LqrWeights
        The LQR weights.
    hold_step : float
        Control period in the hold (tau).
    actuator : ActuatorModel
        The lag and delay the gains allow for.
    hold_start : numpy.ndarray, optional
        Where the hold's iteration starts (:func:`compute_gain_schedule`).
    """
    arrays = (reference.times, reference.states, reference.tensions)
    world = law.world
    # In a world the law's own masses play no part in the design.
    masses = None if world is not None else tuple(np.asarray(law.model.mu).tolist())
    key = (*(id(a) for a in arrays), masses,
           law.k1.tobytes(), law.k2.tobytes(), law.closed, weights, float(hold_step),
           None if world is None else world.tobytes(), actuator,
           None if hold_start is None else np.asarray(hold_start, dtype=float).tobytes())
    entry = _CACHE.get(key)
    if entry is not None and all(a is b for a, b in zip(entry[0], arrays)):
        _CACHE.move_to_end(key)
        return entry[1]
    schedule = compute_gain_schedule(law, *arrays, weights, hold_step,
                                     None if world is None else world.copy(), actuator,
                                     hold_start)
    _CACHE[key] = (arrays, schedule)
    while len(_CACHE) > _CACHE_SIZE:
        _CACHE.popitem(last=False)
    return schedule
