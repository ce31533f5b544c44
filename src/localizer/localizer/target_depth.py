"""Representative depth and aim point of one detected plant from a (refined) disparity map.

A detection box holds the plant, soil around it, and sometimes part of a neighbour. The box
median mixes all three (the soil pulls it far, more so the sparser the plant). Instead:

1. Local ground: a plane fitted to the 3D points of a ring of pixels around the box (width
   `ring_fraction` of the box's larger side), by total least squares with the points more than
   `inlier_sigmas` robust sigmas off the plane dropped and the fit repeated (neighbouring
   plants in the ring are off the plane). The ring's robust sigma is the depth noise here.
2. Plant pixels, from colour when the guide image is RGB: vegetation by the excess-green index
   (2g - r - b of the chromaticities, Woebbecke et al. 1995) above its Otsu threshold over box and
   ring, when that split separates two classes (means at least `min_green_contrast` apart).
   Colour does not depend on the depth noise; selecting pixels by their measured height does
   (noise that lifts a soil pixel over the threshold selects it), which biases the depth
   towards the camera the noisier the disparity. Without usable colour (grey images, no green):
   box pixels higher above the plane than max(min_height_m, height_sigmas x that noise). Of
   either, the 8-connected component (after a 3x3 closing) whose bounding box best fits the
   detection box is the detected plant: the detector drew the box around it, while a neighbour
   reaching into the box covers only part of it.
3. Representative depth: the median z of the plant pixels, spread their robust sigma
   (1.4826 MAD). A median is a maximally trimmed mean: leaf tips and mismatches do not move it.
4. Aim point, the plant's base centre: the 3D centroid of the plant pixels moved along the
   plane's normal onto the plane (the stem stands on the ground under the canopy's centre; going
   along the normal rather than the viewing ray keeps this right for a tilted camera). On the
   simulator's plants, whose true base is known, the centroid of even the exact visible mask lies
   a median 7.6 mm from the base (asymmetric leaves); the box centre 7.7 mm; the densest point of
   the mask (where blades converge) 12.0 mm: the centroid it is.

A target with nothing above the ground (a flat marker, a seedling under the noise) is taken at
the ground plane where the box centre's viewing ray meets it. With no usable ring (the box fills
the image, or the ring has no valid depth) the box's valid pixels give a median depth and the
aim point is the box centre at that depth ('box' method).
"""
from __future__ import annotations

from dataclasses import dataclass
import math

import cv2
import numpy as np

from weed_common.stereo import box_pixel_slices, RectifiedStereo

ROBUST_SIGMA = 1.4826  # MAD to standard deviation for a normal distribution


@dataclass(frozen=True)
class DepthOptions:
    ring_fraction: float = 0.25      # ring width around the box, fraction of its larger side
    min_ring_px: int = 4             # and at least this many pixels
    min_ring_points: int = 20        # valid ring pixels needed to fit the ground
    inlier_sigmas: float = 2.5       # ground fit: drop points further off the plane than this
    plane_iterations: int = 4
    max_plane_points: int = 4096     # ground fit on at most this many ring points, evenly spaced
    height_sigmas: float = 3.0       # plant pixels stand this many ground-noise sigmas above the plane
    min_height_m: float = 0.003      # and at least this high
    min_plant_pixels: int = 6        # fewer plant pixels than this: a flat target
    min_green_contrast: float = 0.05  # excess-green class means this far apart, or colour is not used

    def __post_init__(self) -> None:
        if not (0 <= self.ring_fraction <= 2 and self.min_ring_px >= 1 and self.min_ring_points >= 3
                and self.inlier_sigmas > 0 and self.plane_iterations >= 1 and self.height_sigmas >= 0
                and self.min_height_m >= 0 and self.min_plant_pixels >= 1 and self.max_plane_points >= 3):
            raise ValueError(f'invalid depth options: {self}')


@dataclass(frozen=True)
class GroundPlane:
    """Points p with normal . (p - point) = 0; the normal points towards the camera."""

    normal: np.ndarray
    point: np.ndarray
    noise_m: float    # robust sigma of the inliers' distances to the plane

    def height(self, points: np.ndarray) -> np.ndarray:
        """Signed distance above the plane (towards the camera), m."""
        return (points - self.point) @ self.normal

    def intersect(self, direction: np.ndarray) -> np.ndarray | None:
        """Where the ray from the camera centre along `direction` meets the plane, or None."""
        facing = float(direction @ self.normal)
        if abs(facing) < 1e-9:
            return None
        t = float(self.point @ self.normal) / facing
        return t * direction if t > 0 else None


