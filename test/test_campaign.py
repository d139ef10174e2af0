"""Dispersion campaigns: seeded draws, the sample flight, and Dask runs that agree."""

from __future__ import annotations

import csv
from dataclasses import replace
import json
import math
import os
import signal
import subprocess
import time

import numpy as np
import pytest
from tether_formation.campaign.dispersion import DispersionSpec, draw_sample
from tether_formation.campaign.flights import (
    CampaignCase, end_errors, ESTIMATE_COLUMNS, fly_sample, MASS_ERRORS,
    mass_estimate_errors, simulator_settings,
)
from tether_formation.control.halt_guard import GuardSettings
from tether_formation.dynamics.safety import PhysicalLimits
from tether_formation.estimation.world_estimator import EstimatorSettings
from tether_formation.report.campaign_figures import campaign_report
from tether_formation.tools.campaign_cli import (
    campaign_jobs, campaign_options, CampaignOptions, configured_guard, configured_options,
    flown_samples,
    make_case, RowWriter, run_campaign, SAMPLES_PER_TASK, split_overrides, summarise,
)
from tether_formation.tools.campaign_dds import compare, node_overrides
from tether_formation.world.truth_model import MeasurementNoise

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
DEPLOY = os.path.join(ROOT, 'config', 'deploy.yaml')
SPEC = DispersionSpec(mass_sigma=0.02, tension_scale_sigma=0.02, tension_noise=0.01)
# A quick plan of the deployment: the campaign machinery, not the plan, is under test;
# the law without the configuration's estimator and guard unless a test turns them on.
QUICK = ['n_intervals:=40', 'search.starts:=3', 'estimator:=false', 'guard:=false']


@pytest.fixture(scope='module')
def case() -> CampaignCase:
    base = make_case(DEPLOY, QUICK, seed=5, progress=lambda _: None)
    return replace(base, spec=SPEC)


def test_dispersion_names_are_checked_and_routed():
    spec, planner = split_overrides(['mass_sigma:=0.02', 'spin_rate:=5.0',
                                     'tension_noise:=0.01'])
    assert spec == DispersionSpec(mass_sigma=0.02, tension_noise=0.01)
    assert planner == ['spin_rate:=5.0']
    with pytest.raises(ValueError, match='mass_sigma: expected a finite value >= 0'):
        DispersionSpec(mass_sigma=-0.1)
    with pytest.raises(ValueError, match='unknown dispersion mass_sgima; known: '):
        DispersionSpec.from_values({'mass_sgima': 0.1})
    with pytest.raises(ValueError, match='would draw masses near zero'):
        DispersionSpec(mass_sigma=0.3)


def test_a_sample_is_drawn_from_its_seed_and_index_alone():
    first = [draw_sample(SPEC, (100.0, 100.0, 100.0), 5, i) for i in range(50)]
    backwards = [draw_sample(SPEC, (100.0, 100.0, 100.0), 5, i) for i in reversed(range(50))]
    assert first == backwards[::-1]
    assert draw_sample(SPEC, (100.0,) * 3, 6, 0) != first[0]
    # Turning another dispersion on leaves the mass draws as they were.
    more = replace(SPEC, tension_bias_sigma_n=0.5)
    assert [d.masses_kg for d in first] == [
        draw_sample(more, (100.0,) * 3, 5, i).masses_kg for i in range(50)]


def test_masses_are_drawn_with_the_stated_spread():
    masses = np.array([draw_sample(SPEC, (100.0, 200.0, 50.0), 1, i).masses_kg
                       for i in range(4000)])
    np.testing.assert_allclose(masses.mean(axis=0), [100.0, 200.0, 50.0], rtol=0.002)
    # The standard deviation of each within 5 % (its standard error is 1.1 % here).
    np.testing.assert_allclose(masses.std(axis=0, ddof=1) / [100.0, 200.0, 50.0], 0.02,
                               rtol=0.05)


def test_a_sample_without_dispersion_is_the_planners_validation_flight(case):
    """The same law, world and grid as the planner's validation: the same end state."""
    nominal = replace(case, spec=DispersionSpec())
    row = fly_sample(nominal, 0, 'lqr').row
    expected = end_errors(nominal, case.plan.validation.states[:, -1])
    assert row['status'] == 'met'
    for key, value in expected.items():
        assert row[key] == value, key
    assert row['max_deviation_from_plan'] == pytest.approx(
        case.plan.validation.max_state_error, rel=1e-12)


