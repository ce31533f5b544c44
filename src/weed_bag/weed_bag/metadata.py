"""rosbag2's metadata.yaml: written as version 8, read from versions 4 to 9.

Version 8 keeps `offered_qos_profiles` as a YAML string with integer policies, which
Humble's rosbag2 parses; Jazzy's version 9 made it a YAML list with policy names,
which Humble rejects. Reading accepts both, so bags from `ros2 bag record` play here.
"""
from __future__ import annotations

from dataclasses import dataclass, field
import os
from pathlib import Path
from typing import Any

import yaml

from weed_bag.errors import BagError

METADATA_FILE = 'metadata.yaml'
WRITTEN_VERSION = 8
STORAGE_ID = 'mcap'

# rmw policy numbers, as metadata versions <= 8 store them; version 9 stores the names.
_POLICY_NUMBERS = {
    'history': {'system_default': 0, 'keep_last': 1, 'keep_all': 2, 'unknown': 3},
    'reliability': {'system_default': 0, 'reliable': 1, 'best_effort': 2, 'unknown': 3, 'best_available': 4},
    'durability': {'system_default': 0, 'transient_local': 1, 'volatile': 2, 'unknown': 3, 'best_available': 4},
    'liveliness': {'system_default': 0, 'automatic': 1, 'manual_by_topic': 3, 'unknown': 4, 'best_available': 5},
}
_DURATION_KEYS = ('deadline', 'lifespan', 'liveliness_lease_duration')
# rmw's "infinite" duration as rosbag2 writes it for the unset time policies.
INFINITE_DURATION = {'sec': 9223372036, 'nsec': 854775807}


def normalise_qos(profile: dict[str, Any]) -> dict[str, Any]:
    """One offered QoS profile with integer policies and every key present."""
    result: dict[str, Any] = {}
    for key, numbers in _POLICY_NUMBERS.items():
        value = profile.get(key, 0)
        if isinstance(value, str):
            value = numbers.get(value.lower(), numbers['unknown'])
        result[key] = int(value)
    result['depth'] = int(profile.get('depth', 0))
    for key in _DURATION_KEYS:
        duration = profile.get(key) or INFINITE_DURATION
        result[key] = {'sec': int(duration.get('sec', 0)), 'nsec': int(duration.get('nsec', 0))}
    result['avoid_ros_namespace_conventions'] = bool(profile.get('avoid_ros_namespace_conventions', False))
    return result


def parse_qos_profiles(value: str | list | None) -> list[dict[str, Any]]:
    """offered_qos_profiles of any metadata version (YAML string or list) as dicts."""
    if not value:
        return []
    if isinstance(value, str):
        try:
            value = yaml.safe_load(value)
        except yaml.YAMLError as exc:
            raise BagError(f'unreadable offered_qos_profiles: {exc}') from None
    if not isinstance(value, list):
        raise BagError('offered_qos_profiles is neither a list nor a YAML string of one')
    return [normalise_qos(profile) for profile in value]


def dump_qos_profiles(profiles: list[dict[str, Any]]) -> str:
    """offered_qos_profiles as metadata version 8 stores them: a YAML string."""
    if not profiles:
        return ''
    ordered = [
        {key: normalise_qos(p)[key] for key in (
            'history', 'depth', 'reliability', 'durability', 'deadline', 'lifespan',
            'liveliness', 'liveliness_lease_duration', 'avoid_ros_namespace_conventions')}
        for p in profiles
    ]
    return yaml.safe_dump(ordered, default_flow_style=False, sort_keys=False).rstrip('\n')


@dataclass
class TopicInfo:
    name: str
    type: str  # noqa: A003 (rosbag2's name for it, in metadata.yaml and in ros2 bag info)
    serialization_format: str = 'cdr'
    offered_qos_profiles: list[dict[str, Any]] = field(default_factory=list)
    type_description_hash: str = ''
    message_count: int = 0


@dataclass
class FileInfo:
    path: str
    starting_time_ns: int = 0
    duration_ns: int = 0
    message_count: int = 0


