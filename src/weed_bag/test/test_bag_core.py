"""The bag format without ROS running: definitions, metadata, write/read, other readers."""
from __future__ import annotations

import shutil

from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
import pytest
from rclpy.serialization import deserialize_message, serialize_message
from rosbags.highlevel import AnyReader
from rosbags.rosbag2 import StoragePlugin
from rosbags.rosbag2 import Writer as RosbagsWriter
from rosbags.typesys import get_types_from_msg, get_typestore, Stores
from sensor_msgs.msg import Image

from weed_bag import BagError, BagReader, BagWriter, read_metadata
from weed_bag.metadata import dump_qos_profiles, parse_qos_profiles
from weed_bag.testing import RELIABLE, write_string_bag
from weed_bag.types import message_definition, type_hash


def test_definition_holds_every_dependency_once_and_parses():
    text = message_definition('stereo_msgs/msg/DisparityImage')
    assert text.count('MSG: sensor_msgs/Image') == 1
    assert text.count('MSG: std_msgs/Header') == 1
    assert 'MSG: builtin_interfaces/Time' in text
    assert 'MSG: sensor_msgs/RegionOfInterest' in text
    # rosbags parses the same layout rosbag2 writes, and finds the same fields it knows.
    store = get_typestore(Stores.ROS2_JAZZY)
    first, *_ = text.split('=' * 80)
    ours = get_types_from_msg(first, 'stereo_msgs/msg/DisparityImage')['stereo_msgs/msg/DisparityImage']
    assert [f[0] for f in ours[1]] == [f[0] for f in store.fielddefs['stereo_msgs/msg/DisparityImage'][1]]


def test_type_hash_is_rosidl_hash():
    store = get_typestore(Stores.ROS2_JAZZY)
    assert type_hash('sensor_msgs/msg/Image') == store.hash_rihs01('sensor_msgs/msg/Image')


def test_unknown_type_is_a_clear_error():
    with pytest.raises(BagError, match="unknown message type 'nope_msgs/msg/Thing'"):
        message_definition('nope_msgs/msg/Thing')
    with pytest.raises(BagError, match='no Missing.msg'):
        message_definition('std_msgs/msg/Missing')


def test_qos_string_and_list_forms_agree():
    v8 = dump_qos_profiles(RELIABLE)
    assert isinstance(v8, str) and 'reliability: 1' in v8
    v9 = [{'history': 'keep_last', 'depth': 10, 'reliability': 'reliable', 'durability': 'volatile',
           'liveliness': 'automatic'}]
    assert parse_qos_profiles(v8) == parse_qos_profiles(v9)


def test_round_trip_keeps_bytes_order_and_metadata(tmp_path):
    payloads = write_string_bag(tmp_path / 'bag', 120)
    reader = BagReader(tmp_path / 'bag')
    messages = list(reader.messages())
    assert [m.data for m in messages] == payloads
    assert [m.log_time_ns for m in messages] == sorted(m.log_time_ns for m in messages)
    meta = read_metadata(tmp_path / 'bag')
    assert meta.version == 8 and meta.message_count == 120
    assert meta.topic('/in').message_count == 120
    assert meta.duration_ns == 119 * 10_000_000


def test_split_by_size_and_by_duration(tmp_path):
    payloads = write_string_bag(tmp_path / 'sized', 300, compression='none', chunk_size=512, max_file_bytes=4096)
    reader = BagReader(tmp_path / 'sized')
    assert len(reader.metadata.files) > 2
    assert sum(f.message_count for f in reader.metadata.files) == 300
    assert [m.data for m in reader.messages()] == payloads

    write_string_bag(tmp_path / 'timed', 100, period_ns=100_000_000, max_file_duration_ns=2_000_000_000)
    timed = BagReader(tmp_path / 'timed')
    assert [f.message_count for f in timed.metadata.files] == [20, 20, 20, 20, 20]


