"""Dispersion campaigns: N seeded dispersed flights of a maneuver per mode, on Dask.

``python -m tether_formation.tools.campaign_cli CONFIG --samples N [--seed S]
[--modes none,lqr,lqr_replan] [--scheduler ADDRESS] [--workers W] [--dds K]
[--name NAME] [--out DIR] [name:=value ...]``

The plan is made once (as the planner node makes it) and shared with every worker. Each
sample is one flight of :func:`tether_formation.campaign.flights.fly_sample` in a world
drawn from the dispersions (``mass_sigma:=0.02 tension_noise:=0.01 ...``; the names of
:class:`~tether_formation.campaign.dispersion.DispersionSpec`, which also holds the orbit of
every sample's world: ``eccentricity:=0.01 start_true_anomaly_deg:=90``).
The feedback modes fly the law as the configuration's controller does: with the world
estimator (``estimator.enabled``), told the campaign's tension and measurement noise, and
with the halt guard (``guard.enabled``, with the controller's ``guard.*`` settings);
``estimator:=false`` or ``guard:=false`` (or ``true``) decide instead, and
``guard.margin:=4.0`` (``guard.horizon_periods``, ``guard.watch``) changes a setting.
``none`` stays Eq. 22 on the model, the paper's law. With the estimator the rows hold
the final estimates and the summary the error of the estimated masses; with the guard
the rows hold its counts. ``declare_lag:=true`` designs the feedback's gains for the
nominal ``tension_lag_s``. Other ``name:=value`` are planner parameters. Dask runs the
flights: a LocalCluster with one single-threaded worker process per core unless
``--scheduler`` names an existing one.
Rows stream to ``rows.csv`` and ``rows.parquet`` as they come; a lost worker's samples
are run again (Dask's retries), and a sample's draws depend only on the seed and its
index, so the rows are the same on any number of workers. ``--dds K`` then flies the
first K samples of each mode again through the nodes over DDS and compares
(:mod:`.campaign_dds`). Then ``summary.json``, the figures and ``report.md``.
"""

from __future__ import annotations

import argparse
import csv
from dataclasses import asdict, dataclass, fields
import json
import math
import os
import signal
import sys
import time
from typing import Any, Callable, Iterator, Sequence

import numpy as np

from ..campaign.dispersion import DispersionSpec
from ..campaign.flights import (
    campaign_estimator, CampaignCase, EndTolerances, ESTIMATING_MODES, fly_sample,
    MASS_ERRORS, mass_estimate_errors, MODES, REPLANNING_MODES, SampleResult,
)
from ..control.halt_guard import GuardSettings
from ..dynamics.safety import PhysicalLimits
from ..dynamics.scaling import Scaling
from ..interface.param_files import (merged_sections, node_values, parameter_files,
                                     parameter_value)
from ..planning.planner import Planner
from ..planning.settings import problem_and_settings
from ..schemas.guard import GUARD_SPECS
from ..schemas.planner import load_planner_values

# Tasks in flight per worker: enough to keep it busy, few enough that memory stays
# bounded whatever the campaign's size.
_IN_FLIGHT_PER_WORKER = 4
# Samples per task of the modes without replanning (about a second each).
SAMPLES_PER_TASK = 4
_CHEAP_MODES = tuple(m for m in MODES if m not in REPLANNING_MODES)
# Samples per mode whose spin rates are kept for the figure.
_HISTORIES = 200
_HISTORY_POINTS = 200
_PERCENTILES = (50, 95, 99)
_ERRORS = ('spin_rate_error', 'length_error', 'angle_error_deg')


class RowWriter:
    """Appends result rows to CSV and Parquet as they arrive (Parquet in row groups)."""

    def __init__(self, directory: str, group: int = 256) -> None:
        self.csv_path = os.path.join(directory, 'rows.csv')
        self.parquet_path = os.path.join(directory, 'rows.parquet')
        self._csv_file = open(self.csv_path, 'w', newline='', encoding='utf-8')
        self._csv: csv.DictWriter | None = None
        self._parquet = None
        self._pending: list[dict[str, Any]] = []
        self._group = group
        self.rows = 0

    def write(self, row: dict[str, Any]) -> None:
        """Append one row: the first row's columns, in its order (any order of keys)."""
        if self._csv is None:
            self._csv = csv.DictWriter(self._csv_file, fieldnames=list(row))
            self._csv.writeheader()
        fields = self._csv.fieldnames
        if row.keys() != set(fields):
            raise ValueError(f'a row with columns {sorted(row)} does not fit the columns '
                             f'{sorted(fields)} of the first')
        # A halted flight's row lists its keys in another order; Parquet row groups
        # must all have the first one's.
        row = {k: row[k] for k in fields}
        self._csv.writerow(row)
        self._csv_file.flush()
        self._pending.append(row)
        self.rows += 1
        if len(self._pending) >= self._group:
            self._flush_parquet()

    def _flush_parquet(self) -> None:
        import pyarrow as pa
        import pyarrow.parquet as pq
        if not self._pending:
            return
        table = pa.Table.from_pylist(self._pending)
        if self._parquet is None:
            self._parquet = pq.ParquetWriter(self.parquet_path, table.schema)
        self._parquet.write_table(table.cast(self._parquet.schema))
        self._pending = []

    def close(self) -> None:
        """Write what is pending and close both files."""
        self._flush_parquet()
        if self._parquet is not None:
            self._parquet.close()
        self._csv_file.close()


