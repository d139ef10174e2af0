#!/usr/bin/env bash
# Benchmarks (not tests): measured in one run on this machine, reported as ratios.
#   scripts/bench.sh [--count N] [--only SECTIONS]
# SECTIONS: a comma-separated choice of loop (1, 2), plans (3), demo (4), feedback (5),
# replan (6), campaign (7) and world (8); all by default.
# 1. raw DDS round trip between two processes (JointState, the suite's QoS and executor),
#    as rclpy messages and as CDR bytes packed in place (what the nodes send);
# 2. the lockstep closed loop (simulator <-> tension_controller), station keeping for two
#    orbits; also once more with the recorder listening, and once with the recorder in
#    between the two closed loops of each repetition;
# 2b. where a step's time goes, measured in the unrecorded closed loops: the simulator and
#    the controller mark each state's and command's arrival and departure
#    (timeline_file; bench/step_split splits every step into the two deliveries, the
#    two callbacks and the two publish calls), with the integrator and the law timed
#    in-process (bench/step_profile) inside their callbacks.
# 1, 2 and 2b are repeated three times, interleaved, and the medians reported.
# 3. planning: seconds to a validated plan per maneuver file, from the shell
#    (scripts/plan.sh, figures included), first (empty compile cache), cold (new planner:
#    worker start-up and solver construction included) and warm (same planner again),
#    over the wall time of the stronger of two plain 12-start Opti searches of the same
#    problem in the same run (bench/opti_baseline: IPOPT's defaults, and the adaptive
#    barrier with the graph expanded; spin-up and deployment; aim for the shell
#    <= 0.15, the median of three turns of a shell plan and the stronger search), and
#    the refinement solve time against n_intervals 100, 200, 400, 800 with the weakly
#    active tension bounds of each.
# 4. the demo (planned deployment flown over DDS): wall time, split by the supervisor's
#    timeline (run.json) into start-up, planning (the planner's time to a validated
#    plan), flying (first to last state), stopping and the report.
# 5. the cost of the libration feedback: the demo's deployment flown with
#    libration_feedback none and lqr, three times each, interleaved; the lockstep step
#    rates (from summary.json) and their ratio (aim >= 0.9), and the controller's gain
#    computation time per plan.
# 6. replanning: the deployment at 5 rev/orbit flown offline with the simulator's masses
#    105, 100, 95 kg and a replan every 285 s (as the lqr_replan sweep flies it): the
#    replan's solve and total time, the gain computation, against the first plan and
#    against the period (a replan must cost far less than the time between replans).
# 7. campaigns: dispersed lqr samples of the deployment per second on a Dask LocalCluster
#    of one worker and of two, and their ratio (aim >= 1.7 on two cores); replanned
#    samples at 8 rev/orbit with the shipped estimator and guard, the estimating flight
#    in compiled blocks and stepped from Python: the median wall times and their ratio.
# 8. the elastic world: one orbit of station keeping flown over DDS in lockstep in the
#    rigid world, in the elastic world with massless tethers and with 5 elements per
#    tether (estimator off, so that the controller's work is the same in all three),
#    three times each, interleaved: the wall time per step of the flight (a flight that
#    a limit halts counts its steps) and its ratio to the rigid one (aims <= 3 and
#    <= 10).
# Prints tables and writes results/bench/bench.json.
set -euo pipefail
# shellcheck source=scripts/_env.sh
source "$(dirname "${BASH_SOURCE[0]}")/_env.sh"
count=3000
only=loop,plans,demo,feedback,replan,campaign,world
while [ $# -gt 0 ]; do
    case "$1" in
        --count)
            [[ "${2:-}" =~ ^[0-9]+$ ]] || { echo "bench.sh: --count needs a number" >&2; exit 2; }
            count=$2; shift 2 ;;
        --only)
            [[ "${2:-}" =~ ^(loop|plans|demo|feedback|replan|campaign|world)(,(loop|plans|demo|feedback|replan|campaign|world))*$ ]] \
                || { echo "bench.sh: --only needs sections among loop,plans,demo,feedback,replan,campaign,world" >&2; exit 2; }
            only=$2; shift 2 ;;
        -h|--help) tf_usage "$0"; exit 0 ;;
        *) echo "bench.sh: unknown argument '$1'" >&2; exit 2 ;;
    esac
