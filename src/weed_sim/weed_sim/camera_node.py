"""Simulator camera node: a field bed (weed_sim.field) moving under the simulated OAK-D-SR, in real time.

Publishes what the OAK-D-SR camera node (stereo_depth) publishes: `stereo/left/image_rect`,
`stereo/right/image_rect` (sensor_msgs/Image, rgb8), `stereo/left/camera_info` and
`stereo/right/camera_info` (rectified, the ROS layout: left P[3] = 0, right P[3] = -fx*B), with the
same QoS; and the bed's exact truth of every capture on `ground_truth/targets`
(weed_msgs/WeedTargetArray, as the simulator's bags carry it: weeds in `targets`, crops in `crops`,
track_id = instance + 1, aim method 'truth', position_camera the true base centre in the left optical
frame at the capture's stamp; radius is the plant's true footprint radius), transient-local so that a
recorder which subscribes late still gets every capture's truth. Every message of a capture carries its
stamp. /diagnostics: frames published and late, render time, achieved rate.

Timing is the wall clock (ROS system time, no use_sim_time). Capture k happens at t_k = t0 + k / rate_hz
(t0: the first capture), the bed then speed_m_s * (t_k - t0) along world +x. A worker thread renders
and publishes. When rendering cannot keep up it skips the capture instants that have passed and renders
the newest one (never one more than a frame period old), counting the skipped ones as 'frames late':
stamps stay on the grid of capture instants, and the bed in an image is where it was at its stamp.

The laser spot: the device simulator reports its beam's transitions (weed_msgs/LaserBeam on
`beam_topic`, a sweep's rates with its on); a capture at a time the beam was on shows its spot where the
beam (moved on at a sweep's rates) from the true unit
(`laser_position`, `laser_rotation_deg`) meets the scene, in both views.

After `duration_s` of captures the node stays `hold_s` (the graph behind it finishes the last frames),
then exits with status 0.
"""
from __future__ import annotations

import bisect
import math
import threading
import time

import numpy as np
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from scipy.spatial.transform import Rotation
from sensor_msgs.msg import CameraInfo, Image

from weed_bag.player import SUBSCRIBERS_SETTLE_S
from weed_common.cdr import Header
from weed_common.diagnostics import NodeDiagnostics
from weed_common.images import image_bytes
from weed_common.node_main import main_for, StartupError
from weed_common.parameters import declare_parameters, Parameter
from weed_common.qos import overridable, publisher_qos
from weed_common.sync import stamp_ns
from weed_msgs.msg import LaserBeam, WeedTargetArray
from weed_sim.camera import StereoCamera
from weed_sim.export import camera_info, LEFT_FRAME, RIGHT_FRAME, truth_target
from weed_sim.field import BedFrame, capture, field_trial_entropy, FieldBed, generate_bed, SENSOR_STREAM
from weed_sim.laser import LaserUnit
from weed_sim.render import StereoRenderer
from weed_sim.scene import LIGHTING_NAMES

LOG_PERIOD_S = 5.0   # bed time between progress lines (the field trial's progress bar reads them)
# The beam's transitions and the captures' truth: a subscriber that joins late still gets them all.
LATCHED_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1000, reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.TRANSIENT_LOCAL)


def _three_values(name: str):
    return lambda value: None if len(value) == 3 else f'{name} must hold 3 values, got {len(value)}'