def _rows(results) -> list[dict]:
    # NaN (the errors of a failed flight) is not equal to itself: compare it as None.
    rows = [{k: (None if isinstance(v, float) and math.isnan(v) else v)
             for k, v in r.row.items() if k != 'wall_time_s'} for r in results]
    return sorted(rows, key=lambda r: (r['mode'], r['sample']))


def test_tasks_cover_every_sample_of_every_mode_once_sample_by_sample():
    jobs = campaign_jobs(10, ('none', 'lqr', 'lqr_replan'))
    flown = [(mode, i) for mode, indices in jobs for i in indices]
    assert sorted(flown) == sorted((m, i) for m in ('none', 'lqr', 'lqr_replan')
                                   for i in range(10))
    # Replanned flights one per task, the cheap ones SAMPLES_PER_TASK at a time.
    assert {len(ix) for m, ix in jobs if m == 'lqr_replan'} == {1}
    assert max(len(ix) for m, ix in jobs if m != 'lqr_replan') == SAMPLES_PER_TASK
    # No task waits for samples far ahead of those in flight.
    assert all(max(ix) - min(ix) < SAMPLES_PER_TASK for _, ix in jobs)
    firsts = [min(ix) for _, ix in jobs]
    assert firsts == sorted(firsts)


@pytest.mark.integration
def test_the_rows_do_not_depend_on_the_workers_nor_on_a_worker_lost_midway(case):
    from dask.distributed import Client, LocalCluster
    samples, modes = 2 * SAMPLES_PER_TASK, ('none', 'lqr')  # four tasks
    with LocalCluster(n_workers=1, threads_per_worker=1, dashboard_address=None) as one, \
            Client(one) as client:
        alone = _rows(flown_samples(client, case, samples, modes))
    with LocalCluster(n_workers=2, threads_per_worker=1, dashboard_address=None) as two, \
            Client(two) as client:
        pids = client.run(os.getpid)
        results = []
        for result in flown_samples(client, case, samples, modes):
            results.append(result)
            if len(results) == 1:
                # Kill one worker while the other samples are in flight; its nanny starts
                # a new one and the scheduler runs its samples again.
                os.kill(next(iter(pids.values())), signal.SIGKILL)
        disturbed = _rows(results)
        assert set(client.run(os.getpid).values()) != set(pids.values()), 'no worker died'
    assert len(alone) == samples * len(modes)
    assert disturbed == alone


@pytest.mark.integration
def test_campaign_writes_rows_summary_figures_and_report(case, tmp_path):
    out = str(tmp_path / 'campaign')
    summary = run_campaign(case, 3, ('none', 'lqr'), out, workers=1,
                           progress=lambda _: None)
    with open(os.path.join(out, 'rows.csv'), encoding='utf-8') as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == 6
    import pyarrow.parquet as pq
    table = pq.read_table(os.path.join(out, 'rows.parquet'))
    assert table.num_rows == 6 and 'mass_1_kg' in table.column_names
    with open(os.path.join(out, 'summary.json'), encoding='utf-8') as f:
        assert json.load(f) == json.loads(json.dumps(summary))
    tol = case.tolerances
    for mode in ('none', 'lqr'):
        mine = [r for r in rows if r['mode'] == mode]
        met = [r for r in mine if r['status'] == 'met']
        # The status agrees with the errors and the stated tolerances.
        for r in mine:
            if r['status'] == 'failed':
                continue
            ok = (float(r['spin_rate_error']) <= tol.spin_rate_fraction
                  and float(r['length_error']) <= tol.length
                  and float(r['angle_error_deg']) <= tol.angle_deg)
            assert ok == (r['status'] == 'met'), r
        assert summary['modes'][mode]['success_rate'] == len(met) / 3
        finite = [float(r['length_error']) for r in mine
                  if math.isfinite(float(r['length_error']))]
        if finite:
            assert summary['modes'][mode]['end_errors']['length_error']['p50'] == \
                pytest.approx(float(np.percentile(finite, 50)), rel=1e-12)
    for name in ('end_error_cdf.png', 'spin_rates.png', 'report.md'):
        assert os.path.getsize(os.path.join(out, name)) > 0
    with open(os.path.join(out, 'report.md'), encoding='utf-8') as f:
        assert '| lqr | 3 |' in f.read()


