"""Read the serialized messages of a rosbag2 MCAP bag (ours or rosbag2's own)."""
from __future__ import annotations

from collections.abc import Iterable, Iterator
from dataclasses import dataclass
from pathlib import Path
import struct

from mcap.exceptions import McapError
from mcap.reader import make_reader
from mcap.records import Channel, McapRecord, Message, Schema
from mcap.stream_reader import StreamReader

from weed_bag.errors import BagError
from weed_bag.metadata import BagMetadata, FileInfo, METADATA_FILE, parse_qos_profiles, read_metadata, TopicInfo


@dataclass(frozen=True)
class BagMessage:
    topic: str
    data: bytes
    log_time_ns: int
    publish_time_ns: int


# What reading a damaged MCAP file can raise where the damage starts.
_DAMAGE = (McapError, ValueError, EOFError, struct.error)


class BagReader:
    """A bag directory (metadata.yaml + .mcap files) or a single .mcap file.

    Opening checks that every file is present and complete (has its summary and
    index), so a truncated bag fails at once with the file named, not midway.
    With `salvage`, a file cut short (no summary: a writer killed, a copy cut off) is read
    instead from its start up to the damage: the messages of its complete chunks, in file
    order. `skipped` then says, one line per such file, what was lost.
    """

    def __init__(self, path: str | Path, *, salvage: bool = False) -> None:
        self.path = Path(path)
        self._salvage = salvage
        self._salvaged: set[Path] = set()
        self.skipped: list[str] = []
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
            problem = 'truncated MCAP file (no summary section; the writer did not finish it)'
        except (McapError, ValueError, OSError, EOFError) as exc:
            summary, problem = None, f'truncated or corrupt MCAP file ({exc or type(exc).__name__})'
        if summary is None:
            if not self._salvage:
                raise BagError(f'{file}: {problem}')
            self._salvage_file(file, file_info)
            return
        for schema in summary.schemas.values():
            self.definitions.setdefault(schema.name, schema.data.decode())
        if not self._topics_from_channels:
            return
        stats = summary.statistics
        counts = stats.channel_message_counts if stats else {}
        for channel_id, channel in summary.channels.items():
            self._add_channel(channel, summary.schemas.get(channel.schema_id), counts.get(channel_id, 0))
        if stats and stats.message_count:
            file_info.message_count = stats.message_count
            file_info.starting_time_ns = stats.message_start_time
            file_info.duration_ns = stats.message_end_time - stats.message_start_time

    def _add_channel(self, channel: Channel, schema: Schema | None, message_count: int) -> None:
        """Count a file's channel into its topic, which a lone .mcap file lists only here."""
        info = self.topics.get(channel.topic)
        if info is None:
            info = TopicInfo(
                name=channel.topic,
                type=schema.name if schema else '',
                serialization_format=channel.message_encoding,
                offered_qos_profiles=parse_qos_profiles(channel.metadata.get('offered_qos_profiles')),
                type_description_hash=channel.metadata.get('topic_type_hash', ''),
            )
            self.topics[channel.topic] = info
            self.metadata.topics.append(info)
        info.message_count += message_count

    def _salvage_file(self, file: Path, file_info: FileInfo) -> None:
        """Count what `file` holds before its damage, and say what is lost."""
        counts: dict[int, int] = {}    # channel id -> messages
        times: list[int] = []
        schemas: dict[int, Schema] = {}
        channels: dict[int, Channel] = {}
        for record in self._records_before_damage(file):
            if isinstance(record, Schema):
                schemas[record.id] = record
                self.definitions.setdefault(record.name, record.data.decode())
            elif isinstance(record, Channel):
                channels[record.id] = record
            elif isinstance(record, Message) and record.channel_id in channels:
                counts[record.channel_id] = counts.get(record.channel_id, 0) + 1
                times.append(record.log_time)
        if self._topics_from_channels:
            for channel_id, channel in channels.items():
                self._add_channel(channel, schemas.get(channel.schema_id), counts.get(channel_id, 0))
        readable = sum(counts.values())
        listed = file_info.message_count
        lost = (f'{listed - readable} of the {listed} messages {METADATA_FILE} lists for it are lost' if listed
                else 'whatever followed is lost')
        self.skipped.append(f'{file}: truncated or corrupt MCAP file (no readable summary): reading the '
                            f'{readable} messages before the damage; {lost}')
        self._salvaged.add(file)
        file_info.message_count = readable
        if times:
            file_info.starting_time_ns, file_info.duration_ns = min(times), max(times) - min(times)

    @staticmethod
    def _records_before_damage(file: Path) -> Iterator[McapRecord]:
        """The records of a damaged file from its start, ending quietly where the damage begins.

        A chunk cut short is lost whole: its messages are compressed together.
        """
        with file.open('rb') as stream:
            try:
                yield from StreamReader(stream).records
            except _DAMAGE:
                return

    def _salvaged_messages(self, file: Path, wanted: list[str] | None, start_ns: int | None,
                           end_ns: int | None) -> Iterator[BagMessage]:
        channels: dict[int, Channel] = {}
        for record in self._records_before_damage(file):
            if isinstance(record, Channel):
                channels[record.id] = record
            elif isinstance(record, Message) and record.channel_id in channels:
                topic = channels[record.channel_id].topic
                if ((wanted is None or topic in wanted) and (start_ns is None or record.log_time >= start_ns)
                        and (end_ns is None or record.log_time < end_ns)):
                    yield BagMessage(topic, record.data, record.log_time, record.publish_time)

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
        """Messages in log-time order (a salvaged file's in file order).

        Optionally only those on `topics`, and only log times in [start, end).
        """
        wanted = None if topics is None else list(topics)
        if wanted is not None:
            self.check_topics(wanted)
        for file in self._files:
            if file in self._salvaged:
                yield from self._salvaged_messages(file, wanted, start_ns, end_ns)
                continue
            try:
                with file.open('rb') as stream:
                    reader = make_reader(stream)
                    for _, channel, message in reader.iter_messages(
                            topics=wanted, starting_at=start_ns, ending_before=end_ns, log_time_order=True):
                        yield BagMessage(channel.topic, message.data, message.log_time, message.publish_time)
            except (McapError, ValueError, EOFError) as exc:
                raise BagError(f'{file}: corrupt MCAP data ({exc or type(exc).__name__})') from None
