"""Truth detector node: the detector node's topics and message, made from the simulator's ground truth.

In the field trial it takes the detector node's place (`--detector truth`), so that what the rest of
the loop costs (timing, tracking, prediction, the laser driver) can be told from what the detector costs.

Subscribes `image` (sensor_msgs/Image, the left image the detector would see; only its header is used),
`ground_truth/targets` (weed_msgs/WeedTargetArray of the simulator camera node, one per capture with the
capture's stamp) and `camera_info` (sensor_msgs/CameraInfo of the left rectified camera). Publishes
`detections` (weed_msgs/WeedDetectionArray with the image's header), one detection per true plant of the
image's capture: its class and label (crops are the class `crop`, as the detector reports them), score 1,
its tight box, and the true base projected into the image as the base keypoint (confidence 1; a base
outside the image gives the box centre with confidence 0, as a detector without a keypoint).

The image and its truth come from one capture by different topics, in either order: an image waits
(at most `truth_wait_s`, `max_pending_images` at a time) for the truth of its stamp, and the first images
for the first camera_info; one whose truth does not come in time is dropped and counted on /diagnostics.
Every other image gets its detections (an empty array where the truth has no plant): the frame gate in
front of the pipeline lets the next frame in only when the current one has come out at the end.
"""
from __future__ import annotations

from collections import deque
import time
from typing import Any

from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from sensor_msgs.msg import CameraInfo, Image

from weed_common.cdr import CdrError, decode_image, ImageView
from weed_common.diagnostics import NodeDiagnostics
from weed_common.images import ros_header
from weed_common.node_main import main_for
from weed_common.parameters import declare_parameters, Parameter
from weed_common.qos import overridable, publisher_qos, sensor_qos
from weed_common.stereo import OAK_D_SR, RectifiedStereo
from weed_common.sync import stamp_ns
from weed_msgs.msg import WeedDetection, WeedDetectionArray, WeedTargetArray
from weed_sim.camera_node import LATCHED_QOS

PARAMETERS = [
    Parameter('truth_wait_s', 2.0, 'How long an image waits for the truth of its stamp (and the first '
              'camera_info) before it is dropped (s).', minimum=0.0, maximum=60.0, read_only=True),
    Parameter('max_pending_images', 10, 'Most images waiting for their truth at a time; a newer one pushes the '
              'oldest out (dropped).', minimum=1, maximum=1000, read_only=True),
    Parameter('truth_keep_s', 5.0, 'Truth older than the newest stamp seen (image or truth) by this much is '
              'forgotten (s).', minimum=0.1, maximum=600.0, read_only=True),
]
# How often waiting images are checked against truth_wait_s (s, steady clock).
EXPIRY_PERIOD_S = 0.1
DROPPED = 'images dropped (no truth or camera_info)'


class TruthMatcher:
    """Images paired with the truth of their stamp, whichever arrives first; ROS-free.

    Truth is kept by stamp for `keep_ns` behind the newest stamp seen. Every image waits until `take_ready`
    hands it out with its truth; one that has waited longer than `wait_ns` (on the caller's clock), or is
    pushed out by newer ones beyond `max_pending`, is dropped.
    """

    def __init__(self, wait_ns: int, max_pending: int, keep_ns: int) -> None:
        self.wait_ns, self.max_pending, self.keep_ns = wait_ns, max_pending, keep_ns
        self._truth: dict[int, Any] = {}
        self._pending: deque[tuple[int, int, Any]] = deque()   # (stamp, arrival, image), in arrival order
        self._newest_ns: int | None = None
        self.dropped = 0
        self._dropped_taken = 0

    @property
    def pending(self) -> int:
        return len(self._pending)

    @property
    def truth_stamps(self) -> int:
        return len(self._truth)

    def add_truth(self, stamp: int, truth: Any) -> None:
        """Keep a capture's truth (unless it is older than keep_ns behind the newest stamp)."""
        self._seen(stamp)
        if stamp >= self._newest_ns - self.keep_ns:
            self._truth[stamp] = truth

    def add_image(self, stamp: int, image: Any, now_ns: int) -> None:
        """Let an image wait for its truth; the oldest waiting one is dropped beyond max_pending."""
        self._seen(stamp)
        self._pending.append((stamp, now_ns, image))
        if len(self._pending) > self.max_pending:
            self._pending.popleft()
            self.dropped += 1

    def take_ready(self) -> list[tuple[Any, Any, int]]:
        """(image, truth, arrival of the image) of each waiting image whose truth is here, in arrival order."""
        ready = [(image, self._truth[stamp], arrival) for stamp, arrival, image in self._pending
                 if stamp in self._truth]
        if ready:
            self._pending = deque(entry for entry in self._pending if entry[0] not in self._truth)
        return ready

    def expire(self, now_ns: int) -> None:
        """Drop the images that have waited longer than wait_ns."""
        while self._pending and now_ns - self._pending[0][1] > self.wait_ns:
            self._pending.popleft()
            self.dropped += 1

    def take_dropped(self) -> int:
        """Images dropped since the last call: what a node adds to its /diagnostics count."""
        new, self._dropped_taken = self.dropped - self._dropped_taken, self.dropped
        return new

    def _seen(self, stamp: int) -> None:
        if self._newest_ns is None or stamp > self._newest_ns:
            self._newest_ns = stamp
            oldest_kept = stamp - self.keep_ns
            for old in [kept for kept in self._truth if kept < oldest_kept]:
                del self._truth[old]