done
tf_ensure_setup
tf_activate
# The benchmarks live in the repository (bench/), not in the installed package.
export PYTHONPATH="$TF_ROOT${PYTHONPATH:+:$PYTHONPATH}"
out="$TF_ROOT/results/bench"
mkdir -p "$out"
export ROS_DOMAIN_ID=${ROS_DOMAIN_ID:-$(tf_random_domain)}

round_trip() {
    # $1: executor (events or single_threaded), $2: repetition, $3: --raw for CDR bytes
    local name=$1${3:+_raw}
    TF_EXECUTOR=$1 python -m bench.round_trip echo ${3:-} &
    local echo_pid=$!
    TF_EXECUTOR=$1 python -m bench.round_trip ping --count "$count" ${3:-} \
        > "$out/round_trip_${name}_$2.json" \
        || { kill -INT $echo_pid; wait $echo_pid || true; return 1; }
    kill -INT $echo_pid
    wait $echo_pid || true
}
closed_loop() {
    # $1: name, $2...: run_maneuver.sh arguments. Two orbits of station keeping; the
    # supervisor's run.json has the step rate from run_status.
    local name=$1
    shift
    "$TF_ROOT/scripts/run_maneuver.sh" "$TF_ROOT/config/station_keeping.yaml" "$@" \
        --out "$out/$name" > "$out/$name.log" 2>&1 \
        || { tail -n 20 "$out/$name.log" >&2; return 1; }
}
# Interleaved repetitions; the medians are reported (the machine's speed drifts).
section_loop() {
    for rep in 1 2 3; do
        echo "[bench] repetition $rep: DDS round trips ($count messages), closed loops, step profile"
        round_trip events "$rep"
        round_trip events "$rep" --raw
        round_trip single_threaded "$rep"
        # Simulator and controller alone (the physical loop, with their step timelines),
        # then with the recorder.
        closed_loop "closed_loop_$rep" --no-record \
            "simulator:timeline_file:=$out/timeline_simulator_$rep.npz" \
            "tension_controller:timeline_file:=$out/timeline_controller_$rep.npz"
        python -m bench.step_split "$out/timeline_simulator_$rep.npz" \
            "$out/timeline_controller_$rep.npz" > "$out/step_timeline_$rep.json"
        closed_loop "closed_loop_recorded_$rep"
        python -m bench.step_profile "$TF_ROOT/config/station_keeping.yaml" \
            --steps "$count" > "$out/step_profile_$rep.json" 2> "$out/step_profile_$rep.log"
    done

    python - "$out" <<'PY'
import glob, json, os, platform, statistics, sys
out = sys.argv[1]


def median_of(pattern, key):
    return statistics.median(json.load(open(p))[key] for p in glob.glob(os.path.join(out, pattern)))




def rates(name):
    return [json.load(open(p))['run']['step_rate_hz']
            for p in sorted(glob.glob(os.path.join(out, f'{name}_[0-9]', 'run.json')))]


events_hz = median_of('round_trip_events_[0-9].json', 'dds_round_trip_hz')
raw_hz = median_of('round_trip_events_raw_[0-9].json', 'dds_round_trip_hz')
single_hz = median_of('round_trip_single_threaded_[0-9].json', 'dds_round_trip_hz')
loops, recorded = rates('closed_loop'), rates('closed_loop_recorded')
# Each repetition's recorded and unrecorded loops ran back to back: the ratio per
# repetition, then its median.
with_recorder = [r / u for r, u in zip(recorded, loops)]
loop = json.load(open(os.path.join(out, 'closed_loop_recorded_1', 'summary.json')))
loop_hz = statistics.median(loops)
profiles = [json.load(open(p))['per_step_us']
            for p in sorted(glob.glob(os.path.join(out, 'step_profile_[0-9].json')))]
stages = json.load(open(os.path.join(out, 'step_profile_1.json')))['stages']
period_us = 1e6 / loop_hz
# In-process: the integrator and the law inside the callbacks.
breakdown = {k: statistics.median(p[k] for p in profiles) for k in stages}
# Measured in the runs: the parts of each step (means over the steps, median of runs).
timelines = [json.load(open(p))
             for p in sorted(glob.glob(os.path.join(out, 'step_timeline_[0-9].json')))]
parts = {k: statistics.median(t['parts'][k]['mean_us'] for t in timelines)
         for k in timelines[0]['parts']}
medians = {k: statistics.median(t['parts'][k]['median_us'] for t in timelines)
           for k in timelines[0]['parts']}
descriptions = timelines[0]['descriptions']
result = {
    'dds_round_trip_hz': events_hz,
    'dds_round_trip_cdr_bytes_hz': raw_hz,
    'dds_round_trip_single_threaded_executor_hz': single_hz,
    'closed_loop_step_hz': loop_hz,
    'closed_loop_over_round_trip': loop_hz / events_hz,
    'closed_loop_over_cdr_bytes_round_trip': loop_hz / raw_hz,
    'closed_loop_step_hz_runs': loops,
    'closed_loop_with_recorder_step_hz': statistics.median(recorded),
    'closed_loop_with_recorder_step_hz_runs': recorded,
    'closed_loop_with_recorder_over_without': statistics.median(with_recorder),
    'closed_loop_steps': loop['steps'],
    'closed_loop_wall_time_s': loop['wall_time_s'],
    'step_breakdown_us': breakdown,
    'step_breakdown_stages': stages,
    'step_timeline_mean_us': parts,
    'step_timeline_median_us': medians,
    'step_timeline_parts': descriptions,
    'step_period_us': period_us,
    'machine': {'cpus': os.cpu_count(), 'python': platform.python_version(),
                'processor': platform.machine()},
}
with open(os.path.join(out, 'bench.json'), 'w') as f:
    json.dump(result, f, indent=2)
rows = [
    ('raw DDS round trip (EventsExecutor)', f"{result['dds_round_trip_hz']:.0f} Hz"),
    ('raw DDS round trip (SingleThreadedExecutor)',
     f"{result['dds_round_trip_single_threaded_executor_hz']:.0f} Hz"),
    ('raw DDS round trip (EventsExecutor, CDR bytes)', f'{raw_hz:.0f} Hz'),
    ('lockstep closed-loop step rate', f"{result['closed_loop_step_hz']:.0f} Hz"),
    ('  ... with the recorder listening',
     f"{result['closed_loop_with_recorder_step_hz']:.0f} Hz"),
    ('closed loop / raw round trip',
     f"{result['closed_loop_over_round_trip']:.2f} (bar 0.6, goal 0.8)"),
    ('closed loop / raw round trip of CDR bytes',
     f"{result['closed_loop_over_cdr_bytes_round_trip']:.2f}"),
    ('closed loop with the recorder / without',
     f"{result['closed_loop_with_recorder_over_without']:.2f} (bar 0.85, goal 0.95)"),
    ('two orbits of station keeping, recorded',
     f"{loop['steps']} steps in {loop['wall_time_s']:.1f} s"),
]
width = max(len(r[0]) for r in rows)
print(f"| {'measure':<{width}} | value |")
print(f"|{'-' * (width + 2)}|-------|")
for name, value in rows:
    print(f'| {name:<{width}} | {value} |')
print()
# The measured parts of a step, with the in-process integrator and law inside the
# callbacks they belong to.
inside = {'controller_callback': [('law', 'of which the law (in-process)')],
          'simulator_callback': [('integrator', 'of which the integrator (in-process)')]}
rows = []
for key, text in descriptions.items():
    rows.append((text, parts[key], medians[key]))
    for stage, label in inside.get(key, []):
        rows.append(('  ' + label, breakdown[stage], None))
width = max(len(r[0]) for r in rows)
print(f"| {'a lockstep step (timelines of 3 runs)':<{width}} | mean us | median us | share |")
print(f"|{'-' * (width + 2)}|---:|---:|---:|")
for text, mean, median in rows:
    share = f'{100.0 * mean / parts["period"]:.0f} %'
    median_text = '' if median is None else f'{median:.1f}'
    print(f'| {text:<{width}} | {mean:.1f} | {median_text} | {share} |')
print(f"| {'step period':<{width}} | {parts['period']:.1f} | {medians['period']:.1f} | 100 % |")
print(f"| {'  for comparison: one raw round trip of CDR bytes':<{width}} | "
      f'{1e6 / raw_hz:.1f} | | |')
print(f"| {'  for comparison: one raw round trip of rclpy messages':<{width}} | "
      f'{1e6 / events_hz:.1f} | | |')
print(f"[bench] wrote {os.path.join(out, 'bench.json')}")
PY
}
section_plans() {
    echo "[bench] planning: cold and warm plans, grid scaling"
    python -m bench.bench_plans "$out/bench.json" \
        "$TF_ROOT"/config/{spin_up,despin_reshape,deploy,retrieve}.yaml
}
section_demo() {
    echo "[bench] demo: planned deployment flown over DDS"
    demo_out="$out/demo"
    t0=$(date +%s.%N)
    "$TF_ROOT/scripts/run_maneuver.sh" "$TF_ROOT/config/deploy.yaml" --out "$demo_out" > "$out/demo.log" 2>&1
    t1=$(date +%s.%N)
    python - "$out/bench.json" "$demo_out" "$t0" "$t1" <<'PY'
import json, os, sys
bench_path, demo, t0, t1 = sys.argv[1], sys.argv[2], float(sys.argv[3]), float(sys.argv[4])
summary = json.load(open(os.path.join(demo, 'summary.json')))
plan = json.load(open(os.path.join(demo, 'plan.json')))
# The supervisor's timeline (run.json): seconds from its start to each milestone.
at = json.load(open(os.path.join(demo, 'run.json')))['timeline_s']
total = t1 - t0
entry = {'total_s': total, 'planning_s': plan['total_time_s'],
         'flying_s': at['run_ended'] - at['run_started'], 'steps': summary['steps'],
         'simulated_s': summary['sim_time_s'], 'timeline_s': at,
         'split_s': {
             'setup and supervisor start (before its clock)': total - at['done'],
             'node start-up and discovery (before planning)':
                 at['plan_published'] - plan['total_time_s'],
             'planning': plan['total_time_s'],
             'plan to first step': at['run_started'] - at['plan_published'],
             'flying': at['run_ended'] - at['run_started'],
             'run end to nodes stopped': at['nodes_stopped'] - at['run_ended'],
             'flight report': at['report_written'] - at['nodes_stopped'],
             'supervisor exit': at['done'] - at['report_written']}}
entry['other_s'] = total - entry['planning_s'] - entry['flying_s']
data = json.load(open(bench_path)) if os.path.exists(bench_path) else {}
data['demo'] = entry
json.dump(data, open(bench_path, 'w'), indent=2)
print('| demo (deploy, 1 orbit + settle) | s |')
print('|---|---|')
for key, value in entry['split_s'].items():
    print(f'| {key} | {value:.2f} |')
print(f"| total | {total:.2f} (neither planning nor flying: {entry['other_s']:.2f}) |")
print(f"| steps flown | {entry['steps']} ({entry['steps'] / entry['flying_s']:.0f} steps/s) |")
PY
}
section_feedback() {
    echo "[bench] libration feedback: the deployment flown with none and lqr, interleaved"
    for rep in 1 2 3; do
        for mode in none lqr; do
            "$TF_ROOT/scripts/run_maneuver.sh" "$TF_ROOT/config/deploy.yaml" \
                --out "$out/feedback_${mode}_$rep" "tension_controller:libration_feedback:=$mode" \
                > "$out/feedback_${mode}_$rep.log" 2>&1 \
                || { tail -n 20 "$out/feedback_${mode}_$rep.log" >&2; exit 1; }
        done
    done
    python - "$out" <<'PY'
import glob, json, os, statistics, sys
out = sys.argv[1]


def runs(mode):
    return [json.load(open(p)) for p in sorted(glob.glob(
        os.path.join(out, f'feedback_{mode}_[0-9]', 'summary.json')))]


rates = {m: [r['step_rate_hz'] for r in runs(m)] for m in ('none', 'lqr')}
gains = [float(r['node_reports']['/tension_controller']['gain_computation_s'])
         for r in runs('lqr')]
entry = {'step_rate_hz': {m: statistics.median(v) for m, v in rates.items()},
         'step_rate_hz_runs': rates, 'gain_computation_s': statistics.median(gains),
         'deviation_from_plan': {m: statistics.median(
             r['max_deviation_from_plan']['max'] for r in runs(m)) for m in rates}}
entry['lqr_over_none'] = entry['step_rate_hz']['lqr'] / entry['step_rate_hz']['none']
bench_path = os.path.join(out, 'bench.json')
data = json.load(open(bench_path)) if os.path.exists(bench_path) else {}
data['libration_feedback'] = entry
json.dump(data, open(bench_path, 'w'), indent=2)
print('| libration feedback (deployment, lockstep) | none | lqr |')
print('|---|---|---|')
print(f"| step rate, median of 3 | {entry['step_rate_hz']['none']:.0f} Hz | "
      f"{entry['step_rate_hz']['lqr']:.0f} Hz |")
print(f"| deviation from the plan | {entry['deviation_from_plan']['none']:.2e} | "
      f"{entry['deviation_from_plan']['lqr']:.2e} |")
print(f"| lqr / none step rate | | {entry['lqr_over_none']:.2f} (aim >= 0.9) |")
print(f"| gain computation per plan | | {entry['gain_computation_s']:.2f} s |")
PY
}
section_replan() {
    echo "[bench] replanning: the mismatched deployment at 5 rev/orbit, a replan every 285 s"
    python -m bench.bench_replan "$out/bench.json" "$TF_ROOT/config/deploy.yaml"
}