def test_time_window_and_topic_filter(tmp_path):
    write_string_bag(tmp_path / 'bag', 50)
    reader = BagReader(tmp_path / 'bag')
    start = reader.metadata.starting_time_ns
    window = list(reader.messages(['/in'], start + 100_000_000, start + 200_000_000))
    assert len(window) == 10
    with pytest.raises(BagError, match=r'topic\(s\) not in the bag: /missing'):
        list(reader.messages(['/missing']))


def test_readable_by_rosbags_and_by_mcap(tmp_path, bundled_bag):
    with AnyReader([bundled_bag]) as reader:
        connections = {c.topic: c for c in reader.connections}
        assert connections['/stereo/left/image_rect'].msgtype == 'sensor_msgs/msg/Image'
        count = 0
        for connection, _, raw in reader.messages():
            message = reader.deserialize(raw, connection.msgtype)
            count += 1
            if connection.topic == '/stereo/right/camera_info':
                assert message.p[3] < 0  # right camera: P[3] = -fx * B
        assert count == 50
    mcap_file = next(bundled_bag.glob('*.mcap'))
    with mcap_file.open('rb') as stream:
        decoded = list(make_reader(stream, decoder_factories=[DecoderFactory()]).iter_decoded_messages(
            topics=['/stereo/left/image_rect']))
    assert len(decoded) == 10
    assert decoded[0].decoded_message.encoding == 'mono8'
    assert decoded[0].schema.encoding == 'ros2msg'


def test_reads_bags_in_rosbag2_jazzy_layout(tmp_path):
    """The rosbags library writes metadata version 9 and channels as rosbag2 does for Jazzy."""
    store = get_typestore(Stores.ROS2_JAZZY)
    path = tmp_path / 'jazzy'
    image = Image(height=1, width=4, encoding='mono8', step=4, data=bytes([1, 2, 3, 4]))
    data = serialize_message(image)
    with RosbagsWriter(path, version=9, storage_plugin=StoragePlugin.MCAP) as writer:
        connection = writer.add_connection('/camera/image', 'sensor_msgs/msg/Image', typestore=store)
        for i in range(5):
            writer.write(connection, 1000 + i, data)
    reader = BagReader(path)
    assert reader.metadata.version == 9
    assert reader.topics['/camera/image'].type == 'sensor_msgs/msg/Image'
    messages = list(reader.messages())
    assert len(messages) == 5 and all(m.data == data for m in messages)
    assert deserialize_message(messages[0].data, Image).data.tobytes() == bytes([1, 2, 3, 4])


def test_missing_truncated_and_incomplete_bags_fail_clearly(tmp_path):
    with pytest.raises(BagError, match='no such bag'):
        BagReader(tmp_path / 'absent')
    write_string_bag(tmp_path / 'bag', 400)
    mcap_file = next((tmp_path / 'bag').glob('*.mcap'))
    truncated = tmp_path / 'truncated'
    shutil.copytree(tmp_path / 'bag', truncated)
    cut = truncated / mcap_file.name
    cut.write_bytes(cut.read_bytes()[: cut.stat().st_size // 2])
    with pytest.raises(BagError, match='truncated'):
        BagReader(truncated)
    (tmp_path / 'bag' / 'metadata.yaml').unlink()
    with pytest.raises(BagError, match='no metadata.yaml'):
        BagReader(tmp_path / 'bag')
    assert len(list(BagReader(mcap_file).messages())) == 400  # a lone .mcap file still reads


def test_writer_refuses_existing_output_and_type_change(tmp_path):
    write_string_bag(tmp_path / 'bag', 1)
    with pytest.raises(BagError, match='already exists'):
        BagWriter(tmp_path / 'bag')
    with BagWriter(tmp_path / 'other') as bag:
        bag.add_topic('/x', 'std_msgs/msg/String')
        with pytest.raises(BagError, match='already in the bag as std_msgs/msg/String'):
            bag.add_topic('/x', 'sensor_msgs/msg/Image')
