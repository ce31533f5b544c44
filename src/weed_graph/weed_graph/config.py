"""Graph files: which nodes to start, with what parameters, remaps and restart policy.

    namespace: /weedbot            # optional, default namespace of every node
    parameters: [common.yaml]      # optional, parameter files or dicts for every node
    shutdown_timeout: 5.0          # optional, seconds a node gets to stop before SIGKILL
    nodes:
      - name: laser_driver         # node name (the process's nodes are renamed to it)
        package: laser_driver      # ament package holding the executable
        executable: laser_node     # <prefix>/lib/<package>/<executable>
        namespace: ...             # optional, overrides the graph's
        parameters: [$(find-pkg-share laser_driver)/config/laser.yaml, {port: /dev/ttyACM0}]
        restart_parameters: {start_state: inactive}   # optional, over the others when the runner restarts it
        remappings: {targets: /weedbot/targets}
        arguments: [--verbose]     # optional, before --ros-args
        env: {VAR: value}          # optional
        on_exit: restart           # restart (default) | shutdown (the graph) | ignore
        max_restarts: 5            # then the graph shuts down with an error
        restart_delay: 0.5         # seconds before the first restart, doubled each time
        restart_delay_max: 8.0
        shutdown_order: 0          # lower stops first (default 50); the laser goes first

Strings (arguments, env, parameter files and string parameter values) may use
`$(find-pkg-share PKG)` and `$(env NAME)` / `$(env NAME default)`;
relative parameter file paths are relative to the graph file.
"""
from __future__ import annotations

from dataclasses import dataclass, field
import difflib
import os
from pathlib import Path
import re
from typing import Any

import yaml

from weed_common.ament import find_executable

ON_EXIT_POLICIES = ('restart', 'shutdown', 'ignore')
GRAPH_KEYS = {'namespace', 'parameters', 'shutdown_timeout', 'nodes'}
NODE_KEYS = {
    'name', 'package', 'executable', 'namespace', 'parameters', 'restart_parameters', 'remappings', 'arguments',
    'env', 'on_exit', 'max_restarts', 'restart_delay', 'restart_delay_max', 'shutdown_order',
}
_NODE_NAME = re.compile(r'^[A-Za-z][A-Za-z0-9_]*$')
_SUBSTITUTION = re.compile(r'\$\((find-pkg-share|env)\s+([^)\s]+)(?:\s+([^)]*))?\)')


class GraphConfigError(ValueError):
    """A graph file that cannot be run; the message lists every problem found."""


@dataclass
class NodeSpec:
    name: str
    package: str
    executable: str
    path: Path
    namespace: str = ''
    parameter_files: list[Path] = field(default_factory=list)
    parameters: dict[str, Any] = field(default_factory=dict)
    # Applied over `parameters` when the runner restarts the node after it died: what a node did at the
    # graph's start is not always what it should do again unasked (a laser driver arming itself).
    restart_parameters: dict[str, Any] = field(default_factory=dict)
    remappings: list[tuple[str, str]] = field(default_factory=list)
    arguments: list[str] = field(default_factory=list)
    env: dict[str, str] = field(default_factory=dict)
    on_exit: str = 'restart'
    max_restarts: int = 5
    restart_delay: float = 0.5
    restart_delay_max: float = 8.0
    shutdown_order: int = 50

    def command(self, *, restart: bool = False) -> list[str]:
        """The process's command line: executable, arguments, then the ROS arguments.

        With `restart_parameters` over the others when it is a restart.
        """
        cmd = [str(self.path), *self.arguments, '--ros-args', '-r', f'__node:={self.name}']
        if self.namespace:
            cmd += ['-r', f'__ns:={self.namespace}']
        for file in self.parameter_files:
            cmd += ['--params-file', str(file)]
        parameters = {**self.parameters, **self.restart_parameters} if restart else self.parameters
        for key, value in parameters.items():
            text = yaml.safe_dump(value, default_flow_style=True).strip().removesuffix('...').strip()
            cmd += ['-p', f'{key}:={text}']
        for source, target in self.remappings:
            cmd += ['-r', f'{source}:={target}']
        return cmd