PARAMETERS = [
    Parameter('seed', 1, "The bed, its light and the sensor noise; the field trial's own seeds "
              '(weed_sim.field.field_trial_entropy), never a data-set scene.', minimum=0, maximum=2**31 - 1,
              read_only=True),
    Parameter('speed_m_s', 0.05, 'Speed of the bed along world +x (m/s); 0 = a static bed.', minimum=0.0,
              maximum=1.0, read_only=True),
    Parameter('duration_s', 60.0, 'Bed time the camera films, from the first capture (s); then the node '
              'holds hold_s and exits.', minimum=0.1, maximum=3600.0, read_only=True),
    Parameter('hold_s', 3.0, 'How long the node stays after the last capture (s).', minimum=0.0, maximum=600.0,
              read_only=True),
    Parameter('weeds_per_m2', 20.0, 'Weed density over the bed (weeds/m², a Poisson count).', minimum=0.0,
              maximum=1000.0, read_only=True),
    Parameter('crop_rows', 2, 'Crop rows along the bed, 0.15 m apart, centred on the view.', minimum=0, maximum=5,
              read_only=True),
    Parameter('lighting', 'overcast', 'The light over the bed.', choices=list(LIGHTING_NAMES), read_only=True),
    Parameter('height_m', 0.30, 'Camera height above the ground (m).', minimum=0.15, maximum=1.0, read_only=True),
    Parameter('tilt_rad', 0.0, 'Camera pitch forward from straight down (rad).', minimum=0.0, maximum=0.5,
              read_only=True),
    Parameter('scale', 0.5, 'Image size as a fraction of 1280x800 (0.5: 640x400), intrinsics scaled with it.',
              minimum=0.05, maximum=1.0, read_only=True),
    Parameter('rate_hz', 10.0, 'Capture rate (frames/s).', minimum=0.1, maximum=60.0, read_only=True),
    Parameter('switch_after_s', -1.0, "Table 12's switching: a weed appears in the upstream half of the view "
              'this long after the first capture (s); negative = none.', minimum=-1.0, maximum=3600.0,
              read_only=True),
    Parameter('laser_position', [0.06, 0.0, 0.0], "The true laser unit's position in the left optical frame (m).",
              check=_three_values('laser_position'), read_only=True),
    Parameter('laser_rotation_deg', [0.0, 0.0, 0.0], "The true laser unit's axes in the left optical frame: xyz "
              "Euler angles (degrees) from the camera's.", check=_three_values('laser_rotation_deg'), read_only=True),
    Parameter('beam_topic', '/laser_sim/beam', "The laser device's own beam reports (weed_msgs/LaserBeam).",
              read_only=True),
    Parameter('wait_for_subscribers', 0, 'Before the first capture, wait until every image and camera_info topic '
              'has this many subscribers (and the counts have settled); 0 = start at once.', minimum=0,
              maximum=100, read_only=True),
    Parameter('wait_timeout_s', 60.0, 'Longest wait for the subscribers (s); then the node starts anyway, with a '
              'warning.', minimum=0.0, maximum=3600.0, read_only=True),
    Parameter('start_delay_s', 1.5, 'Pause after the subscribers are there, for the nodes behind them to connect '
              'among themselves (s).', minimum=0.0, maximum=600.0, read_only=True),
]


class BeamTimeline:
    """The beam's transitions by stamp, as the device reported them: whether it was on at an instant, and where.

    An on carries the axes' rates while it lasts (a sweep; 0 for a fixed shot). Reports may arrive out
    of order; captures only move forward, so what lies before the newest capture's state is forgotten.
    """

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._stamps: list[int] = []
        self._states: list[tuple[bool, float, float, float, float]] = []

    def add(self, stamp_ns: int, on: bool, pan: float, tilt: float, pan_rate: float = 0.0,
            tilt_rate: float = 0.0) -> None:
        with self._lock:
            index = bisect.bisect_right(self._stamps, stamp_ns)
            self._stamps.insert(index, stamp_ns)
            self._states.insert(index, (bool(on), float(pan), float(tilt), float(pan_rate), float(tilt_rate)))

    def angles_at(self, stamp_ns: int) -> tuple[float, float] | None:
        """(pan, tilt) if the beam was on at `stamp_ns`, else None."""
        with self._lock:
            index = bisect.bisect_right(self._stamps, stamp_ns) - 1
            if index < 0:
                return None
            on, pan, tilt, pan_rate, tilt_rate = self._states[index]
            elapsed_s = (stamp_ns - self._stamps[index]) / 1e9
            return (pan + pan_rate * elapsed_s, tilt + tilt_rate * elapsed_s) if on else None

    def forget_before(self, stamp_ns: int) -> None:
        """Drop the transitions before `stamp_ns` but the one that sets the state at that instant."""
        with self._lock:
            keep_from = max(bisect.bisect_right(self._stamps, stamp_ns) - 1, 0)
            del self._stamps[:keep_from], self._states[:keep_from]