def test_tension_lags_are_drawn_per_tether_around_their_nominal_time_constant(case):
    lagged = replace(SPEC, tension_lag_s=20.0, tension_lag_sigma=0.1)
    draws = [draw_sample(lagged, (100.0,) * 3, 3, i) for i in range(2000)]
    lags = np.array([d.tension_lag_s for d in draws])
    # Sample moments of 6000 draws: the mean within 4 standard errors, the spread to 5 %.
    assert abs(lags.mean() - 20.0) < 4.0 * 2.0 / math.sqrt(lags.size)
    assert abs(lags.std() / 2.0 - 1.0) < 0.05
    # Drawn after everything else: a campaign's other draws do not move with its lags.
    plain = [draw_sample(SPEC, (100.0,) * 3, 3, i) for i in range(2000)]
    assert [replace(d, tension_lag_s=(0.0,) * 3) for d in draws] == plain
    with pytest.raises(ValueError, match='tension lag on an eccentric orbit'):
        DispersionSpec(tension_lag_s=1.0, eccentricity=0.01)
    with pytest.raises(ValueError, match='tension_lag_sigma: disperses tension_lag_s'):
        DispersionSpec(tension_lag_sigma=0.1)
    # The sample's world lags: a time constant far below the 1 s control period changes
    # the flight by little, one of 20 s by much more.
    rows = {lag: fly_sample(replace(case, spec=replace(SPEC, tension_lag_s=lag)), 0, 'lqr').row
            for lag in (0.0, 0.01, 20.0)}
    assert rows[20.0]['tension_lag_2_s'] == 20.0 and rows[0.0]['tension_lag_2_s'] == 0.0
    small, large = (max(abs(rows[lag][f'end_{n}'] - rows[0.0][f'end_{n}'])
                        for n in ('theta_1', 'Lambda_1', 'dtheta_1', 'dLambda_1'))
                    for lag in (0.01, 20.0))
    assert 0.0 < small < 1e-3 * large, (small, large)


ELASTIC = replace(SPEC, stiffness_n=1e5, stiffness_sigma=0.1, tether_mass_sigma=0.1,
                  out_of_plane_sigma_m=10.0)


def test_the_elastic_worlds_draws_come_last_and_reach_the_sample_and_the_nodes(case):
    draws = [draw_sample(ELASTIC, (100.0,) * 3, 3, i) for i in range(2000)]
    stiffness = np.array([d.stiffness_n for d in draws])
    lift = np.array([d.out_of_plane_m for d in draws])
    # Sample moments of 6000 draws: the means within 4 standard errors, spreads to 5 %.
    assert abs(stiffness.mean() - 1e5) < 4.0 * 1e4 / math.sqrt(stiffness.size)
    assert abs(stiffness.std() / 1e4 - 1.0) < 0.05
    assert abs(lift.mean()) < 4.0 * 10.0 / math.sqrt(lift.size)
    assert abs(lift.std() / 10.0 - 1.0) < 0.05
    # Drawn after everything else: the other draws do not move with them.
    plain = [draw_sample(SPEC, (100.0,) * 3, 3, i) for i in range(2000)]
    assert [replace(d, stiffness_n=(0.0,) * 3, tether_mass_kg=(0.0,) * 3,
                    out_of_plane_m=(0.0,) * 3) for d in draws] == plain
    assert 'stiffness_1_n' not in plain[0].columns()
    assert draws[0].columns()['stiffness_2_n'] == draws[0].stiffness_n[1]
    with pytest.raises(ValueError, match='stiffness_sigma: disperses the elastic world'):
        DispersionSpec(stiffness_sigma=0.1)
    with pytest.raises(ValueError, match='stiffness_n: the elastic world has its winches'):
        DispersionSpec(stiffness_n=1e5, tension_lag_s=5.0)
    # The sample's world and the nodes' parameters are those of its draw.
    world = simulator_settings(replace(case, spec=ELASTIC), draw_sample(
        ELASTIC, case.plan.problem.masses, case.seed, 4))
    elastic = world.truth.elastic
    drawn = draw_sample(ELASTIC, case.plan.problem.masses, case.seed, 4)
    assert elastic.stiffness_n == drawn.stiffness_n
    assert elastic.out_of_plane_m == drawn.out_of_plane_m
    overrides = node_overrides(replace(case, spec=ELASTIC), 4, 'lqr', 0.0, 0.0, 0.0)
    assert 'simulator:truth.elastic.enabled:=true' in overrides
    assert f'simulator:truth.elastic.stiffness_n:=[{drawn.stiffness_n[0]!r},' \
        f'{drawn.stiffness_n[1]!r},{drawn.stiffness_n[2]!r}]' in overrides


