"""Simulated frames out: rosbag2 bags, a YOLO detection set, a stereo training set, a contact sheet."""
from __future__ import annotations

from collections.abc import Iterable
from pathlib import Path
import zlib

import cv2
from geometry_msgs.msg import Pose, PoseArray
import numpy as np
from rclpy.serialization import serialize_message
from sensor_msgs.msg import CameraInfo, Image
from stereo_msgs.msg import DisparityImage
import yaml

from weed_bag.writer import BagWriter
from weed_common.classes import CROP_LABEL
from weed_common.images import numpy_to_image
from weed_msgs.msg import WeedTarget, WeedTargetArray
from weed_sim.camera import StereoCamera
from weed_sim.ground_truth import PlantTruth
from weed_sim.plants import CLASS_NAMES
from weed_sim.sequences import Frame

LEFT_FRAME = 'oak_left_camera_optical_frame'
RIGHT_FRAME = 'oak_right_camera_optical_frame'
RELIABLE = [{'history': 1, 'depth': 10, 'reliability': 1, 'durability': 2, 'liveliness': 1}]
TOPICS = {
    '/stereo/left/image_rect': 'sensor_msgs/msg/Image',
    '/stereo/right/image_rect': 'sensor_msgs/msg/Image',
    '/stereo/left/camera_info': 'sensor_msgs/msg/CameraInfo',
    '/stereo/right/camera_info': 'sensor_msgs/msg/CameraInfo',
    '/ground_truth/disparity': 'stereo_msgs/msg/DisparityImage',
    '/ground_truth/instances': 'sensor_msgs/msg/Image',
    '/ground_truth/targets': 'weed_msgs/msg/WeedTargetArray',
    '/ground_truth/markers': 'geometry_msgs/msg/PoseArray',
}


def _stamp(header, stamp_ns: int, frame_id: str) -> None:
    header.stamp.sec, header.stamp.nanosec = divmod(stamp_ns, 1_000_000_000)
    header.frame_id = frame_id


def camera_info(camera: StereoCamera, stamp_ns: int, right: bool) -> CameraInfo:
    """Rectified CameraInfo in the standard ROS layout (weed_common.stereo): right P[3] = -fx * B."""
    info = CameraInfo(**camera.stereo.camera_info_fields('right' if right else 'left'))
    _stamp(info.header, stamp_ns, RIGHT_FRAME if right else LEFT_FRAME)
    return info


def image_message(pixels: np.ndarray, encoding: str, stamp_ns: int, frame_id: str) -> Image:
    msg = numpy_to_image(pixels, encoding)
    _stamp(msg.header, stamp_ns, frame_id)
    return msg


def frame_messages(frame: Frame, camera: StereoCamera) -> dict[str, object]:
    stamp = frame.stamp_ns
    truth = frame.truth
    disparity = DisparityImage(f=camera.stereo.fx, t=camera.stereo.baseline_m, delta_d=1.0 / 256.0)
    _stamp(disparity.header, stamp, LEFT_FRAME)
    disparity.image = image_message(truth.disparity, '32FC1', stamp, LEFT_FRAME)
    valid = truth.disparity > 0
    disparity.min_disparity = float(truth.disparity[valid].min()) if valid.any() else 0.0
    disparity.max_disparity = float(truth.disparity[valid].max()) if valid.any() else 0.0
    targets = WeedTargetArray(laser_frame_id='')
    _stamp(targets.header, stamp, LEFT_FRAME)
    for plant in truth.plants:
        (targets.targets if plant.is_weed else targets.crops).append(truth_target(plant, camera))
    markers = PoseArray()
    _stamp(markers.header, stamp, LEFT_FRAME)
    for x, y, z in truth.markers_camera:
        pose = Pose()
        pose.position.x, pose.position.y, pose.position.z = float(x), float(y), float(z)
        markers.poses.append(pose)
    return {
        '/stereo/left/image_rect': image_message(frame.left, 'rgb8', stamp, LEFT_FRAME),
        '/stereo/right/image_rect': image_message(frame.right, 'rgb8', stamp, RIGHT_FRAME),
        '/stereo/left/camera_info': camera_info(camera, stamp, right=False),
        '/stereo/right/camera_info': camera_info(camera, stamp, right=True),
        '/ground_truth/disparity': disparity,
        '/ground_truth/instances': image_message(truth.instance.astype(np.int32), '32SC1', stamp, LEFT_FRAME),
        '/ground_truth/targets': targets,
        '/ground_truth/markers': markers,
    }


def truth_target(plant: PlantTruth, camera: StereoCamera) -> WeedTarget:
    """A plant's ground truth as a target: its true base is the aim point (aim_method 'truth')."""
    x0, y0, x1, y1 = plant.box
    depth = float(plant.reference_camera[2])
    target = WeedTarget(track_id=plant.instance + 1, class_id=yolo_class(plant), label=plant.label, score=1.0,
                        x_min=float(x0), y_min=float(y0), x_max=float(x1), y_max=float(y1), depth=depth,
                        aim_method='truth',
                        radius=float(np.hypot(x1 - x0, y1 - y0) / 2 * depth / camera.stereo.fx))
    target.position_camera.x, target.position_camera.y, target.position_camera.z = map(float, plant.reference_camera)
    return target


