"""The collocation's own continuous representation of a plan, and its samples.

Hermite-Simpson represents the state on each interval by the cubic through the two node
states with the model's derivatives there as slopes (the midpoint defect makes the
midpoint state lie on it), and the tensions as linear between the nodes. Everything
derived from a plan (the commanded lengths, the reference the controller tracks, the
gains along it) is evaluated from this representation, never from numeric slopes across
the nodes where bang-bang tensions switch.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..control.control_law import TensionLaw
from ..control.trajectory import LengthProfile, Reference
from ..dynamics.model import FormationModel


@dataclass(frozen=True)
class CollocatedPlan:
    """States cubic and tensions linear between collocation nodes (nondimensional).

    Attributes
    ----------
    node_times : numpy.ndarray
        Node times (N + 1,), tau from the start of the plan.
    node_states, node_slopes : numpy.ndarray
        States and their derivatives from the model at the nodes (8, N + 1).
    node_tensions : numpy.ndarray
        Tensions at the nodes (3, N + 1).
    """

    node_times: np.ndarray
    node_states: np.ndarray
    node_slopes: np.ndarray
    node_tensions: np.ndarray

    @classmethod
    def from_interleaved(cls, model: FormationModel, times: np.ndarray, states: np.ndarray,
                         tensions: np.ndarray) -> 'CollocatedPlan':
        """Build from the node-and-midpoint arrays of a solution (nodes at even indices)."""
        x, u = np.asarray(states)[:, 0::2], np.asarray(tensions)[:, 0::2]
        slopes = np.asarray(model.dynamics.map(x.shape[1])(x, u))
        return cls(np.asarray(times, dtype=float)[0::2].copy(), x.copy(), slopes, u.copy())

    @property
    def duration(self) -> float:
        """Final time of the plan, tau."""
        return float(self.node_times[-1])

    def _locate(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        nodes = self.node_times
        t = np.clip(np.asarray(t, dtype=float), nodes[0], nodes[-1])
        k = np.clip(np.searchsorted(nodes, t, side='right') - 1, 0, nodes.size - 2)
        h = nodes[k + 1] - nodes[k]
        return k, h, (t - nodes[k]) / h

    def evaluate(self, t: np.ndarray) -> tuple[np.ndarray, ...]:
        """States, their rates, tensions and tension rates at times ``t`` (K,).

        Returns
        -------
        tuple of numpy.ndarray
            ``x`` (8, K), ``dx/dtau`` (8, K), ``u`` (3, K), ``du/dtau`` (3, K). At a node
            the rates are those of the interval that starts there (the last node: the
            interval that ends there).
        """
        k, h, s = self._locate(t)
        x0, x1 = self.node_states[:, k], self.node_states[:, k + 1]
        m0, m1 = self.node_slopes[:, k] * h, self.node_slopes[:, k + 1] * h
        s2, s3 = s * s, s * s * s
        x = ((2 * s3 - 3 * s2 + 1) * x0 + (s3 - 2 * s2 + s) * m0
             + (-2 * s3 + 3 * s2) * x1 + (s3 - s2) * m1)
        dx = ((6 * s2 - 6 * s) * x0 + (3 * s2 - 4 * s + 1) * m0
              + (-6 * s2 + 6 * s) * x1 + (3 * s2 - 2 * s) * m1) / h
        u0, u1 = self.node_tensions[:, k], self.node_tensions[:, k + 1]
        return x, dx, u0 + s * (u1 - u0), (u1 - u0) / h

    def tension_integral(self, t: np.ndarray) -> np.ndarray:
        """Integral of the (piecewise linear) tensions from 0 to each of ``t``, (3, K)."""
        u, nodes = self.node_tensions, self.node_times
        at_nodes = np.concatenate(
            [np.zeros((3, 1)), np.cumsum(0.5 * (u[:, 1:] + u[:, :-1]) * np.diff(nodes), axis=1)],
            axis=1)
        k, h, s = self._locate(t)
        u0, u1 = u[:, k], u[:, k + 1]
        return at_nodes[:, k] + h * s * (u0 + 0.5 * s * (u1 - u0))

    def held_tensions(self, t: np.ndarray, step: float) -> np.ndarray:
        """Mean tensions over ``[t, t + step]`` (up to the end): what a hold must apply.

        A zero-order hold that applied the tension at the start of each period would be
        half a period late through every change; the mean over the period gives the same
        impulse as the plan.
        """
        t = np.asarray(t, dtype=float)
        end = np.minimum(t + step, self.duration)
        mean = (self.tension_integral(end) - self.tension_integral(t)) / np.maximum(
            end - t, 1e-300)
        last = end - t <= 0.0
        if np.any(last):
            mean[:, last] = self.evaluate(t[last])[2]
        return mean


def sample_times(duration: float, step: float) -> np.ndarray:
    """Return ``0, step, 2 step, ...`` up to ``duration``, with ``duration`` itself last."""
    if not (duration > 0.0 and step > 0.0):
        raise ValueError(f'duration and step must be > 0, got {duration}, {step}')
    count = int(np.floor(duration / step * (1.0 + 1e-12)))
    times = np.arange(count + 1) * step
    if duration - times[-1] > 1e-9 * step:
        times = np.append(times, duration)
    else:
        times[-1] = duration
    return times


@dataclass(frozen=True)
class SampledPlan:
    """A plan sampled on the control grid: what is sent to the controller.

    Attributes
    ----------
    times : numpy.ndarray
        tau from the start of the plan (K,).
    states : numpy.ndarray
        Optimal states (8, K).
    tensions : numpy.ndarray
        Optimal tensions (3, K), each the mean over the control period that starts at its
        time (the value a zero-order hold applies; at the last point, the final tension).
    commanded, commanded_rates : numpy.ndarray
        Eq. 22 inverted along the plan: commanded lengths and their rates (K, 3).
    """

    times: np.ndarray
    states: np.ndarray
    tensions: np.ndarray
    commanded: np.ndarray
    commanded_rates: np.ndarray

    @property
    def profile(self) -> LengthProfile:
        """Commanded lengths, nondimensional, as a length profile."""
        return LengthProfile(self.times, self.commanded, self.commanded_rates)

    @property
    def reference(self) -> Reference:
        """Optimal states and tensions, nondimensional, as a tracking reference."""
        return Reference(self.times, self.states, self.tensions)


def sample_plan(plan: CollocatedPlan, law: TensionLaw, step: float,
                start: float = 0.0) -> SampledPlan:
    """Sample a plan every ``step`` (the control period) and invert Eq. 22 along it.

    With the samples on the controller's own grid, Eq. 22 is evaluated at the samples
    themselves, where it gives the tension to hold over the period that starts there;
    between samples the commanded lengths are cubic with their exact rates. ``start``
    (tau) samples only what remains of the plan from then on, with times counted from it.
    """
    times = sample_times(plan.duration - start, step)
    x, dx, _, du = plan.evaluate(start + times)
    u = plan.held_tensions(start + times, step)
    lam_c, dlam_c = law.commanded_lengths_with_rates(x, u, dx, du)
    return SampledPlan(times, x, u, lam_c.T, dlam_c.T)
