"""One frame's detections to tracked 3D targets in the camera and laser frames (ROS-free)."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from localizer.hand_eye import HandEye
from localizer.target_depth import DepthOptions, measure_target, TargetDepth
from localizer.tracking import Measurement, Track, Tracker, TrackerOptions
from weed_common.stereo import RectifiedStereo


@dataclass(frozen=True)
class Detection:
    class_id: int
    label: str
    score: float
    box: tuple[float, float, float, float]   # x_min, y_min, x_max, y_max, edge coordinates (px)


@dataclass(frozen=True)
class Target:
    detection: Detection
    depth: TargetDepth
    position_camera: np.ndarray   # aim point, left optical frame, m
    position_laser: np.ndarray    # aim point, laser frame, m
    track_id: int
    velocity_laser: np.ndarray    # m/s


@dataclass
class FrameResult:
    targets: list[Target]
    unmeasured: list[Detection]   # detections with no valid depth in or around their box


class Localizer:
    """Representative depth, aim point, hand-eye transform and tracking for each frame."""

    def __init__(self, hand_eye: HandEye, depth_options: DepthOptions = DepthOptions(),
                 tracker_options: TrackerOptions = TrackerOptions()) -> None:
        self.hand_eye = hand_eye
        self.depth_options = depth_options
        self.tracker = Tracker(tracker_options)

    def process(self, stamp_ns: int, disparity: np.ndarray, camera: RectifiedStereo,
                detections: list[Detection], guide: np.ndarray | None = None) -> FrameResult:
        """guide: the (H, W, 3) RGB left image, for telling plant from soil by colour (target_depth)."""
        if disparity.shape != (camera.height, camera.width):
            raise ValueError(f'disparity is {disparity.shape[1]}x{disparity.shape[0]}, '
                             f'camera_info {camera.width}x{camera.height}')
        if guide is not None and guide.shape[:2] != disparity.shape:
            raise ValueError(f'image is {guide.shape[1]}x{guide.shape[0]}, disparity '
                             f'{disparity.shape[1]}x{disparity.shape[0]}')
        measured: list[tuple[Detection, TargetDepth]] = []
        unmeasured = []
        for detection in detections:
            depth = measure_target(disparity, detection.box, camera, self.depth_options, guide)
            if depth is None:
                unmeasured.append(detection)
            else:
                measured.append((detection, depth))
        in_laser = [self.hand_eye.to_laser(depth.base_camera) for _, depth in measured]
        tracks: list[Track] = self.tracker.update(
            stamp_ns, [Measurement(d.class_id, p) for (d, _), p in zip(measured, in_laser)])
        targets = [Target(detection, depth, depth.base_camera, laser, track.track_id, track.velocity.copy())
                   for (detection, depth), laser, track in zip(measured, in_laser, tracks)]
        return FrameResult(targets, unmeasured)
