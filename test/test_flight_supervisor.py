"""The flight supervisor (tether_formation.flight) without flying.

The overrides it writes and the names it refuses are checked against the node schemas;
its exit statuses and its stopping of every node are checked with stand-in executables
that play the nodes' parts (one failure each).
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import textwrap
import time

import pytest
from tether_formation.control.law_settings import FREE_RUNNING_DELAY_PERIODS
from tether_formation.flight.options import FlightOptions, Override, parse_arguments, UsageError
from tether_formation.flight.processes import NodeProcess, stop_in_order
from tether_formation.flight.run_files import (
    check_config, flight_nodes, maneuver_of, NodeLaunch, run_parameters, watch_sees_simulator,
    write_overrides,
)
from tether_formation.interface.param_files import shared_names
import yaml

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
CONFIG_DIR = os.path.join(ROOT, 'config')
DEPLOY = os.path.join(CONFIG_DIR, 'deploy.yaml')
STATION_KEEPING = os.path.join(CONFIG_DIR, 'station_keeping.yaml')
FORMATION = os.path.join(CONFIG_DIR, 'formation.yaml')


def _options(config: str, out: str, *overrides: str, **kwargs) -> FlightOptions:
    parsed = parse_arguments([config, '--out', out, *overrides], ROOT)
    return FlightOptions(**{**parsed.__dict__, **kwargs})


def _written(tmp_path, options: FlightOptions) -> dict:
    maneuver = maneuver_of(options.config)
    nodes = flight_nodes(maneuver, options.relay)
    path = tmp_path / 'overrides.yaml'
    write_overrides(str(path), options.config, run_parameters(options, maneuver, nodes))
    document = yaml.safe_load(path.read_text(encoding='utf-8'))
    return {node: body['ros__parameters'] for node, body in document.items()}


def test_overrides_go_to_every_node_that_declares_them_and_only_there(tmp_path):
    out = str(tmp_path / "it's a \"run\": here")  # quotes and a colon survive YAML
    written = _written(tmp_path, _options(
        DEPLOY, out, 'k1:=50.0', 'simulator:end_time_s:=10.0',
        'tension_bounds:=[0.05, 100.0]', '--start', 'measured'))
    # k1 is a parameter of the law: the planner and the controller, not the others.
    assert written['planner']['k1'] == 50.0 and written['tension_controller']['k1'] == 50.0
    assert 'k1' not in written['simulator'] and 'k1' not in written['recorder']
    assert written['simulator']['end_time_s'] == 10.0
    assert written['planner']['tension_bounds'] == [0.05, 100.0]
    assert written['recorder']['output_dir'] == out
    assert written['planner']['plan_file'] == os.path.join(out, 'plan.json')
    assert written['planner']['start_from'] == 'measured'
    assert written['simulator']['initial.source'] == 'config'
    # The simulator starts once the recorder, the planner and the controller listen.
    assert written['simulator']['start_after_subscribers'] == 3
    # ... and once the supervisor's watch and the recorder hear the run status.
    assert written['simulator']['start_after_status_subscribers'] == 2


@pytest.mark.integration
@pytest.mark.skipif(os.geteuid() != 0, reason='network namespaces need root')
def test_a_watch_that_cannot_reach_the_simulator_is_not_waited_for(tmp_path):
    name = f'tf_watch_{os.getpid()}'
    subprocess.run(['ip', 'netns', 'add', name], check=True)
    try:
        assert not watch_sees_simulator({'simulator': name})
        written = _written(tmp_path, _options(DEPLOY, str(tmp_path), netns={'simulator': name}))
        # Only the recorder: the supervisor's watch is not on the simulator's network.
        assert written['simulator']['start_after_status_subscribers'] == 1
        # From inside that namespace the watch is on it again.
        inside = subprocess.run(
            ['ip', 'netns', 'exec', name, sys.executable, '-c',
             'from tether_formation.flight.run_files import watch_sees_simulator as w; '
             f'print(w({{"simulator": "{name}"}}))'],
            capture_output=True, text=True, check=True)
        assert inside.stdout.strip() == 'True', inside.stderr
    finally:
        subprocess.run(['ip', 'netns', 'del', name], check=True)


def test_a_free_running_flight_declares_one_delay_to_both_sides_unless_one_is_set(tmp_path):
    free = 'simulator:mode:=free_running'
    delay = FREE_RUNNING_DELAY_PERIODS

    def pair(*args, config=DEPLOY):
        written = _written(tmp_path, _options(config, str(tmp_path), *args))
        return (written.get('tension_controller', {}).get('command_delay_periods'),
                written.get('simulator', {}).get('command_latency_periods'))

    assert pair(free) == (delay, delay)
    # The side that is set decides the other.
    assert pair(free, 'tension_controller:command_delay_periods:=0') == (0, 0)
    assert pair(free, 'simulator:command_latency_periods:=3') == (3, 3)
    assert pair(free, 'simulator:command_latency_periods:=3',
                'tension_controller:command_delay_periods:=1') == (1, 3)
    # A lockstep flight has no delay to declare.
    assert pair() == (None, None)
    # A free-running file that states its delay: the flight gives it to the simulator.
    own = tmp_path / 'own.yaml'
    own.write_text(yaml.safe_dump({
        'simulator': {'ros__parameters': {'mode': 'free_running'}},
        'tension_controller': {'ros__parameters': {'command_delay_periods': 2}}}))
    assert pair(config=str(own)) == (None, 2)


def test_relays_are_not_counted_as_listeners_and_take_their_own_overrides(tmp_path):
    written = _written(tmp_path, _options(STATION_KEEPING, str(tmp_path), '--relay',
                                          'state_relay:loss:=0.25'))
    assert written['simulator']['start_after_subscribers'] == 2
    assert written['state_relay'] == {'loss': 0.25}
    assert 'command_relay' not in written
    assert 'planner' not in written  # station keeping has no planner


@pytest.mark.parametrize('override, reason', [
    ('planner:no_such_name:=1.0', "planner declares no parameter 'no_such_name'"),
    ('simulator:mdoe:=lockstep', 'did you mean mode'),
    ('kk1:=1.0', "declares 'kk1' (did you mean k1"),
    ('recorder:k1:=1.0', "recorder declares no parameter 'k1'"),
    ('viewer:k1:=1.0', "names unknown node 'viewer'"),
])
def test_misspelt_or_misaimed_override_is_refused_naming_what_exists(tmp_path, override,
                                                                     reason):
    options = _options(DEPLOY, str(tmp_path), override)
    with pytest.raises(UsageError) as caught:
        run_parameters(options, 'deploy', flight_nodes('deploy', False))
    assert reason in str(caught.value)
    if 'declares no parameter' in reason:
        assert 'its parameters are: ' in str(caught.value)


def test_every_shipped_parameter_file_names_only_declared_parameters():
    configs = sorted(f for f in os.listdir(CONFIG_DIR) if f.endswith('.yaml'))
    assert len(configs) >= 6
    for name in configs:
        path = os.path.join(CONFIG_DIR, name)
        assert check_config(path, flight_nodes(maneuver_of(path), True)) == [], name


@pytest.mark.parametrize('text, reason', [
    ('simulator:\n  ros__parameters:\n    mdoe: lockstep\n', 'did you mean mode'),
    ('/**:\n  ros__parameters:\n    masses: [1.0, 1.0, 1.0]\n', 'which no node declares'),
    ('tension_controller:\n  ros__parameters:\n    lqr:\n      lenght: 1.0\n',
     "'lqr.lenght' (did you mean lqr.length"),
])
def test_parameter_file_entry_no_node_declares_is_refused(tmp_path, text, reason):
    path = tmp_path / 'bad.yaml'
    path.write_text(text, encoding='utf-8')
    with pytest.raises(UsageError, match=reason.replace('(', r'\(')):
        check_config(str(path), flight_nodes('', False))


def test_section_of_a_node_outside_the_flight_is_a_warning(tmp_path):
    path = tmp_path / 'extra.yaml'
    path.write_text('my_viewer:\n  ros__parameters:\n    anything: 1.0\n', encoding='utf-8')
    warnings = check_config(str(path), flight_nodes('', False))
    assert len(warnings) == 1 and "'my_viewer'" in warnings[0]


def test_shared_names_come_from_shared_sections_and_untargeted_p(tmp_path):
    path = tmp_path / 'p.yaml'
    path.write_text('/**:\n  ros__parameters:\n    a: 1.0\n    b: {c: 2.0}\n'
                    'simulator:\n  ros__parameters:\n    d: 1.0\n', encoding='utf-8')
    argv = ['exe', '--ros-args', '--params-file', str(path), '-p', 'e:=1.0',
            '-p', 'simulator:f:=2.0', '-r', 'x:=y', '--', '-p', 'g:=3.0']
    assert shared_names(argv) == {'a', 'b.c', 'e'}


def test_argument_errors_name_the_argument():
    for argv, reason in [([], 'CONFIG is required'),
                         ([DEPLOY, '--namespace', '1bad'], "'1bad' is not a ROS namespace"),
                         ([DEPLOY, '--netns'], '--netns needs NODE=NAMESPACE'),
                         ([DEPLOY, '--timeout', '0'], "'0' is not a positive integer")]:
        with pytest.raises(UsageError, match=reason):
            parse_arguments(argv, ROOT)
    parsed = parse_arguments([DEPLOY, '--namespace', 'sat_a/', 'planner:k1:=5.0'], ROOT)
    assert parsed.namespace == '/sat_a'
    assert parsed.overrides == (Override('planner', 'k1', '5.0'),)
    assert parsed.out == os.path.join(ROOT, 'results', 'deploy')


# ------------------------------------------------------------------ stopping processes
_SLOW_STOPPER = textwrap.dedent("""
    import os, signal, sys, time
    marker, delay, obey = sys.argv[1], float(sys.argv[2]), sys.argv[3] == 'obey'
    def on_int(signum, frame):
        with open(marker, 'a') as f:
            f.write(f'int {time.monotonic()}\\n')
        if obey:
            time.sleep(delay)
            with open(marker, 'a') as f:
                f.write(f'exit {time.monotonic()}\\n')
            os._exit(0)
    signal.signal(signal.SIGINT, on_int if obey else signal.SIG_IGN)
    if not obey:
        with open(marker, 'a') as f:
            f.write('ignoring\\n')
    open(marker + '.ready', 'w').close()
    while True:
        time.sleep(0.05)
