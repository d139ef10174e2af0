"""The paper's Eq. 22 tension law and its inverse.

    u_j = u0_j + k1_j (Lambda_j - Lambda_c_j) + k2_j Lambda_j'

``u0`` is the exact tension vector that makes every length acceleration vanish at the
current state (a linear solve on the model's tension map, never a printed formula).

With an estimate of the world (:meth:`TensionLaw.set_world`: mass fractions, and per
tether the scale ``g`` and bias ``b`` of the applied tension ``g u + b``) the law is the
same in the tensions the world applies: ``u0`` comes from the estimated fractions, and
the command is ``(u0 + k1 (Lambda - Lambda_c) + k2 Lambda' - b) / g``, so that the loop
has the gains it was designed with.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import casadi as ca
import numpy as np

from .law_settings import REFERENCE_K1, REFERENCE_K2
from ..dynamics.compiled import BlockedMap, CompiledFunction
from ..dynamics.model import FormationModel, parametric_tension_map, STATE_SIZE, WORLD_SIZE

# Compiled steps of the law and of the tracker, per model (its mass fractions), openness
# and kind: the code depends on nothing else.
COMPILED_LAWS: dict[tuple, CompiledFunction | BlockedMap] = {}

# |det A| below this means the triangle has (nearly) degenerated and u0 is meaningless.
SINGULAR_DETERMINANT = 1e-9


class SingularGeometryError(ValueError):
    """Raised when ``u0`` cannot be computed because the triangle has degenerated."""


def check_geometry(det: float) -> None:
    """Raise :class:`SingularGeometryError` when the tension system's determinant is ~0."""
    if not abs(det) > SINGULAR_DETERMINANT:
        raise SingularGeometryError(
            f'tension system singular (det = {det:.3e}): the triangle has degenerated, '
            'theta_1 - theta_2 is near 0 or -180 deg')


def _per_tether(name: str, value: float | Sequence[float]) -> np.ndarray:
    arr = np.broadcast_to(np.asarray(value, dtype=float), (3,)).copy()
    if not np.all(np.isfinite(arr)):
        raise ValueError(f'{name}: values must be finite, got {arr.tolist()}')
    return arr


@dataclass(frozen=True)
class LawOutput:
    """One evaluation of the law.

    Attributes
    ----------
    tensions : numpy.ndarray
        Tensions to apply, clipped to the limits (nondimensional).
    unclipped : numpy.ndarray
        The law's value before clipping.
    u0 : numpy.ndarray
        The equilibrium tensions at the state.
    saturated : numpy.ndarray
        Boolean mask of the tethers whose tension hit a limit.
    lengths, length_rates : numpy.ndarray
        The three tether lengths and their rates at the state.
    """

    tensions: np.ndarray
    unclipped: np.ndarray
    u0: np.ndarray
    saturated: np.ndarray
    lengths: np.ndarray
    length_rates: np.ndarray