@dataclass(frozen=True)
class TargetDepth:
    depth_m: float            # representative depth, z in the left optical frame
    spread_m: float           # robust sigma of the depths it was taken from
    base_camera: np.ndarray   # aim point (the base centre), left optical frame, m
    plant_pixels: int         # pixels the depth was taken from (0 for a flat target)
    method: str               # 'plant', 'flat' or 'box' (see the module docstring)


def fit_ground_plane(points: np.ndarray, options: DepthOptions = DepthOptions()) -> GroundPlane | None:
    """Robust total-least-squares plane through (N, 3) points; None if fewer than min_ring_points."""
    # A plane has three parameters: a few thousand evenly spread points fix it as well as the
    # hundreds of thousands a large box's ring holds at 1280x800, at a fraction of the cost.
    step = max(1, math.ceil(len(points) / options.max_plane_points))
    points = points[::step]
    inliers = points
    plane = None
    for _ in range(options.plane_iterations):
        if len(inliers) < options.min_ring_points:
            return plane
        centre = inliers.mean(axis=0)
        offsets = inliers - centre
        # The normal is the direction of least spread: the scatter matrix's smallest eigenvector
        # (the same as the SVD's last right-singular vector, without an N x 3 factorisation).
        normal = np.linalg.eigh(offsets.T @ offsets)[1][:, 0]
        if normal @ -centre < 0:   # towards the camera, which sits at the origin
            normal = -normal
        distance = (points - centre) @ normal
        spread = ROBUST_SIGMA * float(np.median(np.abs((inliers - centre) @ normal)))
        plane = GroundPlane(normal, centre, spread)
        inliers = points[np.abs(distance) <= max(options.inlier_sigmas * spread, 1e-5)]
    return plane


def measure_target(disparity: np.ndarray, box, camera: RectifiedStereo,
                   options: DepthOptions = DepthOptions(), guide: np.ndarray | None = None) -> TargetDepth | None:
    """Representative depth and aim point of the plant in `box` (edge coordinates, see weed_common.stereo).

    disparity: (H, W) left-view disparity in px of `camera`'s images, NaN or <= 0 where invalid.
    guide: the (H, W, 3) RGB left image, for the vegetation mask (optional).
    None when neither the box nor its surroundings hold a valid disparity.
    """
    height, width = disparity.shape
    rows, cols = box_pixel_slices(box, width, height)
    if rows.start >= rows.stop or cols.start >= cols.stop:
        return None
    ring = max(options.min_ring_px, int(round(options.ring_fraction * max(rows.stop - rows.start,
                                                                          cols.stop - cols.start))))
    outer_rows = slice(max(rows.start - ring, 0), min(rows.stop + ring, height))
    outer_cols = slice(max(cols.start - ring, 0), min(cols.stop + ring, width))
    v, u = np.mgrid[outer_rows, outer_cols]
    depth = camera.depth_from_disparity(disparity[outer_rows, outer_cols])
    points = camera.back_project(u, v, depth)
    valid = np.isfinite(depth)
    inside = np.zeros(depth.shape, bool)
    inside[rows.start - outer_rows.start:rows.stop - outer_rows.start,
           cols.start - outer_cols.start:cols.stop - outer_cols.start] = True
    plane = fit_ground_plane(points[valid & ~inside], options)
    box_valid = valid & inside
    if plane is None:
        return _box_median(points, box_valid, box, camera)

    green = None if guide is None or guide.ndim != 3 else vegetation_mask(guide[outer_rows, outer_cols], options)
    if green is not None:
        candidates = green & box_valid
    else:
        threshold = max(options.min_height_m, options.height_sigmas * plane.noise_m)
        candidates = np.zeros(depth.shape, bool)
        candidates[box_valid] = plane.height(points[box_valid]) > threshold
    plant = _boxed_component(candidates, slice(rows.start - outer_rows.start, rows.stop - outer_rows.start),
                             slice(cols.start - outer_cols.start, cols.stop - outer_cols.start))
    count = int(plant.sum())
    if count >= options.min_plant_pixels:
        plant_points = points[plant]
        z = plant_points[:, 2]
        median = float(np.median(z))
        centroid = plant_points.mean(axis=0)
        base = centroid - plane.height(centroid) * plane.normal
        return TargetDepth(median, ROBUST_SIGMA * float(np.median(np.abs(z - median))), base, count, 'plant')
    hit = plane.intersect(camera.ray(*_box_centre(box)))
    if hit is None:
        return _box_median(points, box_valid, box, camera)
    return TargetDepth(float(hit[2]), plane.noise_m, hit, 0, 'flat')


