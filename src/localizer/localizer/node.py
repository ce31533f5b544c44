"""Localizer node: detections + refined disparity -> tracked weed targets in the camera and laser frames.

Subscribes `stereo/disparity_refined` (stereo_msgs/DisparityImage), `detections`
(weed_msgs/WeedDetectionArray), `stereo/left/camera_info` (rectified) and
`stereo/left/image_rect` (whose colours separate plant from soil in each box), paired by
exact stamp. Publishes, with the capture stamp of the frame:
- `weeds/targets` (weed_msgs/WeedTargetArray): per target its track id, class, box, depth and
  spread, aim point (base centre) in the camera and laser frames, velocity, age since capture;
- `weeds/poses` (geometry_msgs/PoseArray, laser frame): the aim points, for any subscriber;
- `weeds/markers` (visualization_msgs/MarkerArray, laser frame): a sphere in the class colour
  and a text label per target, for RViz and Foxglove (each array first deletes the last).
The hand-eye transform (camera optical frame -> laser frame) is read from `hand_eye_file`.
"""
from __future__ import annotations

from pathlib import Path
import time

from ament_index_python.packages import get_package_share_directory
from builtin_interfaces.msg import Duration
from geometry_msgs.msg import Point, Pose, PoseArray, Vector3
from rclpy.node import Node
from sensor_msgs.msg import CameraInfo, Image
from std_msgs.msg import ColorRGBA
from stereo_msgs.msg import DisparityImage
from visualization_msgs.msg import Marker, MarkerArray

from localizer.hand_eye import HandEye, HandEyeError
from localizer.localize import Detection, FrameResult, Localizer
from localizer.target_depth import DepthOptions
from localizer.tracking import TrackerOptions
from weed_common.colours import class_colour
from weed_common.diagnostics import NodeDiagnostics
from weed_common.images import image_to_numpy, ImageError, to_rgb
from weed_common.node_main import main_for, StartupError
from weed_common.parameters import declare_parameters, Parameter
from weed_common.qos import overridable, publisher_qos, sensor_qos
from weed_common.stereo import RectifiedStereo
from weed_common.sync import stamp_ns
from weed_common.synced_inputs import SyncedInput, SyncedInputs
from weed_msgs.msg import WeedDetectionArray, WeedTarget, WeedTargetArray

DEPTH = DepthOptions()
TRACKING = TrackerOptions()
PARAMETERS = [
    Parameter('hand_eye_file', '', 'YAML with the 4x4 camera-optical-to-laser transform; empty = the '
              "package's config/hand_eye.yaml.", read_only=True),
    Parameter('min_score', 0.0, 'Detections below this score are not localised.', minimum=0.0, maximum=1.0,
              read_only=True),
    Parameter('max_detections', 1000, 'A detection array holding more is dropped as malformed (the detector '
              'sends at most its max_detections, up to 1000; localising takes about 1 ms a detection).',
              minimum=1, maximum=100000, read_only=True),
    Parameter('depth.ring_fraction', DEPTH.ring_fraction, 'Ground ring around a box, fraction of its larger '
              'side.', minimum=0.0, maximum=2.0, read_only=True),
    Parameter('depth.min_height_m', DEPTH.min_height_m, 'Plant pixels stand at least this high above the '
              'local ground (m).', minimum=0.0, maximum=1.0, read_only=True),
    Parameter('depth.height_sigmas', DEPTH.height_sigmas, 'And this many ground-noise sigmas.', minimum=0.0,
              maximum=100.0, read_only=True),
    Parameter('depth.min_plant_pixels', DEPTH.min_plant_pixels, 'Fewer plant pixels: a flat target, located on '
              'the ground plane.', minimum=1, maximum=100000, read_only=True),
    Parameter('tracking.gate_m', TRACKING.gate_m, "Largest distance (m) from a track's prediction to its next "
              'measurement.', minimum=1e-4, maximum=10.0, read_only=True),
    Parameter('tracking.max_unseen_s', TRACKING.max_unseen_s, 'A track not seen for this long ends (s).',
              minimum=0.01, maximum=60.0, read_only=True),
    Parameter('tracking.alpha', TRACKING.alpha, 'Position gain of the alpha-beta filter.', minimum=0.01,
              maximum=1.0, read_only=True),
    Parameter('tracking.beta', TRACKING.beta, 'Velocity gain of the alpha-beta filter.', minimum=0.0,
              maximum=1.0, read_only=True),
    Parameter('tracking.match_class', TRACKING.match_class, 'Associate only targets of the same class.',
              read_only=True),
    Parameter('marker_scale_m', 0.01, 'Diameter of the target spheres in weeds/markers (m).', minimum=1e-4,
              maximum=1.0, read_only=True),
    Parameter('sync_queue_size', 4, 'Messages per input kept while waiting for the same stamp on the others.',
              minimum=1, maximum=100, read_only=True),
]