class TensionLaw:
    """Eq. 22 for one model, with gains and tension limits.

    Parameters
    ----------
    model : FormationModel
        The formation model (provides the exact ``u0``).
    k1, k2 : float or sequence of 3 floats
        Nondimensional gains per tether.
    u_min, u_max : float
        Tension limits (nondimensional). ``u_min >= 0``: a tether cannot push.
    closed : bool
        ``False`` for the open (V) formation: ``u_3 = 0`` and only two lengths are held.
    """

    def __init__(self, model: FormationModel, k1: float | Sequence[float] = REFERENCE_K1,
                 k2: float | Sequence[float] = REFERENCE_K2, u_min: float = 0.0,
                 u_max: float = np.inf, closed: bool = True) -> None:
        self.model = model
        self.closed = bool(closed)
        # u0 and the determinant of its linear system: the one source of both.
        self._equilibrium = (model.equilibrium_tensions if self.closed
                             else model.equilibrium_tensions_open)
        self.set_gains(k1, k2)
        self.set_limits(u_min, u_max)
        self._law = self._build_law()
        self._inverse: dict[bool, ca.Function | BlockedMap] = {}
        self.world: np.ndarray | None = None
        self._world_law: CompiledFunction | None = None
        self._world_equilibrium: ca.Function | None = None

    def set_world(self, world: np.ndarray | None) -> None:
        """Fly with an estimate of the world (fractions, gains, biases), or None: the model."""
        if world is None:
            self.world = None
            return
        w = np.asarray(world, dtype=float)
        if w.shape != (WORLD_SIZE,) or not np.all(np.isfinite(w)) or np.any(w[:6] <= 0.0):
            raise ValueError(f'world: expected {WORLD_SIZE} finite values (fractions and '
                             f'gains > 0), got {w.tolist()}')
        self.world = w

    def equilibrium_in(self, x: ca.SX, mu: ca.SX) -> tuple[ca.SX, ca.SX]:
        """``u0`` (applied) and the determinant at ``x`` for the mass fractions ``mu``."""
        a, b = parametric_tension_map()(x, mu)
        if self.closed:
            return ca.solve(a, -b), ca.det(a)
        a_open = a[0:2, 0:2]
        return ca.vertcat(ca.solve(a_open, -b[0:2]), 0.0), ca.det(a_open)

    def symbolic(self, x: ca.SX, lam_c: ca.SX, k1: ca.SX, k2: ca.SX,
                 correction: ca.SX | None = None,
                 world: ca.SX | None = None) -> tuple[ca.SX, ...]:
        """Eq. 22 as CasADi expressions: the one definition every evaluation uses.

        Parameters
        ----------
        world : casadi.SX, optional
            The estimated world (:meth:`set_world`'s nine values); None: the model.

        Returns
        -------
        tuple of casadi.SX
            The unclipped tensions to command (plus ``correction``, if given), ``u0``
            (applied), the determinant of the tension system, the lengths and their rates.
        """
        if world is None:
            u0, det = self._equilibrium(x)
        else:
            u0, det = self.equilibrium_in(x, world[0:3])
        lam, dlam = self.model.lengths(x)
        raw = u0 + k1 * (lam - lam_c) + k2 * dlam
        if correction is not None:
            raw = raw + correction
        if world is not None:
            raw = (raw - world[6:9]) / world[3:6]
        if not self.closed:
            raw = ca.vertcat(raw[0:2], 0.0)
        return raw, u0, det, lam, dlam

    def _build_law(self, with_world: bool = False) -> CompiledFunction:
        """One CasADi function for the whole law: a single call per control step.

        ``with_world``: the estimated world is a last input. Kept per model and kind: a
        law is made for every plan validated, and generating its code again costs more
        than the validation flight.
        """
        key = ('law', tuple(np.asarray(self.model.mu).tolist()), self.closed, with_world)
        if key not in COMPILED_LAWS:
            COMPILED_LAWS[key] = self._generate_law(with_world)
        return COMPILED_LAWS[key]

    def _generate_law(self, with_world: bool) -> CompiledFunction:
        x = ca.SX.sym('x', STATE_SIZE)
        lam_c = ca.SX.sym('lambda_c', 3)
        k1, k2 = ca.SX.sym('k1', 3), ca.SX.sym('k2', 3)
        lo, hi = ca.SX.sym('u_min'), ca.SX.sym('u_max')
        world = ca.SX.sym('world', WORLD_SIZE) if with_world else None
        raw, u0, det, lam, dlam = self.symbolic(x, lam_c, k1, k2, world=world)
        clipped = ca.fmin(ca.fmax(raw, lo), hi)
        if not self.closed:
            clipped = ca.vertcat(clipped[0:2], 0.0)
        name = ('eq22_closed' if self.closed else 'eq22_open') + ('_world' if with_world else '')
        inputs = [x, lam_c, k1, k2, lo, hi] + ([world] if with_world else [])
        return CompiledFunction(ca.Function(name, inputs, [clipped, raw, u0, det, lam, dlam]))

    def set_gains(self, k1: float | Sequence[float], k2: float | Sequence[float]) -> None:
        """Replace both gains (validated: finite and >= 0)."""
        k1a, k2a = _per_tether('k1', k1), _per_tether('k2', k2)
        if np.any(k1a <= 0.0):
            raise ValueError(f'k1: gains must be > 0, got {k1a.tolist()}')
        if np.any(k2a < 0.0):
            raise ValueError(f'k2: gains must be >= 0, got {k2a.tolist()}')
        self.k1, self.k2 = k1a, k2a

    def set_limits(self, u_min: float, u_max: float) -> None:
        """Replace the tension limits (``0 <= u_min < u_max``)."""
        if not np.isfinite(u_min) or u_min < 0.0:
            raise ValueError(f'u_min: must be finite and >= 0, got {u_min}')
        if np.isnan(u_max) or u_max <= u_min:
            raise ValueError(f'u_max: must exceed u_min = {u_min}, got {u_max}')
        self.u_min, self.u_max = float(u_min), float(u_max)

    def equilibrium(self, x: np.ndarray) -> np.ndarray:
        """Exact ``u0`` at state ``x``.

        Raises
        ------
        SingularGeometryError
            If the triangle is (nearly) degenerate, so that ``u0`` is undefined.
        """
        u0, det = self._equilibrium(x)
        check_geometry(float(det))
        return np.asarray(u0).ravel()

    def equilibria(self, xs: np.ndarray) -> np.ndarray:
        """Exact ``u0`` at each column of ``xs`` (8, K), in one call; returns (3, K).

        Raises
        ------
        SingularGeometryError
            If the triangle is (nearly) degenerate at any of the states.
        """
        count = xs.shape[1]
        u0, det = self._equilibrium.map(count)(xs)
        check_geometry(float(np.min(np.abs(np.asarray(det)))))
        return np.asarray(u0)

    def applied_equilibria(self, xs: np.ndarray, world: np.ndarray | None) -> np.ndarray:
        """:meth:`equilibria` in the world ``world`` (applied tensions), or the model's."""
        if world is None:
            return self.equilibria(xs)
        if self._world_equilibrium is None:
            x, mu = ca.SX.sym('x', STATE_SIZE), ca.SX.sym('mu', 3)
            self._world_equilibrium = ca.Function('world_equilibrium', [x, mu],
                                                  list(self.equilibrium_in(x, mu)))
        count = xs.shape[1]
        u0, det = self._world_equilibrium.map(count)(xs, np.asarray(world[0:3]))
        check_geometry(float(np.min(np.abs(np.asarray(det)))))
        return np.asarray(u0)

    def evaluate(self, x: np.ndarray, lambda_c: np.ndarray) -> LawOutput:
        """Tensions for state ``x`` and commanded lengths ``lambda_c`` (3 values).

        Raises
        ------
        SingularGeometryError
            If the triangle is (nearly) degenerate, so that ``u0`` is undefined.
        """
        upper = self.u_max if np.isfinite(self.u_max) else 1e300
        if self.world is None:
            out = self._law(x, lambda_c, self.k1, self.k2, self.u_min, upper)
        else:
            if self._world_law is None:
                self._world_law = self._build_law(with_world=True)
            out = self._world_law(x, lambda_c, self.k1, self.k2, self.u_min, upper, self.world)
        check_geometry(float(out[3][0]))
        clipped, raw = out[0], out[1]
        saturated = (raw < self.u_min) | (raw > self.u_max)
        if not self.closed:
            saturated[2] = False
        return LawOutput(clipped, raw, out[2], saturated, out[4], out[5])

    def commanded_lengths(self, x: np.ndarray, u: np.ndarray) -> np.ndarray:
        """Invert the law: lengths that make it return ``u`` at state ``x``."""
        lam, dlam = self.model.length_state(x)
        u0 = self.equilibrium(x)
        return lam - (np.asarray(u, dtype=float) - u0 - self.k2 * dlam) / self.k1

    def commanded_lengths_with_rates(self, x: np.ndarray, u: np.ndarray, dx: np.ndarray,
                                     du: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Invert the law along a trajectory, with the exact rate of the result.

        Parameters
        ----------
        x, dx : numpy.ndarray
            States and their time derivatives (8, K).
        u, du : numpy.ndarray
            Tensions and their time derivatives (3, K).

        Returns
        -------
        tuple of numpy.ndarray
            Commanded lengths and their rates, (3, K) each: in an estimated world
            (:meth:`set_world`), those that make the world apply ``u``.
        """
        with_world = self.world is not None
        # In a world the masses are inputs (the law's own play no part), so its inverse
        # is compiled once, for every law and every replan of estimated masses.
        key = ('eq22_inverse_world', self.closed)
        if with_world and True not in self._inverse and key in COMPILED_LAWS:
            self._inverse[True] = COMPILED_LAWS[key]
        if with_world not in self._inverse:
            xs, us = ca.SX.sym('x', STATE_SIZE), ca.SX.sym('u', 3)
            dxs, dus = ca.SX.sym('dx', STATE_SIZE), ca.SX.sym('du', 3)
            k1, k2 = ca.SX.sym('k1', 3), ca.SX.sym('k2', 3)
            world = ca.SX.sym('world', WORLD_SIZE) if with_world else None
            # Eq. 22 solved for Lambda_c: zero commanded length gives the law's offset,
            # in the tensions the world applies.
            raw, _, _, lam, _ = self.symbolic(xs, ca.SX.zeros(3), k1, k2, world=world)
            if with_world:
                raw = raw * world[3:6] + world[6:9]
            lam_c = (raw - us) / k1
            if not self.closed:
                lam_c = ca.vertcat(lam_c[0:2], lam[2])  # tether 3 is slack: any length
            rate = ca.jtimes(lam_c, ca.vertcat(xs, us), ca.vertcat(dxs, dus))
            inverse = ca.Function(
                'eq22_inverse' + ('_world' if with_world else ''),
                [xs, us, dxs, dus, k1, k2] + ([world] if with_world else []), [lam_c, rate])
            if with_world:
                self._inverse[True] = COMPILED_LAWS[key] = BlockedMap(inverse)
            else:
                self._inverse[False] = inverse
        args = [x, u, dx, du, self.k1, self.k2] + ([self.world] if with_world else [])
        if with_world:
            lam_c, rate = self._inverse[True](*args)
            return lam_c[:, :, 0].T, rate[:, :, 0].T
        lam_c, rate = self._inverse[False].map(np.shape(x)[1])(*args)
        return np.asarray(lam_c), np.asarray(rate)
