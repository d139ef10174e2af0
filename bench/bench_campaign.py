"""Campaign benchmark: dispersed flights per second on one and on two Dask workers.

``python -m bench.bench_campaign OUT.json [CONFIG] [--samples N]`` plans
the maneuver once (default the deployment at 2 rev/orbit), then flies the same N
dispersed ``lqr`` samples on a LocalCluster of one worker and of two, in one run, and
writes the ``campaign`` entry of results/bench/bench.json: samples per second on each
and their ratio (aim: at least 1.7 on two cores). On the two workers it also reads each
worker's resident memory after N and after 4 N more samples: their ratio says whether
memory grows with the campaign's size (aim: about 1).

The ``replanned`` entry flies a few replanned samples of the deployment at 8 rev/orbit, as
the shipped configuration flies them (the world estimator and the halt guard on), in one
process, with the estimating flight in compiled blocks and stepped from Python: the
median wall time of each and their ratio.
"""

from __future__ import annotations

import argparse
from dataclasses import replace
import os
import time

import numpy as np
from tether_formation.campaign.dispersion import DispersionSpec
from tether_formation.campaign.flights import fly_sample
from tether_formation.records.json_file import update_json
from tether_formation.tools.campaign_cli import flown_samples, make_case, SAMPLES_PER_TASK

_SPEC = DispersionSpec(mass_sigma=0.02, tension_scale_sigma=0.02, tension_noise=0.01)


def _worker_rss_mb(client) -> float:
    """Return the largest resident memory of the workers, MB."""
    import psutil
    sizes = client.run(lambda: psutil.Process().memory_info().rss)
    return max(sizes.values()) / 2 ** 20


def _rate(case, samples: int, workers: int) -> tuple[float, float, float]:
    """Return samples per second, and the workers' memory after N and 4 N more samples."""
    from dask.distributed import Client, LocalCluster
    with LocalCluster(n_workers=workers, threads_per_worker=1,
                      dashboard_address=None) as cluster, Client(cluster) as client:
        client.wait_for_workers(workers)
        # One warm-up task per worker: process start-up and imports are not throughput.
        list(flown_samples(client, case, workers * SAMPLES_PER_TASK, ('lqr',)))
        t0 = time.perf_counter()
        count = sum(1 for _ in flown_samples(client, case, samples, ('lqr',)))
        rate = count / (time.perf_counter() - t0)
        after_n = _worker_rss_mb(client)
        if workers > 1:
            sum(1 for _ in flown_samples(client, case, 4 * samples, ('lqr',)))
        return rate, after_n, _worker_rss_mb(client)


def _replanned(config: str, samples: int) -> dict:
    """Return the median wall time of replanned samples, in blocks and stepped, and more."""
    case = make_case(config, ['spin_rate:=8.0'], seed=1, progress=lambda _: None)
    case = replace(case, spec=_SPEC)
    fly_sample(case, samples, 'lqr_replan')  # compiles what a first sample compiles
    times: dict[bool, list[float]] = {True: [], False: []}
    for index in range(samples):
        for fused in (True, False):
            row = fly_sample(replace(case, fused=fused), index, 'lqr_replan').row
            times[fused].append(row['wall_time_s'])
    fused, stepped = (float(np.median(times[f])) for f in (True, False))
    return {'samples': samples, 'spin_rate': 8.0, 'estimator': case.estimator is not None,
            'guard': case.guard is not None, 'median_s_blocks': fused,
            'median_s_stepped': stepped, 'blocks_over_stepped': fused / stepped,
            'largest_s_blocks': max(times[True])}


def main(argv: list[str] | None = None) -> int:
    """Measure and write the campaign entry of the benchmark file."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('bench_json')
    parser.add_argument('config', nargs='?', default=os.path.join('config', 'deploy.yaml'))
    parser.add_argument('--samples', type=int, default=40)
    args = parser.parse_args(argv)
    case = make_case(args.config, [], seed=1, progress=lambda _: None)
    case = replace(case, spec=_SPEC)
    one, _, _ = _rate(case, args.samples, 1)
    two, rss_n, rss_5n = _rate(case, args.samples, 2)
    entry = {'samples': args.samples, 'mode': 'lqr', 'dispersion': _SPEC.as_dict(),
             'samples_per_s_1_worker': one, 'samples_per_s_2_workers': two,
             'two_over_one': two / one, 'cpus': os.cpu_count(),
             'worker_rss_mb_after_n': rss_n, 'worker_rss_mb_after_5n': rss_5n,
             'memory_5n_over_n': rss_5n / rss_n}
    replanned = _replanned(args.config, max(args.samples // 8, 3))
    update_json(args.bench_json, {'campaign': entry, 'replanned_sample': replanned})
    print('| campaign (deployment, lqr, dispersed) | value |')
    print('|---|---|')
    print(f'| samples per second, 1 worker | {one:.2f} |')
    print(f'| samples per second, 2 workers | {two:.2f} |')
    print(f"| 2 workers / 1 | {entry['two_over_one']:.2f} (aim >= 1.7) |")
    print(f'| worker memory after {5 * args.samples} / after {args.samples} samples | '
          f"{entry['memory_5n_over_n']:.2f} ({rss_5n:.0f} / {rss_n:.0f} MB; aim about 1) |")
    print(f"| replanned sample at 8 rev/orbit, median of {replanned['samples']}, blocks | "
          f"{replanned['median_s_blocks']:.2f} s (aim <= 5 s on two workers) |")
    print(f"| the same stepped from Python | {replanned['median_s_stepped']:.2f} s |")
    print(f"| blocks / stepped | {replanned['blocks_over_stepped']:.2f} |")
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
