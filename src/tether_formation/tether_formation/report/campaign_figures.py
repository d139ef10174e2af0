"""Figures and report of a dispersion campaign."""

from __future__ import annotations

import math
import os
from typing import Any

import matplotlib

matplotlib.use('Agg')
import matplotlib.pyplot as plt  # noqa: E402  (the backend must be chosen first)
import numpy as np  # noqa: E402

from ..campaign.flights import CampaignCase  # noqa: E402

_MODE_COLOURS = {'none': 'tab:grey', 'lqr': 'tab:blue', 'lqr_replan': 'tab:green'}


def _cdf(ax, values: list[float], label: str, colour: str) -> None:
    finite = np.sort([v for v in values if math.isfinite(v) and v > 0.0])
    if finite.size:
        ax.step(finite, np.arange(1, finite.size + 1) / len(values), where='post',
                label=label, color=colour)


def campaign_figures(case: CampaignCase, errors: dict[str, dict[str, list[float]]],
                     histories: dict[str, list[np.ndarray]], out: str) -> list[str]:
    """Write ``end_error_cdf.png`` and ``spin_rates.png`` into ``out``; return the paths.

    The CDFs are of the end spin-rate error (fraction of the target) and the end length
    error (L) per mode, with the tolerances marked; the spin rates are those of every
    kept sample over the plan's.
    """
    tol = case.tolerances
    fig, axes = plt.subplots(1, 2, figsize=(11, 4))
    for ax, key, limit, unit in ((axes[0], 'spin_rate_error', tol.spin_rate_fraction,
                                  'fraction of the target'),
                                 (axes[1], 'length_error', tol.length, 'L')):
        for mode, by_key in errors.items():
            _cdf(ax, by_key[key], mode, _MODE_COLOURS.get(mode, 'k'))
        ax.axvline(limit, color='tab:red', linestyle=':', label='tolerance')
        ax.set_xscale('log')
        ax.set_xlabel(f'{key.replace("_", " ")} at the plan end ({unit})')
        ax.set_ylabel('fraction of samples')
        ax.grid(True, which='both', alpha=0.3)
        ax.legend()
    fig.suptitle(f'{case.plan.problem.name}: end errors of the dispersed flights')
    fig.tight_layout()
    cdf_path = os.path.join(out, 'end_error_cdf.png')
    fig.savefig(cdf_path, dpi=120)
    plt.close(fig)

    modes = [m for m in histories if histories[m]]
    fig, axes = plt.subplots(1, max(1, len(modes)), figsize=(5 * max(1, len(modes)), 4),
                             squeeze=False)
    plan = case.plan.sampled
    for ax, mode in zip(axes[0], modes):
        for spins in histories[mode]:
            ax.plot(spins[0], spins[1], color=_MODE_COLOURS.get(mode, 'k'), alpha=0.4,
                    linewidth=1.0)
            ax.plot(spins[0], spins[2], color='tab:orange', alpha=0.4, linewidth=1.0)
        orbits = plan.times / (2.0 * math.pi)
        # The plan on top, thin, so that samples that follow it still show around it.
        ax.plot(orbits, plan.states[4], 'k:', linewidth=0.8, label="plan theta_1'")
        ax.plot(orbits, plan.states[5], 'k--', linewidth=0.8, label="plan theta_2'")
        ax.set_title(f"{mode}: theta_1' (colour), theta_2' (orange) of "
                     f'{len(histories[mode])} samples')
        ax.set_xlabel('orbits')
        ax.set_ylabel('spin rate (rev/orbit)')
        ax.grid(True, alpha=0.3)
        ax.legend()
    fig.tight_layout()
    spin_path = os.path.join(out, 'spin_rates.png')
    fig.savefig(spin_path, dpi=120)
    plt.close(fig)
    return [cdf_path, spin_path]


def _fmt(value: float | None, digits: str = '.2e') -> str:
    return '-' if value is None else format(value, digits)


def campaign_report(summary: dict[str, Any]) -> str:
    """Return report.md of a campaign from its summary."""
    tol = summary['tolerances']
    lines = [f"# Dispersion campaign: {summary['maneuver']}", '',
             f"Seed {summary['seed']}; plan cost {summary['plan_cost']:.6g}, tau_f "
             f"{summary['plan_tau_f']:.4f}; {summary['wall_time_s']:.0f} s wall."
             + ('' if summary.get('complete', True) else
                ' **Interrupted: only the flights done are summed up.**'), '',
             'Dispersions (1 sigma): ' + ', '.join(
                 f'{k} {v:g}' for k, v in summary['dispersion'].items() if v) + '.', '',
             f"Success: at the plan's end, on the true state, spin rates within "
             f"{tol['spin_rate_fraction']:.0%} of the target, lengths within "
             f"{tol['length']:g} L and theta_1 - theta_2 within {tol['angle_deg']:g} deg.",
             '', '| mode | samples | success | spin error p50 / p95 / p99 | length error (L) '
             'p50 / p95 / p99 | angle error (deg) p50 / p95 / p99 | statuses |',
             '|---|---|---|---|---|---|---|']
    for mode, entry in summary['modes'].items():
        cells = []
        for key in ('spin_rate_error', 'length_error', 'angle_error_deg'):
            p = entry['end_errors'][key]
            cells.append(' / '.join(_fmt(p[k]) for k in ('p50', 'p95', 'p99')))
        statuses = ', '.join(f'{k} {v}' for k, v in sorted(entry['statuses'].items()))
        rate = entry['success_rate']
        lines.append(f"| {mode} | {entry['samples']} | {_fmt(rate, '.1%')} | "
                     + ' | '.join(cells) + f' | {statuses} |')
    estimated = {m: e['estimate_errors'] for m, e in summary['modes'].items()
                 if 'estimate_errors' in e}
    if estimated:
        lines += ['', '## World estimates', '',
                  "The feedback modes flew with the controller's world estimator, told the "
                  "campaign's noise. Its masses against the drawn ones, kg: as estimated "
                  '(on the configured total mass, which the motion does not reveal) and as '
                  'fractions of the drawn total.', '',
                  '| mode | mass error p50 / p95 / p99 | at the drawn total p50 / p95 / p99 |',
                  '|---|---|---|']
        for mode, entry in estimated.items():
            cells = [' / '.join(_fmt(entry[key][k]) for k in ('p50', 'p95', 'p99'))
                     for key in ('mass_error_kg', 'mass_error_at_drawn_total_kg')]
            lines.append(f'| {mode} | ' + ' | '.join(cells) + ' |')
    dds = summary.get('dds')
    if dds:
        lines += ['', f"## Offline flights against the nodes over DDS ({dds['samples_per_mode']} "
                  'per mode)', '',
                  'The same samples flown through the nodes; they agree when the final true '
                  f"states differ by at most {dds['tolerance']:g}. "
                  + ('All agree.' if dds['all_agree'] else '**Not all agree.**'), '',
                  '| mode | sample | final states differ by | spin error offline / DDS |',
                  '|---|---|---|---|']
        for c in dds['flights']:
            if 'max_state_difference' in c:
                lines.append(f"| {c['mode']} | {c['sample']} | {c['max_state_difference']:.2e} "
                             f"| {_fmt(c['spin_rate_error_offline'])} / "
                             f"{_fmt(c['spin_rate_error_dds'])} |")
            else:
                lines.append(f"| {c['mode']} | {c['sample']} | failed | {c['reason'][-80:]} |")
    lines += ['', '![end errors](end_error_cdf.png)', '', '![spin rates](spin_rates.png)', '']
    return '\n'.join(lines)
