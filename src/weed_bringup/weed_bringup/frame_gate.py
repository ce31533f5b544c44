"""Frame gate: admission control at the pipeline's entrance.

Subscribes, as raw bytes (never deserialised), `camera/left/image_rect`, `camera/right/image_rect`
(sensor_msgs/Image), `camera/left/camera_info` and `camera/right/camera_info` (sensor_msgs/CameraInfo),
groups them by header stamp into captures, and forwards a complete capture's four messages unchanged
to `stereo/left/image_rect`, `stereo/right/image_rect`, `stereo/left/camera_info` and
`stereo/right/camera_info` when the pipeline has room for it; otherwise the capture waits, oldest
first, if fewer than `max_waiting` do (a lossless replay), or is dropped whole (the robot).

The pipeline has room when fewer than `max_in_flight` frames are in it and, with
`wait_for_first_stages`, its first stages are free: the detector (`detections`,
weed_msgs/WeedDetectionArray) and the disparity node (`stereo/disparity`, stereo_msgs/DisparityImage)
have both put out every frame admitted so far. A frame is in flight from its forwarding until
`weeds/targets` (weed_msgs/WeedTargetArray) publishes its stamp, which releases it and any older
frames, or until `release_after_s` passes on the steady clock. A first stage's output of a frame
(stamped with the capture stamp, read from the raw bytes) frees that stage of it and of any older
frame; a frame no first stage puts out holds them for `first_stages_release_after_s` at most. Each
release lets the oldest waiting capture in.

Why: every image subscriber behind it keeps only its newest frame. When the stages are slower than
the camera, the detector and the disparity node each pick their own newest frame, different ones,
and the stamp pairing downstream almost never completes (pipeline-bench: 1 of 30 frames reached
weeds/targets). Admitting a frame only when the first stages are free gives both the same frame,
and admitting it then, not when the last stage is done, lets them work on the next frame while WLS
and the localizer finish the one before (throughput above 1 / latency); `max_in_flight` bounds the
frames inside, so a slow last stage never builds a queue.
In a lossless replay (lossless.yaml) the limit is what keeps every frame: no stage's input queue can
hold more frames than are in flight, so with `max_in_flight` no larger than those queues none
overflows, however slow a stage is; the captures the player sends meanwhile wait in the gate. Its
reliable queues keep every frame, so it does not wait for the first stages.
With no limit (`max_in_flight: 0`) it still counts the frames in flight.

The gate subscribes to the camera only once its outputs have `expect_subscribers` subscribers: a
bag player waits for its own subscribers, which are the gate alone, so the gate waits in its place
for the slow starters behind it (the detector loading its model); frames forwarded before them would
be lost to a replay that must show every frame.
"""
from __future__ import annotations

from collections import deque
import time

from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from sensor_msgs.msg import CameraInfo, Image
from stereo_msgs.msg import DisparityImage

from weed_common.cdr import CdrError, header_stamp_ns
from weed_common.diagnostics import NodeDiagnostics
from weed_common.node_main import main_for
from weed_common.parameters import declare_parameters, Parameter
from weed_common.qos import overridable, publisher_events, publisher_qos, sensor_qos, subscription_events
from weed_common.synced_inputs import subscribe_overridable, SyncedInput, SyncedInputs
from weed_msgs.msg import WeedDetectionArray, WeedTargetArray

# (parameter key, input topic, output topic, type), in the order a capture is forwarded: the left
# image first, so the detector (which needs nothing else) starts at once.
STREAMS = (
    ('left_image', 'camera/left/image_rect', 'stereo/left/image_rect', Image),
    ('right_image', 'camera/right/image_rect', 'stereo/right/image_rect', Image),
    ('left_info', 'camera/left/camera_info', 'stereo/left/camera_info', CameraInfo),
    ('right_info', 'camera/right/camera_info', 'stereo/right/camera_info', CameraInfo),
)
COMPLETION_TOPIC = 'weeds/targets'
# The first stages' outputs, each stamped with the capture stamp: the detector and the disparity node work
# on a frame side by side; once both have put it out they are free for the next.
FIRST_STAGE_OUTPUTS = (('detections', WeedDetectionArray), ('stereo/disparity', DisparityImage))
# How often frames held past release_after_s are let go while no capture arrives, so that the
# in-flight figure on /diagnostics is current; an arriving capture checks for itself.
EXPIRY_PERIOD_S = 0.1
SUBSCRIBERS_CHECK_PERIOD_S = 0.1

