"""Paper-style figures of a maneuver: the four time-history panels and shape snapshots."""

from __future__ import annotations

import math
from typing import Sequence

# A Figure of its own renders with Agg to a file and needs no pyplot, whose import (its
# backends and state) is a third of a second of every plan from the shell.
from matplotlib.figure import Figure
import numpy as np

from ..dynamics.model import FormationModel

_TETHER_COLOURS = ('tab:red', 'tab:green', 'tab:blue')

# Fixed margins, in figure fractions, instead of tight_layout: its extra draw of every
# text was half of a figure's time (0.45 s of the two figures of a plan from the shell).
_HISTORY_MARGINS = {'left': 0.07, 'right': 0.985, 'bottom': 0.08, 'top': 0.93,
                    'wspace': 0.2, 'hspace': 0.08}
_SHAPE_MARGINS = {'left': 0.06, 'right': 0.99, 'bottom': 0.07, 'top': 0.88,
                  'wspace': 0.06, 'hspace': 0.2}


def time_histories(model: FormationModel, times: np.ndarray, states: np.ndarray,
                   tensions: np.ndarray, path: str, title: str,
                   overlay: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None) -> str:
    """Lengths, length rates, tensions and libration rates against orbits, as a PNG.

    Parameters
    ----------
    model : FormationModel
        Gives tether 3 from the state.
    times, states, tensions : numpy.ndarray
        Trajectory (tau), states (8, M) and tensions (3, M).
    path : str
        PNG file to write.
    title : str
        Figure title.
    overlay : tuple, optional
        A second trajectory (times, states, tensions) drawn dashed, e.g. the flown one.

    Returns
    -------
    str
        ``path``.
    """
    fig = Figure(figsize=(11, 7))
    axes = fig.subplots(2, 2, sharex=True)
    series = [('plan', times, states, tensions, '-')]
    if overlay is not None:
        series.append(('flown', *overlay, '--'))
    for label, t, x, u, style in series:
        orbits = np.asarray(t) / (2.0 * math.pi)
        lam, dlam = (np.asarray(v) for v in model.lengths.map(x.shape[1])(x))
        for j in range(3):
            c = _TETHER_COLOURS[j]
            axes[0, 0].plot(orbits, lam[j], style, color=c, label=f'tether {j + 1} {label}')
            axes[0, 1].plot(orbits, dlam[j], style, color=c)
            if u is not None:
                axes[1, 0].plot(orbits, u[j], style, color=c)
        for j in range(2):
            axes[1, 1].plot(orbits, x[4 + j], style, color=_TETHER_COLOURS[j],
                            label=f"theta_{j + 1}' {label}")
    labels = (('lengths Lambda_j [L]', "length rates Lambda_j' [w L]"),
              ('tensions u_j [m w^2 L]', "libration rates theta_j' [rev/orbit]"))
    for r in range(2):
        for c in range(2):
            axes[r, c].set_ylabel(labels[r][c])
            axes[r, c].grid(True, alpha=0.3)
        axes[1, r].set_xlabel('time [orbits]')
    axes[0, 0].legend(fontsize=7)
    axes[1, 1].legend(fontsize=7)
    fig.suptitle(title)
    fig.subplots_adjust(**_HISTORY_MARGINS)
    fig.savefig(path, dpi=110)
    return path