def default_hand_eye_file() -> Path:
    return Path(get_package_share_directory('localizer')) / 'config' / 'hand_eye.yaml'


def _point(values) -> Point:
    return Point(x=float(values[0]), y=float(values[1]), z=float(values[2]))


class LocalizerNode(Node):
    def __init__(self) -> None:
        super().__init__('localizer')
        self.params = p = declare_parameters(self, PARAMETERS)
        path = p['hand_eye_file'] or default_hand_eye_file()
        try:
            hand_eye = HandEye.load(path)
        except HandEyeError as exc:
            raise StartupError(str(exc)) from None
        depth = DepthOptions(ring_fraction=p['depth.ring_fraction'], min_height_m=p['depth.min_height_m'],
                             height_sigmas=p['depth.height_sigmas'], min_plant_pixels=p['depth.min_plant_pixels'])
        tracking = TrackerOptions(gate_m=p['tracking.gate_m'], max_unseen_s=p['tracking.max_unseen_s'],
                                  alpha=p['tracking.alpha'], beta=p['tracking.beta'],
                                  match_class=p['tracking.match_class'])
        self.localizer = Localizer(hand_eye, depth, tracking)
        self.diagnostics = NodeDiagnostics(self)
        self.diagnostics.set_value('laser frame', hand_eye.parent_frame)
        self.targets_pub = self.create_publisher(WeedTargetArray, 'weeds/targets', publisher_qos(),
                                                 qos_overriding_options=overridable())
        self.poses_pub = self.create_publisher(PoseArray, 'weeds/poses', publisher_qos(),
                                               qos_overriding_options=overridable())
        self.markers_pub = self.create_publisher(MarkerArray, 'weeds/markers', publisher_qos(),
                                                 qos_overriding_options=overridable())
        self.inputs = SyncedInputs(self, self.diagnostics, [
            SyncedInput(DisparityImage, 'stereo/disparity_refined', sensor_qos(depth=2), 'disparities in'),
            SyncedInput(WeedDetectionArray, 'detections', publisher_qos(), 'detections in'),
            SyncedInput(CameraInfo, 'stereo/left/camera_info', sensor_qos(depth=2), 'camera_infos in'),
            SyncedInput(Image, 'stereo/left/image_rect', sensor_qos(depth=2), 'images in'),
        ], self.on_frame, queue_size=p['sync_queue_size'])
        self.inputs.subscribe()
        self.get_logger().info(f'hand-eye from {path} ({hand_eye.child_frame} -> {hand_eye.parent_frame}), '
                               'waiting for refined disparity and detections')

    def on_frame(self, disparity_msg: DisparityImage, detections_msg: WeedDetectionArray, info: CameraInfo,
                 image: Image) -> None:
        camera_frame = self.localizer.hand_eye.child_frame
        if disparity_msg.header.frame_id != camera_frame:
            # The hand-eye transform is for another camera frame: its aim points would be wrong.
            self.diagnostics.error('wrong frame', f"dropped a frame: it is in '{disparity_msg.header.frame_id}', "
                                                  f"the hand-eye transform is from '{camera_frame}'")
            return
        if len(detections_msg.detections) > self.params['max_detections']:
            self.diagnostics.error('oversized detection arrays', f'dropped a frame: {len(detections_msg.detections)} '
                                   f"detections, more than max_detections={self.params['max_detections']}")
            return
        try:
            disparity = image_to_numpy(disparity_msg.image)
            guide = to_rgb(image) if image.encoding != 'mono8' else None
            camera = RectifiedStereo.from_left_camera_info(info, disparity_msg.t)
        except (ImageError, ValueError) as exc:
            self.diagnostics.error('bad input', f'dropped a frame: {exc}')
            return
        detections = [Detection(d.class_id, d.label, d.score, (d.x_min, d.y_min, d.x_max, d.y_max))
                      for d in detections_msg.detections if d.score >= self.params['min_score']]
        stamp = stamp_ns(disparity_msg.header)
        started = time.perf_counter()
        try:
            result = self.localizer.process(stamp, disparity, camera, detections, guide)
        except ValueError as exc:
            self.diagnostics.error('size mismatch', f'dropped a frame: {exc}')
            return
        # The paper's "Calc": representative depth, 3D point, hand-eye and tracking, without conversions.
        self.diagnostics.duration('localize', (time.perf_counter() - started) * 1000)
        for detection in result.unmeasured:   # a weed the laser cannot be pointed at: say so
            self.diagnostics.error('targets without depth', f'frame {stamp}: no valid disparity in or around the '
                                   f'{detection.label} box {[round(v, 1) for v in detection.box]}')
        self.publish(disparity_msg, result)
        self.diagnostics.count('frames out')
        self.diagnostics.count('targets out', len(result.targets))
        self.diagnostics.latency(stamp)

    def publish(self, disparity_msg: DisparityImage, result: FrameResult) -> None:
        header = disparity_msg.header
        laser_frame = self.localizer.hand_eye.parent_frame
        age_ns = max(0, self.get_clock().now().nanoseconds - stamp_ns(header))
        age = Duration(sec=age_ns // 1_000_000_000, nanosec=age_ns % 1_000_000_000)
        targets = WeedTargetArray(header=header, laser_frame_id=laser_frame)
        poses = PoseArray()
        poses.header.stamp, poses.header.frame_id = header.stamp, laser_frame
        markers = MarkerArray(markers=[Marker(action=Marker.DELETEALL)])
        for target in result.targets:
            d = target.detection
            targets.targets.append(WeedTarget(
                track_id=target.track_id, class_id=d.class_id, label=d.label, score=float(d.score),
                x_min=float(d.box[0]), y_min=float(d.box[1]), x_max=float(d.box[2]), y_max=float(d.box[3]),
                depth=target.depth.depth_m, depth_spread=target.depth.spread_m,
                position_camera=_point(target.position_camera), position_laser=_point(target.position_laser),
                velocity=Vector3(x=float(target.velocity_laser[0]), y=float(target.velocity_laser[1]),
                                 z=float(target.velocity_laser[2])),
                age=age))
            pose = Pose(position=_point(target.position_laser))
            pose.orientation.w = 1.0
            poses.poses.append(pose)
            markers.markers += self._markers(poses.header, target)
        self.targets_pub.publish(targets)
        self.poses_pub.publish(poses)
        self.markers_pub.publish(markers)

    def _markers(self, header, target) -> list[Marker]:
        r, g, b = class_colour(target.detection.class_id)
        colour = ColorRGBA(r=r / 255, g=g / 255, b=b / 255, a=1.0)
        size = self.params['marker_scale_m']
        sphere = Marker(header=header, ns='weeds', id=2 * target.track_id, type=Marker.SPHERE, action=Marker.ADD,
                        pose=Pose(position=_point(target.position_laser)), color=colour)
        sphere.pose.orientation.w = 1.0
        sphere.scale.x = sphere.scale.y = sphere.scale.z = size
        text = Marker(header=header, ns='weed_labels', id=2 * target.track_id + 1, type=Marker.TEXT_VIEW_FACING,
                      action=Marker.ADD, color=colour,
                      text=f'{target.detection.label} #{target.track_id} {target.detection.score:.2f}\n'
                           f'z {target.depth.depth_m * 1000:.0f} mm')
        text.pose.position = _point(target.position_laser)
        text.pose.position.z -= 1.5 * size    # nearer the laser than the sphere: z is the beam axis
        text.pose.orientation.w = 1.0
        text.scale.z = size
        return [sphere, text]


main = main_for(LocalizerNode)
