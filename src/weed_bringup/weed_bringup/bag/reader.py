"""Read the serialized messages of a rosbag2 MCAP bag (ours or rosbag2's own)."""
from __future__ import annotations

from collections.abc import Iterable, Iterator
from dataclasses import dataclass
from pathlib import Path

from mcap.exceptions import McapError
from mcap.reader import make_reader

from weed_bringup.bag.errors import BagError
from weed_bringup.bag.metadata import METADATA_FILE, BagMetadata, FileInfo, TopicInfo, parse_qos_profiles, read_metadata


@dataclass(frozen=True)
class BagMessage:
    topic: str
    data: bytes
    log_time_ns: int
    publish_time_ns: int


class BagReader:
    """A bag directory (metadata.yaml + .mcap files) or a single .mcap file.

    Opening checks that every file is present and complete (has its summary and
    index), so a truncated bag fails at once with the file named, not midway.
    """

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        if not self.path.exists():
            raise BagError(f'{self.path}: no such bag')
        if self.path.is_file():
            self._files = [self.path]
            self.metadata = BagMetadata(files=[FileInfo(path=self.path.name)])
        else:
            if not (self.path / METADATA_FILE).is_file() and list(self.path.glob('*.mcap')):
                raise BagError(f'{self.path}: has .mcap files but no {METADATA_FILE}; '
                               f'play a single file by its path instead')
            self.metadata = read_metadata(self.path)
            self._files = [self.path / f.path for f in self.metadata.files]
        # A bag directory lists its topics in metadata.yaml; a lone .mcap file only in its channels.
        self._topics_from_channels = not self.metadata.topics
        self.topics: dict[str, TopicInfo] = {t.name: t for t in self.metadata.topics}
        self.definitions: dict[str, str] = {}
        for file, file_info in zip(self._files, self.metadata.files):
            self._check_and_index(file, file_info)

    def _check_and_index(self, file: Path, file_info: FileInfo) -> None:
        if not file.is_file():
            raise BagError(f'{self.path}: file {file.name} listed in {METADATA_FILE} is missing')
        try:
            with file.open('rb') as stream:
                summary = make_reader(stream).get_summary()
        except (McapError, ValueError, OSError, EOFError) as exc:
            raise BagError(f'{file}: truncated or corrupt MCAP file ({exc or type(exc).__name__})') from None
        if summary is None:
            raise BagError(f'{file}: truncated MCAP file (no summary section; the writer did not finish it)')
        for schema in summary.schemas.values():
            self.definitions.setdefault(schema.name, schema.data.decode())
        if not self._topics_from_channels:
            return
        stats = summary.statistics
        counts = stats.channel_message_counts if stats else {}
        for channel_id, channel in summary.channels.items():
            info = self.topics.get(channel.topic)
            if info is None:
                schema = summary.schemas.get(channel.schema_id)
                info = TopicInfo(
                    name=channel.topic,
                    type=schema.name if schema else '',
                    serialization_format=channel.message_encoding,
                    offered_qos_profiles=parse_qos_profiles(channel.metadata.get('offered_qos_profiles')),
                    type_description_hash=channel.metadata.get('topic_type_hash', ''),
                )
                self.topics[channel.topic] = info
                self.metadata.topics.append(info)
            info.message_count += counts.get(channel_id, 0)
        if stats and stats.message_count:
            file_info.message_count = stats.message_count
            file_info.starting_time_ns = stats.message_start_time
            file_info.duration_ns = stats.message_end_time - stats.message_start_time

    def check_topics(self, topics: Iterable[str]) -> None:
        missing = sorted(set(topics) - set(self.topics))
        if missing:
            raise BagError(f"{self.path}: topic(s) not in the bag: {', '.join(missing)} "
                           f"(it has {', '.join(sorted(self.topics)) or 'none'})")

    def messages(
        self,
        topics: Iterable[str] | None = None,
        start_ns: int | None = None,
        end_ns: int | None = None,
    ) -> Iterator[BagMessage]:
        """Messages in log-time order, optionally only `topics` and log times in [start, end)."""
        wanted = None if topics is None else list(topics)
        if wanted is not None:
            self.check_topics(wanted)
        for file in self._files:
            try:
                with file.open('rb') as stream:
                    reader = make_reader(stream)
                    for _, channel, message in reader.iter_messages(
                            topics=wanted, starting_at=start_ns, ending_before=end_ns, log_time_order=True):
                        yield BagMessage(channel.topic, message.data, message.log_time, message.publish_time)
            except (McapError, ValueError, EOFError) as exc:
                raise BagError(f'{file}: corrupt MCAP data ({exc or type(exc).__name__})') from None