def _box_centre(box) -> tuple[float, float]:
    """The box centre in pixel-centre coordinates (u, v)."""
    x_min, y_min, x_max, y_max = (float(value) for value in box)
    return (x_min + x_max) / 2 - 0.5, (y_min + y_max) / 2 - 0.5


def _box_median(points: np.ndarray, box_valid: np.ndarray, box, camera: RectifiedStereo) -> TargetDepth | None:
    if not box_valid.any():
        return None
    z = points[box_valid][:, 2]
    median = float(np.median(z))
    base = camera.ray(*_box_centre(box)) * median
    return TargetDepth(median, ROBUST_SIGMA * float(np.median(np.abs(z - median))), base, int(box_valid.sum()), 'box')


def vegetation_mask(rgb: np.ndarray, options: DepthOptions = DepthOptions()) -> np.ndarray | None:
    """Pixels of an RGB region whose excess green is above the region's Otsu threshold.

    None if the region does not split into two classes of distinct greenness.
    """
    values = rgb.astype(np.float32)
    total = values.sum(axis=2) + 1e-6
    excess_green = (2 * values[..., 1] - values[..., 0] - values[..., 2]) / total   # in [-1, 2]
    scaled = np.clip((excess_green + 1) * (255 / 3), 0, 255).astype(np.uint8)
    threshold, _ = cv2.threshold(scaled, 0, 255, cv2.THRESH_BINARY + cv2.THRESH_OTSU)
    green = scaled > threshold
    if green.all() or not green.any():
        return None
    if excess_green[green].mean() - excess_green[~green].mean() < options.min_green_contrast:
        return None
    return green


def _boxed_component(mask: np.ndarray, box_rows: slice, box_cols: slice) -> np.ndarray:
    """The 8-connected component (of a 3x3 closing of `mask`, restricted to `mask`) the box was drawn around.

    A detector's box is tight around its plant: the component whose own bounding box overlaps the
    detection box best (IoU) is the plant; a neighbour reaching in covers only part of it. Ties
    go to the larger component.
    """
    if not mask.any():
        return mask
    closed = cv2.morphologyEx(mask.astype(np.uint8), cv2.MORPH_CLOSE, np.ones((3, 3), np.uint8))
    count, labels, stats, _ = cv2.connectedComponentsWithStats(closed, connectivity=8)
    left, top = stats[1:, cv2.CC_STAT_LEFT], stats[1:, cv2.CC_STAT_TOP]
    right, bottom = left + stats[1:, cv2.CC_STAT_WIDTH], top + stats[1:, cv2.CC_STAT_HEIGHT]
    overlap = (np.clip(np.minimum(right, box_cols.stop) - np.maximum(left, box_cols.start), 0, None)
               * np.clip(np.minimum(bottom, box_rows.stop) - np.maximum(top, box_rows.start), 0, None))
    box_area = (box_rows.stop - box_rows.start) * (box_cols.stop - box_cols.start)
    iou = overlap / ((right - left) * (bottom - top) + box_area - overlap)
    best = 1 + int(np.lexsort((stats[1:, cv2.CC_STAT_AREA], iou))[-1])
    return (labels == best) & mask


def box_median_depth(disparity: np.ndarray, box, camera: RectifiedStereo) -> float | None:
    """The plain median depth of the box's valid pixels: the reference the accuracy script compares to."""
    rows, cols = box_pixel_slices(box, *disparity.shape[::-1])
    depth = camera.depth_from_disparity(disparity[rows, cols])
    depth = depth[np.isfinite(depth)]
    return float(np.median(depth)) if depth.size else None