def write_bag(path: Path, frames: Iterable[Frame], camera: StereoCamera, *, description: str = '') -> int:
    """Write frames as a bag; ground truth rides on /ground_truth/* with the images' stamps."""
    count = 0
    with BagWriter(path, compression='zstd', custom_data={'weed_sim': description} if description else None) as bag:
        for name, type_name in TOPICS.items():
            bag.add_topic(name, type_name, RELIABLE)
        for frame in frames:
            for name, message in frame_messages(frame, camera).items():
                bag.write(name, serialize_message(message), frame.stamp_ns)
            count += 1
    return count


# The dataset's classes: the six weeds, then the crop.
DATASET_CLASSES = (*CLASS_NAMES, CROP_LABEL)


def yolo_class(plant: PlantTruth) -> int:
    """The plant's index in DATASET_CLASSES."""
    return plant.class_id if plant.is_weed else len(CLASS_NAMES)


def yolo_label_lines(frame: Frame) -> list[str]:
    """Pose rows `class cx cy w h kx ky v` (normalised) for every plant of a frame, crops included.

    The keypoint is the plant's base in edge coordinates (as the box): visibility 2 where the
    base is seen, 1 where a leaf covers it, and 0 0 0 where it lies outside the image.
    """
    h, w = frame.left.shape[:2]
    lines = []
    for plant in frame.truth.plants:
        x0, y0, x1, y1 = plant.box
        if plant.base_in_image(w, h):
            u, v = plant.reference_pixel + 0.5
            keypoint = f'{u / w:.6f} {v / h:.6f} {2 if plant.base_visible else 1}'
        else:
            keypoint = '0 0 0'
        lines.append(f'{yolo_class(plant)} {(x0 + x1) / 2 / w:.6f} {(y0 + y1) / 2 / h:.6f} '
                     f'{(x1 - x0) / w:.6f} {(y1 - y0) / h:.6f} {keypoint}')
    return lines


def split_of(scene_index: int, validation_fraction: float = 0.2) -> str:
    """Train/val by scene (never by frame), stable under any dataset size."""
    bucket = zlib.crc32(f'scene-{scene_index}'.encode()) % 1000
    return 'val' if bucket < validation_fraction * 1000 else 'train'


def write_yolo_frame(root: Path, scene_index: int, frame: Frame) -> None:
    split = split_of(scene_index)
    name = f'scene{scene_index:05d}_f{frame.index:02d}'
    (root / 'images' / split).mkdir(parents=True, exist_ok=True)
    (root / 'labels' / split).mkdir(parents=True, exist_ok=True)
    cv2.imwrite(str(root / 'images' / split / f'{name}.jpg'), frame.left[..., ::-1], [cv2.IMWRITE_JPEG_QUALITY, 92])
    (root / 'labels' / split / f'{name}.txt').write_text(''.join(line + '\n' for line in yolo_label_lines(frame)))


def write_yolo_yaml(root: Path, description: str, scene_seeds: list[int]) -> None:
    """data.yaml: splits, classes, the pose layout (one keypoint: the base), and the scene seeds (first, last)."""
    (root / 'data.yaml').write_text(yaml.safe_dump({
        'path': str(root.resolve()), 'train': 'images/train', 'val': 'images/val',
        'nc': len(DATASET_CLASSES), 'names': list(DATASET_CLASSES), 'kpt_shape': [1, 3], 'flip_idx': [0],
        'source': description, 'scene_seeds': scene_seeds,
    }, sort_keys=False))


def write_stereo_frame(root: Path, scene_index: int, frame: Frame) -> None:
    """left/right PNG and the left disparity (float32 .npy, pixels, 0 = unknown)."""
    write_stereo_pair(root / split_of(scene_index), f'scene{scene_index:05d}_f{frame.index:02d}',
                      frame.left, frame.right, frame.truth.disparity)


def write_stereo_pair(folder: Path, name: str, left: np.ndarray, right: np.ndarray, disparity: np.ndarray) -> None:
    """`name`_left.png, _right.png (from RGB) and _disparity.npy in `folder`: the stereo export's layout."""
    folder.mkdir(parents=True, exist_ok=True)
    cv2.imwrite(str(folder / f'{name}_left.png'), left[..., ::-1])
    cv2.imwrite(str(folder / f'{name}_right.png'), right[..., ::-1])
    np.save(folder / f'{name}_disparity.npy', disparity)


def annotate(frame: Frame) -> np.ndarray:
    """The left image with each plant's box, label and reference point drawn in (BGR)."""
    image = np.ascontiguousarray(frame.left[..., ::-1])
    for plant in frame.truth.plants:
        colour = (40, 220, 255) if plant.is_weed else (255, 160, 60)
        x0, y0, x1, y1 = plant.box
        cv2.rectangle(image, (x0, y0), (x1 - 1, y1 - 1), colour, 2)
        cv2.putText(image, f'{plant.label} z={plant.reference_camera[2] * 1000:.0f}mm', (x0, max(y0 - 5, 12)),
                    cv2.FONT_HERSHEY_SIMPLEX, 0.5, colour, 1, cv2.LINE_AA)
        u, v = plant.reference_pixel
        cv2.drawMarker(image, (int(round(u)), int(round(v))), colour, cv2.MARKER_CROSS, 12, 2)
    return image