""")


def _child(tmp_path, name: str, delay: float, obey: bool) -> NodeProcess:
    script = tmp_path / 'child.py'
    script.write_text(_SLOW_STOPPER, encoding='utf-8')
    marker = str(tmp_path / name)
    process = NodeProcess(NodeLaunch(name, name), [sys.executable, str(script), marker,
                                                   str(delay), 'obey' if obey else 'ignore'],
                          str(tmp_path / f'{name}.log'))
    for _ in range(200):
        if os.path.exists(marker + '.ready'):
            break
        time.sleep(0.05)
    return process


@pytest.mark.integration
def test_stop_interrupts_every_node_first_then_kills_the_one_that_ignores_it(tmp_path):
    first = _child(tmp_path, 'first', 0.5, True)
    stubborn = _child(tmp_path, 'stubborn', 0.0, False)
    last = _child(tmp_path, 'last', 0.1, True)
    warnings = []
    statuses = stop_in_order([first, stubborn, last], grace_s=1.0, warn=warnings.append)
    assert statuses == {'first': 0, 'stubborn': -signal.SIGKILL, 'last': 0}
    assert warnings == ['stubborn did not stop within 1 s; killing it']

    def times(name):
        lines = (tmp_path / name).read_text().split()
        return dict(zip(lines[::2], map(float, lines[1::2])))
    # Every node had its SIGINT before the first one had finished flushing.
    assert max(times('first')['int'], times('last')['int']) < times('first')['exit']


# ------------------------------------------------------------------ whole flights, stand-ins
_STAND_IN = textwrap.dedent("""\
    #!{python}
    # Plays one node of a flight for the supervisor tests; STAND_IN_CASE says which part.
    import json, os, signal, sys, time
    import yaml
    name = os.path.basename(sys.argv[0])
    overrides = sys.argv[len(sys.argv) - sys.argv[::-1].index('--params-file')]
    out = os.path.dirname(overrides)
    case = os.environ['STAND_IN_CASE']
    node = name
    if '__node:=state_relay' in sys.argv:
        node = 'state_relay'
    elif '__node:=command_relay' in sys.argv:
        node = 'command_relay'
    os.makedirs(os.path.join(out, 'stand_in'), exist_ok=True)
    with open(os.path.join(out, 'stand_in', node + '.json'), 'a') as f:
        f.write(json.dumps({{'pid': os.getpid(), 'argv': sys.argv[1:]}}) + '\\n')
    sections = {{k.rsplit('/', 1)[-1]: v for k, v in yaml.safe_load(open(overrides)).items()}}
    params = (sections.get(node) or {{}}).get('ros__parameters', {{}})
    signal.signal(signal.SIGINT, lambda *_: sys.exit(0))
    done = os.path.join(out, 'simulation_done')
    if node == 'planner' and case == 'plan_fails':
        with open(params['failure_file'], 'w') as f:
            json.dump({{'failures': [{{'problem': 'deploy', 'status': 'infeasible',
                                      'message': 'no feasible point'}}]}}, f)
    if node == 'simulator':
        if case == 'bad_parameters':
            print('[FATAL] invalid parameters: mode: a stand-in refusal', flush=True)
            sys.exit(2)
        if case in ('ends', 'respawn'):
            deadline = time.monotonic() + (3.0 if case == 'respawn' else 0.3)
            while time.monotonic() < deadline:
                time.sleep(0.05)
            open(done, 'w').close()
            sys.exit(0)
    if node == 'tension_controller' and case in ('controller_dies', 'respawn'):
        starts = len(open(os.path.join(out, 'stand_in', node + '.json')).readlines())
        if case == 'controller_dies' or starts == 1:
            time.sleep(0.3)
            sys.exit(3)
    if node == 'recorder' and case in ('ends', 'respawn'):
        while not os.path.exists(done):
            time.sleep(0.05)
        summary = {{'run_state': 'finished', 'steps': 7, 'sim_time_s': 7.0,
                   'wall_time_s': 0.5}}
        with open(os.path.join(params['output_dir'], 'summary.json'), 'w') as f:
            json.dump(summary, f)
        sys.exit(0)
    while True:
        time.sleep(0.05)