@pytest.mark.integration
def test_a_sample_of_the_elastic_world_flies_it_to_the_end_conditions(case):
    # The deployment's plan and law carry into the elastic world (doc/results/
    # elastic_world.md): a dispersed sample of it meets the end conditions.
    row = fly_sample(replace(case, spec=ELASTIC), 0, 'lqr').row
    assert row['status'] == 'met', row['reason']
    assert row['stiffness_1_n'] == draw_sample(ELASTIC, case.plan.problem.masses, case.seed,
                                               0).stiffness_n[0]


def test_eq22_alone_holds_the_lengths_up_to_the_lag_routh_hurwitz_allows(case):
    # Eq. 22 makes each length error e obey e'' + k2 e' + k1 e = 0. Behind a lag tau the
    # loop is tau s^3 + s^2 + k2 s + k1, stable (Routh-Hurwitz) for tau < k2 / k1:
    # 0.1 orbits / 2 pi, 90 s at 500 km.
    limit_s = case.settings.k2 / case.settings.k1 / case.scaling.to_tau(1.0)
    statuses = {
        factor: fly_sample(replace(case, spec=DispersionSpec(tension_lag_s=factor * limit_s)),
                           0, 'none').row['status']
        for factor in (0.6, 1.5)}
    assert statuses[0.6] != 'failed' and statuses[1.5] == 'failed', (limit_s, statuses)


def test_an_eccentric_orbit_is_a_fixed_parameter_of_the_campaigns_world(case):
    spec, planner = split_overrides(['eccentricity:=0.01', 'spin_rate:=5.0',
                                     'start_true_anomaly_deg:=90'])
    assert spec == DispersionSpec(eccentricity=0.01, start_true_anomaly_deg=90.0)
    assert planner == ['spin_rate:=5.0']
    with pytest.raises(ValueError, match='eccentricity: 1.0 is not an ellipse'):
        DispersionSpec(eccentricity=1.0)
    # The plan assumes a circular orbit. On the ellipse the orbital frame turns at
    # 1 + 2 e cos(nu) + O(e^2): a spin held inertially reads up to 2 e rev/orbit off, a
    # fraction e of the 2 rev/orbit target (measured 1.16 e, a miss of the 1 % criterion).
    circular = fly_sample(replace(case, spec=DispersionSpec()), 0, 'lqr').row
    eccentric = fly_sample(replace(case, spec=spec), 0, 'lqr').row
    assert circular['spin_rate_error'] < 1e-3
    assert 0.3 * 0.01 < eccentric['spin_rate_error'] < 2.0 * 0.01
    assert eccentric['max_deviation_from_plan'] > 5.0 * circular['max_deviation_from_plan']


@pytest.mark.integration
def test_an_interrupted_campaign_sums_up_what_it_flew(tmp_path):
    """Ctrl-C mid-campaign: exit 130, and the rows and summary of the flights done."""
    out = tmp_path / 'interrupted'
    process = subprocess.Popen(
        [os.path.join(ROOT, 'scripts', 'campaign.sh'), DEPLOY, '--samples', '500', '--modes',
         'lqr', '--workers', '1', '--out', str(out), *QUICK, 'mass_sigma:=0.02'],
        stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, start_new_session=True)
    rows = out / 'rows.csv'
    deadline = time.monotonic() + 300.0
    while time.monotonic() < deadline and process.poll() is None:
        if rows.exists() and len(rows.read_text().splitlines()) >= 4:  # header and 3 rows
            break
        time.sleep(0.2)
    os.killpg(process.pid, signal.SIGTERM)  # what a batch system sends to stop a job
    output = process.communicate(timeout=120)[0]
    assert process.returncode == 130, output[-3000:]
    summary = json.loads((out / 'summary.json').read_text())
    flown = len(rows.read_text().splitlines()) - 1
    assert summary['complete'] is False
    assert 3 <= summary['modes']['lqr']['samples'] == flown < 500
    assert 'Interrupted' in (out / 'report.md').read_text()


