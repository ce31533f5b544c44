"""The live view over ROS and WebSocket: the annotated image topic and the Foxglove bridge serving it.

A test peer plays the pipeline (left image, camera_info, targets, laser state, poses); the live view and
the bridge run as processes; a WebSocket client speaks the Foxglove protocol to the bridge, as the
Foxglove app does: it reads the advertised channels, subscribes, and decodes the CDR of the binary
message frames with rclpy.
"""
from __future__ import annotations

import importlib.util
import json
from pathlib import Path
import re
import time

from geometry_msgs.msg import PoseArray
import numpy as np
from rclpy.serialization import deserialize_message, serialize_message
from sensor_msgs.msg import CameraInfo, Image
import yaml

from weed_bringup import foxglove_bridge, foxglove_probe, live_view
from weed_bringup.foxglove_bridge import PARAMETERS as BRIDGE_PARAMETERS, Throttle, topic_and_type
from weed_bringup.foxglove_probe import FoxgloveClient
from weed_bringup.live_view import NewestFrame
from weed_common.ament import find_executable
from weed_common.testing import DiagnosticsPeer, Process
from weed_msgs.msg import LaserState, WeedTarget, WeedTargetArray

CONFIG = Path(__file__).resolve().parents[1] / 'config'
WIDTH, HEIGHT = 320, 200
IMAGE_RATE_HZ = 2.0


def test_yaml_defaults_match_the_declared_parameters():
    for name, module in (('live_view', live_view), ('foxglove_bridge', foxglove_bridge)):
        values = yaml.safe_load((CONFIG / f'{name}.yaml').read_text())[name]['ros__parameters']
        assert values == {spec.name: spec.default for spec in module.PARAMETERS}, name
    bridge = yaml.safe_load((CONFIG / 'foxglove_bridge.yaml').read_text())['foxglove_bridge']['ros__parameters']
    assert bridge['host'] == '127.0.0.1' and bridge['port'] == 8765   # this machine only, Foxglove's usual port


def test_the_layout_shows_what_the_bridge_serves():
    layout = json.loads((CONFIG / 'foxglove_layout.json').read_text())
    panels = layout['configById']
    topics = [foxglove_bridge.topic_and_type(entry)[0] for entry in foxglove_bridge.SERVED_TOPICS]
    served = {t if t.startswith('/') else f'/{t}' for t in topics}
    shown = {panels['Image!weedbot_view']['imageMode']['imageTopic'], panels['RawMessages!weedbot_laser']['topicPath'],
             panels['DiagnosticSummary!weedbot_nodes']['topicToRender'], *panels['3D!weedbot_targets']['topics']}
    assert shown == {'/view/annotated', '/laser/state', '/diagnostics', '/weeds/markers', '/weeds/poses'} <= served

    def leaves(node):
        return [node] if isinstance(node, str) else leaves(node['first']) + leaves(node['second'])

    assert sorted(leaves(layout['layout'])) == sorted(panels)   # every panel configured is on screen


def test_topics_are_given_with_their_types():
    assert topic_and_type('/tf_static:tf2_msgs/msg/TFMessage') == ('/tf_static', 'tf2_msgs/msg/TFMessage')
    check = next(p for p in BRIDGE_PARAMETERS if p.name == 'topics').problem
    assert check(['laser/state:weed_msgs/msg/LaserState']) is None
    assert 'is not TOPIC:TYPE' in check(['laser/state'])
    assert 'is not a message type name' in check(['laser/state:LaserState'])


