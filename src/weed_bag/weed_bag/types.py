"""Message types by name: the generated class, the full ros2msg definition, the type hash.

Definitions come from the `.msg` files installed in each package's share folder, the
same source rosbag2 uses, so a bag written here carries the exact text (comments
included) that `ros2 bag record` would write for the same installation.
"""
from __future__ import annotations

import functools
import importlib
import json
from pathlib import Path
import re

from ament_index_python.packages import get_package_share_directory, PackageNotFoundError

from weed_bag.errors import BagError

PRIMITIVE_TYPES = frozenset({
    'bool', 'byte', 'char', 'float32', 'float64', 'int8', 'uint8', 'int16', 'uint16',
    'int32', 'uint32', 'int64', 'uint64', 'string', 'wstring',
})
DEFINITION_SEPARATOR = '=' * 80 + '\n'
_CONSTANT = re.compile(r'^\S+\s+\w+\s*=')


def split_type_name(type_name: str) -> tuple[str, str, str]:
    """'sensor_msgs/msg/Image' -> ('sensor_msgs', 'msg', 'Image'); 'pkg/Name' means msg."""
    parts = type_name.split('/')
    if len(parts) == 2:
        parts = [parts[0], 'msg', parts[1]]
    if len(parts) != 3 or not all(parts):
        raise BagError(f"'{type_name}' is not a message type name (expected package/msg/Name)")
    return parts[0], parts[1], parts[2]


def _interface_file(type_name: str, suffix: str) -> Path:
    package, kind, name = split_type_name(type_name)
    try:
        share = Path(get_package_share_directory(package))
    except PackageNotFoundError:
        raise BagError(f"unknown message type '{type_name}': package '{package}' is not installed") from None
    path = share / kind / f'{name}{suffix}'
    if not path.is_file():
        raise BagError(f"unknown message type '{type_name}': no {path.name} in {share / kind}")
    return path


def message_class(type_name: str) -> type:
    """The generated Python class of a message type."""
    package, kind, name = split_type_name(type_name)
    try:
        module = importlib.import_module(f'{package}.{kind}')
        return getattr(module, name)
    except (ImportError, AttributeError):
        raise BagError(f"unknown message type '{type_name}': no Python class {package}.{kind}.{name}") from None


def _field_types(definition: str, package: str) -> list[str]:
    """Non-primitive field types of one .msg text, as package/msg/Name."""
    found = []
    for line in definition.splitlines():
        line = line.split('#', 1)[0].strip()
        if not line or _CONSTANT.match(line):
            continue
        field_type = re.sub(r'\[.*\]$', '', line.split()[0])
        field_type = field_type.split('<=')[0]
        if field_type in PRIMITIVE_TYPES:
            continue
        if field_type == 'Header':
            found.append('std_msgs/msg/Header')
        elif '/' in field_type:
            dep_package, dep_name = field_type.split('/')[0], field_type.split('/')[-1]
            found.append(f'{dep_package}/msg/{dep_name}')
        else:
            found.append(f'{package}/msg/{field_type}')
    return found


@functools.cache
def message_definition(type_name: str) -> str:
    """Full ros2msg definition: the type's .msg text, then each dependency once.

    The layout is rosbag2's: dependencies follow depth-first, each after a line of 80
    '=' and a 'MSG: package/Name' line.
    """
    package, _, _ = split_type_name(type_name)
    text = _interface_file(type_name, '.msg').read_text()
    parts = [text]
    seen = {type_name}
    pending = list(reversed(_field_types(text, package)))
    while pending:
        dependency = pending.pop()
        if dependency in seen:
            continue
        seen.add(dependency)
        dep_package, _, dep_name = split_type_name(dependency)
        dep_text = _interface_file(dependency, '.msg').read_text()
        parts.append(f'{DEFINITION_SEPARATOR}MSG: {dep_package}/{dep_name}\n{dep_text}')
        pending.extend(reversed(_field_types(dep_text, dep_package)))
    return '\n'.join(part.rstrip('\n') for part in parts) + '\n'


@functools.cache
def type_hash(type_name: str) -> str:
    """The RIHS01 type description hash rosidl generated for the type."""
    data = json.loads(_interface_file(type_name, '.json').read_text())
    for entry in data.get('type_hashes', []):
        if entry.get('type_name') == '/'.join(split_type_name(type_name)):
            return entry['hash_string']
    raise BagError(f"no type hash for '{type_name}' in its generated description")