section_campaign() {
    echo "[bench] campaigns: dispersed deployment samples on one and two Dask workers"
    python -m bench.bench_campaign "$out/bench.json" "$TF_ROOT/config/deploy.yaml"
}

section_world() {
    echo "[bench] the elastic world: one orbit of station keeping, rigid and elastic, interleaved"
    local -A worlds=(
        [rigid]=""
        [elastic]="simulator:truth.elastic.enabled:=true"
        [elastic5]="simulator:truth.elastic.enabled:=true simulator:truth.elastic.elements:=5")
    for rep in 1 2 3; do
        for world in rigid elastic elastic5; do
            # A halted flight still times its steps: its status is not the bench's.
            # shellcheck disable=SC2086  # the world's overrides are words
            "$TF_ROOT/scripts/run_maneuver.sh" "$TF_ROOT/config/station_keeping.yaml" \
                --out "$out/world_${world}_$rep" simulator:end_time_s:=5678.0 \
                tension_controller:estimator.enabled:=false ${worlds[$world]} \
                > "$out/world_${world}_$rep.log" 2>&1 || true
            [ -f "$out/world_${world}_$rep/run.json" ] \
                || { tail -n 20 "$out/world_${world}_$rep.log" >&2; exit 1; }
        done
    done
    python - "$out" <<'PY'
import glob, json, os, statistics, sys
out = sys.argv[1]
worlds = ('rigid', 'elastic', 'elastic5')


def runs(world):
    return [json.load(open(p))['run'] for p in sorted(glob.glob(
        os.path.join(out, f'world_{world}_[0-9]', 'run.json')))]


per_step = {w: [r['flying_wall_s'] / r['steps'] * 1e3 for r in runs(w)] for w in worlds}
entry = {'ms_per_step': {w: statistics.median(v) for w, v in per_step.items()},
         'ms_per_step_runs': per_step,
         'ended': {w: [r['state'] for r in runs(w)] for w in worlds}}
# Each repetition's three flights ran back to back: the ratio per repetition, its median.
for w in worlds[1:]:
    entry[f'{w}_over_rigid'] = statistics.median(
        e / r for e, r in zip(per_step[w], per_step['rigid']))
bench_path = os.path.join(out, 'bench.json')
data = json.load(open(bench_path)) if os.path.exists(bench_path) else {}
data['elastic_world'] = entry
json.dump(data, open(bench_path, 'w'), indent=2)
print('| one orbit of station keeping, lockstep, estimator off | rigid | elastic | '
      'elastic, 5 elements |')
print('|---|---|---|---|')
print('| wall time per step, median of 3 | ' + ' | '.join(
    f"{entry['ms_per_step'][w]:.2f} ms" for w in worlds) + ' |')
print(f"| over the rigid world | 1 | {entry['elastic_over_rigid']:.2f} (aim <= 3) | "
      f"{entry['elastic5_over_rigid']:.2f} (aim <= 10) |")
print('| how the flights ended | ' + ' | '.join(
    ', '.join(entry['ended'][w]) for w in worlds) + ' |')
PY
}

for section in loop plans demo feedback replan campaign world; do
    if [[ ",$only," == *",$section,"* ]]; then
        "section_$section"
    fi
done