PARAMETERS = [
    Parameter('max_in_flight', 2, 'Frames admitted into the pipeline and not yet out of it (0 = no limit: every '
              'complete capture passes, a lossless replay). 2 lets the detector and disparity work on the next '
              'frame while WLS and the localizer finish one (with wait_for_first_stages); 1 admits a frame only once '
              'the one before is out.', minimum=0, maximum=100, read_only=True),
    Parameter('wait_for_first_stages', True, 'Admit a frame only once the detector (detections) and the disparity '
              'node (stereo/disparity) have put out every frame admitted before it, so that both work on the same '
              'frame (they keep only their newest input). A lossless replay, whose reliable queues keep every '
              'frame, need not wait.', read_only=True),
    Parameter('max_waiting', 0, 'Complete captures held, oldest first, while the pipeline has no room; each goes in '
              'as room is made, and one beyond this many is dropped. 0 = none: a capture that finds the pipeline '
              'full is dropped (the robot: a frame that waited would be stale); a lossless replay waits instead.',
              minimum=0, maximum=10000, read_only=True),
    Parameter('release_after_s', 10.0, 'A frame whose targets have not come out after this long (steady clock) '
              'no longer counts as in flight, so a frame lost downstream cannot close the gate for good. Longer '
              "than a frame's slowest pass (SGBM at 1280x800 on a busy 2-core CPU: about 4.5 s), short enough "
              'that a lost frame stops the robot only briefly.', minimum=0.1, maximum=3600.0, read_only=True),
    Parameter('first_stages_release_after_s', 5.0, 'With wait_for_first_stages: a frame that the detector or the '
              'disparity node has not put out after this long (steady clock; one of them dropped it) no longer '
              'holds the next frame back. Longer than the slower of the two takes on a busy CPU.',
              minimum=0.1, maximum=3600.0, read_only=True),
    Parameter('sync_queue_size', 4, 'Messages per input kept while waiting for the rest of their capture; a '
              'capture left incomplete is dropped once a newer one is complete.', minimum=1, maximum=100,
              read_only=True),
    *(Parameter(f'expect_subscribers.{key}', 0, f'Subscribe to the camera only once {output} has this many '
                'subscribers (a replay waits for the slow starters behind the gate: the bag player waits for '
                'the gate). 0 = do not wait.', minimum=0, maximum=100, read_only=True)
      for key, _, output, _ in STREAMS),
    Parameter('wait_for_subscribers_s', 60.0, 'Longest wait for expect_subscribers; then the gate subscribes '
              'anyway, warning which outputs have fewer.', minimum=0.0, maximum=3600.0, read_only=True),
]