@dataclass(frozen=True)
class CampaignOptions:
    """What a campaign's ``name:=value`` choose besides the dispersions and the plan.

    Attributes
    ----------
    estimator : bool
        Fly the modes of ``ESTIMATING_MODES`` with the world estimator.
    guard : bool
        Fly the feedback modes with the halt guard (the simulator's limits, the
        configured controller's settings: :func:`configured_guard`).
    declare_lag : bool
        Design the feedback modes' gains for the nominal ``tension_lag_s``.
    """

    estimator: bool = False
    guard: bool = False
    declare_lag: bool = False


_OPTION_NAMES = {f.name for f in fields(CampaignOptions)}
_BOOLEANS = {'true': True, 'false': False}


def _controller_values(config: str) -> dict[str, Any]:
    """Return what the parameter files of a run with ``config`` give its controller.

    The ``formation.yaml`` beside it, then the file itself.
    """
    return node_values(merged_sections(parameter_files(config)), 'tension_controller')


def configured_options(config: str) -> CampaignOptions:
    """Return the options the controller of a run with ``config`` flies with.

    The ``estimator.enabled`` and ``guard.enabled`` of its parameter files (the
    ``formation.yaml`` beside it, then the file): a campaign flies the law as the nodes
    would, unless its ``name:=value`` say otherwise.
    """
    values = _controller_values(config)
    return CampaignOptions(estimator=bool(values.get('estimator.enabled', False)),
                           guard=bool(values.get('guard.enabled', False)))


# The guard's settings a campaign's name:=value may give (guard.enabled is its option guard).
_GUARD_SPECS = {spec.name: spec for spec in GUARD_SPECS if spec.name != 'guard.enabled'}


def configured_guard(config: str, closed: bool,
                     overrides: Sequence[str] = ()) -> GuardSettings:
    """Return the guard the controller of a run with ``config`` flies with.

    Its ``guard.*`` settings from the parameter files (the schema's defaults where they
    say nothing), then from ``overrides`` (``guard.margin:=4.0``), on the simulator's
    limits: a sample halts where a simulator would.

    Raises
    ------
    ValueError
        For a guard setting out of its range.
    """
    values = {name: spec.default for name, spec in _GUARD_SPECS.items()}
    given = _controller_values(config)
    values.update({k: v for k, v in given.items() if k in values})
    for rule in overrides:
        name, sep, text = rule.partition(':=')
        if sep and name in _GUARD_SPECS:
            value = parameter_value(text)
            reason = _GUARD_SPECS[name].validate(value)
            if reason:
                raise ValueError(f'{name}: {reason}')
            values[name] = value
    return GuardSettings(PhysicalLimits(closed=closed), values['guard.horizon_periods'],
                         values['guard.margin'], values['guard.watch'])


def campaign_options(overrides: Sequence[str],
                     defaults: CampaignOptions = CampaignOptions()) -> CampaignOptions:
    """Return the campaign's own options among ``name:=value`` overrides.

    ``defaults``: those of the options not given (:func:`configured_options`).

    Raises
    ------
    ValueError
        For an option whose value is not true or false.
    """
    values: dict[str, bool] = asdict(defaults)
    for rule in overrides:
        name, sep, text = rule.partition(':=')
        if sep and name in _OPTION_NAMES:
            if text.strip().lower() not in _BOOLEANS:
                raise ValueError(f'{name}: {text!r} is not true or false')
            values[name] = _BOOLEANS[text.strip().lower()]
    return CampaignOptions(**values)


