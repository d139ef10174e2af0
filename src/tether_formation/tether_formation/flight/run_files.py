"""Which nodes a flight starts, with which parameters: the overrides file and its checks.

Each override is written into the section of every node it applies to, because
node-specific entries win over shared ones in ROS parameter files. Every name is checked
against the schema of the node it is aimed at before anything starts, so a misspelt
parameter stops the flight with the names that do exist instead of flying without it.
"""

from __future__ import annotations

from dataclasses import dataclass
import difflib
import os
import subprocess
from typing import Any

import yaml

from .options import FlightOptions, UsageError
from ..control.law_settings import FREE_RUNNING_DELAY_PERIODS
from ..interface.param_files import (
    in_namespace_document, is_shared_section, merged_sections, node_values, parameter_files,
    read_sections, section_node, unknown_name_reason,
)
from ..schemas.executables import declared_names


@dataclass(frozen=True)
class NodeLaunch:
    """One node of a flight: its name, executable and name remappings."""

    name: str
    executable: str
    remaps: tuple[str, ...] = ()

    def ros_arguments(self) -> list[str]:
        """Return the ``-r`` arguments of its remappings."""
        args: list[str] = []
        for rule in self.remaps:
            args += ['-r', rule]
        return args


# The order nodes start in: the listeners first, the simulator (which starts the run once
# they all listen) last.
_STATE_RELAY = NodeLaunch('state_relay', 'fault_relay', (
    '__node:=state_relay', 'input:=formation/state', 'output:=relayed/formation/state'))
_COMMAND_RELAY = NodeLaunch('command_relay', 'fault_relay', (
    '__node:=command_relay', 'input:=relayed/formation/tension_cmd',
    'output:=formation/tension_cmd'))
# The simulator first, so that no new step starts while the others flush their records.
STOP_ORDER = ('simulator', 'tension_controller', 'planner', 'recorder', 'state_relay',
              'command_relay')


def maneuver_of(config: str) -> str:
    """Return the maneuver a parameter file plans ('' when it has no planner section).

    The shared formation.yaml beside it counts too (see ``parameter_files``).

    Raises
    ------
    UsageError
        If the file is not a readable ROS parameter file.
    """
    try:
        sections = merged_sections(parameter_files(config))
    except ValueError as exc:
        raise UsageError(f"CONFIG '{config}' is not a readable YAML parameter file: "
                         f'{exc}') from exc
    for key, params in sections.items():
        if section_node(key) == 'planner':
            return str(params.get('maneuver', 'spin_up'))
    return ''


def flight_nodes(maneuver: str, relay: bool, record: bool = True) -> list[NodeLaunch]:
    """Return the nodes of a flight in start order (``record``: with the recorder)."""
    nodes = [NodeLaunch('recorder', 'recorder')] if record else []
    if maneuver:
        nodes.append(NodeLaunch('planner', 'planner'))
    controller = ('formation/state:=relayed/formation/state',
                  'formation/tension_cmd:=relayed/formation/tension_cmd') if relay else ()
    nodes += [NodeLaunch('tension_controller', 'tension_controller', controller),
              NodeLaunch('simulator', 'simulator')]
    return ([_STATE_RELAY, _COMMAND_RELAY] if relay else []) + nodes


def _yaml_value(override) -> Any:
    try:
        return yaml.safe_load(override.text)
    except yaml.YAMLError as exc:
        raise UsageError(f"override '{override}': the value is not YAML: {exc}") from exc


def run_parameters(options: FlightOptions, maneuver: str,
                   nodes: list[NodeLaunch]) -> dict[str, dict[str, Any]]:
    """Return ``node -> {name: value}``: what the flight sets, then the user's overrides.

    Raises
    ------
    UsageError
        If an override names a node that is not in the flight, or a parameter that the
        node it is aimed at (or, untargeted, every node) does not declare.
    """
    names = [n.name for n in nodes]
    listeners = len([n for n in nodes if n.executable != 'fault_relay']) - 1
    values: dict[str, dict[str, Any]] = {n: {} for n in names}
    if 'recorder' in values:
        values['recorder']['output_dir'] = options.out
    values['simulator']['start_after_subscribers'] = listeners
    # The supervisor's own watch, and the recorder, must see the run start and end; the
    # watch counts only when it can reach the simulator.
    values['simulator']['start_after_status_subscribers'] = (
        watch_sees_simulator(options.netns) + ('recorder' in values))
    if maneuver:
        from_plan = options.start == 'plan'
        values['planner'].update({
            'plan_file': os.path.join(options.out, 'plan.json'),
            'failure_file': os.path.join(options.out, 'plan_failure.json'),
            'start_from': 'config' if from_plan else 'measured'})
        values['simulator'].update({'stop_after_plan': True,
                                    'initial.source': 'plan' if from_plan else 'config'})
        values['tension_controller']['wait_for_plan'] = True
    executables = {n.name: n.executable for n in nodes}
    for override in options.overrides:
        value = _yaml_value(override)
        if override.node is not None:
            if override.node not in values:
                raise UsageError(f"override '{override}' names unknown node "
                                 f"'{override.node}' (one of: {' '.join(names)})")
            declared = declared_names(executables[override.node])
            if override.name not in declared:
                raise UsageError(unknown_name_reason(
                    override.node, [override.name], declared, f"override '{override}'"))
            values[override.node][override.name] = value
            continue
        targets = [n for n in names if override.name in declared_names(executables[n])]
        if not targets:
            every = set().union(*(declared_names(e) for e in executables.values()))
            near = difflib.get_close_matches(override.name, sorted(every), n=3)
            hint = f' (did you mean {", ".join(near)}?)' if near else ''
            raise UsageError(f"override '{override}': no node of this flight "
                             f"({' '.join(names)}) declares {override.name!r}{hint}")
        for node in targets:
            values[node][override.name] = value
    _declare_free_running_delay(options.config, values)
    return values