@dataclass
class GraphConfig:
    source: Path
    nodes: list[NodeSpec]
    shutdown_timeout: float = 5.0

    def node(self, name: str) -> NodeSpec:
        return next(n for n in self.nodes if n.name == name)


def substitute(text: str) -> str:
    """Expand $(find-pkg-share PKG) and $(env NAME [default]) in a string."""
    def expand(match: re.Match) -> str:
        kind, argument, default = match.groups()
        if kind == 'env':
            value = os.environ.get(argument, default)
            if value is None:
                raise GraphConfigError(f'$(env {argument}): variable is not set and has no default')
            return value
        from ament_index_python.packages import get_package_share_directory, PackageNotFoundError
        try:
            return get_package_share_directory(argument)
        except PackageNotFoundError:
            raise GraphConfigError(f'$(find-pkg-share {argument}): package is not installed') from None

    return _SUBSTITUTION.sub(expand, text)


class _Problems:
    def __init__(self, source: Path) -> None:
        self.source = source
        self.items: list[str] = []

    def add(self, where: str, text: str) -> None:
        self.items.append(f'{where}: {text}')

    def unknown_keys(self, where: str, given: dict, allowed: set[str]) -> None:
        for key in sorted(set(given) - allowed, key=str):
            close = difflib.get_close_matches(str(key), sorted(allowed), n=1)
            hint = f" (did you mean '{close[0]}'?)" if close else ''
            self.add(f'{where}.{key}', f'unknown key{hint}')

    def raise_if_any(self) -> None:
        if self.items:
            raise GraphConfigError(f'{self.source}: ' + '; '.join(self.items))


def _parameters(value: Any, where: str, base: Path, problems: _Problems) -> tuple[list[Path], dict[str, Any]]:
    files: list[Path] = []
    inline: dict[str, Any] = {}
    if value is None:
        return files, inline
    if not isinstance(value, list):
        value = [value]
    for index, entry in enumerate(value):
        if isinstance(entry, dict):
            for key, item in entry.items():
                try:
                    inline[key] = substitute(item) if isinstance(item, str) else item
                except GraphConfigError as exc:
                    problems.add(f'{where}[{index}].{key}', str(exc))
        elif isinstance(entry, str):
            try:
                path = Path(substitute(entry))
            except GraphConfigError as exc:
                problems.add(f'{where}[{index}]', str(exc))
                continue
            path = path if path.is_absolute() else base / path
            if not path.is_file():
                problems.add(f'{where}[{index}]', f'parameter file {path} does not exist')
            files.append(path)
        else:
            problems.add(f'{where}[{index}]', 'must be a parameter file path or a mapping of parameters')
    return files, inline


def _remappings(value: Any, where: str, problems: _Problems) -> list[tuple[str, str]]:
    if value is None:
        return []
    if isinstance(value, dict):
        return [(str(k), str(v)) for k, v in value.items()]
    if isinstance(value, list):
        pairs = []
        for entry in value:
            source, sep, target = str(entry).partition(':=')
            if not sep:
                problems.add(where, f"'{entry}' is not FROM:=TO")
            pairs.append((source, target))
        return pairs
    problems.add(where, 'must be a mapping FROM: TO or a list of FROM:=TO')
    return []


def _number(node: dict, key: str, default: float, where: str, problems: _Problems, *, integer: bool = False):
    value = node.get(key, default)
    kind = int if integer else (int, float)
    if isinstance(value, bool) or not isinstance(value, kind) or value < 0:
        problems.add(f'{where}.{key}', f"must be a non-negative {'integer' if integer else 'number'}, got {value!r}")
        return default
    return value