def test_rows_in_another_key_order_land_in_their_columns(tmp_path):
    # A halted flight's row names status and reason before the errors; the writer must
    # put every value under its own column in both files, across Parquet row groups.
    import pyarrow.parquet as pq
    writer = RowWriter(str(tmp_path), group=2)
    rows = [{'sample': 0, 'status': 'ok', 'length_error': 1e-3},
            {'sample': 1, 'length_error': 2e-3, 'status': 'ok'},
            {'status': 'halted', 'sample': 2, 'length_error': math.nan}]
    for row in rows:
        writer.write(row)
    with pytest.raises(ValueError, match='does not fit'):
        writer.write({'sample': 3, 'status': 'ok'})
    writer.close()
    table = pq.read_table(writer.parquet_path).to_pylist()
    with open(writer.csv_path, newline='', encoding='utf-8') as f:
        read = list(csv.DictReader(f))
    assert [r['status'] for r in table] == ['ok', 'ok', 'halted']
    assert [r['sample'] for r in table] == [0, 1, 2]
    assert [r['length_error'] for r in table][:2] == [1e-3, 2e-3]
    assert [r['status'] for r in read] == ['ok', 'ok', 'halted']
    assert list(read[0]) == ['sample', 'status', 'length_error'] and writer.rows == 3


# The estimator's campaign: masses, scales and noise dispersed, the law told the noise.
ESTIMATED = ['estimator:=true', 'mass_sigma:=0.02', 'tension_scale_sigma:=0.02',
             'tension_noise:=0.01', 'angle_noise_deg:=0.005', 'length_noise_m:=0.5']


@pytest.fixture(scope='module')
def estimated_case() -> CampaignCase:
    return make_case(DEPLOY, QUICK + ESTIMATED, seed=5, progress=lambda _: None)


@pytest.fixture(scope='module')
def estimated_rows(estimated_case) -> dict[tuple[str, int], dict]:
    return {(mode, i): fly_sample(estimated_case, i, mode).row
            for mode in ('none', 'lqr') for i in (0, 1)}


def test_the_estimator_option_is_routed_apart_and_follows_the_campaigns_noise(
        case, estimated_case):
    assert campaign_options(ESTIMATED) == CampaignOptions(estimator=True)
    assert campaign_options(['estimator:=False']) == CampaignOptions(estimator=False)
    assert campaign_options(['mass_sigma:=0.02']) == CampaignOptions()
    # A campaign flies the law as the configuration's controller does, unless told.
    configured = configured_options(DEPLOY)
    assert configured == CampaignOptions(estimator=True, guard=True)
    assert campaign_options(['guard:=false'], configured) == CampaignOptions(estimator=True)
    with pytest.raises(ValueError, match="estimator: 'yes' is not true or false"):
        campaign_options(['estimator:=yes'])
    spec, planner = split_overrides(ESTIMATED + ['spin_rate:=5.0'])
    assert planner == ['spin_rate:=5.0'] and spec == estimated_case.spec
    settings = estimated_case.estimator
    # The noise the world has, in the nominal units the law flies in.
    noise = MeasurementNoise(math.radians(0.005), 0.0, 0.5, 0.0)
    assert settings.tension_noise == 0.01
    np.testing.assert_array_equal(settings.measurement_sigmas,
                                  noise.sigmas(estimated_case.scaling))
    assert settings.measurement_sigmas[2] == 0.5 / 10000.0  # m over the reference length
    assert settings.mass_sigma == EstimatorSettings().mass_sigma
    assert case.estimator is None  # made without the option


