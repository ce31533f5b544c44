"""tf2_msgs built here is the one a system Jazzy install has: same type hashes, same bytes on the wire.

Where the reference hashes come from (public generated ROS 2 sources, found by a code search whose index
names no repository for them, so the files are named here by what they are):
- TFMessage: rosidl_generator_c's `*__description.c` of two unrelated packages with a TFMessage field
  (`my_mesh_interfaces/msg/MeshTf`, `object_search_msgs/msg/ObjectMaskWithTf`), whose
  `tf2_msgs__msg__TFMessage__EXPECTED_HASH` is the hash of the system tf2_msgs they were built against
  (their debug builds assert it at run time), and a table of ROS 2 type hashes in an rmw_zenoh client;
- TF2Error: `tf2_msgs/msg/detail/tf2_error__description.c` of a tf2_msgs build (its `get_type_hash`).
The test does not rest on them alone: it also computes each hash from the definitions itself, per
REP-2011 (https://ros.org/reps/rep-2011.html, "Type hash"), with its own reading of the `.msg` files,
and compares with what rosidl generated here and with what the middleware announces in discovery.
"""
from __future__ import annotations

import hashlib
import json
from pathlib import Path
import re
import time

from ament_index_python.packages import get_package_share_directory
from geometry_msgs.msg import TransformStamped
import pytest
import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.serialization import deserialize_message

from tf2_msgs.msg import TF2Error, TFMessage

REFERENCE_HASHES = {
    'tf2_msgs/msg/TFMessage': 'RIHS01_e369d0f05a23ae52508854b66f6aa0437f3449d652e8cbf22d5abe85d020f087',
    'tf2_msgs/msg/TF2Error': 'RIHS01_db2485e7d6a0ec75bf087e058ee45df682acc3a621ca7780503d10aac141809a',
}

# REP-2011 / type_description_interfaces/msg/FieldType.msg: the value type's id, plus 48 for an array,
# 96 for a bounded and 144 for an unbounded sequence.
FIELD_TYPE_IDS = {
    'nested': 1, 'int8': 2, 'uint8': 3, 'int16': 4, 'uint16': 5, 'int32': 6, 'uint32': 7, 'int64': 8,
    'uint64': 9, 'float32': 10, 'float64': 11, 'char': 13, 'bool': 15, 'byte': 16, 'string': 17, 'wstring': 18,
}
ARRAY, BOUNDED_SEQUENCE, UNBOUNDED_SEQUENCE = 48, 96, 144
FIELD = re.compile(r'^(?P<type>[A-Za-z0-9_/]+)(?P<array>\[(?P<bound><=)?(?P<size>\d*)\])?\s+(?P<name>\w+)(?:\s+.*)?$')


def msg_path(type_name: str) -> Path:
    package, _, name = type_name.split('/')
    return Path(get_package_share_directory(package)) / 'msg' / f'{name}.msg'


def field_of(package: str, line: str) -> dict:
    """One field line of a .msg file as REP-2011's Field (without the default value, which is not hashed)."""
    match = FIELD.match(line)
    assert match, f'cannot read field line {line!r}'
    base, nested_name = match['type'], ''
    if base not in FIELD_TYPE_IDS:
        if base == 'Header':
            base = 'std_msgs/Header'
        owner, _, name = base.rpartition('/')
        nested_name, base = f'{owner or package}/msg/{name}', 'nested'
    type_id, capacity = FIELD_TYPE_IDS[base], 0
    if match['array'] is not None:
        if match['bound']:
            type_id, capacity = type_id + BOUNDED_SEQUENCE, int(match['size'])
        elif match['size']:
            type_id, capacity = type_id + ARRAY, int(match['size'])
        else:
            type_id += UNBOUNDED_SEQUENCE
    return {'name': match['name'],
            'type': {'type_id': type_id, 'capacity': capacity, 'string_capacity': 0, 'nested_type_name': nested_name}}


def individual_description(type_name: str) -> dict:
    package = type_name.split('/')[0]
    fields = []
    for raw in msg_path(type_name).read_text().splitlines():
        line = raw.split('#', 1)[0].strip()
        if line and not re.match(r'^\S+\s+[A-Z][A-Z0-9_]*\s*=', line):    # constants are not hashed
            fields.append(field_of(package, line))
    return {'type_name': type_name, 'fields': fields}