def shape_snapshots(model: FormationModel, times: np.ndarray, states: np.ndarray,
                    path: str, title: str, count: int = 8,
                    reference_length: float | None = None) -> str:
    """Draw the formation's shape at ``count`` instants, in the orbital frame, as a PNG."""
    picks: Sequence[int] = np.linspace(0, states.shape[1] - 1, count).round().astype(int)
    cols = min(count, 4)
    rows = int(math.ceil(count / cols))
    fig = Figure(figsize=(3.0 * cols, 3.0 * rows))
    # One extent for all: shared axes, labelled on the outer panels only.
    axes = np.atleast_1d(fig.subplots(rows, cols, sharex=True, sharey=True)).ravel()
    scale = reference_length or 1.0
    unit = 'km' if reference_length else 'L'
    if reference_length:
        scale = reference_length / 1000.0
    extent = 0.0
    for k in picks:
        r, _ = model.positions(states[:, k])
        extent = max(extent, float(np.max(np.abs(np.asarray(r)))))
    extent = 1.15 * extent * scale
    for ax, k in zip(axes, picks):
        r = np.asarray(model.positions(states[:, k])[0]) * scale
        closed = np.vstack([r, r[:1]])
        # Orbital frame drawn with the local vertical (x) up and along-track (y) left.
        ax.plot(-closed[:, 1], closed[:, 0], '-', color='0.4', lw=1)
        for j in range(3):
            ax.plot(-r[j, 1], r[j, 0], 'o', color=_TETHER_COLOURS[j], ms=6)
        ax.plot(0.0, 0.0, '+', color='k')
        ax.set_xlim(-extent, extent)
        ax.set_ylim(-extent, extent)
        ax.set_aspect('equal')
        ax.set_title(f'{times[k] / (2.0 * math.pi):.3f} orbits', fontsize=9)
        ax.tick_params(labelsize=7)
        ax.label_outer()
    for ax in axes[len(picks):]:
        ax.axis('off')
    for ax in axes[::cols]:
        ax.set_ylabel(f'radial (up) [{unit}]', fontsize=8)
    fig.suptitle(f'{title}: masses 1 red, 2 green, 3 blue; along-track to the left')
    fig.subplots_adjust(**_SHAPE_MARGINS)
    fig.savefig(path, dpi=110)
    return path


def plan_histories(masses: Sequence[float], times: np.ndarray, states: np.ndarray,
                   tensions: np.ndarray, path: str, title: str,
                   overlay: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None) -> str:
    """:func:`time_histories` of the formation of these masses (arguments that pickle)."""
    return time_histories(FormationModel.from_masses(masses), times, states, tensions, path,
                          title, overlay=overlay)


def plan_shapes(masses: Sequence[float], times: np.ndarray, states: np.ndarray, path: str,
                title: str, reference_length: float | None = None) -> str:
    """:func:`shape_snapshots` of the formation of these masses (arguments that pickle)."""
    return shape_snapshots(FormationModel.from_masses(masses), times, states, path, title,
                           reference_length=reference_length)


def spin_rate_comparison(plan: tuple[np.ndarray, np.ndarray],
                         flights: dict[str, tuple[np.ndarray, np.ndarray]], path: str,
                         title: str) -> str:
    """Draw the planned and flown libration rates of one maneuver, one flight per label.

    Parameters
    ----------
    plan : (times, states)
        The plan: tau (M,) and states (8, M), on the flights' clock.
    flights : dict
        Label -> (times, states) of each flight.
    path, title : str
        PNG file to write and its title.
    """
    fig = Figure(figsize=(10, 6.5))
    axes = fig.subplots(2, 1, sharex=True)
    t_plan, x_plan = plan
    styles = ('--', ':', '-.', (0, (5, 1, 1, 1)))
    colours = ('tab:red', 'tab:green', 'tab:blue', 'tab:orange', 'tab:purple')
    for j, ax in enumerate(axes):
        ax.plot(t_plan / (2.0 * math.pi), x_plan[4 + j], '-', color='k', lw=2.0,
                label='plan')
        for k, (label, (t, x)) in enumerate(flights.items()):
            ax.plot(t / (2.0 * math.pi), x[4 + j], linestyle=styles[k % len(styles)],
                    color=colours[k % len(colours)], lw=1.2, label=f'flown, {label}')
        # The plan's range: a flight that diverges leaves the axes instead of hiding it.
        lo, hi = float(np.min(x_plan[4 + j])), float(np.max(x_plan[4 + j]))
        margin = 0.25 * max(hi - lo, 1.0)
        ax.set_ylim(lo - margin, hi + margin)
        ax.set_ylabel(f"theta_{j + 1}' [rev/orbit]")
        ax.grid(True, alpha=0.3)
    axes[0].legend(fontsize=8)
    axes[1].set_xlabel('time [orbits]')
    fig.suptitle(title + ' (a flight that diverges leaves the axes)')
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    return path