class InFlight:
    """The frames admitted and not yet out of the pipeline, and whether another may go in.

    With `first_stages` (how many stages the pipeline starts with, side by side), another goes in only
    once each of them has put out every frame admitted so far. A stage keeps only its newest input, so
    its output of a frame says it is done with every older one too.
    """

    def __init__(self, limit: int, release_after_ns: int, first_stages: int = 0,
                 first_stages_release_after_ns: int = 0) -> None:
        self._limit = limit                    # 0: no limit
        self._release_after_ns = release_after_ns
        self._admitted: dict[int, int] = {}    # capture stamp -> steady time of its admission (ns)
        self._first_stages_release_after_ns = first_stages_release_after_ns
        self._newest_out = [-1] * first_stages   # per first stage: the newest stamp it put out
        self._in_first_stages: dict[int, int] = {}   # admitted, and some first stage has not put it out

    def __len__(self) -> int:
        return len(self._admitted)

    @property
    def in_first_stages(self) -> int:
        """Frames some first stage is still working on (or lost)."""
        return len(self._in_first_stages)

    def admit(self, stamp_ns: int, now_ns: int) -> bool:
        if (self._limit and len(self._admitted) >= self._limit) or self._in_first_stages:
            return False
        self._admitted[stamp_ns] = now_ns
        if self._newest_out:
            self._in_first_stages[stamp_ns] = now_ns
        return True

    def first_stage_output(self, stage: int, stamp_ns: int) -> None:
        """First stage `stage` put out the frame `stamp_ns`."""
        self._newest_out[stage] = max(self._newest_out[stage], stamp_ns)
        self._release_first_stages(min(self._newest_out))

    def expire(self, now_ns: int) -> tuple[int, int]:
        """Release what waited too long: (frames no longer in flight, frames no longer holding the first stages).

        A frame released from flight no longer holds the first stages either; it is counted once, as released
        from flight.
        """
        expired = [stamp for stamp, since in self._admitted.items() if now_ns - since >= self._release_after_ns]
        for stamp in expired:
            del self._admitted[stamp]
            self._in_first_stages.pop(stamp, None)
        stuck = [stamp for stamp, since in self._in_first_stages.items()
                 if now_ns - since >= self._first_stages_release_after_ns]
        for stamp in stuck:
            del self._in_first_stages[stamp]
        return len(expired), len(stuck)

    def complete(self, stamp_ns: int) -> tuple[bool, int]:
        """The pipeline's output of `stamp_ns` is out: release it and every older frame.

        The pipeline has passed the older ones: they were lost on the way. Returns (whether it was in
        flight, older ones released).
        """
        released = [stamp for stamp in self._admitted if stamp <= stamp_ns]
        for stamp in released:
            del self._admitted[stamp]
        self._release_first_stages(stamp_ns)
        was_in_flight = stamp_ns in released
        return was_in_flight, len(released) - was_in_flight

    def _release_first_stages(self, newest_out_ns: int) -> None:
        for stamp in [stamp for stamp in self._in_first_stages if stamp <= newest_out_ns]:
            del self._in_first_stages[stamp]