def test_the_guard_is_the_configured_controllers(tmp_path):
    """The guard.* of the parameter files, the schema's defaults elsewhere."""
    assert configured_guard(DEPLOY, True) == GuardSettings(PhysicalLimits(closed=True))
    with open(os.path.join(ROOT, 'config', 'formation.yaml')) as f:
        formation = f.read()
    guard_section = '    guard:\n      enabled: true\n'
    assert guard_section in formation
    (tmp_path / 'formation.yaml').write_text(formation.replace(
        guard_section, guard_section + '      margin: 4.0\n'))
    with open(DEPLOY) as f:
        (tmp_path / 'deploy.yaml').write_text(f.read())
    guard = configured_guard(str(tmp_path / 'deploy.yaml'), False)
    assert guard == GuardSettings(PhysicalLimits(closed=False), margin=4.0)
    # A campaign's own name:=value wins, and is neither a dispersion nor the planner's.
    rules = ['guard.margin:=2.5', 'guard.horizon_periods:=120', 'spin_rate:=5.0']
    assert configured_guard(DEPLOY, True, rules) == GuardSettings(
        PhysicalLimits(closed=True), horizon_steps=120, margin=2.5)
    assert split_overrides(rules)[1] == ['spin_rate:=5.0']
    with pytest.raises(ValueError, match='guard.margin'):
        configured_guard(DEPLOY, True, ['guard.margin:=0.5'])


def test_a_sample_flown_with_the_estimator_holds_estimates_of_its_drawn_world(
        estimated_case, estimated_rows):
    case = estimated_case
    nominal_total = case.scaling.total_mass
    for i in (0, 1):
        row = estimated_rows[('lqr', i)]
        assert row['status'] == 'met', row
        draw = draw_sample(case.spec, case.plan.problem.masses, case.seed, i)
        drawn = np.array(draw.masses_kg)
        estimated = np.array([row[f'est_mass_{k}_kg'] for k in (1, 2, 3)])
        assert np.all(np.abs(drawn - 100.0) > 0.3)  # far enough from the model's masses
        # The motion fixes the mass fractions; the estimator keeps the configured total
        # and reads the drawn one as a common tension scale.
        assert estimated.sum() == pytest.approx(nominal_total, rel=1e-12)
        at_drawn_total = estimated * drawn.sum() / nominal_total
        assert np.max(np.abs(at_drawn_total - drawn)) < 0.5, (at_drawn_total, drawn)
        scales = np.array([row[f'est_tension_scale_{k}'] for k in (1, 2, 3)])
        expected = (1.0 + np.array(draw.tension_scale)) * nominal_total / drawn.sum() - 1.0
        np.testing.assert_allclose(scales, expected, atol=0.01)
        assert all(math.isfinite(row[c]) and row[c] >= 0.0 for c in ESTIMATE_COLUMNS
                   if c.endswith('_std'))
        # The row's draw is the draw.
        assert [row[f'mass_{k}_kg'] for k in (1, 2, 3)] == drawn.tolist()
        np.testing.assert_allclose(mass_estimate_errors(row)['mass_error_at_drawn_total_kg'],
                                   np.abs(at_drawn_total - drawn), rtol=1e-12)


def _comparable(row: dict) -> dict:
    # NaN is not equal to itself: compare it as None; the wall time always differs.
    return {k: (None if isinstance(v, float) and math.isnan(v) else v)
            for k, v in row.items() if k != 'wall_time_s'}


def test_without_the_estimator_a_row_is_the_row_it_was(case, estimated_case, estimated_rows):
    """The paper's law stays itself in an estimator campaign; campaigns without it too."""
    plain = replace(estimated_case, estimator=None)
    for i in (0, 1):
        before = fly_sample(plain, i, 'none').row
        assert not any(k.startswith('est_') for k in before)
        with_option = estimated_rows[('none', i)]
        assert set(with_option) == set(before) | set(ESTIMATE_COLUMNS)
        assert all(math.isnan(with_option[c]) for c in ESTIMATE_COLUMNS)
        assert _comparable({k: with_option[k] for k in before}) == _comparable(before)
        # The feedback mode flies another law with the estimator, in the same world.
        lqr = fly_sample(plain, i, 'lqr').row
        estimated = estimated_rows[('lqr', i)]
        assert {k: lqr[k] for k in lqr if k.startswith(('mass_', 'tension_', 'initial_'))} \
            == {k: estimated[k] for k in lqr if k.startswith(('mass_', 'tension_', 'initial_'))}
        assert estimated['end_theta_1'] != lqr['end_theta_1']


