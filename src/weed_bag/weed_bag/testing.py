"""Test helpers for packages whose tests play or record bags: small bags, the bag tool, the bundled bags."""
from __future__ import annotations

from pathlib import Path

from rclpy.serialization import serialize_message
from std_msgs.msg import String

from weed_bag.reader import BagReader
from weed_bag.writer import BagWriter
from weed_common.ament import find_executable

BUNDLED_BAGS = Path(__file__).resolve().parents[3] / 'bags'
BUNDLED_BAG = BUNDLED_BAGS / 'cones_stereo'
RELIABLE = [{'history': 1, 'depth': 10, 'reliability': 1, 'durability': 2, 'liveliness': 1}]


def write_string_bag(path: Path, count: int, topic: str = '/in', *, start_ns: int = 1_000_000_000_000,
                     period_ns: int = 10_000_000, **writer_options) -> list[bytes]:
    """A bag of `count` std_msgs/String messages; returns their serialized bytes in order."""
    payloads = [serialize_message(String(data=f'message {i:04d} ' + 'x' * (i % 7))) for i in range(count)]
    with BagWriter(path, **writer_options) as bag:
        bag.add_topic(topic, 'std_msgs/msg/String', RELIABLE)
        for i, data in enumerate(payloads):
            bag.write(topic, data, start_ns + i * period_ns)
    return payloads


def bag_tool() -> str:
    return str(find_executable('weed_bag', 'bag'))


def messages_by_topic(path: Path) -> dict[str, list[bytes]]:
    found: dict[str, list[bytes]] = {}
    for message in BagReader(path).messages():
        found.setdefault(message.topic, []).append(message.data)
    return found