class FrameGate(Node):
    def __init__(self) -> None:
        super().__init__('frame_gate')
        self.params = declare_parameters(self, PARAMETERS)
        first_stages = FIRST_STAGE_OUTPUTS if self.params['wait_for_first_stages'] else ()
        self.in_flight = InFlight(self.params['max_in_flight'], round(self.params['release_after_s'] * 1e9),
                                  len(first_stages), round(self.params['first_stages_release_after_s'] * 1e9))
        self.diagnostics = NodeDiagnostics(self)
        self.diagnostics.set_value('max in flight', self.params['max_in_flight'] or 'no limit')
        self.diagnostics.set_value('waits for first stages', 'yes' if first_stages else 'no')
        self.waiting: deque[tuple[bytes, ...]] = deque()   # captures held while the pipeline is full
        self._show_state()
        self.publishers_out = []
        for _, _, output, kind in STREAMS:
            topic = self.resolve_topic_name(output)
            self.publishers_out.append(self.create_publisher(
                kind, output, publisher_qos(), qos_overriding_options=overridable(),
                event_callbacks=publisher_events(self, topic)))
        topic = self.resolve_topic_name(COMPLETION_TOPIC)
        # Completions are small and must not be lost (a lost one holds a frame until its timeout): reliable.
        subscribe_overridable(self, WeedTargetArray, COMPLETION_TOPIC, self.on_completion, publisher_qos(), raw=True,
                              event_callbacks=subscription_events(self, topic))
        # Reliable for the same reason; a disparity image is a few MB, but only its stamp is read (raw).
        for stage, (output, kind) in enumerate(first_stages):
            topic = self.resolve_topic_name(output)
            subscribe_overridable(self, kind, output, lambda data, stage=stage, topic=topic:
                                  self.on_first_stage_output(stage, topic, data),
                                  publisher_qos(), raw=True, event_callbacks=subscription_events(self, topic))
        # Sensor data as every image subscriber, two deep: the gate takes a message within milliseconds, but on a
        # loaded CPU the next capture may come before it is scheduled, and losing one of a capture's four
        # messages loses the capture.
        self.camera = SyncedInputs(self, self.diagnostics, [SyncedInput(kind, source, sensor_qos(depth=2))
                                                            for _, source, _, kind in STREAMS],
                                   self.on_capture, queue_size=self.params['sync_queue_size'],
                                   dropped_as='unpaired messages dropped', raw=True, log_matches=True)
        steady = Clock(clock_type=ClockType.STEADY_TIME)
        self.create_timer(EXPIRY_PERIOD_S, self._expire, clock=steady)
        self.expected = [self.params[f'expect_subscribers.{key}'] for key, *_ in STREAMS]
        self.wait_deadline = time.monotonic() + self.params['wait_for_subscribers_s']
        if any(self.expected):
            self.get_logger().info('waiting for the pipeline before subscribing to the camera: ' + ', '.join(
                f'{n} subscribers on {self.resolve_topic_name(output)}'
                for n, (_, _, output, _) in zip(self.expected, STREAMS) if n))
            self.subscriber_check = self.create_timer(SUBSCRIBERS_CHECK_PERIOD_S, self._check_subscribers,
                                                      clock=steady)
        else:
            self._subscribe()

    def _check_subscribers(self) -> None:
        short = [f'{self.resolve_topic_name(output)} ({publisher.get_subscription_count()} of {n})'
                 for n, publisher, (_, _, output, _) in zip(self.expected, self.publishers_out, STREAMS)
                 if publisher.get_subscription_count() < n]
        if short and time.monotonic() < self.wait_deadline:
            return
        if short:
            self.get_logger().warn('subscribing to the camera with fewer subscribers than expected on '
                                   + ', '.join(short))
        self.subscriber_check.cancel()
        self._subscribe()

    def _subscribe(self) -> None:
        self.camera.subscribe()
        limit = self.params['max_in_flight']
        first_stages = (', each once the first stages are free' if self.params['wait_for_first_stages'] else '')
        self.get_logger().info((f'frame gate open: at most {limit} frame(s) in flight' if limit else
                                'frame gate open: every capture passes (no limit)') + first_stages)

    def on_capture(self, *capture: bytes) -> None:
        """A complete capture: forwarded if the pipeline has room and none waits before it, else held or dropped."""
        self.diagnostics.count('captures in')
        now = time.monotonic_ns()
        self._expire(now)
        if self.waiting or not self._forward(capture, now):
            if len(self.waiting) < self.params['max_waiting']:
                self.waiting.append(capture)
            else:
                self.diagnostics.count('frames dropped (busy)')
        self._show_state()

    def _forward(self, capture: tuple[bytes, ...], now_ns: int) -> bool:
        """Admit the capture into the pipeline and publish it; False when the pipeline is full."""
        stamp = header_stamp_ns(capture[0])   # read once already: the synchroniser paired it by this stamp
        if not self.in_flight.admit(stamp, now_ns):
            return False
        for publisher, data in zip(self.publishers_out, capture):
            publisher.publish(data)
        self.diagnostics.count('frames forwarded')
        self.diagnostics.latency(stamp)
        return True

    def _let_waiting_in(self) -> None:
        now = time.monotonic_ns()
        while self.waiting and self._forward(self.waiting[0], now):
            self.waiting.popleft()

    def _show_state(self) -> None:
        self.diagnostics.set_value('frames in flight', len(self.in_flight))
        self.diagnostics.set_value('frames in the first stages', self.in_flight.in_first_stages)
        self.diagnostics.set_value('frames waiting', len(self.waiting))

    def on_first_stage_output(self, stage: int, topic: str, data: bytes) -> None:
        try:
            stamp = header_stamp_ns(data)
        except CdrError as exc:
            self.diagnostics.error('bad input', f'dropped a message on {topic}: {exc}')
            return
        self.in_flight.first_stage_output(stage, stamp)
        self._let_waiting_in()
        self._show_state()

    def on_completion(self, data: bytes) -> None:
        try:
            stamp = header_stamp_ns(data)
        except CdrError as exc:
            self.diagnostics.error('bad input', f'dropped a message on {COMPLETION_TOPIC}: {exc}')
            return
        completed, overtaken = self.in_flight.complete(stamp)
        if completed:
            self.diagnostics.count('frames completed')
        if overtaken:
            self.diagnostics.count('frames released by a newer completion', overtaken)
        self._let_waiting_in()
        self._show_state()

    def _expire(self, now_ns: int | None = None) -> None:
        expired, stuck = self.in_flight.expire(time.monotonic_ns() if now_ns is None else now_ns)
        if expired:
            self.diagnostics.count('frames released by timeout', expired)
        if stuck:
            self.diagnostics.count('first stages released by timeout', stuck)
        if expired or stuck:
            self._let_waiting_in()
            self._show_state()


main = main_for(FrameGate)
