"""Localizer node: detections + refined disparity -> tracked weed targets and crops in the camera and laser frames.

Subscribes `stereo/disparity_refined` (stereo_msgs/DisparityImage), `detections`
(weed_msgs/WeedDetectionArray, with each plant's base keypoint), `stereo/left/camera_info`
(rectified) and `stereo/left/image_rect` (whose colours separate plant from soil in each box),
paired by exact stamp. Overlapping detections are merged first, one per plant (`merge.*`); a plant
with a crop detection among its boxes is a crop. Publishes, with the capture stamp of the frame:
- `weeds/targets` (weed_msgs/WeedTargetArray): in `targets` the weeds, in `crops` the crop plants
  (never targets), each with its track id (weeds and crops are tracked apart, so ids may repeat
  between the two lists), class, box, depth and spread, aim point (the base) in the camera and
  laser frames, aim method, footprint radius, velocity, age since capture;
- `weeds/poses` (geometry_msgs/PoseArray, laser frame): the weeds' aim points, for any subscriber;
- `weeds/markers` (visualization_msgs/MarkerArray, laser frame): a sphere in the class colour and a
  text label per weed (namespaces `weeds`, `weed_labels`), a translucent white disc of the crop's
  footprint radius and a label per crop (`crops`, `crop_labels`): the no-fire zones, for RViz and
  Foxglove (each array first deletes the last).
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
from localizer.localize import Detection, FrameResult, Localizer, Target
from localizer.merge import MergeOptions
from localizer.target_depth import DepthOptions
from localizer.tracking import TrackerOptions
from weed_common.cdr import decode_disparity, decode_image, DisparityView, ImageView
from weed_common.classes import is_crop
from weed_common.colours import class_colour
from weed_common.diagnostics import NodeDiagnostics
from weed_common.images import image_to_numpy, ImageError, ros_header, to_rgb
from weed_common.node_main import main_for, StartupError
from weed_common.parameters import declare_parameters, Parameter
from weed_common.qos import overridable, publisher_qos, sensor_qos
from weed_common.stereo import RectifiedStereo
from weed_common.sync import stamp_ns
from weed_common.synced_inputs import SyncedInput, SyncedInputs
from weed_msgs.msg import WeedDetectionArray, WeedTarget, WeedTargetArray

DEPTH = DepthOptions()
TRACKING = TrackerOptions()
MERGE = MergeOptions()
CROP_COLOUR = ColorRGBA(r=0.9, g=0.9, b=0.9, a=0.5)   # crops: translucent white, apart from every class colour
PARAMETERS = [
    Parameter('hand_eye_file', '', 'YAML with the 4x4 camera-optical-to-laser transform; empty = the '
              "package's config/hand_eye.yaml.", read_only=True),
    Parameter('min_score', 0.0, 'Weed detections below this score are not localised; crop detections are all '
              'kept (a doubtful crop still makes its plant a crop, never a target).', minimum=0.0, maximum=1.0,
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
    Parameter('depth.vegetation_margin_px', DEPTH.vegetation_margin_px, 'Ground ring pixels this close to '
              'vegetation (by colour) are left out of the ground fit; -1 keeps them.', minimum=-1, maximum=100,
              read_only=True),
    Parameter('depth.footprint_pad_m', DEPTH.footprint_pad_m, 'Added to a footprint radius measured from the '
              "plant's pixels (a crop's no-fire zone), for leaf tips the vegetation mask misses and the aim "
              "point's error (m).", minimum=0.0, maximum=1.0, read_only=True),
    Parameter('aim.min_keypoint_confidence', DEPTH.min_keypoint_confidence, "The detector's base keypoint is the "
              'aim point (its ray met with the local ground) from this confidence on; below it, the plant '
              "pixels' centroid dropped onto the ground.", minimum=0.0, maximum=1.0, read_only=True),
    Parameter('aim.use_keypoint', DEPTH.use_keypoint, 'Aim at the base keypoint where it is confident; false: '
              "always at the plant pixels' centroid dropped onto the ground (the keypoints still tell touching "
              'plants apart).', read_only=True),
    Parameter('merge.iou', MERGE.iou, 'Detections (any classes) whose boxes overlap by this IoU are one plant: '
              'one target (the highest score), or a crop if any of them is one.', minimum=0.01, maximum=1.0,
              read_only=True),
    Parameter('merge.cover', MERGE.cover, 'Or whose intersection covers this fraction of the smaller box.',
              minimum=0.01, maximum=1.0, read_only=True),
    Parameter('merge.base_distance', MERGE.base_distance, 'But two detections whose base keypoints are both '
              'confident (aim.min_keypoint_confidence) are one plant only if their bases lie within this many '
              "times the smaller box's diagonal of each other (two plants' overlapping boxes point at two "
              'bases); 0 = boxes alone decide.', minimum=0.0, maximum=10.0, read_only=True),
    Parameter('tracking.gate_m', TRACKING.gate_m, "Largest distance (m) from a track's prediction to its next "
              'measurement.', minimum=1e-4, maximum=10.0, read_only=True),
    Parameter('tracking.max_unseen_s', TRACKING.max_unseen_s, 'A track not seen for this long ends (s).',
              minimum=0.01, maximum=60.0, read_only=True),
    Parameter('tracking.alpha', TRACKING.alpha, 'Position gain of the alpha-beta filter.', minimum=0.01,
              maximum=1.0, read_only=True),
    Parameter('tracking.beta', TRACKING.beta, 'Velocity gain of the alpha-beta filter.', minimum=0.0,
              maximum=1.0, read_only=True),
    Parameter('tracking.max_speed_m_s', TRACKING.max_speed_m_s, 'Fastest a plant moves under the camera (m/s): '
              'a track seen once, with no velocity yet, gates its next measurement within what it covers.',
              minimum=0.0, maximum=5.0, read_only=True),
    Parameter('tracking.match_class', TRACKING.match_class, 'Associate only targets of the same class.',
              read_only=True),
    Parameter('tracking.shared_velocity', TRACKING.shared_velocity, "Every target carries the bed's velocity (the "
              "median of the tracks' newest fitted velocities), not its own track's, and tracks are associated with "
              "it: all plants ride on one bed, and one track's velocity is noisy.", read_only=True),
    Parameter('tracking.bed_samples', TRACKING.bed_samples, "The bed's velocity is the median of this many newest "
              'fitted velocities of weed tracks (each frame adds one per weed track measured three times or more; '
              'crops only until a weed is seen twice).', minimum=1, maximum=10000, read_only=True),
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
                             height_sigmas=p['depth.height_sigmas'], min_plant_pixels=p['depth.min_plant_pixels'],
                             vegetation_margin_px=p['depth.vegetation_margin_px'],
                             footprint_pad_m=p['depth.footprint_pad_m'],
                             min_keypoint_confidence=p['aim.min_keypoint_confidence'],
                             use_keypoint=p['aim.use_keypoint'])
        tracking = TrackerOptions(gate_m=p['tracking.gate_m'], max_unseen_s=p['tracking.max_unseen_s'],
                                  alpha=p['tracking.alpha'], beta=p['tracking.beta'],
                                  max_speed_m_s=p['tracking.max_speed_m_s'], match_class=p['tracking.match_class'],
                                  shared_velocity=p['tracking.shared_velocity'],
                                  bed_samples=p['tracking.bed_samples'])
        merge = MergeOptions(iou=p['merge.iou'], cover=p['merge.cover'], base_distance=p['merge.base_distance'],
                             min_base_confidence=p['aim.min_keypoint_confidence'])
        self.localizer = Localizer(hand_eye, depth, tracking, merge)
        self.diagnostics = NodeDiagnostics(self)
        self.diagnostics.set_value('laser frame', hand_eye.parent_frame)
        self.targets_pub = self.create_publisher(WeedTargetArray, 'weeds/targets', publisher_qos(),
                                                 qos_overriding_options=overridable())
        self.poses_pub = self.create_publisher(PoseArray, 'weeds/poses', publisher_qos(),
                                               qos_overriding_options=overridable())
        self.markers_pub = self.create_publisher(MarkerArray, 'weeds/markers', publisher_qos(),
                                                 qos_overriding_options=overridable())
        self.inputs = SyncedInputs(self, self.diagnostics, [
            SyncedInput(DisparityImage, 'stereo/disparity_refined', sensor_qos(depth=2), 'disparities in',
                        decode_disparity),
            SyncedInput(WeedDetectionArray, 'detections', publisher_qos(), 'detections in'),
            SyncedInput(CameraInfo, 'stereo/left/camera_info', sensor_qos(depth=2), 'camera_infos in'),
            SyncedInput(Image, 'stereo/left/image_rect', sensor_qos(depth=2), 'images in', decode_image),
        ], self.on_frame, queue_size=p['sync_queue_size'])
        self.inputs.subscribe()
        self.get_logger().info(f'hand-eye from {path} ({hand_eye.child_frame} -> {hand_eye.parent_frame}), '
                               'waiting for refined disparity and detections')

    def on_frame(self, disparity_msg: DisparityView, detections_msg: WeedDetectionArray, info: CameraInfo,
                 image: ImageView) -> None:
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
        detections = [Detection(d.class_id, d.label, d.score, (d.x_min, d.y_min, d.x_max, d.y_max),
                                (d.base_x, d.base_y), d.base_confidence)
                      for d in detections_msg.detections if d.score >= self.params['min_score'] or is_crop(d.label)]
        stamp = stamp_ns(disparity_msg.header)
        started = time.perf_counter()
        try:
            result = self.localizer.process(stamp, disparity, camera, detections, guide)
        except ValueError as exc:
            self.diagnostics.error('size mismatch', f'dropped a frame: {exc}')
            return
        # The paper's "Calc": representative depth, 3D point, hand-eye and tracking, without conversions.
        self.diagnostics.duration('localize', (time.perf_counter() - started) * 1000)
        for detection in result.unmeasured:   # a weed the laser cannot be pointed at, or a crop it cannot avoid
            self.diagnostics.error('targets without depth', f'frame {stamp}: no valid disparity in or around the '
                                   f'{detection.label} box {[round(v, 1) for v in detection.box]}')
        self.publish(disparity_msg, result)
        self.diagnostics.count('frames out')
        self.diagnostics.count('targets out', len(result.targets))
        self.diagnostics.count('crops out', len(result.crops))
        self.diagnostics.count('detections merged', len(result.merged))
        self.diagnostics.count('weeds cut by the border held back', len(result.partial))
        self.diagnostics.latency(stamp)

    def publish(self, disparity_msg: DisparityView, result: FrameResult) -> None:
        header = ros_header(disparity_msg.header)
        laser_frame = self.localizer.hand_eye.parent_frame
        age_ns = max(0, self.get_clock().now().nanoseconds - stamp_ns(header))
        age = Duration(sec=age_ns // 1_000_000_000, nanosec=age_ns % 1_000_000_000)
        targets = WeedTargetArray(header=header, laser_frame_id=laser_frame,
                                  targets=[_target_message(target, age) for target in result.targets],
                                  crops=[_target_message(crop, age) for crop in result.crops])
        poses = PoseArray()
        poses.header.stamp, poses.header.frame_id = header.stamp, laser_frame
        markers = MarkerArray(markers=[Marker(action=Marker.DELETEALL)])
        for target in result.targets:
            pose = Pose(position=_point(target.position_laser))
            pose.orientation.w = 1.0
            poses.poses.append(pose)
            markers.markers += self._markers(poses.header, target)
        for crop in result.crops:
            markers.markers += self._crop_markers(poses.header, crop)
        self.targets_pub.publish(targets)
        self.poses_pub.publish(poses)
        self.markers_pub.publish(markers)

    def _markers(self, header, target: Target) -> list[Marker]:
        r, g, b = class_colour(target.detection.class_id)
        colour = ColorRGBA(r=r / 255, g=g / 255, b=b / 255, a=1.0)
        size = self.params['marker_scale_m']
        sphere = Marker(header=header, ns='weeds', id=2 * target.track_id, type=Marker.SPHERE, action=Marker.ADD,
                        pose=Pose(position=_point(target.position_laser)), color=colour)
        sphere.pose.orientation.w = 1.0
        sphere.scale.x = sphere.scale.y = sphere.scale.z = size
        return [sphere, self._label(header, 'weed_labels', 2 * target.track_id + 1, target, colour)]

    def _crop_markers(self, header, crop: Target) -> list[Marker]:
        size = self.params['marker_scale_m']
        # A disc of the crop's footprint: the beam must stay out of it. Its axis is the laser frame's z
        # (the beam axis, which looks down on the ground), so it lies roughly flat on the ground.
        disc = Marker(header=header, ns='crops', id=2 * crop.track_id, type=Marker.CYLINDER, action=Marker.ADD,
                      pose=Pose(position=_point(crop.position_laser)), color=CROP_COLOUR)
        disc.pose.orientation.w = 1.0
        disc.scale.x = disc.scale.y = max(2 * crop.depth.radius_m, size)
        disc.scale.z = size / 4
        return [disc, self._label(header, 'crop_labels', 2 * crop.track_id + 1, crop, CROP_COLOUR)]

    def _label(self, header, namespace: str, marker_id: int, target: Target, colour: ColorRGBA) -> Marker:
        size = self.params['marker_scale_m']
        text = Marker(header=header, ns=namespace, id=marker_id, type=Marker.TEXT_VIEW_FACING,
                      action=Marker.ADD, color=colour,
                      text=f'{target.detection.label} #{target.track_id} {target.detection.score:.2f}\n'
                           f'z {target.depth.depth_m * 1000:.0f} mm {target.depth.method}')
        text.pose.position = _point(target.position_laser)
        text.pose.position.z -= 1.5 * size    # nearer the laser than the sphere: z is the beam axis
        text.pose.orientation.w = 1.0
        text.scale.z = size
        return text


def _target_message(target: Target, age: Duration) -> WeedTarget:
    d = target.detection
    return WeedTarget(
        track_id=target.track_id, class_id=d.class_id, label=d.label, score=float(d.score),
        x_min=float(d.box[0]), y_min=float(d.box[1]), x_max=float(d.box[2]), y_max=float(d.box[3]),
        depth=target.depth.depth_m, depth_spread=target.depth.spread_m,
        position_camera=_point(target.position_camera), position_laser=_point(target.position_laser),
        aim_method=target.depth.method, radius=float(target.depth.radius_m),
        velocity=Vector3(x=float(target.velocity_laser[0]), y=float(target.velocity_laser[1]),
                         z=float(target.velocity_laser[2])),
        age=age)


main = main_for(LocalizerNode)
