"""One frame's detections to tracked 3D targets and crops in the camera and laser frames (ROS-free).

Per frame: overlapping detections are merged into one per plant (merge.py: a group holding a
crop detection is a crop, never a target); each plant's depth and aim point are measured
(target_depth.py), moved into the laser frame (hand_eye.py) and tracked (tracking.py). Weeds and
crops have a tracker each, so a crop never continues a weed's track (or the other way round);
their ids count independently, so a weed and a crop may carry the same id. Every plant rides on one
bed: with `shared_velocity` (the default) every target and crop carries the bed's velocity, the
median of the newest `bed_samples` fitted velocities of the weed tracks (tracking.BedMotion), and
the trackers predict every track with it to associate the next frame's plants; without, a weed seen
before carries its own track's, and each track is predicted with its own. A plant seen for the first
time has no velocity of its own yet and gets the bed's either way: a crop seen once must still be
predicted to where the bed has carried it when the laser fires beside it. Crops move with the bed's
velocity whenever there is one, shared or not: crops stand in rows at a spacing the bed covers
between two frames at speed, so a crop's own track may continue on its neighbour.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from localizer.hand_eye import HandEye
from localizer.merge import group_detections, MergeOptions
from localizer.target_depth import DepthOptions, measure_target, TargetDepth
from localizer.tracking import BedMotion, Measurement, Track, Tracker, TrackerOptions
from weed_common.stereo import RectifiedStereo


@dataclass(frozen=True)
class Detection:
    class_id: int
    label: str
    score: float
    box: tuple[float, float, float, float]   # x_min, y_min, x_max, y_max, edge coordinates (px)
    base: tuple[float, float] | None = None   # the detector's base keypoint (x, y), edge coordinates (px)
    base_confidence: float = 0.0              # 0..1; 0 from a detector without a keypoint head


@dataclass(frozen=True)
class Target:
    detection: Detection          # the plant's representative detection (merge.py)
    depth: TargetDepth            # depth, aim point, aim method, footprint radius
    position_camera: np.ndarray   # aim point, left optical frame, m
    position_laser: np.ndarray    # aim point, laser frame, m
    track_id: int
    velocity_laser: np.ndarray    # m/s


@dataclass
class FrameResult:
    targets: list[Target]         # the weeds: what the laser may shoot
    unmeasured: list[Detection]   # plants (weeds and crops) with no valid depth in or around their box
    crops: list[Target] = field(default_factory=list)       # the crop plants, located as targets: never shot
    merged: list[Detection] = field(default_factory=list)   # detections merged into another one's plant
    # Weeds cut by the image's border with no confident base keypoint: their base may lie outside the
    # image, and an aim at the visible part's centre would waste the one shot their track gets. They
    # become targets once the keypoint is confident or the plant is in view (crops are never held back).
    partial: list[Detection] = field(default_factory=list)


class Localizer:
    """Merging, representative depth, aim point, hand-eye transform and tracking for each frame."""

    def __init__(self, hand_eye: HandEye, depth_options: DepthOptions = DepthOptions(),
                 tracker_options: TrackerOptions = TrackerOptions(),
                 merge_options: MergeOptions = MergeOptions()) -> None:
        self.hand_eye = hand_eye
        self.depth_options = depth_options
        self.merge_options = merge_options
        self.tracker = Tracker(tracker_options)        # weeds
        self.crop_tracker = Tracker(tracker_options)   # crops
        self.bed = BedMotion(tracker_options.bed_samples)

    def process(self, stamp_ns: int, disparity: np.ndarray, camera: RectifiedStereo,
                detections: list[Detection], guide: np.ndarray | None = None) -> FrameResult:
        """guide: the (H, W, 3) RGB left image, for telling plant from soil by colour (target_depth)."""
        if disparity.shape != (camera.height, camera.width):
            raise ValueError(f'disparity is {disparity.shape[1]}x{disparity.shape[0]}, '
                             f'camera_info {camera.width}x{camera.height}')
        if guide is not None and guide.shape[:2] != disparity.shape:
            raise ValueError(f'image is {guide.shape[1]}x{guide.shape[0]}, disparity '
                             f'{disparity.shape[1]}x{disparity.shape[0]}')
        groups = group_detections(detections, self.merge_options)
        weeds: list[tuple[Detection, TargetDepth]] = []
        crops: list[tuple[Detection, TargetDepth]] = []
        result = FrameResult([], [], merged=[member for group in groups for member in group.merged])
        for group in groups:
            detection = group.representative
            depth = measure_target(disparity, detection.box, camera, self.depth_options, guide,
                                   detection.base, detection.base_confidence)
            if depth is None:
                result.unmeasured.append(detection)
            elif group.is_crop:
                crops.append((detection, depth))
            elif depth.method != 'keypoint' and touches_border(detection.box, camera):
                result.partial.append(detection)
            else:
                weeds.append((detection, depth))
        weed_tracks = self._track(self.tracker, stamp_ns, weeds)
        crop_tracks = self._track(self.crop_tracker, stamp_ns, crops)
        bed = self.bed.update([track for _, _, track in weed_tracks], [track for _, _, track in crop_tracks])
        known = bed is not None
        bed = bed if known else np.zeros(3)
        shared = self.tracker.options.shared_velocity
        result.targets = [self._target(*tracked, bed, with_bed=shared) for tracked in weed_tracks]
        result.crops = [self._target(*tracked, bed, with_bed=shared or known) for tracked in crop_tracks]
        return result

    def _track(self, tracker: Tracker, stamp_ns: int, measured: list[tuple[Detection, TargetDepth]]):
        in_laser = [self.hand_eye.to_laser(depth.base_camera) for _, depth in measured]
        bed = self.bed.velocity if tracker.options.shared_velocity else None
        tracks = tracker.update(stamp_ns, [Measurement(d.class_id, p) for (d, _), p in zip(measured, in_laser)], bed)
        return list(zip(measured, in_laser, tracks))

    @staticmethod
    def _target(measured: tuple[Detection, TargetDepth], laser: np.ndarray, track: Track, bed: np.ndarray,
                with_bed: bool = False) -> Target:
        """with_bed: the bed's velocity even for a plant seen before."""
        detection, depth = measured
        velocity = track.velocity.copy() if track.hits > 1 and not with_bed else bed.copy()
        return Target(detection, depth, depth.base_camera, laser, track.track_id, velocity)


def touches_border(box: tuple[float, float, float, float], camera: RectifiedStereo, margin_px: float = 1.0) -> bool:
    """Whether a box (edge coordinates) reaches within `margin_px` of the image's border."""
    x_min, y_min, x_max, y_max = box
    return (x_min < margin_px or y_min < margin_px or x_max > camera.width - margin_px
            or y_max > camera.height - margin_px)