def _declare_free_running_delay(config: str, values: dict[str, dict[str, Any]]) -> None:
    """Fly a free-running flight with one fixed delay that its controller is designed for.

    Free-running, the simulator steps on its timer and a command arrives some periods
    after the state it answers, more under load. The simulator holds each command from
    ``command_latency_periods`` after its state, so that the delay is fixed, and the
    controller's gains are designed for it (``command_delay_periods``). Where the
    configuration or the command line sets one of the two, the other follows it;
    where neither is set, both are :data:`FREE_RUNNING_DELAY_PERIODS`.
    """
    if 'tension_controller' not in values or 'simulator' not in values:
        return
    sections = merged_sections(parameter_files(config))
    mode = values['simulator'].get('mode', node_values(sections, 'simulator').get('mode'))
    if mode != 'free_running':
        return
    pairs = (('tension_controller', 'command_delay_periods'),
             ('simulator', 'command_latency_periods'))
    stated = {}
    for node, name in pairs:
        for source in (values[node], node_values(sections, node)):
            if name in source:
                stated.setdefault(node, source[name])
    delay = next(iter(stated.values()), FREE_RUNNING_DELAY_PERIODS)
    for node, name in pairs:
        if node not in stated:
            values[node][name] = delay


def check_config(config: str, nodes: list[NodeLaunch]) -> list[str]:
    """Check a parameter file's names against the schemas of the suite's nodes.

    Returns the warnings (sections that name no node of the suite).

    Raises
    ------
    UsageError
        If a node's own section names a parameter that node does not declare, or a shared
        entry names one that no node of the flight declares.
    """
    sections = read_sections(config)
    # A file may hold sections of suite nodes this flight does not start (a recorder's
    # with --no-record, a relay's without --relay): check them against their schemas too.
    executables = {n.name: n.executable for n in flight_nodes('maneuver', True)}
    executables.update({n.name: n.executable for n in nodes})
    warnings = []
    everyone = frozenset().union(*(declared_names(e) for e in executables.values()))
    for key, params in sections.items():
        node = section_node(key)
        if is_shared_section(key):
            unknown = set(params) - everyone
            if unknown:
                raise UsageError(f'{config}: the shared section {key!r} sets '
                                 f'{", ".join(sorted(unknown))}, which no node declares')
        elif node in executables:
            declared = declared_names(executables[node])
            unknown = set(params) - declared
            if unknown:
                raise UsageError(unknown_name_reason(
                    node, unknown, declared, f'its section of {config}'))
        else:
            warnings.append(f'{config}: section {key!r} names no node of the suite '
                            f'({" ".join(executables)}); its entries are not used')
    return warnings


def write_overrides(path: str, config: str, values: dict[str, dict[str, Any]],
                    namespace: str = '') -> None:
    """Write the overrides parameter file (sections with no entries are left out).

    In a ``namespace`` each section is keyed with the node's name in it.
    """
    document = in_namespace_document(
        {node: {'ros__parameters': params} for node, params in values.items() if params},
        namespace)
    with open(path, 'w', encoding='utf-8') as f:
        f.write(f'# Written by the flight supervisor: command-line overrides of '
                f'{os.path.basename(config)}.\n')
        yaml.safe_dump(document, f, default_flow_style=None, sort_keys=False)


def write_config_in_namespace(path: str, config: str, namespace: str) -> None:
    """Write ``config`` with its node sections keyed for nodes in ``namespace``."""
    with open(config, encoding='utf-8') as f:
        document = yaml.safe_load(f) or {}
    with open(path, 'w', encoding='utf-8') as f:
        f.write(f'# Written by the flight supervisor: {os.path.basename(config)} for nodes in '
                f'{namespace} (rcl matches node sections by fully qualified name).\n')
        yaml.safe_dump(in_namespace_document(document, namespace), f,
                       default_flow_style=None, sort_keys=False)


def watch_sees_simulator(netns: dict[str, str]) -> bool:
    """Whether the supervisor shares the network namespace the simulator runs in.

    A namespace named by ``ip netns`` is a bind mount of its nsfs file, so the namespace
    is the same when the device and inode of that file match this process's.
    """
    name = netns.get('simulator')
    if not name:
        return True
    try:
        theirs = os.stat(os.path.join('/run/netns', name))
        ours = os.stat('/proc/self/ns/net')
    except OSError:
        return False
    return (theirs.st_dev, theirs.st_ino) == (ours.st_dev, ours.st_ino)


def check_netns(netns: dict[str, str], nodes: list[NodeLaunch]) -> None:
    """Refuse a network namespace for a node not in the flight, or one that does not exist."""
    names = [n.name for n in nodes]
    for node, namespace in netns.items():
        if node not in names:
            raise UsageError(f"--netns names unknown node '{node}' (one of: {' '.join(names)})")
        try:
            found = subprocess.run(['ip', 'netns', 'exec', namespace, 'true'],
                                   capture_output=True, check=False).returncode == 0
        except OSError:  # no ip command
            found = False
        if not found:
            raise UsageError(f'--netns {node}={namespace}: no such network namespace '
                             '(or not root)')