def truth_detection(target, stereo: RectifiedStereo, width: int, height: int) -> WeedDetection:
    """A true plant (a weed_msgs/WeedTarget of the truth) as a perfect detector with the base keypoint sees it."""
    p = target.position_camera
    seen = p.z > 0
    if seen:
        # + 0.5: from the projection's pixel-centre coordinates to the edge coordinates of boxes and keypoints.
        base_x, base_y = stereo.project((p.x, p.y, p.z)) + 0.5
        seen = 0 <= base_x < width and 0 <= base_y < height
    if not seen:
        base_x, base_y = (target.x_min + target.x_max) / 2, (target.y_min + target.y_max) / 2
    return WeedDetection(class_id=target.class_id, label=target.label, score=1.0, x_min=target.x_min,
                         y_min=target.y_min, x_max=target.x_max, y_max=target.y_max, base_x=float(base_x),
                         base_y=float(base_y), base_confidence=1.0 if seen else 0.0)


class TruthDetectorNode(Node):
    def __init__(self) -> None:
        super().__init__('truth_detector')
        self.params = p = declare_parameters(self, PARAMETERS)
        self.matcher = TruthMatcher(round(p['truth_wait_s'] * 1e9), p['max_pending_images'],
                                    round(p['truth_keep_s'] * 1e9))
        self.stereo: RectifiedStereo | None = None   # from the first valid camera_info on
        self.diagnostics = NodeDiagnostics(self)
        self.diagnostics.set_value('model', 'ground truth (weed_sim)')
        self.publisher = self.create_publisher(WeedDetectionArray, 'detections', publisher_qos(),
                                               qos_overriding_options=overridable())
        # Raw: only the image's header and size are read, not its pixels (weed_common.cdr).
        self.create_subscription(Image, 'image', self.on_image, sensor_qos(depth=1),
                                 qos_overriding_options=overridable(), raw=True)
        self.create_subscription(WeedTargetArray, 'ground_truth/targets', self.on_truth, LATCHED_QOS)
        self.create_subscription(CameraInfo, 'camera_info', self.on_camera_info, sensor_qos(depth=1),
                                 qos_overriding_options=overridable())
        self.create_timer(EXPIRY_PERIOD_S, self.publish_ready, clock=Clock(clock_type=ClockType.STEADY_TIME))
        self.get_logger().info(f'truth detector: boxes and bases from {self.resolve_topic_name("ground_truth/targets")}'
                               f', an image waits up to {p["truth_wait_s"]:g} s for its truth')

    def on_camera_info(self, msg: CameraInfo) -> None:
        self.diagnostics.count('camera infos in')
        try:
            # Projecting into the left view does not involve the baseline, which a left CameraInfo lacks.
            self.stereo = RectifiedStereo.from_left_camera_info(msg, OAK_D_SR.baseline_m)
        except ValueError as exc:
            self.diagnostics.error('bad camera_info', f'ignored a camera_info: {exc}')
            return
        self.publish_ready()

    def on_truth(self, msg: WeedTargetArray) -> None:
        self.diagnostics.count('truth arrays in')
        self.matcher.add_truth(stamp_ns(msg.header), msg)
        self.publish_ready()

    def on_image(self, data: bytes) -> None:
        self.diagnostics.count('images in')
        try:
            msg = decode_image(data)
        except CdrError as exc:
            self.diagnostics.error('bad images', f'skipped an image: {exc}')
            return
        self.matcher.add_image(stamp_ns(msg.header), msg, time.monotonic_ns())
        self.publish_ready()

    def publish_ready(self) -> None:
        """Publish the detections of every waiting image whose truth is here, once the camera is known."""
        now_ns = time.monotonic_ns()
        self.matcher.expire(now_ns)
        if self.stereo is not None:
            for image, truth, arrival in self.matcher.take_ready():
                self.diagnostics.duration('truth wait', (now_ns - arrival) / 1e6)
                self.publish(image, truth)
        dropped = self.matcher.take_dropped()
        if dropped:
            self.diagnostics.count(DROPPED, dropped)
        self.diagnostics.set_value('images waiting', self.matcher.pending)
        self.diagnostics.set_value('truth stamps held', self.matcher.truth_stamps)

    def publish(self, image: ImageView, truth: WeedTargetArray) -> None:
        out = WeedDetectionArray(header=ros_header(image.header), image_width=image.width, image_height=image.height)
        out.detections = [truth_detection(target, self.stereo, image.width, image.height)
                          for target in [*truth.targets, *truth.crops]]
        self.publisher.publish(out)
        self.diagnostics.count('detection arrays out')
        self.diagnostics.latency(stamp_ns(image.header))


main = main_for(TruthDetectorNode)