def split_overrides(overrides: Sequence[str]) -> tuple[DispersionSpec, list[str]]:
    """Return the dispersion spec of ``name:=value`` overrides and the planner's others.

    The campaign's own options (:func:`campaign_options`) and the guard's settings
    (:func:`configured_guard`) are neither.

    Raises
    ------
    ValueError
        For an override that is not ``name:=value`` or a bad dispersion value.
    """
    names = {f.name for f in fields(DispersionSpec)}
    dispersion: dict[str, float] = {}
    planner: list[str] = []
    for rule in overrides:
        name, sep, text = rule.partition(':=')
        if not sep or not name:
            raise ValueError(f'override {rule!r} is not name:=value')
        if name in _OPTION_NAMES or name in _GUARD_SPECS:
            continue
        if name in names:
            try:
                dispersion[name] = float(text)
            except ValueError as exc:
                raise ValueError(f'{name}: {text!r} is not a number') from exc
        else:
            planner.append(rule)
    return DispersionSpec.from_values(dispersion), planner


# Replanning of lqr_replan, as the nodes would be set for it: period, least horizon and
# bumpless-transfer time, s.
REPLANNING_S = (285.0, 450.0, 60.0)


def make_case(config: str, overrides: Sequence[str], seed: int,
              replanning_s: tuple[float, float, float] = REPLANNING_S,
              progress: Callable[[str], None] = print) -> CampaignCase:
    """Plan a maneuver file once and return the campaign's shared case.

    Raises
    ------
    RuntimeError
        If no validated plan was found.
    """
    spec, planner_overrides = split_overrides(overrides)
    options = campaign_options(overrides, configured_options(config))
    values = load_planner_values(config, planner_overrides)
    problem, settings = problem_and_settings(values)
    scaling = Scaling.from_parameters(values)
    planner = Planner(settings)
    try:
        plan = planner.plan(problem, progress)
    finally:
        planner.close()
    if not plan.ok:
        raise RuntimeError(f'no validated plan: {plan.status}: {plan.message}')
    period, horizon, blend = (float(scaling.to_tau(v)) for v in replanning_s)
    estimator = campaign_estimator(spec, scaling) if options.estimator else None
    guard = configured_guard(config, problem.closed, overrides) if options.guard else None
    return CampaignCase(plan, settings, scaling, spec, int(seed), period, horizon, blend,
                        EndTolerances(), estimator, guard, options.declare_lag)


def _client(scheduler: str | None, workers: int | None):
    from dask.distributed import Client, LocalCluster
    if scheduler:
        return Client(scheduler), None
    cluster = LocalCluster(n_workers=workers or os.cpu_count() or 1, threads_per_worker=1,
                           processes=True, dashboard_address=None)
    return Client(cluster), cluster


def fly_batch(case: CampaignCase, mode: str, indices: Sequence[int]) -> list[SampleResult]:
    """Fly the samples ``indices`` of one mode (one Dask task): their results, in order."""
    return [fly_sample(case, index, mode, _HISTORY_POINTS if index < _HISTORIES else 0)
            for index in indices]


def campaign_jobs(samples: int, modes: Sequence[str]) -> list[tuple[str, tuple[int, ...]]]:
    """Return the tasks of a campaign: (mode, sample indices), in the order they are sent.

    Sample by sample, every mode of each, so that the progress rate and the time to go stay
    honest: the modes cost very differently (a replanned flight costs tens of plain ones).
    The cheap modes go ``SAMPLES_PER_TASK`` samples to a task, so that a task lasts long enough for
    the scheduler's and the client's work on it not to eat into the workers' cores.
    """
    jobs = []
    for start in range(0, samples, SAMPLES_PER_TASK):
        block = range(start, min(start + SAMPLES_PER_TASK, samples))
        for mode in modes:
            if mode in _CHEAP_MODES:
                jobs.append((mode, tuple(block)))
            else:
                jobs += [(mode, (index,)) for index in block]
    return jobs


def flown_samples(client, case: CampaignCase, samples: int, modes: Sequence[str],
                  retries: int = 3) -> Iterator[SampleResult]:
    """Yield every sample of every mode as it is flown, with a bounded number in flight."""
    from dask.distributed import as_completed
    # hash=False: a key of its own, not shared with an earlier scatter being released.
    shared = client.scatter(case, broadcast=True, hash=False)
    jobs = iter(campaign_jobs(samples, modes))
    window = max(1, _IN_FLIGHT_PER_WORKER * max(1, len(client.scheduler_info()['workers'])))

    def submit(mode: str, indices: tuple[int, ...]):
        # pure=False: a key of its own for every submission, so that flying the same
        # samples again on one client (a benchmark's warm-up) never waits on an old key.
        return client.submit(fly_batch, shared, mode, indices, retries=retries, pure=False)

    running = as_completed()
    for _ in range(window):
        job = next(jobs, None)
        if job is None:
            break
        running.add(submit(*job))
    for future in running:
        results = future.result()
        future.release()
        job = next(jobs, None)
        if job is not None:
            running.add(submit(*job))
        yield from results


