"""ROS parameter files and ``--ros-args`` overrides: which names are shared, which unknown.

A parameter file has one section per node name and a shared ``/**`` section. rclpy
silently ignores an entry that names no declared parameter, so a misspelt name would fly
as if it had not been written. The nodes and the flight supervisor refuse such an entry
when it is aimed at one node (its own section, a ``node:name:=value`` override); shared
entries stay shared, since each node takes only the names it declares.

The formation every node shares (masses, orbit, L, the law's gains, ...) is stated once,
in the ``formation.yaml`` beside the maneuver files; each node gets it as a first
``--params-file`` and the maneuver file as a second one, whose entries win
(:func:`parameter_files`). Offline tools merge the two files the way rcl does
(:func:`merged_sections`, :func:`node_values`).
"""

from __future__ import annotations

import difflib
import os
from typing import Any, Iterable, Mapping, Sequence

import yaml


def is_shared_section(key: str) -> bool:
    """Tell whether a parameter-file section applies to any node (``/**``, ``/ns/*``)."""
    return key.rstrip('/').rsplit('/', 1)[-1] in ('*', '**')


def section_node(key: str) -> str:
    """Return the node name a section key is aimed at (``/**/simulator`` -> ``simulator``).

    A shared key (see :func:`is_shared_section`) gives its last token, ``*`` or ``**``.
    """
    return key.rstrip('/').rsplit('/', 1)[-1]


def in_namespace_document(document: Mapping[str, Any], namespace: str) -> dict[str, Any]:
    """Return a parameter document whose node sections apply to nodes in ``namespace``.

    rcl matches a node section by the fully qualified node name, so the section
    ``simulator`` does not reach ``/sat_a/simulator``. Each node section is keyed with
    the node's name in ``namespace`` (``/sat_a/simulator``); shared sections stay as
    they are. ``namespace`` is normalised ('' or ``/a/b``).
    """
    out: dict[str, Any] = {}
    for key, body in document.items():
        if is_shared_section(str(key)) or not namespace:
            out[str(key)] = body
        else:
            out[f'{namespace}/{section_node(str(key))}'] = body
    return out


def flatten(tree: Mapping[str, Any], prefix: str = '') -> dict[str, Any]:
    """Return the dotted parameter names and values of a nested ``ros__parameters`` tree."""
    flat: dict[str, Any] = {}
    for key, value in tree.items():
        name = f'{prefix}{key}'
        if isinstance(value, Mapping):
            flat.update(flatten(value, name + '.'))
        else:
            flat[name] = value
    return flat


def read_sections(path: str) -> dict[str, dict[str, Any]]:
    """Return ``section -> {dotted name: value}`` of a ROS parameter file.

    Raises
    ------
    ValueError
        If the file cannot be read or is not a ROS parameter file (the message says why).
    """
    try:
        with open(path, encoding='utf-8') as f:
            document = yaml.safe_load(f) or {}
    except (OSError, yaml.YAMLError) as exc:
        raise ValueError(f'cannot read parameter file {path}: {exc}') from exc
    if not isinstance(document, Mapping):
        raise ValueError(f'{path}: not a ROS parameter file')
    sections = {}
    for key, body in document.items():
        params = body.get('ros__parameters') if isinstance(body, Mapping) else None
        if not isinstance(params, Mapping):
            raise ValueError(f'{path}: section {key!r} has no ros__parameters mapping')
        sections[str(key)] = flatten(params)
    return sections


SHARED_FILE = 'formation.yaml'


def parameter_files(config: str) -> list[str]:
    """Return the parameter files the nodes of a run with ``config`` get, in order.

    That is the ``formation.yaml`` in the directory of ``config`` (when there is one and
    it is not ``config`` itself), then ``config``: later files override earlier ones.
    """
    shared = os.path.join(os.path.dirname(config), SHARED_FILE)
    if not os.path.isfile(shared) or (os.path.exists(config)
                                      and os.path.samefile(shared, config)):
        return [config]
    return [shared, config]


def params_file_args(config: str) -> list[str]:
    """Return the ``--params-file`` arguments of :func:`parameter_files` of ``config``."""
    args: list[str] = []
    for path in parameter_files(config):
        args += ['--params-file', path]
    return args


