"""Per-frame ground truth from a render: depth, disparity, masks, boxes, 3D reference points."""
from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from weed_sim.camera import StereoCamera
from weed_sim.scene import Scene

if TYPE_CHECKING:   # the renderer (OpenGL) is not needed to read the truth, only to make it
    from weed_sim.render import StereoRender

MIN_VISIBLE_PIXELS = 12  # fewer visible pixels than this is not a detectable plant
# The base counts as hidden when the surface seen at its pixel is this much nearer the camera
# (a leaf over the stem), as a pose label's visibility 1 says.
BASE_COVER_M = 0.002


@dataclass(frozen=True)
class PlantTruth:
    instance: int
    class_id: int
    label: str
    box: tuple[int, int, int, int]   # x_min, y_min, x_max, y_max in pixels; max edges exclusive
    visible_pixels: int
    reference_camera: np.ndarray     # base centre, left optical frame, metres
    reference_pixel: np.ndarray      # its projection into the left image (pixel-centre coordinates)
    base_visible: bool               # nothing covers the base at that pixel (it may still lie outside the image)

    @property
    def is_weed(self) -> bool:
        return self.class_id >= 0

    def base_in_image(self, width: int, height: int) -> bool:
        u, v = self.reference_pixel
        return -0.5 <= u < width - 0.5 and -0.5 <= v < height - 0.5


@dataclass
class FrameTruth:
    depth: np.ndarray      # (H, W) float32 metres along the optical axis, 0 = none
    disparity: np.ndarray  # (H, W) float32 pixels, x_right = x_left - d, 0 = none
    instance: np.ndarray   # (H, W) int32: plant/distractor instance, -1 ground
    plants: list[PlantTruth]
    markers_camera: np.ndarray  # (N, 3) board targets in the left optical frame

    def mask(self, instance: int) -> np.ndarray:
        return self.instance == instance


def frame_truth(scene: Scene, camera: StereoCamera, render: StereoRender, *, offset=(0.0, 0.0, 0.0),
                hidden=()) -> FrameTruth:
    depth = render.left.depth
    disparity = np.nan_to_num(camera.stereo.disparity_from_depth(depth), nan=0.0).astype(np.float32)   # 0: no surface
    instance = render.left.instance
    plants = []
    present = np.bincount(instance.ravel() + 1)
    offset = np.asarray(offset, float)
    for plant in scene.plants:
        if (plant.instance in hidden or plant.instance + 1 >= len(present)
                or present[plant.instance + 1] < MIN_VISIBLE_PIXELS):
            continue
        rows, cols = np.nonzero(instance == plant.instance)
        reference = camera.to_left_optical((plant.reference_world + offset)[None])[0]
        pixel = camera.stereo.project(reference)
        plants.append(PlantTruth(
            instance=plant.instance, class_id=plant.class_id, label=plant.label,
            box=(int(cols.min()), int(rows.min()), int(cols.max()) + 1, int(rows.max()) + 1),
            visible_pixels=len(rows), reference_camera=reference, reference_pixel=pixel,
            base_visible=_base_uncovered(depth, pixel, float(reference[2]))))
    markers = camera.to_left_optical(scene.markers + offset) if len(scene.markers) else np.zeros((0, 3))
    return FrameTruth(depth, disparity, instance, plants, markers)


def _base_uncovered(depth: np.ndarray, pixel: np.ndarray, base_depth: float) -> bool:
    """Whether the surface seen at the base's pixel is the base (soil or stem), not a leaf above it."""
    column, row = int(round(pixel[0])), int(round(pixel[1]))
    if not (0 <= row < depth.shape[0] and 0 <= column < depth.shape[1]):
        return False
    seen = float(depth[row, column])
    return seen <= 0 or seen >= base_depth - BASE_COVER_M