def _percentiles(values: list[float]) -> dict[str, float | None]:
    finite = np.asarray([v for v in values if math.isfinite(v)])
    return {f'p{p}': (float(np.percentile(finite, p)) if finite.size else None)
            for p in _PERCENTILES}


def summarise(case: CampaignCase, errors: dict[str, dict[str, list[float]]],
              statuses: dict[str, dict[str, int]], elapsed_s: float,
              estimates: dict[str, dict[str, list[float]]] | None = None) -> dict[str, Any]:
    """Return the campaign summary: per mode the success rate and the error percentiles.

    With the estimator, each mode that flew it also gets the percentiles of its mass
    estimates' errors (``estimates``: per mode, :func:`mass_estimate_errors` pooled).
    """
    modes = {}
    for mode, counts in statuses.items():
        total = sum(counts.values())
        modes[mode] = {'samples': total, 'statuses': counts,
                       'success_rate': counts.get('met', 0) / total if total else None,
                       'end_errors': {k: _percentiles(errors[mode][k]) for k in _ERRORS}}
        if case.estimator is not None and mode in ESTIMATING_MODES and estimates:
            modes[mode]['estimate_errors'] = {
                k: _percentiles(v) for k, v in estimates[mode].items()}
    out = {'maneuver': case.plan.problem.name, 'seed': case.seed,
           'dispersion': case.spec.as_dict(), 'tolerances': asdict(case.tolerances),
           'tolerance_units': {'spin_rate_fraction': 'of the target spin rate',
                               'length': 'L', 'angle_deg': 'deg (theta_1 - theta_2)'},
           'evaluated_at': "the plan's end, on the true state", 'plan_cost':
           case.plan.solution.cost, 'plan_tau_f': case.plan.solution.tau_f,
           'modes': modes, 'wall_time_s': elapsed_s}
    if case.estimator is not None:
        out['estimator'] = asdict(case.estimator)
    return out


@dataclass(frozen=True)
class DdsCheck:
    """What ``--dds`` needs to fly samples through the nodes.

    Attributes
    ----------
    samples : int
        Samples per mode to fly again (the first ones).
    config : str
        The maneuver file.
    planner_overrides : tuple of str
        The campaign's planner ``name:=value``.
    """

    samples: int
    config: str
    planner_overrides: tuple[str, ...] = ()


def run_campaign(case: CampaignCase, samples: int, modes: Sequence[str], out: str,
                 scheduler: str | None = None, workers: int | None = None,
                 progress: Callable[[str], None] = print,
                 dds: DdsCheck | None = None) -> dict[str, Any]:
    """Fly a campaign and write its rows, summary, figures and report into ``out``."""
    os.makedirs(out, exist_ok=True)
    client, cluster = _client(scheduler, workers)
    writer = RowWriter(out)
    errors = {m: {k: [] for k in _ERRORS} for m in modes}
    estimates = {m: {k: [] for k in MASS_ERRORS} for m in modes}
    statuses: dict[str, dict[str, int]] = {m: {} for m in modes}
    histories: dict[str, list[np.ndarray]] = {m: [] for m in modes}
    checked = min(dds.samples, samples) if dds is not None else 0
    kept: dict[tuple[str, int], dict[str, Any]] = {}
    total = samples * len(modes)
    t0 = last = time.monotonic()
    interrupted = False
    try:
        progress(f'[campaign] {total} flights ({samples} samples x {len(modes)} modes) on '
                 f'{len(client.scheduler_info()["workers"])} workers')
        for done, result in enumerate(flown_samples(client, case, samples, modes), 1):
            row = result.row
            writer.write(row)
            mode = row['mode']
            statuses[mode][row['status']] = statuses[mode].get(row['status'], 0) + 1
            for key in _ERRORS:
                errors[mode][key].append(float(row[key]))
            if case.estimator is not None:
                for key, values in mass_estimate_errors(row).items():
                    estimates[mode][key] += values
            if result.spins is not None:
                histories[mode].append(result.spins)
            if row['sample'] < checked:
                kept[(mode, row['sample'])] = row
            now = time.monotonic()
            if now - last >= 1.0 or done == total:
                last = now
                rate = done / (now - t0)
                eta = (total - done) / rate if rate > 0 else math.inf
                progress(f'[campaign] {done}/{total} flights ({100 * done / total:.0f} %), '
                         f'{rate:.2f} flights/s, about {eta:.0f} s to go')
    except KeyboardInterrupt:
        # Ctrl-C: what was flown is summed up as an incomplete campaign, nothing is lost.
        interrupted = True
        progress('[campaign] interrupted: summing up the flights done')
    finally:
        writer.close()
        client.close()
        if cluster is not None:
            cluster.close()
    summary = summarise(case, errors, statuses, time.monotonic() - t0, estimates)
    summary['complete'] = not interrupted
    if checked and not interrupted:
        from .campaign_dds import dds_check
        summary['dds'] = dds_check(case, dds.config, dds.planner_overrides, kept, checked,
                                   modes, out, REPLANNING_S, progress)
    with open(os.path.join(out, 'summary.json'), 'w', encoding='utf-8') as f:
        json.dump(summary, f, indent=2)
    from ..report.campaign_figures import campaign_figures, campaign_report
    campaign_figures(case, errors, histories, out)
    with open(os.path.join(out, 'report.md'), 'w', encoding='utf-8') as f:
        f.write(campaign_report(summary))
    return summary