def test_an_estimator_campaigns_rows_fit_one_table_and_its_summary_has_the_mass_errors(
        estimated_case, estimated_rows, tmp_path):
    import pyarrow.parquet as pq
    writer = RowWriter(str(tmp_path))
    rows = [estimated_rows[(mode, i)] for i in (0, 1) for mode in ('none', 'lqr')]
    for row in rows:
        writer.write(row)
    writer.close()
    table = pq.read_table(writer.parquet_path).to_pylist()
    assert [math.isnan(r['est_mass_1_kg']) for r in table] == [True, False, True, False]
    errors = {m: {k: [float(r[k]) for r in rows if r['mode'] == m]
                  for k in ('spin_rate_error', 'length_error', 'angle_error_deg')}
              for m in ('none', 'lqr')}
    statuses = {m: {'met': sum(r['mode'] == m for r in rows)} for m in ('none', 'lqr')}
    # The errors by hand, from the draws.
    lqr = [r for r in rows if r['mode'] == 'lqr']
    by_hand = np.concatenate([
        np.abs(np.array([r[f'est_mass_{k}_kg'] for k in (1, 2, 3)])
               - draw_sample(estimated_case.spec, estimated_case.plan.problem.masses, 5,
                             r['sample']).masses_kg) for r in lqr])
    estimates = {m: {k: [] for k in MASS_ERRORS} for m in ('none', 'lqr')}
    for r in rows:
        for k, v in mass_estimate_errors(r).items():
            estimates[r['mode']][k] += v
    summary = summarise(estimated_case, errors, statuses, 1.0, estimates)
    assert 'estimate_errors' not in summary['modes']['none']
    entry = summary['modes']['lqr']['estimate_errors']
    assert entry['mass_error_kg']['p50'] == pytest.approx(float(np.median(by_hand)), rel=1e-12)
    assert entry['mass_error_at_drawn_total_kg']['p50'] < 0.5 < entry['mass_error_kg']['p50']
    assert summary['estimator']['tension_noise'] == 0.01
    assert '| lqr | ' in campaign_report(summary).split('## World estimates')[1]
    plain = summarise(replace(estimated_case, estimator=None), errors, statuses, 1.0)
    assert 'estimator' not in plain and 'estimate_errors' not in plain['modes']['lqr']


def test_the_nodes_fly_a_feedback_mode_with_the_campaigns_estimator(
        estimated_case, estimated_rows):
    args = node_overrides(estimated_case, 0, 'lqr', 285.0, 450.0, 60.0)
    controller = dict(a.split(':', 1)[1].split(':=') for a in args
                      if a.startswith('tension_controller:'))
    assert controller['estimator.enabled'] == 'true'
    assert float(controller['estimator.tension_noise']) == 0.01
    assert float(controller['estimator.noise.length_m']) == 0.5
    assert float(controller['estimator.noise.angle_deg']) == 0.005
    assert float(controller['estimator.publish_period_s']) == 0.0
    # Without the estimator offline, the nodes fly without it whatever the configuration.
    for args in (node_overrides(estimated_case, 0, 'none', 285.0, 450.0, 60.0),
                 node_overrides(replace(estimated_case, estimator=None), 0, 'lqr',
                                285.0, 450.0, 60.0)):
        assert [a for a in args if 'estimator' in a] == [
            'tension_controller:estimator.enabled:=false']
        assert 'tension_controller:guard.enabled:=false' in args
    offline = estimated_rows[('lqr', 0)]
    dds = {**offline, 'exit_status': 0, 'est_mass_2_kg': offline['est_mass_2_kg'] + 0.25}
    assert compare(offline, dds)['max_mass_estimate_difference_kg'] == pytest.approx(0.25)
    assert 'max_mass_estimate_difference_kg' not in compare(
        estimated_rows[('none', 0)], {**estimated_rows[('none', 0)], 'exit_status': 0})
