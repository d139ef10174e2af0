"""A maneuver flown in the rigid and in the elastic world, side by side, as one figure.

``python -m tether_formation.tools.elastic_figure PNG [CONFIG] [name:=value ...]``

plans the maneuver of CONFIG (default ``config/deploy.yaml``; ``name:=value`` are planner
overrides), then flies the plan offline twice with the same law (Eq. 22 and the libration
feedback, no estimator) on the same control grid: in the model's rigid planar world and
in the elastic world with its defaults, tilted by 20 m out of the orbital plane
(satellites 1 and 3 lifted by +20 m and -20 m). The figure has each tether's strain and
each satellite's distance from the plane in the elastic world, and the lengths and the
spin rates of both flights.
"""

from __future__ import annotations

import os
import sys

import matplotlib

matplotlib.use('Agg')
import matplotlib.pyplot as plt  # noqa: E402  (the backend must be chosen first)
import numpy as np  # noqa: E402

from ..control.tracking import fly  # noqa: E402
from ..dynamics.integrator import HeldTensionIntegrator  # noqa: E402
from ..dynamics.scaling import Scaling  # noqa: E402
from ..planning.planner import flight_law, flight_tracker, Planner  # noqa: E402
from ..planning.settings import problem_and_settings  # noqa: E402
from ..schemas.planner import load_planner_values  # noqa: E402
from ..world.elastic_world import ElasticSettings, ElasticStepper  # noqa: E402

TILT_M = (20.0, 0.0, -20.0)
_COLOURS = ('tab:red', 'tab:green', 'tab:blue')


def flight(result, settings, world) -> tuple[np.ndarray, np.ndarray]:
    """Fly a plan offline in ``world`` with the settings' feedback; times and states (8, M)."""
    law = flight_law(result.problem, settings)
    tracker = flight_tracker(law, settings, 'lqr')
    plan, period = result.sampled, settings.control_period
    tracker.set_plan(0.0, plan.profile, plan.reference, period)
    times = np.arange(int(round(plan.times[-1] / period)) + 1) * period
    return times, fly(tracker, world, plan.states[:, 0], times, period)


class _Recorded:
    """The elastic world, its strain and out-of-plane distances kept after every step."""

    def __init__(self, world: ElasticStepper, scaling: Scaling) -> None:
        self.world, self.scaling = world, scaling
        self.strains: list[np.ndarray] = []
        self.heights: list[np.ndarray] = []

    def step(self, x: np.ndarray, u: np.ndarray, dt: float) -> np.ndarray:
        x = self.world.step(x, u, dt)
        self.strains.append(self.world.stretch())
        self.heights.append(self.scaling.to_metres(self.world.satellites()[0][:, 2]))
        return x


def figure(path: str, config: str, overrides: list[str]) -> str:
    """Plan, fly both worlds and write the PNG at ``path``; returns ``path``."""
    values = load_planner_values(config, overrides)
    problem, settings = problem_and_settings(values)
    scaling = Scaling.from_parameters(values)
    planner = Planner(settings)
    try:
        result = planner.plan(problem)
    finally:
        planner.close()
    if not result.ok:
        raise RuntimeError(f'no plan: {result.message}')
    model = flight_law(problem, settings).model
    rigid_t, rigid_x = flight(result, settings, HeldTensionIntegrator(model))
    elastic = _Recorded(ElasticStepper(ElasticSettings(out_of_plane_m=TILT_M), model,
                                       np.asarray(model.mu) * scaling.total_mass, scaling,
                                       closed=problem.closed), scaling)
    _, elastic_x = flight(result, settings, elastic)
    strains, heights = elastic.strains, elastic.heights
    orbits = rigid_t / (2.0 * np.pi)
    fig, axes = plt.subplots(2, 2, figsize=(11, 7), sharex=True)
    for k, strain in enumerate(np.array(strains).T):
        axes[0, 0].plot(orbits[1:], strain, color=_COLOURS[k], label=f'tether {k + 1}')
    axes[0, 0].set_ylabel('strain (elastic world)')
    for j, height in enumerate(np.array(heights).T):
        axes[0, 1].plot(orbits[1:], height, color=_COLOURS[j], label=f'satellite {j + 1}')
    axes[0, 1].set_ylabel('distance from the orbital plane [m]')
    for k in range(2):
        axes[1, 0].plot(orbits, rigid_x[2 + k], color=_COLOURS[k], label=f'tether {k + 1} rigid')
        axes[1, 0].plot(orbits, elastic_x[2 + k], color=_COLOURS[k], linestyle='--',
                        label=f'tether {k + 1} elastic')
        # theta' in units of the orbital rate is rev/orbit.
        axes[1, 1].plot(orbits, rigid_x[4 + k], color=_COLOURS[k],
                        label=f"theta_{k + 1}' rigid")
        axes[1, 1].plot(orbits, elastic_x[4 + k], color=_COLOURS[k], linestyle='--',
                        label=f"theta_{k + 1}' elastic")
    axes[1, 0].set_ylabel('lengths Lambda_1, Lambda_2 [L]')
    axes[1, 1].set_ylabel('libration rates [rev/orbit]')
    for ax in axes.ravel():
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
    for ax in axes[1]:
        ax.set_xlabel('time [orbits]')
    deviation = float(np.max(np.abs(elastic_x - rigid_x)))
    fig.suptitle(f'{os.path.basename(config)}: rigid world (solid) and elastic world, tilted '
                 f'{TILT_M[0]:g} m (dashed); largest state difference {deviation:.2g}')
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    print(f'[elastic_figure] largest state difference {deviation:.3g}, largest strain '
          f'{np.max(strains):.3g}, largest distance from the plane '
          f'{np.max(np.abs(heights)):.3g} m; wrote {path}')
    return path


def main(argv: list[str] | None = None) -> int:
    """Command-line entry: ``PNG [CONFIG] [name:=value ...]``."""
    args = list(sys.argv[1:] if argv is None else argv)
    if not args or args[0] in ('-h', '--help'):
        print(__doc__)
        return 0 if args else 2
    path, rest = args[0], args[1:]
    config = rest.pop(0) if rest and ':=' not in rest[0] else os.path.join(
        os.getcwd(), 'config', 'deploy.yaml')
    figure(path, config, rest)
    return 0


if __name__ == '__main__':
    sys.exit(main())