@dataclass
class BagMetadata:
    files: list[FileInfo] = field(default_factory=list)
    topics: list[TopicInfo] = field(default_factory=list)
    storage_identifier: str = STORAGE_ID
    version: int = WRITTEN_VERSION
    compression_format: str = ''
    compression_mode: str = ''
    ros_distro: str = 'jazzy'
    custom_data: dict[str, str] = field(default_factory=dict)

    @property
    def message_count(self) -> int:
        return sum(f.message_count for f in self.files)

    @property
    def starting_time_ns(self) -> int:
        starts = [f.starting_time_ns for f in self.files if f.message_count]
        return min(starts) if starts else 0

    @property
    def duration_ns(self) -> int:
        busy = [f for f in self.files if f.message_count]
        if not busy:
            return 0
        return max(f.starting_time_ns + f.duration_ns for f in busy) - self.starting_time_ns

    def topic(self, name: str) -> TopicInfo | None:
        return next((t for t in self.topics if t.name == name), None)

    def to_yaml(self) -> str:
        info = {
            'version': WRITTEN_VERSION,
            'storage_identifier': self.storage_identifier,
            'duration': {'nanoseconds': self.duration_ns},
            'starting_time': {'nanoseconds_since_epoch': self.starting_time_ns},
            'message_count': self.message_count,
            'topics_with_message_count': [
                {
                    'topic_metadata': {
                        'name': t.name,
                        'type': t.type,
                        'serialization_format': t.serialization_format,
                        'offered_qos_profiles': dump_qos_profiles(t.offered_qos_profiles),
                        'type_description_hash': t.type_description_hash,
                    },
                    'message_count': t.message_count,
                }
                for t in self.topics
            ],
            'compression_format': self.compression_format,
            'compression_mode': self.compression_mode,
            'relative_file_paths': [f.path for f in self.files],
            'files': [
                {
                    'path': f.path,
                    'starting_time': {'nanoseconds_since_epoch': f.starting_time_ns},
                    'duration': {'nanoseconds': f.duration_ns},
                    'message_count': f.message_count,
                }
                for f in self.files
            ],
            'custom_data': self.custom_data or None,
            'ros_distro': self.ros_distro,
        }
        return yaml.safe_dump({'rosbag2_bagfile_information': info}, default_flow_style=False, sort_keys=False)


def write_metadata(bag_dir: Path, metadata: BagMetadata) -> None:
    """Write metadata.yaml atomically, so a reader never sees half a file."""
    target = Path(bag_dir) / METADATA_FILE
    temporary = target.with_suffix('.yaml.tmp')
    temporary.write_text(metadata.to_yaml())
    os.replace(temporary, target)


def _nanoseconds(node: Any, key: str) -> int:
    return int((node or {}).get(key, 0) or 0)


def read_metadata(bag_dir: Path) -> BagMetadata:
    """Parse a bag directory's metadata.yaml (rosbag2 versions 4 to 9)."""
    path = Path(bag_dir) / METADATA_FILE
    if not path.is_file():
        raise BagError(f'{bag_dir} is not a bag: no {METADATA_FILE}')
    try:
        document = yaml.safe_load(path.read_text())
        info = document['rosbag2_bagfile_information']
    except (yaml.YAMLError, KeyError, TypeError) as exc:
        raise BagError(f'{path} is not rosbag2 metadata: {exc}') from None
    version = int(info.get('version', 0))
    if not 4 <= version <= 9:
        raise BagError(f'{path}: rosbag2 metadata version {version} is not supported (4 to 9 are)')
    storage = info.get('storage_identifier', '')
    if storage != STORAGE_ID:
        raise BagError(f"{path}: storage '{storage}' is not supported; this tool reads mcap bags")
    topics = []
    for entry in info.get('topics_with_message_count') or []:
        meta = entry['topic_metadata']
        topics.append(TopicInfo(
            name=meta['name'],
            type=meta['type'],
            serialization_format=meta.get('serialization_format', 'cdr'),
            offered_qos_profiles=parse_qos_profiles(meta.get('offered_qos_profiles')),
            type_description_hash=meta.get('type_description_hash', ''),
            message_count=int(entry.get('message_count', 0)),
        ))
    files = [
        FileInfo(
            path=f['path'],
            starting_time_ns=_nanoseconds(f.get('starting_time'), 'nanoseconds_since_epoch'),
            duration_ns=_nanoseconds(f.get('duration'), 'nanoseconds'),
            message_count=int(f.get('message_count', 0)),
        )
        for f in info.get('files') or []
    ]
    if not files:  # versions before 5 list only the paths
        files = [FileInfo(path=p) for p in info.get('relative_file_paths') or []]
    return BagMetadata(
        files=files,
        topics=topics,
        storage_identifier=storage,
        version=version,
        compression_format=info.get('compression_format', '') or '',
        compression_mode=info.get('compression_mode', '') or '',
        ros_distro=info.get('ros_distro', '') or '',
        custom_data=info.get('custom_data') or {},
    )