def test_images_are_throttled_to_the_rate_the_newest_of_a_burst_going_out_last():
    throttle = Throttle(period_ns=500)
    assert throttle.offer(b'a', 0) == b'a'
    assert throttle.offer(b'b', 100) is None and throttle.offer(b'c', 200) is None   # b is replaced by c
    assert throttle.due(499) is None and throttle.due(500) == b'c' and throttle.due(1500) is None
    assert throttle.offer(b'd', 900) is None and throttle.due(1000) == b'd'          # 500 after c went out
    assert throttle.offer(b'e', 1600) == b'e' and throttle.dropped == 1
    # The live view's drawing: a frame that comes while one waits replaces it.
    pending = NewestFrame()
    assert not pending.put('frame 1') and pending.put('frame 2')   # frame 1 was never drawn
    assert pending.take() == 'frame 2'
    pending.close()
    assert pending.take() is None


def start(executable: str, env, *parameters: str) -> Process:
    return Process([find_executable('weed_bringup', executable), '--ros-args',
                    *(item for p in parameters for item in ('-p', p))], env)


class FakePipeline:
    """What the graph publishes for a frame: the left image and camera_info, targets, laser state, poses."""

    def __init__(self, peer: DiagnosticsPeer) -> None:
        self.peer = peer
        self.image = peer.publisher(Image, '/stereo/left/image_rect')
        self.info = peer.publisher(CameraInfo, '/stereo/left/camera_info')
        self.targets = peer.publisher(WeedTargetArray, '/weeds/targets')
        self.laser = peer.publisher(LaserState, '/laser/state')
        self.poses = peer.publisher(PoseArray, '/weeds/poses')
        self.stamps: list[int] = []

    def frame(self) -> None:
        stamp = 1_000_000_000 + 100_000_000 * len(self.stamps)
        self.stamps.append(stamp)
        image = Image(height=HEIGHT, width=WIDTH, encoding='rgb8', step=3 * WIDTH,
                      data=bytes(np.full((HEIGHT, WIDTH, 3), 60, np.uint8)))
        info = CameraInfo(height=HEIGHT, width=WIDTH, p=[190.0, 0, 159.5, 0, 0, 190.0, 99.5, 0, 0, 0, 1, 0])
        targets = WeedTargetArray(targets=[WeedTarget(track_id=7, label='crabgrass', score=0.9, x_min=140.0,
                                                      y_min=80.0, x_max=180.0, y_max=120.0, depth=0.3)])
        targets.targets[0].position_camera.z = 0.3   # on the optical axis: the image centre
        for message in (image, info, targets):
            message.header.stamp.sec, message.header.stamp.nanosec = divmod(stamp, 1_000_000_000)
            message.header.frame_id = 'left_optical_frame'
        self.info.publish(info)
        self.image.publish(serialize_message(image))
        self.laser.publish(LaserState(lifecycle_state=3, armed=True, has_target=True, target_id=7))
        self.poses.publish(PoseArray())
        self.peer.executor.spin_once(timeout_sec=0.02)   # the image before its targets, as in the graph
        self.targets.publish(targets)


