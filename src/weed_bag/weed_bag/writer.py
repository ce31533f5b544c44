"""Write a rosbag2 bag with MCAP storage from serialized messages."""
from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
import threading
from typing import Any

from mcap.writer import CompressionType, Writer

from weed_bag.errors import BagError
from weed_bag.metadata import BagMetadata, dump_qos_profiles, FileInfo, TopicInfo, write_metadata
from weed_bag.types import message_definition, type_hash

COMPRESSIONS = {'none': CompressionType.NONE, 'zstd': CompressionType.ZSTD, 'lz4': CompressionType.LZ4}
LIBRARY = 'weedbot weed_bag'


class _McapFile:
    """One open .mcap file of the bag, with its schema and channel ids."""

    def __init__(self, path: Path, compression: CompressionType, chunk_size: int) -> None:
        self.path = path
        self.stream = path.open('wb')
        self.writer = Writer(self.stream, chunk_size=chunk_size, compression=compression)
        self.writer.start(profile='ros2', library=LIBRARY)
        self.schemas: dict[str, int] = {}
        self.channels: dict[str, int] = {}
        self.sequences: dict[str, int] = {}
        self.info = FileInfo(path=path.name)
        self.first_ns: int | None = None
        self.last_ns = 0

    def register(self, topic: TopicInfo) -> None:
        if topic.type not in self.schemas:
            self.schemas[topic.type] = self.writer.register_schema(
                name=topic.type, encoding='ros2msg', data=message_definition(topic.type).encode())
        self.channels[topic.name] = self.writer.register_channel(
            topic=topic.name,
            message_encoding=topic.serialization_format,
            schema_id=self.schemas[topic.type],
            metadata={
                'offered_qos_profiles': dump_qos_profiles(topic.offered_qos_profiles),
                'topic_type_hash': topic.type_description_hash,
            },
        )
        self.sequences[topic.name] = 0

    def write(self, topic: str, data: bytes, log_time_ns: int, publish_time_ns: int) -> None:
        self.sequences[topic] += 1
        self.writer.add_message(
            channel_id=self.channels[topic], log_time=log_time_ns, data=data,
            publish_time=publish_time_ns, sequence=self.sequences[topic])
        if self.first_ns is None or log_time_ns < self.first_ns:
            self.first_ns = log_time_ns
        self.last_ns = max(self.last_ns, log_time_ns)
        self.info.message_count += 1
        self.info.starting_time_ns = self.first_ns
        self.info.duration_ns = self.last_ns - self.first_ns

    def close(self, serialized_metadata: str) -> None:
        self.writer.add_metadata('rosbag2', {'serialized_metadata': serialized_metadata})
        self.writer.finish()
        self.stream.close()

    def size(self) -> int:
        return self.stream.tell()


class BagWriter:
    """A bag directory being written; `close()` (or leaving the `with`) completes it.

    Files are split when one grows past `max_file_bytes` or spans more than
    `max_file_duration_ns` of log time (0 disables either); metadata.yaml is rewritten
    at every split, so a bag is readable up to its last completed file even if the
    writer is killed.
    """

    def __init__(
        self,
        path: str | Path,
        *,
        compression: str = 'zstd',
        chunk_size: int = 1 << 20,
        max_file_bytes: int = 0,
        max_file_duration_ns: int = 0,
        custom_data: dict[str, str] | None = None,
    ) -> None:
        if compression not in COMPRESSIONS:
            raise BagError(f"unknown compression '{compression}' (choose from {', '.join(COMPRESSIONS)})")
        self.path = Path(path)
        if self.path.exists() and (not self.path.is_dir() or any(self.path.iterdir())):
            raise BagError(f'{self.path} already exists; choose a new output path')
        self.path.mkdir(parents=True, exist_ok=True)
        self._compression = COMPRESSIONS[compression]
        self._chunk_size = chunk_size
        self._max_file_bytes = max_file_bytes
        self._max_file_duration_ns = max_file_duration_ns
        self._lock = threading.Lock()
        self._metadata = BagMetadata(custom_data=dict(custom_data or {}))
        self._topics: dict[str, TopicInfo] = {}
        self._file: _McapFile | None = None
        self._open_next_file()

    @property
    def topics(self) -> dict[str, TopicInfo]:
        return self._topics

    def add_topic(
        self,
        name: str,
        type_name: str,
        offered_qos_profiles: Sequence[dict[str, Any]] = (),
        serialization_format: str = 'cdr',
    ) -> None:
        """Declare a topic before writing to it; declaring it again is a no-op."""
        with self._lock:
            known = self._topics.get(name)
            if known is not None:
                if known.type != type_name:
                    raise BagError(f'topic {name} is already in the bag as {known.type}, not {type_name}')
                return
            topic = TopicInfo(
                name=name, type=type_name, serialization_format=serialization_format,
                offered_qos_profiles=list(offered_qos_profiles), type_description_hash=type_hash(type_name))
            self._file.register(topic)
            self._topics[name] = topic
            self._metadata.topics.append(topic)

    def write(self, topic: str, data: bytes, log_time_ns: int, publish_time_ns: int | None = None) -> None:
        """Append one serialized message; log time is when it was received, in ns."""
        with self._lock:
            if self._file is None:
                raise BagError(f'{self.path}: the bag is closed')
            if topic not in self._topics:
                raise BagError(f'topic {topic} was not added to the bag before writing')
            if self._needs_split(log_time_ns):
                self._close_file()
                self._open_next_file()
            self._file.write(topic, data, log_time_ns, log_time_ns if publish_time_ns is None else publish_time_ns)
            self._topics[topic].message_count += 1

    def close(self) -> None:
        with self._lock:
            if self._file is not None:
                self._close_file()
                self._file = None

    def __enter__(self) -> BagWriter:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def _needs_split(self, log_time_ns: int) -> bool:
        current = self._file
        if not current.info.message_count:
            return False
        if self._max_file_bytes and current.size() >= self._max_file_bytes:
            return True
        return bool(self._max_file_duration_ns and log_time_ns - current.first_ns >= self._max_file_duration_ns)

    def _open_next_file(self) -> None:
        index = len(self._metadata.files)
        self._file = _McapFile(self.path / f'{self.path.name}_{index}.mcap', self._compression, self._chunk_size)
        self._metadata.files.append(self._file.info)
        for topic in self._topics.values():
            self._file.register(topic)

    def _close_file(self) -> None:
        self._file.close(self._metadata.to_yaml())
        write_metadata(self.path, self._metadata)
