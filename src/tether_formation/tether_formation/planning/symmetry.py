"""Time-reversal mirror symmetry of the maneuvers: a retrieval is a deployment run backwards.

The Hill equations (doc/model.md) are invariant under time reversal combined with the
reflection of the orbital plane about the local horizontal, ``x -> -x`` (time reversal
alone flips the sign of the Coriolis terms; the reflection flips them back, and it leaves
the ``-3 x`` term and the tether forces consistent). The reflection about the local
vertical, ``y -> -y``, works as well: the two differ by the rotation by pi, which is a
symmetry of the Hill equations without time reversal, so with a free orientation they give
the same maneuver turned by half a turn. This module uses the first.

A reflection reverses the sense in which the triangle is traversed, so ``theta_1 -
theta_2`` would change sign and leave its bounds. Relabelling the satellites 1 <-> 3
restores it: the reflected tether between (new) masses 1 and 2 is the old tether 2, the one
between 2 and 3 the old tether 1, and tether 3 joins the same pair. With the plan of
duration ``T`` mapped by ``tau -> T - tau``:

    theta_1(tau)  -> -theta_2(T - tau),     theta_2(tau)  -> -theta_1(T - tau)
    Lambda_1(tau) ->  Lambda_2(T - tau),    Lambda_2(tau) ->  Lambda_1(T - tau)
    theta_1'      ->  theta_2',             theta_2'      ->  theta_1'
    Lambda_1'     -> -Lambda_2',            Lambda_2'     -> -Lambda_1'
    u             ->  (u_2, u_1, u_3),      masses        ->  (m_3, m_2, m_1)

so the spin rates keep their sign and ``theta_1 - theta_2`` keeps its value. The
acceleration cost is a sum of squares of quantities that are mapped onto each other up to
sign, and the final time is unchanged, so costs are equal. The Hermite-Simpson NLP is
mapped onto itself exactly (interval ``k`` onto interval ``N - 1 - k``, the grid reversed):
a collocated optimum of one problem is, to rounding, a collocated optimum of its mirror,
with the multipliers mapped with it. Deployment from ``0.1 L`` to ``L`` at spin ``s`` is
mapped onto retrieval from ``L`` to ``0.1 L`` at the same ``s``.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from .problem import Boundary, ManeuverProblem
from .transcription import interleave, NlpLayout, Solution
from ..dynamics.model import STATE_SIZE

# x_mirror = STATE_SIGN * x[STATE_ORDER] (at the reversed time).
STATE_ORDER = np.array([1, 0, 3, 2, 5, 4, 7, 6])
STATE_SIGN = np.array([-1.0, -1.0, 1.0, 1.0, 1.0, 1.0, -1.0, -1.0])
# u_mirror = u[TENSION_ORDER].
TENSION_ORDER = np.array([1, 0, 2])
_NAMES = {'deploy': 'retrieve', 'retrieve': 'deploy'}


def _neg(value: float | None) -> float | None:
    return None if value is None else 0.0 - value


def mirror_boundary(bnd: Boundary) -> Boundary:
    """Conditions on the mirror image of a state (the rates of its reversed motion).

    Raises
    ------
    ValueError
        If the conditions fix an orientation: the mirror would fix that of tether 2.
    """
    if bnd.theta_1_deg is not None:
        raise ValueError('a boundary that fixes theta_1 has no mirror in this form (it '
                         'would fix theta_2)')
    s1, s2 = bnd.spin_rates
    l1, l2 = bnd.lengths
    r1, r2 = bnd.length_rates
    return Boundary(bnd.theta_rel_deg, (s2, s1), (l2, l1), (_neg(r2), _neg(r1)),
                    bnd.lambda_3, None)


def has_mirror(problem: ManeuverProblem) -> bool:
    """Whether :func:`mirror_problem` can map the problem (no orientation is fixed)."""
    return problem.start.theta_1_deg is None and problem.end.theta_1_deg is None


def mirror_problem(problem: ManeuverProblem) -> ManeuverProblem:
    """Return the time-reversed mirror image of a problem (deploy -> retrieve and back).

    Start and end are swapped and mirrored, the masses relabelled 1 <-> 3; the rest (cost,
    weights, bounds, final time) is unchanged. ``mirror_problem(mirror_problem(p))`` is
    ``p``.
    """
    name = _NAMES.get(problem.name, problem.name)
    m1, m2, m3 = problem.masses
    return replace(problem, name=name, masses=(m3, m2, m1),
                   start=mirror_boundary(problem.end), end=mirror_boundary(problem.start))


def _relabelling_invariant(bnd: Boundary) -> bool:
    """Tell whether conditions hold for every tether alike.

    That is an equilateral triangle turning and growing rigidly, or with its rates left
    free, and no orientation fixed.
    """
    pairs = (bnd.spin_rates, bnd.lengths, bnd.length_rates)
    if bnd.theta_1_deg is not None or any(a != b for a, b in pairs):
        return False
    if bnd.lengths[0] is None or bnd.theta_rel_deg is None or \
            abs(bnd.theta_rel_deg + 120.0) > 1e-9:
        return False  # the shape must be the equilateral triangle itself
    if bnd.lambda_3 is not None and abs(bnd.lambda_3 - bnd.lengths[0]) > 1e-12:
        return False
    # Tether 3's rates follow from the others': alike only when the triangle turns and
    # grows rigidly (both fixed), or when nothing is said of them (both free).
    return (bnd.spin_rates[0] is None) == (bnd.length_rates[0] is None)


def orientation_period(problem: ManeuverProblem) -> float:
    """Return the turn (rad) after which an initial orientation starts the same maneuver.

    It is pi, or pi / 3 when the satellites can be relabelled.

    The rotation by half a turn is a symmetry of the Hill equations. When the problem
    treats the three satellites and tethers alike (equal masses, a closed formation, a
    minimum-time cost, and conditions at both ends that hold for every tether alike:
    :func:`_relabelling_invariant`), the cyclic relabelling of the satellites is one too:
    it makes tether 2 the new tether 1, whose orientation is the old one plus 120 deg in
    an equilateral triangle, and with the half turn that is 60 deg. The acceleration cost
    weighs ``theta_1''`` and ``theta_2''`` but not the third tether's, so it is not
    relabelling-invariant. The fold guard on ``theta_1 - theta_2`` concerns one corner
    only; it is inactive at such maneuvers, and test_planner_core compares the search
    over 60 deg with the one over a half turn.
    """
    m1, m2, m3 = problem.masses
    if problem.closed and problem.cost == 'min_time' and m1 == m2 == m3 and \
            _relabelling_invariant(problem.start) and _relabelling_invariant(problem.end):
        return np.pi / 3.0
    return np.pi


def search_orientations(problem: ManeuverProblem, starts: int) -> list[float]:
    """Return the initial orientations (rad) of a search with ``starts`` over half a turn.

    Each of the ``starts`` evenly spaced orientations of half a turn is taken modulo the
    problem's :func:`orientation_period`, and each distinct one is kept once: the same
    physical starts as over the half turn, without the repeats.
    """
    period = orientation_period(problem)
    out: list[float] = []
    for theta in np.linspace(0.0, np.pi, starts, endpoint=False):
        rest = float(theta - period * np.floor(theta / period + 1e-9))
        rest = 0.0 if rest < 1e-9 or rest > period - 1e-9 else rest
        if all(abs(rest - kept) > 1e-9 for kept in out):
            out.append(rest)
    return sorted(out)


def mirror_states(states: np.ndarray) -> np.ndarray:
    """Mirror states (8, K) given in time order: the result is in time order again."""
    x = np.asarray(states, dtype=float)
    return (STATE_SIGN[:, None] * x[STATE_ORDER])[:, ::-1]


def mirror_tensions(tensions: np.ndarray) -> np.ndarray:
    """Mirror tensions (3, K) given in time order: the result is in time order again."""
    return np.asarray(tensions, dtype=float)[TENSION_ORDER][:, ::-1]


def mirror_layout(layout: NlpLayout) -> NlpLayout:
    """Layout of the mirror problem's NLP: the grid reversed, start and end blocks swapped.

    The transcription adds the conditions of each end in the same order (relative angle,
    then ``Lambda_3``), and the mirror maps each onto the same kind at the other end.
    """
    blocks = layout.constraints
    inner = [b for b in blocks if b[1] not in ('start', 'end')]
    starts = [(r, 'start', s) for r, w, s in blocks if w == 'end']
    ends = [(r, 'end', s) for r, w, s in blocks if w == 'start']
    fractions = None if layout.fractions is None else tuple(reversed(layout.fractions))
    return NlpLayout(layout.n, layout.free_time, tuple(inner + starts + ends), fractions)


def _mirror_columns(block: np.ndarray) -> np.ndarray:
    """Mirror an (8, K) block of per-node or per-interval state values (K reversed)."""
    return (STATE_SIGN[:, None] * block[STATE_ORDER])[:, ::-1]


def mirror_decision(layout: NlpLayout, w: np.ndarray) -> np.ndarray:
    """Map a decision vector (or its bound multipliers) to the mirror problem's NLP.

    The map is a signed permutation, so the bound multipliers (positive at an upper bound,
    negative at a lower one) follow the variables with the same signs.
    """
    x, xm, u, rest = layout.split(w)
    parts = [np.ravel(_mirror_columns(x), order='F'), np.ravel(_mirror_columns(xm), order='F'),
             np.ravel(u[TENSION_ORDER][:, ::-1], order='F'), rest]
    return np.concatenate(parts)


def mirror_constraint_multipliers(layout: NlpLayout, lam_g: np.ndarray) -> np.ndarray:
    """Map the constraint multipliers of a solution to the mirror problem's NLP.

    The midpoint defects map as ``M g`` and the Simpson defects as ``-M g`` (``M`` the
    signed permutation of the states): their multipliers map the same way; the path
    constraints and end conditions are invariant, their multipliers are reversed in time
    and the start and end conditions swapped.
    """
    blocks = layout.split_constraints(lam_g)
    inner = [(where, b) for where, _, b in blocks if where not in ('start', 'end')]
    starts = [b for where, _, b in blocks if where == 'start']
    ends = [b for where, _, b in blocks if where == 'end']
    parts = []
    for i, (where, block) in enumerate(inner):
        if block.shape[0] == STATE_SIZE:
            # The first two blocks are the midpoint and the Simpson defects.
            sign = 1.0 if i == 0 else -1.0
            parts.append(sign * _mirror_columns(block))
        else:
            parts.append(block[:, ::-1])
    parts += ends + starts
    return np.concatenate([p.T.ravel() for p in parts])


def mirror_solution(sol: Solution) -> Solution:
    """Return the mirror image of a solve: a solve of the mirror problem, grid reversed.

    Cost, final time, status and constraint violation carry over (the NLPs are mirror
    images); so do the multipliers, so the result is a primal-dual warm start there.
    """
    if sol.layout is None:
        raise ValueError('a solution without its layout cannot be mirrored')
    layout = sol.layout
    target = mirror_layout(layout)
    w = mirror_decision(layout, sol.decision)
    lam_x = None if sol.lam_x is None else mirror_decision(layout, sol.lam_x)
    lam_g = (None if sol.lam_g is None
             else mirror_constraint_multipliers(layout, sol.lam_g))
    x, xm, u, _ = target.split(w)
    times, states, tensions = interleave(x, xm, u, sol.tau_f, target.node_grid)
    return replace(sol, times=times, states=states, tensions=tensions, decision=w,
                   lam_g=lam_g, lam_x=lam_x, layout=target)


def wrap_start_orientation(sol: Solution) -> Solution:
    """Turn a solve by whole turns so that ``theta_1`` starts in ``[0, 2 pi)``.

    Only the sines and cosines of the angles enter the model, so this is the same plan; a
    mirrored plan starts where the original ended, often many turns away.
    """
    if sol.layout is None:
        raise ValueError('a solution without its layout cannot be turned')
    shift = -2.0 * np.pi * np.floor(sol.states[0, 0] / (2.0 * np.pi))
    if shift == 0.0:
        return sol
    x, xm, u, rest = sol.layout.split(sol.decision)
    x, xm = x.copy(), xm.copy()
    x[0:2] += shift
    xm[0:2] += shift
    states = sol.states.copy()
    states[0:2] += shift
    return replace(sol, states=states,
                   decision=np.concatenate([np.ravel(x, order='F'), np.ravel(xm, order='F'),
                                            np.ravel(u, order='F'), rest]))