def test_a_foxglove_client_gets_the_channels_and_decodes_the_targets_and_the_annotated_image(env, capsys):
    view = start('live_view', env, 'scale:=0.5')
    bridge = start('foxglove_bridge', env, 'port:=0', f'max_image_rate_hz:={IMAGE_RATE_HZ}')
    host, port = re.search(r'Foxglove WebSocket server on ws://([\d.]+):(\d+)', bridge.wait_for_line(
        'Foxglove WebSocket server on')).groups()
    assert host == '127.0.0.1'   # localhost unless told otherwise
    with FoxgloveClient.connect(f'ws://{host}:{port}') as client, DiagnosticsPeer() as peer:
        assert client.socket.subprotocol == 'foxglove.sdk.v1'
        pipeline = FakePipeline(peer)
        expected = {'/view/annotated': 'sensor_msgs/msg/Image', '/weeds/targets': 'weed_msgs/msg/WeedTargetArray',
                    '/laser/state': 'weed_msgs/msg/LaserState', '/weeds/poses': 'geometry_msgs/msg/PoseArray',
                    '/diagnostics': 'diagnostic_msgs/msg/DiagnosticArray'}

        def advertised() -> bool:
            client.read()
            return set(expected) <= set(client.channels)

        peer.spin_until(advertised, timeout=30, each=pipeline.frame, explain=lambda: f'{list(client.channels)}')
        for topic, type_name in expected.items():
            channel = client.channels[topic]
            assert (channel['schemaName'], channel['encoding'], channel['schemaEncoding']) == (type_name, 'cdr',
                                                                                               'ros2msg')
        assert 'MSG: weed_msgs/WeedTarget\n' in client.channels['/weeds/targets']['schema']   # the full definition
        # Served with no publisher of it yet, where its type is installed (the workspace's tf2_msgs).
        assert ('/tf_static' in client.channels) == (importlib.util.find_spec('tf2_msgs') is not None)
        # Nobody watches the poses: the bridge has not subscribed to them.
        assert pipeline.poses.get_subscription_count() == 0

        subscriptions = {1: '/weeds/targets', 2: '/view/annotated', 3: '/weeds/poses'}
        client.subscribe(subscriptions)

        def received() -> bool:
            client.read()
            return all(client.frames.get(i) for i in subscriptions)

        peer.spin_until(received, timeout=30, each=pipeline.frame, explain=lambda: f'{list(client.frames)}')
        assert pipeline.poses.get_subscription_count() == 1
        targets = deserialize_message(client.frames[1][-1], WeedTargetArray)
        assert [(t.track_id, t.label) for t in targets.targets] == [(7, 'crabgrass')]
        assert targets.header.stamp.sec * 1_000_000_000 + targets.header.stamp.nanosec in pipeline.stamps
        image = deserialize_message(client.frames[2][-1], Image)
        assert (image.width, image.height, image.encoding) == (WIDTH // 2, HEIGHT // 2, 'rgb8')
        pixels = np.frombuffer(bytes(image.data), np.uint8).reshape(HEIGHT // 2, WIDTH // 2, 3)
        centre = pixels[47:54, 77:84]
        assert ((centre[..., 0] > 200) & (centre[..., 1] < 60)).any()   # the aim cross of track 7, at the centre
        assert image.header.stamp.sec * 1_000_000_000 + image.header.stamp.nanosec in pipeline.stamps

        # At most IMAGE_RATE_HZ images a second, while every targets message goes out.
        images, arrays, started = len(client.frames[2]), len(client.frames[1]), time.monotonic()
        peer.spin_until(lambda: time.monotonic() - started > 3.0, timeout=10,
                        each=lambda: (pipeline.frame(), client.read(), time.sleep(0.05)))
        sent_images = len(client.frames[2]) - images
        assert 1 <= sent_images <= IMAGE_RATE_HZ * (time.monotonic() - started) + 2
        assert len(client.frames[1]) - arrays > sent_images
        # Once the frames stop, the newest one is what the viewer is left with (not the first of the last burst).
        quiet = time.monotonic()
        peer.spin_until(lambda: time.monotonic() - quiet > 2.0, timeout=10, each=client.read)
        newest = deserialize_message(client.frames[2][-1], Image).header.stamp
        assert newest.sec * 1_000_000_000 + newest.nanosec == pipeline.stamps[-1]

        # The client leaves the poses: the bridge drops its subscription.
        client.send(op='unsubscribe', subscriptionIds=[3])
        peer.spin_until(lambda: pipeline.poses.get_subscription_count() == 0, timeout=10)
        # The command-line probe sees the same channels and counts what it receives.
        for _ in range(3):
            pipeline.frame()
        capsys.readouterr()
        assert foxglove_probe.main(['--url', f'ws://{host}:{port}', '--duration', '1.5']) == 0
        probed = capsys.readouterr().out
        assert '(foxglove.sdk.v1)' in probed and '/weeds/targets [weed_msgs/msg/WeedTargetArray]: ' in probed
    assert bridge.stop() == 0, bridge.output
    assert view.stop() == 0, view.output
    assert 'a client watches /weeds/poses: subscribed' in bridge.output
