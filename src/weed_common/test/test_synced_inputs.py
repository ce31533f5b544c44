"""Stamp-synchronised subscriptions: sets to one callback, drops counted, late subscribers lose nothing.

Two participants in this process (two rclpy contexts) on the test's own domain: a publishing stage and a
node with SyncedInputs.
"""
from __future__ import annotations

from collections.abc import Callable, Iterator
import contextlib
import time

import numpy as np
import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import CameraInfo, Image

from weed_common.cdr import decode_image, Header, ImageView
from weed_common.diagnostics import NodeDiagnostics
from weed_common.images import image_bytes, image_to_numpy
from weed_common.synced_inputs import SyncedInput, SyncedInputs

SECOND = 1_000_000_000
TOPICS = ('/left/camera_info', '/right/camera_info')


def qos(durability: DurabilityPolicy) -> QoSProfile:
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10, reliability=ReliabilityPolicy.RELIABLE,
                      durability=durability)


def stamped(stamp_ns: int) -> CameraInfo:
    message = CameraInfo(width=3, height=2)
    message.header.stamp.sec, message.header.stamp.nanosec = divmod(stamp_ns, SECOND)
    return message


@contextlib.contextmanager
def participant(name: str) -> Iterator[tuple[rclpy.node.Node, SingleThreadedExecutor]]:
    context = rclpy.Context()
    rclpy.init(context=context)
    node = rclpy.create_node(name, context=context)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)
    try:
        yield node, executor
    finally:
        node.destroy_node()
        rclpy.shutdown(context=context)


def spin_until(done: Callable[[], bool], *executors: SingleThreadedExecutor, timeout: float = 10.0) -> None:
    deadline = time.monotonic() + timeout
    while not done():
        assert time.monotonic() < deadline, 'timed out'
        for executor in executors:
            executor.spin_once(timeout_sec=0.02)


class Receiver:
    """A node whose two inputs are paired by stamp; the stamps of the sets it got, in order."""

    def __init__(self, node: rclpy.node.Node) -> None:
        self.sets: list[int] = []
        self.inputs = SyncedInputs(node, NodeDiagnostics(node), [
            SyncedInput(CameraInfo, topic, qos(DurabilityPolicy.BEST_AVAILABLE), f'{topic} in') for topic in TOPICS
        ], self.on_set)
        self.inputs.subscribe()

    def on_set(self, left: CameraInfo, right: CameraInfo) -> None:
        assert left.header.stamp == right.header.stamp
        self.sets.append(left.header.stamp.sec)


def test_a_subscriber_that_comes_after_the_frames_still_gets_them_from_a_stage_that_keeps_them(ros_domain_id):
    # What a lossless replay does when discovery is slow: the stage publishes before the next one has matched.
    with participant('stage') as (stage, stage_executor):
        publishers = [stage.create_publisher(CameraInfo, topic, qos(DurabilityPolicy.TRANSIENT_LOCAL))
                      for topic in TOPICS]
        for second in (1, 2, 3):
            for publisher in publishers:
                publisher.publish(stamped(second * SECOND))
        with participant('receiver') as (node, executor):
            receiver = Receiver(node)
            spin_until(lambda: len(receiver.sets) == 3, stage_executor, executor)
            assert receiver.sets == [1, 2, 3] and receiver.inputs.sync.counters.dropped == 0


def test_a_publisher_that_keeps_nothing_is_matched_too_and_unpaired_messages_are_counted(ros_domain_id):
    # A bag player, say: a transient-local subscription would not match it.
    with participant('receiver') as (node, executor), participant('player') as (player, player_executor):
        receiver = Receiver(node)
        left, right = (player.create_publisher(CameraInfo, topic, qos(DurabilityPolicy.VOLATILE)) for topic in TOPICS)
        spin_until(lambda: left.get_subscription_count() and right.get_subscription_count(), executor,
                   player_executor)
        left.publish(stamped(1 * SECOND))      # its right partner never comes
        left.publish(stamped(2 * SECOND))
        right.publish(stamped(2 * SECOND))
        spin_until(lambda: receiver.sets == [2], executor, player_executor)
        assert receiver.inputs.sync.counters.unpaired == 1


def test_a_decoded_input_gets_views_and_drops_bytes_it_cannot_read_as_bad_input(ros_domain_id):
    errors: list[tuple[str, str]] = []
    sets: list[tuple[ImageView, CameraInfo]] = []
    with participant('receiver') as (node, executor), participant('camera') as (camera, camera_executor):
        diagnostics = NodeDiagnostics(node)
        diagnostics.error = lambda name, text: errors.append((name, text))
        SyncedInputs(node, diagnostics, [
            SyncedInput(Image, '/image', qos(DurabilityPolicy.VOLATILE), decode=decode_image),
            SyncedInput(CameraInfo, '/camera_info', qos(DurabilityPolicy.VOLATILE)),
        ], lambda image, info: sets.append((image, info))).subscribe()
        images = camera.create_publisher(Image, '/image', qos(DurabilityPolicy.VOLATILE))
        infos = camera.create_publisher(CameraInfo, '/camera_info', qos(DurabilityPolicy.VOLATILE))
        spin_until(lambda: images.get_subscription_count() and infos.get_subscription_count(), executor,
                   camera_executor)
        images.publish(b'\x00\x01\x00\x00' + bytes(6))   # a stamp and no more
        images.publish(image_bytes(np.full((2, 3), 7, np.uint8), 'mono8', Header.at(SECOND, 'left')))
        infos.publish(stamped(SECOND))
        spin_until(lambda: sets, executor, camera_executor)
        image, info = sets[0]
        assert isinstance(image, ImageView) and image.header.frame_id == 'left'
        assert image_to_numpy(image).tolist() == [[7, 7, 7], [7, 7, 7]]
        assert errors and errors[0][0] == 'bad input' and 'ends inside header.stamp' in errors[0][1], errors