def next_capture(index: int, now_ns: int, t0_ns: int, period_ns: int, frames: int) -> tuple[int | None, int]:
    """The capture to take next, and how many capture instants are skipped for it.

    Capture `index` while its instant t0 + index * period is still to come; once it has passed, the
    newest instant that has (so no frame starts more than a period after its stamp); None when the
    run's `frames` instants are over.
    """
    newest = max((now_ns - t0_ns) // period_ns, index)
    if newest >= frames:
        return None, frames - index
    return newest, newest - index


def truth_message(frame: BedFrame, bed: FieldBed, stamp: int) -> WeedTargetArray:
    """The capture's truth: every plant the left view shows, at its true base and footprint radius."""
    msg = WeedTargetArray(laser_frame_id='')
    msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(stamp, 1_000_000_000)
    msg.header.frame_id = LEFT_FRAME
    for plant in frame.truth.plants:
        target = truth_target(plant, bed.camera)
        target.radius = bed.plants[plant.instance].radius_m
        (msg.targets if plant.is_weed else msg.crops).append(target)
    return msg


class SimCameraNode(Node):
    def __init__(self) -> None:
        super().__init__('sim_camera')
        self.params = p = declare_parameters(self, PARAMETERS)
        self.camera = StereoCamera().scaled(p['scale']).at(p['height_m'], p['tilt_rad'])
        switch_after_s = p['switch_after_s'] if p['switch_after_s'] >= 0 else None
        try:
            self.bed = generate_bed(field_trial_entropy(p['seed']), self.camera, speed_m_s=p['speed_m_s'],
                                    duration_s=p['duration_s'], weeds_per_m2=p['weeds_per_m2'],
                                    crop_rows=p['crop_rows'], lighting=p['lighting'], switch_after_s=switch_after_s)
        except ValueError as exc:
            raise StartupError(str(exc)) from None
        rotation = Rotation.from_euler('xyz', p['laser_rotation_deg'], degrees=True).as_matrix()
        self.laser = LaserUnit(position_camera=np.asarray(p['laser_position'], float), rotation_camera=rotation)
        self.beam = BeamTimeline()
        self.diagnostics = NodeDiagnostics(self)
        qos = {'qos_profile': publisher_qos(depth=2), 'qos_overriding_options': overridable()}
        self.image_publishers = {side: self.create_publisher(Image, f'stereo/{side}/image_rect', **qos)
                                 for side in ('left', 'right')}
        self.info_publishers = {side: self.create_publisher(CameraInfo, f'stereo/{side}/camera_info', **qos)
                                for side in ('left', 'right')}
        self.truth_publisher = self.create_publisher(WeedTargetArray, 'ground_truth/targets', LATCHED_QOS)
        self.create_subscription(LaserBeam, p['beam_topic'], self._on_beam, LATCHED_QOS)
        weeds = sum(plant.is_weed for plant in self.bed.plants)
        bed_text = (f'seed {p["seed"]}: {weeds} weeds and {len(self.bed.plants) - weeds} crops over '
                    f'{self.bed.ground.x1 - self.bed.ground.x0:.2f} m, {p["lighting"]}, {len(self.bed.tiles)} tile(s)')
        self.diagnostics.set_value('bed', bed_text)
        self._stop = threading.Event()
        self._ready = threading.Event()
        self._failure: BaseException | None = None
        # The renderer's OpenGL context belongs to the thread that makes it: the worker does all rendering.
        self._worker = threading.Thread(target=self._run, name='sim-camera', daemon=True)
        self._worker.start()
        self._ready.wait()
        if self._failure is not None:
            raise StartupError(f'cannot render the bed: {self._failure}')
        self.create_timer(0.2, self._check_worker)
        stereo = self.camera.stereo
        self.get_logger().info(f'sim camera: bed {bed_text}; {stereo.width}x{stereo.height} at {p["rate_hz"]:g} Hz '
                               f'for {p["duration_s"]:g} s, bed at {p["speed_m_s"] * 1000:g} mm/s')

    def _on_beam(self, msg: LaserBeam) -> None:
        self.beam.add(stamp_ns(msg.header), msg.on, msg.pan, msg.tilt, msg.pan_rate, msg.tilt_rate)
        self.diagnostics.count('beam transitions in')

    def _check_worker(self) -> None:
        if self._failure is not None:
            raise RuntimeError('the sim camera worker failed') from self._failure

    def _now_ns(self) -> int:
        return self.get_clock().now().nanoseconds

    def _run(self) -> None:
        try:
            renderer = StereoRenderer(self.camera)
            capture(self.bed, renderer, 0.0)   # compiles the shaders, uploads the first view
        except Exception as exc:   # no headless OpenGL here: the node cannot start
            self._failure = exc
            self._ready.set()
            return
        self._ready.set()
        try:
            self._film(renderer)
        except Exception as exc:
            if not self._stop.is_set() and self.context.ok():
                self._failure = exc
            return
        if not self._stop.is_set():
            self.context.try_shutdown()   # the run is over: spin returns and the process exits 0

    def _wait_for_subscribers(self) -> None:
        wanted = self.params['wait_for_subscribers']
        publishers = [*self.image_publishers.values(), *self.info_publishers.values()]
        deadline = time.monotonic() + self.params['wait_timeout_s']
        counts, settled_since = None, time.monotonic()
        while not self._stop.is_set():
            now_counts = [publisher.get_subscription_count() for publisher in publishers]
            if now_counts != counts:
                counts, settled_since = now_counts, time.monotonic()
            if min(counts) >= wanted and time.monotonic() - settled_since >= SUBSCRIBERS_SETTLE_S:
                return
            if time.monotonic() >= deadline:
                short = [f'{pub.topic_name} ({count} of {wanted})' for pub, count in zip(publishers, counts)
                         if count < wanted]
                self.get_logger().warn(f'starting with fewer subscribers than expected on {", ".join(short)}')
                return
            self._stop.wait(0.02)

    def _film(self, renderer: StereoRenderer) -> None:
        p = self.params
        if p['wait_for_subscribers'] > 0:
            self._wait_for_subscribers()
        if self._stop.wait(p['start_delay_s']):
            return
        rng = np.random.default_rng(field_trial_entropy(p['seed'], SENSOR_STREAM))
        period_ns = round(1e9 / p['rate_hz'])
        frames = max(1, round(p['duration_s'] * p['rate_hz']))
        t0 = self._now_ns()
        index = published = late = 0
        next_log_s = 0.0
        newest = None   # the last capture published: index, frame, whether its progress line is out
        while True:
            index, skipped = next_capture(index, self._now_ns(), t0, period_ns, frames)
            if skipped:
                late += skipped
                self.diagnostics.count('frames late', skipped)
            if index is None:
                break
            stamp = t0 + index * period_ns
            if self._stop.wait(max(stamp - self._now_ns(), 0) / 1e9):
                return
            frame = self._publish(renderer, rng, stamp, (stamp - t0) / 1e9)
            published += 1
            if published > 1:
                self.diagnostics.set_value('achieved rate (Hz)', f'{(published - 1) / (stamp - t0) * 1e9:.2f}')
            logged = frame.elapsed_s >= next_log_s
            if logged:
                self._log_progress(index, frame)
                next_log_s = (math.floor(frame.elapsed_s / LOG_PERIOD_S) + 1) * LOG_PERIOD_S
            newest = (index, frame, logged)
            index += 1
        if newest is not None and not newest[2]:   # the progress bar ends at the last capture
            self._log_progress(*newest[:2])
        self.get_logger().info(f'sim camera: {published} frames published, {late} capture instants skipped (late); '
                               f'holding {p["hold_s"]:g} s')
        self._stop.wait(p['hold_s'])

    def _log_progress(self, index: int, frame: BedFrame) -> None:
        weeds = sum(plant.is_weed for plant in frame.truth.plants)
        self.get_logger().info(f'sim camera: frame {index} at {frame.elapsed_s:.1f} s of {self.params["duration_s"]:g} '
                               f's, {weeds} weeds and {len(frame.truth.plants) - weeds} crops in view')

    def _publish(self, renderer: StereoRenderer, rng: np.random.Generator, stamp: int, elapsed_s: float) -> BedFrame:
        started = time.perf_counter()
        frame = capture(self.bed, renderer, elapsed_s, beam=self.beam.angles_at(stamp), laser=self.laser, rng=rng)
        self.beam.forget_before(stamp)
        self.diagnostics.duration('render', (time.perf_counter() - started) * 1000)
        for side, pixels, frame_id in (('left', frame.left, LEFT_FRAME), ('right', frame.right, RIGHT_FRAME)):
            self.image_publishers[side].publish(image_bytes(pixels, 'rgb8', Header.at(stamp, frame_id)))
            self.info_publishers[side].publish(camera_info(self.camera, stamp, right=side == 'right'))
        self.truth_publisher.publish(truth_message(frame, self.bed, stamp))
        self.diagnostics.count('frames published')
        self.diagnostics.latency(stamp)
        return frame

    def destroy_node(self) -> None:
        self._stop.set()
        self._worker.join(timeout=5.0)
        super().destroy_node()


main = main_for(SimCameraNode)