def parse_graph(document: Any, source: Path) -> GraphConfig:
    """Validate a parsed graph document; raise GraphConfigError naming every problem."""
    problems = _Problems(source)
    base = source.parent
    if not isinstance(document, dict):
        raise GraphConfigError(f'{source}: a graph file is a mapping with a nodes list')
    problems.unknown_keys('graph', document, GRAPH_KEYS)
    common_files, common_inline = _parameters(document.get('parameters'), 'parameters', base, problems)
    default_namespace = str(document.get('namespace') or '')
    shutdown_timeout = _number(document, 'shutdown_timeout', 5.0, 'graph', problems)
    raw_nodes = document.get('nodes')
    if not isinstance(raw_nodes, list) or not raw_nodes:
        problems.add('nodes', 'must be a non-empty list of nodes')
        problems.raise_if_any()
    nodes: list[NodeSpec] = []
    seen: set[str] = set()
    for index, raw in enumerate(raw_nodes):
        where = f'nodes[{index}]'
        if not isinstance(raw, dict):
            problems.add(where, 'must be a mapping')
            continue
        name = raw.get('name')
        if isinstance(name, str):
            where = f'nodes[{index}] ({name})'
        problems.unknown_keys(where, raw, NODE_KEYS)
        for key in ('name', 'package', 'executable'):
            if not isinstance(raw.get(key), str) or not raw.get(key):
                problems.add(f'{where}.{key}', 'is required (a string)')
        if not isinstance(name, str) or not raw.get('package') or not raw.get('executable'):
            continue
        if not _NODE_NAME.match(name):
            problems.add(f'{where}.name', 'must start with a letter and hold only letters, digits and _')
        if name in seen:
            problems.add(f'{where}.name', f"'{name}' is used by another node")
        seen.add(name)
        try:
            path = find_executable(raw['package'], raw['executable'])
        except FileNotFoundError as exc:
            problems.add(f'{where}.executable', str(exc))
            path = Path(raw['executable'])
        files, inline = _parameters(raw.get('parameters'), f'{where}.parameters', base, problems)
        restart_parameters = raw.get('restart_parameters') or {}
        if isinstance(restart_parameters, dict):
            _, restart_parameters = _parameters([restart_parameters], f'{where}.restart_parameters', base, problems)
        else:
            problems.add(f'{where}.restart_parameters', 'must be a mapping of parameters')
            restart_parameters = {}
        on_exit = raw.get('on_exit', 'restart')
        if on_exit not in ON_EXIT_POLICIES:
            problems.add(f'{where}.on_exit', f"must be one of {', '.join(ON_EXIT_POLICIES)}, got {on_exit!r}")
        arguments = raw.get('arguments') or []
        if not isinstance(arguments, list):
            problems.add(f'{where}.arguments', 'must be a list')
            arguments = []
        env = raw.get('env') or {}
        if not isinstance(env, dict):
            problems.add(f'{where}.env', 'must be a mapping')
            env = {}
        try:
            arguments = [substitute(str(a)) for a in arguments]
            env = {str(k): substitute(str(v)) for k, v in env.items()}
        except GraphConfigError as exc:
            problems.add(where, str(exc))
        nodes.append(NodeSpec(
            name=name,
            package=raw['package'],
            executable=raw['executable'],
            path=path,
            namespace=str(raw.get('namespace', default_namespace) or ''),
            parameter_files=common_files + files,
            parameters={**common_inline, **inline},
            restart_parameters=restart_parameters,
            remappings=_remappings(raw.get('remappings'), f'{where}.remappings', problems),
            arguments=arguments,
            env=env,
            on_exit=on_exit,
            max_restarts=_number(raw, 'max_restarts', 5, where, problems, integer=True),
            restart_delay=_number(raw, 'restart_delay', 0.5, where, problems),
            restart_delay_max=_number(raw, 'restart_delay_max', 8.0, where, problems),
            shutdown_order=_number(raw, 'shutdown_order', 50, where, problems, integer=True),
        ))
    problems.raise_if_any()
    return GraphConfig(source=source, nodes=nodes, shutdown_timeout=shutdown_timeout)


def load_graph(path: str | Path) -> GraphConfig:
    source = Path(path).resolve()
    if not source.is_file():
        raise GraphConfigError(f'{path}: no such graph file')
    try:
        document = yaml.safe_load(source.read_text())
    except yaml.YAMLError as exc:
        raise GraphConfigError(f'{path}: not valid YAML: {exc}') from None
    return parse_graph(document, source)
