"""Planar three-satellite tethered formation in the orbital frame, defined once with CasADi.

Nondimensional units throughout: time is ``tau = w t``, lengths are fractions of the
reference length ``L`` and tensions are ``T / (m w^2 L)``. The state is

    x = [theta_1, theta_2, Lambda_1, Lambda_2, theta_1', theta_2', Lambda_1', Lambda_2']

and the input is the tension vector ``u = [u_1, u_2, u_3]``. Tether 1 joins masses 1 and
2, tether 2 joins 2 and 3, tether 3 joins 3 and 1.

The equations of motion are written in Cartesian coordinates (Newton in the rotating
orbital frame of the centre of mass, with gravity linearised about it) and mapped to the
generalised coordinates by differentiating the polar decomposition of the two relative
position vectors. One construction, :func:`_relative_motion`, does both for any motion
of the frame: its angular rate, the rate of that and the gravity-gradient coefficient
``mu / R^3``. :class:`FormationModel` is the circular reference orbit (rate one, the
coefficient one: Hill's equations), used by the simulator, the controller and the
planner. :class:`OrbitModel` is a Keplerian ellipse of eccentricity ``e`` about the same
construction, with the true anomaly as a ninth state; only the simulated world flies it.
There ``w`` is the mean motion, so that ``e = 0`` is the circular model.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Mapping, NamedTuple, Sequence, Union

import casadi as ca
import numpy as np

from .scaling import Scaling

STATE_SIZE = 8
INPUT_SIZE = 3
# The state of :class:`OrbitModel`: the formation's and the true anomaly of the orbit.
ORBIT_STATE_SIZE = STATE_SIZE + 1
# A world as the estimator, the law and :class:`.integrator.WorldIntegrator` see it: three
# mass fractions, and per tether the gain and bias of the tension it applies.
WORLD_SIZE = 9
STATE_NAMES = (
    'theta_1', 'theta_2', 'Lambda_1', 'Lambda_2',
    'dtheta_1', 'dtheta_2', 'dLambda_1', 'dLambda_2',
)


def model_world(mu: Sequence[float]) -> np.ndarray:
    """Return the world of a model with mass fractions ``mu``: tensions as commanded."""
    return np.concatenate([np.asarray(mu, dtype=float), np.ones(3), np.zeros(3)])


def mass_fractions(masses: Sequence[float]) -> np.ndarray:
    """Return the mass fractions ``mu_j = m_j / m`` of three positive masses.

    Parameters
    ----------
    masses : sequence of float
        The three masses in any consistent unit.

    Returns
    -------
    numpy.ndarray
        Three fractions summing to one.

    Raises
    ------
    ValueError
        If there are not exactly three finite, strictly positive masses.
    """
    m = np.asarray(masses, dtype=float)
    if m.shape != (3,):
        raise ValueError(f'masses: expected 3 values, got {m.size}')
    if not np.all(np.isfinite(m)) or np.any(m <= 0.0):
        raise ValueError(f'masses: every mass must be finite and > 0, got {m.tolist()}')
    return m / m.sum()


def _polar(angle: ca.SX) -> tuple[ca.SX, ca.SX]:
    """Radial and transverse unit vectors of a direction measured from the local vertical."""
    e_r = ca.vertcat(ca.cos(angle), ca.sin(angle))
    e_t = ca.vertcat(-ca.sin(angle), ca.cos(angle))
    return e_r, e_t


Scalar = Union[float, ca.SX]


class _Frame(NamedTuple):
    """Motion of the orbital frame, nondimensional (Python floats or expressions).

    ``rate`` is its angular rate (the true anomaly rate), ``rate_dot`` the rate of that,
    ``gradient`` the gravity-gradient coefficient ``mu / R^3`` at the centre of mass.
    """

    rate: Scalar
    rate_dot: Scalar
    gradient: Scalar


# The circular orbit at the unit of time: Hill's equations. As floats, the terms they
# null drop out of the expressions (CasADi folds constants), which are then exactly the
# circular model's.
CIRCULAR_FRAME = _Frame(1.0, 0.0, 1.0)


class _Motion(NamedTuple):
    """Expressions of :func:`_relative_motion`."""

    xdot: ca.SX
    length_accelerations: ca.SX
    r: list
    v: list
    lam3: ca.SX
    dlam3: ca.SX


def _relative_motion(mu: Sequence[float], x: ca.SX, u: ca.SX, frame: _Frame) -> _Motion:
    """Build the formation's equations of motion in an orbital frame moving as ``frame``.

    Newton for each mass in the rotating frame with the gravity gradient linearised about
    the centre of mass, ``r'' + 2 W x r' + W' x r + W x (W x r) = -k (r - 3 x e_x) +
    F / m`` (``W`` the frame's rate, ``k`` the gradient coefficient), mapped to
    ``(theta, Lambda)`` by the polar decomposition of the two relative vectors.

    Parameters
    ----------
    mu : sequence of float or casadi.SX
        The mass fractions: numbers (folded into the expressions as constants) or
        symbols (a model whose masses are parameters, as an estimator needs).
    x, u : casadi.SX
        The eight-component state and the tensions.
    frame : _Frame
        The frame's rate, its rate and the gravity-gradient coefficient.

    Returns
    -------
    _Motion
        ``xdot`` (8), the three length accelerations, the positions and velocities of the
        masses relative to the centre of mass, ``Lambda_3`` and its rate.
    """
    mu1, mu2, mu3 = ((mu[j] if isinstance(mu, ca.SX) else float(mu[j])) for j in range(3))
    th1, th2, lam1, lam2 = x[0], x[1], x[2], x[3]
    dth1, dth2, dlam1, dlam2 = x[4], x[5], x[6], x[7]

    er1, et1 = _polar(th1)
    er2, et2 = _polar(th2)
    a1, a2 = lam1 * er1, lam2 * er2
    da1 = dlam1 * er1 + lam1 * dth1 * et1
    da2 = dlam2 * er2 + lam2 * dth2 * et2

    # Positions from the centre-of-mass constraint sum(mu_j r_j) = 0.
    r = [
        -(mu2 + mu3) * a1 - mu3 * a2,
        mu1 * a1 - mu3 * a2,
        mu1 * a1 + (mu1 + mu2) * a2,
    ]
    v = [
        -(mu2 + mu3) * da1 - mu3 * da2,
        mu1 * da1 - mu3 * da2,
        mu1 * da1 + (mu1 + mu2) * da2,
    ]

    d3 = r[0] - r[2]
    dd3 = v[0] - v[2]
    lam3 = ca.norm_2(d3)
    e3 = d3 / lam3
    dlam3 = ca.dot(dd3, e3)

    # Tether k pulls mass a towards mass b and b towards a.
    tethers = ((0, 1, er1), (1, 2, er2), (2, 0, e3))
    forces = [ca.SX.zeros(2) for _ in range(3)]
    for k, (ia, ib, e_k) in enumerate(tethers):
        forces[ia] = forces[ia] + u[k] * e_k
        forces[ib] = forces[ib] - u[k] * e_k

    # Frame terms moved to the right-hand side: Coriolis 2 W (y', -x'), Euler W' (y, -x),
    # centrifugal W^2 r, gravity gradient k (2 x, -y). Circular (W = 1, W' = 0, k = 1):
    # Hill's mu (x'' - 2 y' - 3 x) = F_x, mu (y'' + 2 x') = F_y.
    w, dw, grad = frame
    mus = (mu1, mu2, mu3)
    acc = []
    for j in range(3):
        inertial = ca.vertcat(
            2.0 * w * v[j][1] + dw * r[j][1] + (w * w + 2.0 * grad) * r[j][0],
            -2.0 * w * v[j][0] - dw * r[j][0] + (w * w - grad) * r[j][1])
        acc.append(forces[j] / mus[j] + inertial)

    dd1 = acc[1] - acc[0]
    dd2 = acc[2] - acc[1]
    # Polar decomposition of d = Lambda e_r(theta).
    ddlam1 = ca.dot(dd1, er1) + lam1 * dth1 ** 2
    ddlam2 = ca.dot(dd2, er2) + lam2 * dth2 ** 2
    ddth1 = (ca.dot(dd1, et1) - 2.0 * dlam1 * dth1) / lam1
    ddth2 = (ca.dot(dd2, et2) - 2.0 * dlam2 * dth2) / lam2

    dd3acc = acc[0] - acc[2]
    ddlam3 = ca.dot(dd3acc, e3) + (ca.dot(dd3, dd3) - dlam3 ** 2) / lam3

    xdot = ca.vertcat(dth1, dth2, dlam1, dlam2, ddth1, ddth2, ddlam1, ddlam2)
    return _Motion(xdot, ca.vertcat(ddlam1, ddlam2, ddlam3), r, v, lam3, dlam3)


@dataclass
class FormationModel:
    """Symbolic model of the formation for one set of mass fractions.

    Parameters
    ----------
    mu : sequence of float
        Mass fractions ``m_j / m``; normalised on construction.

    Attributes
    ----------
    dynamics : casadi.Function
        ``(x[8], u[3]) -> dx/dtau[8]``.
    length_accelerations : casadi.Function
        ``(x, u) -> [Lambda_1'', Lambda_2'', Lambda_3'']``.
    tension_map : casadi.Function
        ``x -> (A[3x3], b[3])`` with length accelerations ``A u + b`` (they are affine in
        the tensions).
    lengths : casadi.Function
        ``x -> ([Lambda_1, Lambda_2, Lambda_3], [Lambda_1', Lambda_2', Lambda_3'])``.
    positions : casadi.Function
        ``x -> (r[3x2], v[3x2])``: positions and velocities of the masses relative to the
        centre of mass in the orbital frame (rows are masses, columns x and y).
    equilibrium_tensions : casadi.Function
        ``x -> (u0[3], det A)``: the tensions that make all three length accelerations
        vanish, and the determinant of the 3x3 system (zero for a degenerate triangle).
    equilibrium_tensions_open : casadi.Function
        The same for the open (V) formation, ``u_3 = 0`` and two lengths held.
    jacobi : casadi.Function
        ``x -> H``, the Jacobi-type integral ``sum mu_j (|r_j'|^2 / 2 - 3 x_j^2 / 2)``.
        Its rate is ``-sum_k u_k Lambda_k'`` (the work done by reeling).
    """

    mu: Sequence[float]
    dynamics: ca.Function = field(init=False, repr=False)
    length_accelerations: ca.Function = field(init=False, repr=False)
    tension_map: ca.Function = field(init=False, repr=False)
    lengths: ca.Function = field(init=False, repr=False)
    positions: ca.Function = field(init=False, repr=False)
    jacobi: ca.Function = field(init=False, repr=False)
    equilibrium_tensions: ca.Function = field(init=False, repr=False)
    equilibrium_tensions_open: ca.Function = field(init=False, repr=False)

    def __post_init__(self) -> None:
        self.mu = mass_fractions(self.mu)
        self._build()

    @classmethod
    def from_masses(cls, masses: Sequence[float]) -> 'FormationModel':
        """Build the model from three masses (any unit)."""
        return cls(mass_fractions(masses))

    # ------------------------------------------------------------------ construction
    def _build(self) -> None:
        x = ca.SX.sym('x', STATE_SIZE)
        u = ca.SX.sym('u', INPUT_SIZE)
        # The circular reference orbit: the frame turns at the mean motion, uniformly, and
        # the gravity-gradient coefficient mu / R^3 is one (in units of w^2).
        f = _relative_motion(self.mu, x, u, CIRCULAR_FRAME)
        xdot, lacc, r, v = f.xdot, f.length_accelerations, f.r, f.v
        lam1, lam2, dlam1, dlam2 = x[2], x[3], x[6], x[7]
        lam3, dlam3 = f.lam3, f.dlam3
        mus = tuple(float(m) for m in self.mu)
        a_mat = ca.jacobian(lacc, u)
        b_vec = ca.substitute(lacc, u, ca.SX.zeros(3))

        pos = ca.horzcat(*r).T
        vel = ca.horzcat(*v).T
        jac = sum(
            mus[j] * (0.5 * ca.dot(v[j], v[j]) - 1.5 * r[j][0] ** 2) for j in range(3)
        )

        self.dynamics = ca.Function('dynamics', [x, u], [xdot], ['x', 'u'], ['xdot'])
        self.length_accelerations = ca.Function(
            'length_accelerations', [x, u], [lacc], ['x', 'u'], ['ddLambda'])
        self.tension_map = ca.Function(
            'tension_map', [x], [a_mat, b_vec], ['x'], ['A', 'b'])
        self.lengths = ca.Function(
            'lengths', [x], [ca.vertcat(lam1, lam2, lam3), ca.vertcat(dlam1, dlam2, dlam3)],
            ['x'], ['Lambda', 'dLambda'])
        # Tensions that make every length acceleration vanish (the u0 of the paper's
        # Eq. 22). The determinant tells how far the triangle is from degenerating.
        u0_closed = ca.solve(a_mat, -b_vec)
        a_open = a_mat[0:2, 0:2]
        u0_open = ca.vertcat(ca.solve(a_open, -b_vec[0:2]), 0.0)
        self.equilibrium_tensions = ca.Function(
            'equilibrium_tensions', [x], [u0_closed, ca.det(a_mat)], ['x'], ['u0', 'det'])
        self.equilibrium_tensions_open = ca.Function(
            'equilibrium_tensions_open', [x], [u0_open, ca.det(a_open)], ['x'], ['u0', 'det'])
        self.positions = ca.Function('positions', [x], [pos, vel], ['x'], ['r', 'v'])
        self.jacobi = ca.Function('jacobi', [x], [jac], ['x'], ['H'])

    # ------------------------------------------------------------------ numeric helpers
    def xdot(self, x: np.ndarray, u: np.ndarray) -> np.ndarray:
        """Evaluate the state derivative numerically."""
        return np.asarray(self.dynamics(x, u)).ravel()

    def length_state(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Return the three lengths and their rates at state ``x``."""
        lam, dlam = self.lengths(x)
        return np.asarray(lam).ravel(), np.asarray(dlam).ravel()


@dataclass
class OrbitModel:
    """The formation about a centre of mass on a Keplerian ellipse (the simulated world).

    The centre of mass moves exactly on the ellipse; the relative motion is that of
    :class:`FormationModel` in the orbital frame of the centre of mass, which now turns
    at the varying rate ``nu'`` of the true anomaly, with the gravity gradient ``mu /
    R^3`` of the current radius. The unit of time is the mean motion ``n``, so that

        nu' = (1 + e cos nu)^2 / (1 - e^2)^(3/2),   mu / R^3 = ((1 + e cos nu) / (1 - e^2))^3

    and ``e = 0`` gives the circular equations exactly. The planner and the controller
    keep the circular model.

    Parameters
    ----------
    formation : FormationModel
        The mass fractions; its coordinate maps (positions, lengths) hold here too.
    eccentricity : float
        Of the orbit of the centre of mass, in [0, 1).

    Attributes
    ----------
    dynamics : casadi.Function
        ``(x[9], u[3]) -> dx/dtau[9]``, the state being the formation's eight components
        and the true anomaly ``nu`` (rad) of the centre of mass.
    frame : casadi.Function
        ``nu -> (nu', nu'', mu / R^3)``: the motion of the orbital frame.
    """

    formation: FormationModel
    eccentricity: float
    dynamics: ca.Function = field(init=False, repr=False)
    frame: ca.Function = field(init=False, repr=False)

    def __post_init__(self) -> None:
        e = float(self.eccentricity)
        if not (0.0 <= e < 1.0):
            raise ValueError(f'eccentricity: expected a value in [0, 1), got {self.eccentricity}')
        self.eccentricity = e
        x = ca.SX.sym('x', ORBIT_STATE_SIZE)
        u = ca.SX.sym('u', INPUT_SIZE)
        nu = x[STATE_SIZE]
        p = 1.0 + e * ca.cos(nu)  # the orbit's radius is a (1 - e^2) / p
        rate = p ** 2 / (1.0 - e * e) ** 1.5
        rate_dot = ca.jacobian(rate, nu) * rate
        gradient = (p / (1.0 - e * e)) ** 3
        motion = _relative_motion(self.formation.mu, x[:STATE_SIZE], u,
                                  _Frame(rate, rate_dot, gradient))
        self.dynamics = ca.Function('orbit_dynamics', [x, u], [ca.vertcat(motion.xdot, rate)],
                                    ['x', 'u'], ['xdot'])
        self.frame = ca.Function('orbit_frame', [nu], [rate, rate_dot, gradient], ['nu'],
                                 ['rate', 'rate_dot', 'gradient'])

    def xdot(self, x: np.ndarray, u: np.ndarray) -> np.ndarray:
        """Evaluate the derivative of the nine-component state numerically."""
        return np.asarray(self.dynamics(x, u)).ravel()


def parametric_dynamics() -> ca.Function:
    """Return ``(x[8], u[3], mu[3]) -> dx/dtau``, the mass fractions an input.

    The circular model, built as :class:`FormationModel` builds its own.
    """
    global _PARAMETRIC
    if _PARAMETRIC is None:
        x, u = ca.SX.sym('x', STATE_SIZE), ca.SX.sym('u', INPUT_SIZE)
        mu = ca.SX.sym('mu', 3)
        f = _relative_motion(mu, x, u, CIRCULAR_FRAME)
        _PARAMETRIC = ca.Function('parametric_dynamics', [x, u, mu], [f.xdot],
                                  ['x', 'u', 'mu'], ['xdot'])
    return _PARAMETRIC


def parametric_tension_map() -> ca.Function:
    """Return ``(x[8], mu[3]) -> (A[3x3], b[3])``, the mass fractions an input.

    The length accelerations are ``A u + b``, as in :attr:`FormationModel.tension_map`.
    """
    global _PARAMETRIC_MAP
    if _PARAMETRIC_MAP is None:
        x, u = ca.SX.sym('x', STATE_SIZE), ca.SX.sym('u', INPUT_SIZE)
        mu = ca.SX.sym('mu', 3)
        lacc = _relative_motion(mu, x, u, CIRCULAR_FRAME).length_accelerations
        _PARAMETRIC_MAP = ca.Function(
            'parametric_tension_map', [x, mu],
            [ca.jacobian(lacc, u), ca.substitute(lacc, u, ca.SX.zeros(3))],
            ['x', 'mu'], ['A', 'b'])
    return _PARAMETRIC_MAP


def parametric_motion() -> ca.Function:
    """Return ``(x[8], u[3], mu[3]) -> (dx/dtau, [Lambda_j''], Lambda_3)``, ``mu`` an input.

    What a collocation NLP needs of the model at a point, for an NLP whose masses are
    parameters.
    """
    global _PARAMETRIC_MOTION
    if _PARAMETRIC_MOTION is None:
        x, u = ca.SX.sym('x', STATE_SIZE), ca.SX.sym('u', INPUT_SIZE)
        mu = ca.SX.sym('mu', 3)
        f = _relative_motion(mu, x, u, CIRCULAR_FRAME)
        _PARAMETRIC_MOTION = ca.Function(
            'parametric_motion', [x, u, mu], [f.xdot, f.length_accelerations, f.lam3],
            ['x', 'u', 'mu'], ['xdot', 'ddLambda', 'Lambda_3'])
    return _PARAMETRIC_MOTION


_PARAMETRIC: ca.Function | None = None
_PARAMETRIC_MAP: ca.Function | None = None
_PARAMETRIC_MOTION: ca.Function | None = None


def formation_from(values: Mapping[str, Any]) -> tuple[FormationModel, Scaling]:
    """Return the model and scaling given by a node's formation parameter values."""
    scaling = Scaling.from_parameters(values)
    return FormationModel.from_masses(scaling.masses_kg), scaling