def rep2011_hash(type_name: str) -> str:
    """RIHS01: sha256 of the type description (the type and every type it references, sorted) as JSON."""
    return hash_of(individual_description(type_name))


def hash_of(top: dict) -> str:
    referenced: dict[str, dict] = {}
    queue = nested_names(top)
    while queue:
        name = queue.pop()
        if name not in referenced:
            referenced[name] = individual_description(name)
            queue += nested_names(referenced[name])
    description = {'type_description': top, 'referenced_type_descriptions': [referenced[n] for n in sorted(referenced)]}
    text = json.dumps(description, separators=(', ', ': '), ensure_ascii=True, sort_keys=False)
    return 'RIHS01_' + hashlib.sha256(text.encode()).hexdigest()


def nested_names(description: dict) -> list[str]:
    return [f['type']['nested_type_name'] for f in description['fields'] if f['type']['nested_type_name']]


def generated_hash(type_name: str) -> str:
    """The hash rosidl wrote for the type into the installed type-description JSON."""
    package, kind, name = type_name.split('/')
    data = json.loads((Path(get_package_share_directory(package)) / kind / f'{name}.json').read_text())
    return next(h['hash_string'] for h in data['type_hashes'] if h['type_name'] == type_name)


@pytest.mark.parametrize('type_name', sorted(REFERENCE_HASHES))
def test_type_hash_is_the_system_installs(type_name):
    assert rep2011_hash(type_name) == REFERENCE_HASHES[type_name]
    assert generated_hash(type_name) == REFERENCE_HASHES[type_name]


def test_the_hash_computation_tells_a_changed_definition_apart():
    """The independent computation is sensitive: a renamed field gives another hash."""
    original = individual_description('tf2_msgs/msg/TF2Error')
    assert [f['name'] for f in original['fields']] == ['error', 'error_string']
    assert original['fields'][0]['type']['type_id'] == FIELD_TYPE_IDS['uint8']
    assert hash_of(original) == REFERENCE_HASHES['tf2_msgs/msg/TF2Error']
    renamed = {**original, 'fields': [{**original['fields'][0], 'name': 'code'}, original['fields'][1]]}
    assert hash_of(renamed) != REFERENCE_HASHES['tf2_msgs/msg/TF2Error']


def test_tf2error_has_jazzys_error_codes():
    """Constants do not enter the hash: their names and values are checked on their own."""
    codes = ['NO_ERROR', 'LOOKUP_ERROR', 'CONNECTIVITY_ERROR', 'EXTRAPOLATION_ERROR', 'INVALID_ARGUMENT_ERROR',
             'TIMEOUT_ERROR', 'TRANSFORM_ERROR']
    assert [getattr(TF2Error, code) for code in codes] == list(range(7))


def test_a_published_tfmessage_reaches_a_raw_subscriber_and_decodes(ros_domain_id):
    context = rclpy.Context()
    rclpy.init(context=context)
    try:
        node = rclpy.create_node('tf2_msgs_test', context=context)
        received: list[bytes] = []
        node.create_subscription(TFMessage, '/tf_static', received.append, 10, raw=True)
        publisher = node.create_publisher(TFMessage, '/tf_static', 10)
        message = TFMessage(transforms=[_transform()])
        executor = SingleThreadedExecutor(context=context)
        executor.add_node(node)
        deadline = time.monotonic() + 10.0
        while not received:
            assert time.monotonic() < deadline, 'no TFMessage arrived within 10 s'
            publisher.publish(message)
            executor.spin_once(timeout_sec=0.1)
        assert isinstance(received[0], bytes)
        assert deserialize_message(received[0], TFMessage) == message
        # What a system install's subscriber compares: the hash the publisher announces in discovery.
        announced = node.get_publishers_info_by_topic('/tf_static')[0].topic_type_hash
        assert f'RIHS{announced.version:02d}_{announced.value.hex()}' == REFERENCE_HASHES['tf2_msgs/msg/TFMessage']
        node.destroy_node()
    finally:
        rclpy.shutdown(context=context)


def _transform() -> TransformStamped:
    transform = TransformStamped(child_frame_id='laser_link')
    transform.header.frame_id = 'camera_optical_frame'
    transform.header.stamp.sec = 12
    transform.transform.translation.x = 0.04
    transform.transform.rotation.z = 0.6
    transform.transform.rotation.w = 0.8
    return transform