def merged_sections(paths: Sequence[str]) -> dict[str, dict[str, Any]]:
    """Return ``section -> {dotted name: value}`` of parameter files given in this order.

    As rcl merges ``--params-file`` arguments: a later file's entry replaces an earlier
    file's entry of the same section and name, and sections keep the order in which they
    first appear (the order rcl applies the sections that match a node in).

    Raises
    ------
    ValueError
        If a file cannot be read or is not a ROS parameter file.
    """
    merged: dict[str, dict[str, Any]] = {}
    for path in paths:
        for key, params in read_sections(path).items():
            merged.setdefault(key, {}).update(params)
    return merged


def node_values(sections: Mapping[str, Mapping[str, Any]], node: str) -> dict[str, Any]:
    """Return the entries a node named ``node`` (no namespace) takes from ``sections``.

    The sections that apply to it (shared ones and its own) are applied in order, so a
    node's own entry wins over a shared one stated before it. Names the node does not
    declare are kept: the caller filters by its schema.
    """
    values: dict[str, Any] = {}
    for key, params in sections.items():
        if is_shared_section(key) or section_node(key) == node:
            values.update(params)
    return values


def parameter_value(text: str) -> Any:
    """Return the value rclpy gives a parameter written as ``text`` (a file entry, -p).

    rclpy reads the text as YAML and keeps a bool, an integer, a double or a list of one
    kind of them (or of strings) as such; anything else is the string itself. rclpy
    types a parameter-file entry by Python's text of its YAML value, so that ``1`` is an
    integer where a double is meant, and ``1.0e-10`` (Python's ``1e-10``) a string:
    YAML 1.1 floats have a decimal point.

    Raises
    ------
    ValueError
        For a text that is YAML but neither of those (a mapping), or that YAML cannot
        scan; rclpy refuses both.
    """
    try:
        value = yaml.safe_load(text)
    except yaml.parser.ParserError:
        return text
    except yaml.YAMLError as exc:
        raise ValueError(f'{text!r} is not a parameter value: {exc}') from exc
    if isinstance(value, (bool, int, float)):
        return value
    if isinstance(value, list):
        for kind in (bool, int, float, str):
            if all(isinstance(v, kind) for v in value):
                return value
        return text
    if value is None:
        return text
    if isinstance(value, str):
        return value
    raise ValueError(f'{text!r} is not a parameter value')


def _ros_args(argv: Sequence[str]) -> list[tuple[str, str]]:
    """Return the (flag, value) pairs of ``--params-file`` and ``-p`` in ``--ros-args``."""
    pairs = []
    inside = False
    items = list(argv)
    i = 0
    while i < len(items):
        arg = items[i]
        if arg == '--ros-args':
            inside = True
        elif arg == '--':
            inside = False
        elif inside and arg in ('--params-file', '-p', '--param') and i + 1 < len(items):
            pairs.append((arg, items[i + 1]))
            i += 1
        i += 1
    return pairs


def shared_names(argv: Sequence[str]) -> set[str]:
    """Return the parameter names a command line sets for every node.

    Those are the entries of the shared sections of its parameter files and the
    ``-p name:=value`` overrides that name no node. An unreadable file contributes
    nothing: rcl has refused it already.
    """
    names: set[str] = set()
    for flag, value in _ros_args(argv):
        if flag == '--params-file':
            try:
                sections = read_sections(value)
            except ValueError:
                continue
            for key, params in sections.items():
                if is_shared_section(key):
                    names.update(params)
        else:
            rule = value.partition(':=')[0]
            if ':' not in rule:
                names.add(rule)
    return names


def unknown_name_reason(node: str, unknown: Iterable[str], declared: Iterable[str],
                        where: str) -> str:
    """Return the refusal of parameter names that ``node`` does not declare.

    Parameters
    ----------
    node : str
        The node's name.
    unknown : iterable of str
        The names it does not declare.
    declared : iterable of str
        The names it does declare (listed, nearest matches first).
    where : str
        Where the names were given, e.g. ``'its section of config/deploy.yaml'``.
    """
    known = sorted(declared)
    parts = []
    for name in sorted(unknown):
        near = difflib.get_close_matches(name, known, n=3)
        hint = f' (did you mean {", ".join(near)}?)' if near else ''
        parts.append(f'{name!r}{hint}')
    return (f'{node} declares no parameter {", ".join(parts)} given in {where}; its '
            f'parameters are: {", ".join(known)}')