""")


@pytest.fixture
def stand_ins(tmp_path):
    """Return an install prefix whose executables are stand-ins."""
    prefix = tmp_path / 'prefix'
    exe_dir = prefix / 'lib' / 'tether_formation'
    exe_dir.mkdir(parents=True)
    for name in ('simulator', 'tension_controller', 'planner', 'recorder', 'fault_relay'):
        path = exe_dir / name
        path.write_text(_STAND_IN.format(python=sys.executable), encoding='utf-8')
        path.chmod(0o755)
    return str(prefix)


def _fly(stand_ins, tmp_path, case: str, *argv: str, timeout: float = 60.0,
         interrupt_after: float | None = None) -> tuple[subprocess.CompletedProcess, str]:
    out = str(tmp_path / 'run')
    env = dict(os.environ, AMENT_PREFIX_PATH=stand_ins, STAND_IN_CASE=case,
               ROS_DOMAIN_ID='0')
    command = [sys.executable, '-m', 'tether_formation.flight', *argv, '--out', out]
    if interrupt_after is None:
        return subprocess.run(command, capture_output=True, text=True, timeout=timeout,
                              env=env), out
    process = subprocess.Popen(command, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                               text=True, env=env)
    for _ in range(200):  # until every node has started
        if len(os.listdir(os.path.join(out, 'stand_in'))
               if os.path.isdir(os.path.join(out, 'stand_in')) else []) == 3:
            break
        time.sleep(0.05)
    time.sleep(interrupt_after)
    process.send_signal(signal.SIGINT)
    stdout, stderr = process.communicate(timeout=timeout)
    return subprocess.CompletedProcess(command, process.returncode, stdout, stderr), out


def _started(out: str) -> dict[str, list[dict]]:
    found = {}
    for name in os.listdir(os.path.join(out, 'stand_in')):
        with open(os.path.join(out, 'stand_in', name), encoding='utf-8') as f:
            found[name[:-5]] = [json.loads(line) for line in f]
    return found


def _running(pid: int) -> bool:
    # A stopped node whose supervisor is gone may stay a zombie until something reaps it.
    try:
        with open(f'/proc/{pid}/stat', encoding='utf-8') as f:
            return f.read().rsplit(')', 1)[1].split()[0] != 'Z'
    except FileNotFoundError:
        return False


def _assert_all_stopped(out: str) -> None:
    # The supervisor has exited: none of its nodes may still run. A node it could not
    # reap in time is a zombie (it has exited), which os.kill(pid, 0) would still find.
    pids = [start['pid'] for starts in _started(out).values() for start in starts]
    deadline = time.monotonic() + 5.0
    while any(_running(pid) for pid in pids) and time.monotonic() < deadline:
        time.sleep(0.05)
    assert not [pid for pid in pids if _running(pid)]


@pytest.mark.integration
@pytest.mark.skipif(not sys.platform.startswith('linux'), reason='PR_SET_PDEATHSIG is Linux')
def test_nodes_stop_when_the_supervisor_is_killed(stand_ins, tmp_path):
    """SIGKILL leaves the supervisor no chance to stop its nodes: they stop on their own."""
    out = str(tmp_path / 'run')
    env = dict(os.environ, AMENT_PREFIX_PATH=stand_ins, STAND_IN_CASE='hangs',
               ROS_DOMAIN_ID='0')
    process = subprocess.Popen([sys.executable, '-m', 'tether_formation.flight',
                                STATION_KEEPING, '--out', out], stdout=subprocess.DEVNULL,
                               stderr=subprocess.DEVNULL, env=env)
    stand_in = os.path.join(out, 'stand_in')
    for _ in range(400):
        if os.path.isdir(stand_in) and len(os.listdir(stand_in)) == 3:
            break
        time.sleep(0.05)
    time.sleep(0.5)  # each has written its start line
    pids = [start['pid'] for starts in _started(out).values() for start in starts]
    assert len(pids) == 3 and all(_running(pid) for pid in pids)
    process.kill()
    process.wait(10)
    deadline = time.monotonic() + 15.0
    while any(_running(pid) for pid in pids) and time.monotonic() < deadline:
        time.sleep(0.1)
    assert not any(_running(pid) for pid in pids)


@pytest.mark.integration
@pytest.mark.parametrize('case, argv, status, says', [
    ('plan_fails', [DEPLOY], 1,
     'no validated plan, nothing to fly: plan deploy not published: infeasible'),
    ('controller_dies', [STATION_KEEPING], 1, 'tension_controller exited early (status 3)'),
    ('bad_parameters', [STATION_KEEPING], 2, '[FATAL] invalid parameters: mode: a stand-in'),
    ('hangs', [STATION_KEEPING, '--timeout', '1'], 124, 'run exceeded --timeout 1 s'),
])
def test_each_failure_has_its_exit_status_and_stops_every_node(
        stand_ins, tmp_path, case, argv, status, says):
    run, out = _fly(stand_ins, tmp_path, case, *argv)
    assert run.returncode == status, run.stdout[-2000:] + run.stderr[-2000:]
    assert says in run.stderr
    _assert_all_stopped(out)
    with open(os.path.join(out, 'run.json'), encoding='utf-8') as f:
        record = json.load(f)
    assert record['exit_status'] == status
    # Every node started is recorded (one stopped at once may not have said so yet).
    assert set(_started(out)) <= set(record['nodes'])
    assert {'simulator', 'tension_controller', 'recorder'} <= set(record['nodes'])


@pytest.mark.integration
def test_interrupted_flight_exits_130_and_stops_every_node(stand_ins, tmp_path):
    run, out = _fly(stand_ins, tmp_path, 'hangs', STATION_KEEPING, interrupt_after=0.3)
    assert run.returncode == 130, run.stderr[-2000:]
    assert 'interrupted; stopping the nodes' in run.stderr
    _assert_all_stopped(out)


@pytest.mark.integration
def test_completed_flight_starts_nodes_as_ros2_run_does_and_sums_up(stand_ins, tmp_path):
    run, out = _fly(stand_ins, tmp_path, 'ends', STATION_KEEPING, '--relay',
                    '--namespace', 'sat_a')
    assert run.returncode == 0, run.stdout[-2000:] + run.stderr[-2000:]
    assert '[run] finished: 7 steps, 7.0 s simulated in 0.5 s wall' in run.stdout
    started = _started(out)
    assert sorted(started) == ['command_relay', 'recorder', 'simulator', 'state_relay',
                               'tension_controller']
    overrides = os.path.join(out, 'overrides.yaml')
    formation = os.path.join(out, 'formation.yaml')
    parameters = os.path.join(out, 'parameters.yaml')
    for node, [start] in started.items():
        # The shared formation first, then CONFIG, then the overrides: later files win.
        assert start['argv'][:7] == ['--ros-args', '--params-file', formation,
                                     '--params-file', parameters,
                                     '--params-file', overrides], node
        assert start['argv'][-2:] == ['-r', '__ns:=/sat_a'], node
    # rcl matches node sections by fully qualified name: in a namespace the files key
    # them so, and shared sections stay shared.
    for copy, source in [(parameters, STATION_KEEPING), (formation, FORMATION)]:
        with open(copy, encoding='utf-8') as f:
            keyed = yaml.safe_load(f)
        with open(source, encoding='utf-8') as f:
            original = yaml.safe_load(f)
        assert keyed == {(k if k == '/**' else f'/sat_a/{k}'): v for k, v in original.items()}
    with open(overrides, encoding='utf-8') as f:
        assert set(yaml.safe_load(f)) == {'/sat_a/recorder', '/sat_a/simulator'}
    assert '-r' in started['tension_controller'][0]['argv'][7:9]
    assert 'formation/state:=relayed/formation/state' in started['tension_controller'][0][
        'argv']
    _assert_all_stopped(out)


@pytest.mark.integration
def test_respawn_restarts_the_controller_and_the_flight_goes_on(stand_ins, tmp_path):
    run, out = _fly(stand_ins, tmp_path, 'respawn', STATION_KEEPING, '--respawn')
    assert run.returncode == 0, run.stdout[-2000:] + run.stderr[-2000:]
    assert 'tension_controller exited (status 3); restarting it (--respawn)' in run.stderr
    assert len(_started(out)['tension_controller']) == 2
    _assert_all_stopped(out)


@pytest.mark.integration
def test_flight_without_the_recorder_needs_no_summary(stand_ins, tmp_path):
    run, out = _fly(stand_ins, tmp_path, 'ends', STATION_KEEPING, '--no-record')
    assert run.returncode == 0, run.stdout[-2000:] + run.stderr[-2000:]
    started = _started(out)
    assert sorted(started) == ['simulator', 'tension_controller']
    # Outside a namespace the nodes get the shipped files themselves.
    assert started['simulator'][0]['argv'][:7] == [
        '--ros-args', '--params-file', FORMATION, '--params-file', STATION_KEEPING,
        '--params-file', os.path.join(out, 'overrides.yaml')]
    with open(os.path.join(out, 'overrides.yaml'), encoding='utf-8') as f:
        written = yaml.safe_load(f)
    # The controller is the only listener the simulator waits for.
    assert written['simulator']['ros__parameters']['start_after_subscribers'] == 1
    assert written['simulator']['ros__parameters']['start_after_status_subscribers'] == 1
    with open(os.path.join(out, 'run.json'), encoding='utf-8') as f:
        record = json.load(f)
    assert record['nodes']['simulator'] == [0] and record['exit_status'] == 0
    timeline = list(record['timeline_s'])
    assert timeline.index('nodes_started') < timeline.index('simulator_exited') \
        < timeline.index('nodes_stopped')


def test_the_run_line_gives_the_final_state_not_the_commanded_length_gap():
    from tether_formation.flight.supervisor import summary_lines
    summary = {'run_state': 'finished', 'steps': 10, 'sim_time_s': 10.0, 'wall_time_s': 1.0,
               'final_state': {'lengths': [1.0, 0.5, 1.25], 'spin_rates': [2.0, 2.5],
                               'theta_rel_deg': -120.0},
               'max_length_error': [0.06, 0.01, 0.02]}
    lines = summary_lines(summary)
    assert lines[0] == '[run] finished: 10 steps, 10.0 s simulated in 1.0 s wall'
    assert lines[1] == ('[run] final lengths [1.0, 0.5, 1.25] L, spin rates [2.0, 2.5] '
                        'rev/orbit, relative angle -120.0000 deg')
    assert not any('0.06' in line or 'error' in line for line in lines)
    halted = summary_lines({**summary, 'halt_reason': 'tether 1 shorter than 0.01 L'})
    assert halted[-1] == '[run] halted: tether 1 shorter than 0.01 L'
