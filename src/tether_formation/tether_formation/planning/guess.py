"""Initial guesses for the collocation NLP: boundary values blended in time."""

from __future__ import annotations

import math

import numpy as np

from .problem import Boundary, ManeuverProblem, NOMINAL_BOUNDARY
from .transcription import HermiteSimpson
from ..control.control_law import SingularGeometryError, TensionLaw
from ..dynamics.geometry import theta_rel_for_lambda_3
from ..dynamics.model import STATE_SIZE


def _filled(bnd: Boundary, other: Boundary) -> list[float]:
    """Boundary vector with free entries taken from the other end, else the nominal ones."""
    own, alt = bnd.vector(), other.vector()
    values = [o if o is not None else (a if a is not None else d)
              for o, a, d in zip(own, alt, NOMINAL_BOUNDARY)]
    if bnd.lambda_3 is not None:
        values[0] = math.degrees(theta_rel_for_lambda_3(values[3], values[4], bnd.lambda_3))
    return values


def linear_guess(nlp: HermiteSimpson, theta_1_0: float, tau_f: float) -> np.ndarray:
    """Decision vector blending start and end conditions smoothly over ``tau_f``.

    Rates and lengths follow a smoothstep between the two ends, the angles integrate the
    rates, and the tensions are the equilibrium tensions of the guessed states (clipped to
    the bounds), which keeps the initial dynamics defects small.
    """
    p: ManeuverProblem = nlp.problem
    if p.final_time is not None:
        tau_f = p.final_time
    start, end = _filled(p.start, p.end), _filled(p.end, p.start)
    n = nlp.n
    s = nlp.layout.grid
    blend = 3 * s ** 2 - 2 * s ** 3
    a, b = np.array(start), np.array(end)
    vec = a[:, None] + (b - a)[:, None] * blend[None, :]
    times = s * tau_f
    x = np.empty((STATE_SIZE, 2 * n + 1))
    x[4:6] = vec[1:3]
    x[2:4] = vec[3:5]
    # Length rates consistent with the blended lengths (plus the blended end rates).
    dblend = (6 * s - 6 * s ** 2) / tau_f
    x[6:8] = vec[5:7] + (b[3:5] - a[3:5])[:, None] * dblend[None, :]
    dt = np.diff(times)
    theta_1 = theta_1_0 + np.concatenate([[0.0], np.cumsum(0.5 * (x[4, 1:] + x[4, :-1]) * dt)])
    x[0] = theta_1
    x[1] = theta_1 - np.radians(vec[0])
    if p.start.theta_1_deg is not None:
        x[0] += math.radians(p.start.theta_1_deg) - x[0, 0]
        x[1] = x[0] - np.radians(vec[0])
    law = TensionLaw(nlp.model, closed=p.closed)
    lo, hi = p.tension_bounds
    u = np.empty((3, 2 * n + 1))
    for k in range(2 * n + 1):
        try:
            u[:, k] = np.clip(law.equilibrium(x[:, k]), lo, hi)
        except SingularGeometryError:
            u[:, k] = 0.5 * (lo + hi)
    if not p.closed:
        u[2] = 0.0
    return nlp.pack(x[:, 0::2], x[:, 1::2], u[:, 0::2], tau_f)
