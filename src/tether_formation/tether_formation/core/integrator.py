"""Accurate propagation of the model with tensions held over a control period."""

from __future__ import annotations

import casadi as ca
import numpy as np

from .model import FormationModel, INPUT_SIZE, STATE_SIZE


class HeldTensionIntegrator:
    """Variable-order, variable-step BDF/Adams (SUNDIALS CVODES) over one control period.

    The tensions are constant over the step (zero-order hold). The step length is a
    parameter of the integration problem (time is rescaled to ``[0, 1]``), so a single
    integrator serves any period.

    Parameters
    ----------
    model : FormationModel
        Source of the dynamics.
    rel_tol, abs_tol : float
        CVODES tolerances.
    """

    def __init__(self, model: FormationModel, rel_tol: float = 1e-10,
                 abs_tol: float = 1e-12) -> None:
        if not (0.0 < rel_tol < 1.0) or not (0.0 < abs_tol < 1.0):
            raise ValueError(
                f'integrator tolerances must lie in (0, 1), got rel {rel_tol}, abs {abs_tol}')
        x = ca.SX.sym('x', STATE_SIZE)
        p = ca.SX.sym('p', INPUT_SIZE + 1)
        ode = p[INPUT_SIZE] * model.dynamics(x, p[:INPUT_SIZE])
        self.rel_tol, self.abs_tol = float(rel_tol), float(abs_tol)
        self._step = ca.integrator(
            'held_tension_step', 'cvodes', {'x': x, 'p': p, 'ode': ode}, 0.0, 1.0,
            {'abstol': self.abs_tol, 'reltol': self.rel_tol, 'max_num_steps': 100000})

    def step(self, x: np.ndarray, u: np.ndarray, dt: float) -> np.ndarray:
        """Propagate ``x`` over ``dt`` (nondimensional) with tensions ``u`` held.

        Raises
        ------
        RuntimeError
            If the integrator fails (for example near a singular configuration).
        """
        if dt <= 0.0:
            return np.array(x, dtype=float)
        params = np.concatenate([np.asarray(u, dtype=float), [dt]])
        result = self._step(x0=x, p=params)
        xf = np.asarray(result['xf']).ravel()
        if not np.all(np.isfinite(xf)):
            raise RuntimeError('integration produced a non-finite state')
        return xf