def _interrupt(_signum, _frame) -> None:
    raise KeyboardInterrupt


def main(argv: list[str] | None = None) -> int:
    """Run the command line; return the exit status."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('config')
    parser.add_argument('--samples', type=int, required=True)
    parser.add_argument('--seed', type=int, default=1)
    parser.add_argument('--modes', default='none,lqr,lqr_replan')
    parser.add_argument('--scheduler', default=None, help='address of a Dask scheduler')
    parser.add_argument('--workers', type=int, default=None,
                        help='workers of the embedded cluster (default: one per core)')
    parser.add_argument('--dds', type=int, default=0, metavar='K',
                        help='also fly the first K samples of each mode through the nodes')
    parser.add_argument('--name', default=None)
    parser.add_argument('--out', default=None)
    parser.add_argument('overrides', nargs='*', help='name:=value')
    args = parser.parse_intermixed_args(argv)
    modes = [m for m in args.modes.split(',') if m]
    bad = [m for m in modes if m not in MODES]
    if bad or not modes:
        print(f'campaign: --modes: {",".join(bad) or "(none)"} not in {",".join(MODES)}',
              file=sys.stderr)
        return 2
    if args.samples < 1:
        print(f'campaign: --samples must be at least 1, got {args.samples}', file=sys.stderr)
        return 2
    if not 0 <= args.dds <= args.samples:
        print(f'campaign: --dds must lie in [0, --samples], got {args.dds}', file=sys.stderr)
        return 2
    try:  # refuse bad arguments before planning
        campaign_options(args.overrides)
        load_planner_values(args.config, split_overrides(args.overrides)[1])
    except ValueError as exc:  # ConfigurationError is a ValueError too
        print(f'campaign: {exc}', file=sys.stderr)
        return 2
    name = args.name or os.path.splitext(os.path.basename(args.config))[0]
    out = args.out or os.path.join('results', 'campaign', name)
    try:
        case = make_case(args.config, args.overrides, args.seed)
    except RuntimeError as exc:
        print(f'campaign: {exc}', file=sys.stderr)
        return 1
    dds = DdsCheck(args.dds, args.config, tuple(split_overrides(args.overrides)[1])) \
        if args.dds else None
    # SIGTERM (a batch system, kill) ends a campaign as Ctrl-C does: what was flown is
    # summed up. A background job of a non-interactive shell ignores SIGINT.
    signal.signal(signal.SIGTERM, _interrupt)
    summary = run_campaign(case, args.samples, modes, out, args.scheduler, args.workers,
                           dds=dds)
    for mode, entry in summary['modes'].items():
        rate = entry['success_rate']
        print(f"[campaign] {mode}: {'-' if rate is None else f'{rate:.1%}'} of "
              f"{entry['samples']} met the end conditions")
    if 'dds' in summary:
        print('[campaign] --dds: the offline and the DDS flights '
              + ('agree' if summary['dds']['all_agree'] else 'DO NOT all agree'))
    print(f'[campaign] wrote {out}/report.md')
    if not summary['complete']:
        return 130
    return 0 if summary.get('dds', {}).get('all_agree', True) else 1


if __name__ == '__main__':
    raise SystemExit(main())
