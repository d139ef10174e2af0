"""The command line of one flight (``scripts/run_maneuver.sh``), parsed and checked."""

from __future__ import annotations

from dataclasses import dataclass, field
import os
import re

from ..interface.topics import normalised_namespace

START_MODES = ('plan', 'measured')
_OVERRIDE = re.compile(r'^(?:(?P<node>[a-z_]+):)?(?P<name>[A-Za-z_][A-Za-z0-9_.]*):=(?P<text>.+)$')
_NETNS = re.compile(r'^(?P<node>[a-z_]+)=(?P<ns>[A-Za-z0-9_.-]+)$')


class UsageError(ValueError):
    """A command line the flight cannot start from; the message says what is wrong."""


@dataclass(frozen=True)
class Override:
    """One ``[node:]name:=value`` of the command line.

    Attributes
    ----------
    node : str or None
        The node it is aimed at (None: every node that declares ``name``).
    name : str
        The parameter.
    text : str
        The value as written (YAML, as on the ros2 command line).
    """

    node: str | None
    name: str
    text: str

    def __str__(self) -> str:
        prefix = f'{self.node}:' if self.node else ''
        return f'{prefix}{self.name}:={self.text}'


@dataclass(frozen=True)
class FlightOptions:
    """What one flight was asked for (see ``scripts/run_maneuver.sh --help``)."""

    config: str
    out: str
    start: str = 'plan'
    timeout_s: int = 1800
    respawn: bool = False
    relay: bool = False
    record: bool = True
    namespace: str = ''
    netns: dict[str, str] = field(default_factory=dict)
    overrides: tuple[Override, ...] = ()


def _value(argv: list[str], i: int, need: str) -> str:
    if i + 1 >= len(argv):
        raise UsageError(need)
    return argv[i + 1]


def parse_arguments(argv: list[str], root: str) -> FlightOptions:
    """Return the options of a command line.

    Parameters
    ----------
    argv : list of str
        The arguments after the program name.
    root : str
        The project root (the default output goes to ``root/results/<config name>``).

    Raises
    ------
    UsageError
        Naming the argument that is wrong.
    """
    config = ''
    out = ''
    start = 'plan'
    timeout_s = 1800
    respawn = relay = False
    record = True
    namespace = ''
    netns: dict[str, str] = {}
    overrides: list[Override] = []
    i = 0
    while i < len(argv):
        arg = argv[i]
        if arg == '--out':
            out = _value(argv, i, '--out needs a directory')
            i += 1
        elif arg == '--start':
            start = _value(argv, i, '--start needs plan or measured')
            if start not in START_MODES:
                raise UsageError(f"--start: '{start}' is neither plan nor measured")
            i += 1
        elif arg == '--timeout':
            text = _value(argv, i, '--timeout needs a number of seconds')
            if not text.isdigit() or int(text) <= 0:
                raise UsageError(f"--timeout: '{text}' is not a positive integer")
            timeout_s = int(text)
            i += 1
        elif arg == '--namespace':
            try:
                namespace = normalised_namespace(
                    _value(argv, i, '--namespace needs a ROS namespace'))
            except ValueError as exc:
                raise UsageError(f'--namespace: {exc}') from exc
            i += 1
        elif arg == '--respawn':
            respawn = True
        elif arg == '--relay':
            relay = True
        elif arg == '--no-record':
            record = False
        elif arg == '--netns':
            match = _NETNS.match(argv[i + 1]) if i + 1 < len(argv) else None
            if match is None:
                raise UsageError('--netns needs NODE=NAMESPACE')
            netns[match['node']] = match['ns']
            i += 1
        elif arg.startswith('--'):
            raise UsageError(f"unknown option '{arg}' (see --help)")
        elif ':=' in arg:
            match = _OVERRIDE.match(arg)
            if match is None:
                raise UsageError(f"override '{arg}' is not name:=value or node:name:=value")
            overrides.append(Override(match['node'], match['name'], match['text']))
        elif config:
            raise UsageError(f"more than one CONFIG given ('{config}', '{arg}')")
        else:
            config = arg
        i += 1
    if not config:
        raise UsageError('CONFIG is required')
    if not os.path.isfile(config):
        raise UsageError(f"CONFIG '{config}' does not exist")
    name = os.path.splitext(os.path.basename(config))[0]
    return FlightOptions(
        config=os.path.abspath(config),
        out=os.path.abspath(out or os.path.join(root, 'results', name)), start=start,
        timeout_s=timeout_s, respawn=respawn, relay=relay, record=record, namespace=namespace,
        netns=netns, overrides=tuple(overrides))
