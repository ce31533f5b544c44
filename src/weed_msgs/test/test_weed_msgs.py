"""weed_msgs: generated, serialisable, bag-ready, and every field documented."""
from __future__ import annotations

from pathlib import Path

import pytest
from rclpy.serialization import deserialize_message, serialize_message

from weed_bag.types import message_definition
from weed_msgs.msg import LaserState, WeedDetection, WeedDetectionArray, WeedTarget, WeedTargetArray

MSG_DIR = Path(__file__).resolve().parents[1] / 'msg'
SRV_DIR = Path(__file__).resolve().parents[1] / 'srv'


# Values exactly representable in float32, so equality after a round trip is exact.
def test_target_array_round_trips_through_cdr():
    target = WeedTarget(track_id=7, class_id=2, label='canada_thistle', score=0.875,
                        x_min=10.0, y_min=20.0, x_max=50.5, y_max=80.25, depth=0.3125, depth_spread=0.00390625)
    target.position_camera.x, target.position_camera.z = 0.012, 0.31
    target.position_laser.y = -0.05
    target.velocity.x = 0.125
    target.age.nanosec = 85_000_000
    array = WeedTargetArray(laser_frame_id='laser_link', targets=[target])
    array.header.frame_id = 'oak_left_camera_optical_frame'
    decoded = deserialize_message(serialize_message(array), WeedTargetArray)
    assert decoded == array


def test_detection_array_and_laser_state_round_trip():
    detections = WeedDetectionArray(image_width=1280, image_height=800, detections=[
        WeedDetection(class_id=0, label='crabgrass', score=0.5, x_min=1.0, y_min=2.0, x_max=3.0, y_max=4.0)])
    assert deserialize_message(serialize_message(detections), WeedDetectionArray) == detections
    state = LaserState(lifecycle_state=3, armed=True, has_target=True, target_id=7, pan=0.125, tilt=-0.25,
                       fault_code=LaserState.FAULT_HEARTBEAT_TIMEOUT, fault_text='no heartbeat for 0.5 s')
    assert deserialize_message(serialize_message(state), LaserState) == state


def test_the_calibration_service_round_trips_through_cdr():
    from weed_msgs.srv import CalibrationBeam

    request = CalibrationBeam.Request(command=CalibrationBeam.Request.PULSE, duration_s=0.25)
    assert deserialize_message(serialize_message(request), CalibrationBeam.Request) == request
    response = CalibrationBeam.Response(success=False, message='the interlock is open', settle_s=0.125)
    response.beam_from.sec, response.beam_until.sec = 7, 8
    assert deserialize_message(serialize_message(response), CalibrationBeam.Response) == response


def test_bag_definition_includes_dependencies():
    text = message_definition('weed_msgs/msg/WeedTargetArray')
    for dependency in ('weed_msgs/WeedTarget', 'geometry_msgs/Point', 'geometry_msgs/Vector3',
                       'builtin_interfaces/Duration', 'std_msgs/Header'):
        assert f'MSG: {dependency}\n' in text


@pytest.mark.parametrize('path', sorted([*MSG_DIR.glob('*.msg'), *SRV_DIR.glob('*.srv')]), ids=lambda p: p.name)
def test_every_field_is_documented(path):
    """A comment line (or block) above each field, or one at its end, says what it is."""
    undocumented = []
    commented = False  # a comment block documents the fields below it, up to a blank line
    for line in path.read_text().splitlines():
        stripped = line.strip()
        if not stripped or stripped == '---':   # a blank line, or a service's request/response separator
            commented = False
        elif stripped.startswith('#'):
            commented = True
        elif not commented and '#' not in stripped:
            undocumented.append(stripped)
    assert not undocumented, f'{path.name}: fields without a comment: {undocumented}'
