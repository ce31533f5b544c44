"""Representative depth and aim point of one detected plant from a (refined) disparity map.

A detection box holds the plant, soil around it, and sometimes part of a neighbour. The box
median mixes all three (the soil pulls it far, more so the sparser the plant). Instead:

1. Local ground: a plane fitted to the 3D points of a ring of pixels around the box (width
   `ring_fraction` of the box's larger side), by total least squares with the points more than
   `inlier_sigmas` robust sigmas off the plane dropped and the fit repeated (neighbouring
   plants in the ring are off the plane). The ring's robust sigma is the depth noise here.
   With colour, ring pixels within `vegetation_margin_px` of vegetation are left out first:
   stereo matching carries a leaf's disparity a few pixels onto the soil beside it, a band of
   soil-coloured points at leaf height that lifts the plane (the aim point comes out too near)
   by less than the inlier test can see.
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
4. Aim point, the plant's base (its growing point, where the laser must dwell), by the first of
   these methods that applies (TargetDepth.method):
   - 'keypoint', when the detector regressed the base as a keypoint with a confidence of at least
     `min_keypoint_confidence`: where the keypoint pixel's viewing ray meets the ground plane of
     step 1. The base stands on the ground, and a leaf over it does not matter: the ray goes
     through the leaf to the ground point behind it. Where no plane is usable (no ring, or the ray
     misses it), the keypoint's own depth instead: the median valid depth in a
     `keypoint_window_px` square around the keypoint pixel, taken along its ray (a leaf over the
     base pulls this one towards the camera). Where that window has no valid depth either, the
     next method applies.
   - 'canopy', when step 2 found at least `min_plant_pixels` plant pixels: their 3D centroid moved
     along the plane's normal onto the plane (the stem stands on the ground under the canopy's
     centre; going along the normal rather than the viewing ray keeps this right for a tilted
     camera). On the simulator's plants, whose true base is known, the centroid of even the exact
     visible mask lies a median 7.6 mm from the base (asymmetric leaves); the box centre 7.7 mm;
     the densest point of the mask (where blades converge) 12.0 mm: of the estimates from the
     mask alone the centroid it is, but the mask does not show where the stem is, which is why a
     confident keypoint (the detector's estimate of the base itself) goes first.
   - 'flat': a target with nothing above the ground (a flat marker, a seedling under the noise)
     is taken at the ground plane where the box centre's viewing ray meets it; its depth is that
     point's.
   - 'box': with no usable ring (the box fills the image, or the ring has no valid depth) the
     box's valid pixels give a median depth and the aim point is the box centre at that depth.
   The representative depth and its spread do not depend on the keypoint: they are those of the
   canopy, flat or box case that applies (the plant pixels' median, the flat point's depth, the box
   median); a keypoint moves the aim point only.

The plant's footprint radius (TargetDepth.radius_m), a crop's extent for the laser's no-fire zone, must
cover the leaves on every side of the base, also when the base is not the box's centre. Where the
canopy method found the plant's leaves it is the distance from the aim point to the farthest plant
pixel in the box (of any connected part), both dropped onto the ground plane: the box's corners lie
beyond a round plant's leaves, and a zone that far out spares the weeds next to crops for nothing.
Without leaves, or when the box touches the image border (the plant may go on outside the image), it
is the distance from the aim point to the box's farthest corner at the aim's depth (half the diagonal
would fall short on the far side). The leaves' radius gets `footprint_pad_m` on top, for what the
vegetation mask and the aim point miss.
"""
from __future__ import annotations

from dataclasses import dataclass, replace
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
    min_keypoint_confidence: float = 0.5  # a base keypoint this confident is the aim ('keypoint' method)
    keypoint_window_px: int = 5      # side of the square around the keypoint pixel for its own depth
    use_keypoint: bool = True        # False: always the canopy method (keypoints still tell plants apart in merging)
    # Ground ring pixels within this many pixels of vegetation (by colour) are left out of the ground fit;
    # -1 keeps them. Stereo matching spreads a leaf's disparity a few pixels onto the soil around it.
    vegetation_margin_px: int = 3
    # Added to a footprint measured from the plant's pixels: leaf tips too thin or too pale for the
    # vegetation mask, and the aim point's own error, would otherwise leave the zone short of the leaves.
    footprint_pad_m: float = 0.005

    def __post_init__(self) -> None:
        if not (0 <= self.ring_fraction <= 2 and self.min_ring_px >= 1 and self.min_ring_points >= 3
                and self.inlier_sigmas > 0 and self.plane_iterations >= 1 and self.height_sigmas >= 0
                and self.min_height_m >= 0 and self.min_plant_pixels >= 1 and self.max_plane_points >= 3
                and 0 <= self.min_keypoint_confidence <= 1 and self.keypoint_window_px >= 1
                and self.vegetation_margin_px >= -1 and 0 <= self.footprint_pad_m <= 1):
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
class DepthWindow:
    """The depth map of a box's outer region, back-projecting only the pixels asked for."""

    depth: np.ndarray   # (h, w) m, NaN where invalid
    top: int            # the window's first row and column in the image
    left: int
    camera: RectifiedStereo

    def points(self, mask: np.ndarray, step: int = 1) -> np.ndarray:
        """(N, 3) optical-frame points of every `step`-th pixel of `mask`, in row-major order."""
        index = np.flatnonzero(mask)[::step]
        rows, cols = np.divmod(index, self.depth.shape[1])
        return self.camera.back_project(cols + self.left, rows + self.top, self.depth.ravel()[index])


AIM_METHODS = ('keypoint', 'canopy', 'flat', 'box')   # TargetDepth.method, as the module docstring orders them


@dataclass(frozen=True)
class TargetDepth:
    depth_m: float            # representative depth, z in the left optical frame
    spread_m: float           # robust sigma of the depths it was taken from
    base_camera: np.ndarray   # aim point (the plant's base), left optical frame, m
    plant_pixels: int         # pixels the depth was taken from (0 for a flat target)
    method: str               # how the aim point was found: one of AIM_METHODS (see the module docstring)
    radius_m: float           # footprint radius on the ground around the aim point (module docstring)


def plane_sample_step(count: int, options: DepthOptions = DepthOptions()) -> int:
    """Every how many of `count` ring points the ground fit takes: at most max_plane_points, evenly spaced."""
    return max(1, math.ceil(count / options.max_plane_points))


def fit_ground_plane(points: np.ndarray, options: DepthOptions = DepthOptions()) -> GroundPlane | None:
    """Robust total-least-squares plane through (N, 3) points; None if fewer than min_ring_points."""
    # A plane has three parameters: a few thousand evenly spread points fix it as well as the
    # hundreds of thousands a large box's ring holds at 1280x800, at a fraction of the cost.
    points = points[::plane_sample_step(len(points), options)]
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
                   options: DepthOptions = DepthOptions(), guide: np.ndarray | None = None,
                   base: tuple[float, float] | None = None, base_confidence: float = 0.0) -> TargetDepth | None:
    """Representative depth and aim point of the plant in `box` (edge coordinates, see weed_common.stereo).

    disparity: (H, W) left-view disparity in px of `camera`'s images, NaN or <= 0 where invalid.
    guide: the (H, W, 3) RGB left image, for the vegetation mask (optional).
    base, base_confidence: the detector's base keypoint (x, y) in edge coordinates, as the box, and
    its confidence; it is the aim when at least options.min_keypoint_confidence (the 'keypoint' method).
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
    window = DepthWindow(camera.depth_from_disparity(disparity[outer_rows, outer_cols]), outer_rows.start,
                         outer_cols.start, camera)
    valid = np.isfinite(window.depth)
    inside = np.zeros(valid.shape, bool)
    inside[rows.start - outer_rows.start:rows.stop - outer_rows.start,
           cols.start - outer_cols.start:cols.stop - outer_cols.start] = True
    green = None if guide is None or guide.ndim != 3 else vegetation_mask(guide[outer_rows, outer_cols], options)
    ring = _ground_ring(valid & ~inside, green, options)
    # Only the ring points the fit keeps are back-projected (fit_ground_plane's own sampling then keeps them all).
    plane = fit_ground_plane(window.points(ring, plane_sample_step(np.count_nonzero(ring), options)), options)
    box_valid = valid & inside
    leaves = None
    if plane is None:
        target = _box_median(window.depth, box_valid, box, camera)
    else:
        target, leaves = _on_ground(window, box_valid, plane, box, camera, options, green, (outer_rows, outer_cols),
                                    (rows, cols))
    if target is None:
        return None
    if options.use_keypoint and base is not None and base_confidence >= options.min_keypoint_confidence:
        aim = keypoint_aim(disparity, base, camera, plane, options)
        if aim is not None:
            target = replace(target, base_camera=aim, method='keypoint')
    cut_by_border = rows.start == 0 or cols.start == 0 or rows.stop == height or cols.stop == width
    if leaves is None or cut_by_border:
        radius = footprint_radius(box, target.base_camera, camera)
    else:
        radius = leaf_footprint_radius(leaves, target.base_camera, plane.normal) + options.footprint_pad_m
    return replace(target, radius_m=radius)   # around the final aim


def keypoint_aim(disparity: np.ndarray, base: tuple[float, float], camera: RectifiedStereo,
                 plane: GroundPlane | None, options: DepthOptions = DepthOptions()) -> np.ndarray | None:
    """The aim point of a base keypoint (edge coordinates): its ray met with `plane`, else at its window's depth.

    None when the keypoint is not finite, or the ray misses the plane (or there is none) and the
    keypoint_window_px square around the keypoint pixel holds no valid depth.
    """
    x, y = (float(value) for value in base)
    if not (math.isfinite(x) and math.isfinite(y)):
        return None
    ray = camera.ray(x - 0.5, y - 0.5)   # pixel-centre coordinates, as _box_centre
    if plane is not None:
        hit = plane.intersect(ray)
        if hit is not None:
            return hit
    # Column c spans [c, c + 1): the keypoint lies in pixel (floor(y), floor(x)), the window's centre.
    side = options.keypoint_window_px
    top, left = math.floor(y) - (side - 1) // 2, math.floor(x) - (side - 1) // 2
    window = disparity[max(top, 0):max(top + side, 0), max(left, 0):max(left + side, 0)]
    depth = camera.depth_from_disparity(window)
    depth = depth[np.isfinite(depth)]
    return ray * float(np.median(depth)) if depth.size else None


def _ground_ring(ring: np.ndarray, green: np.ndarray | None, options: DepthOptions) -> np.ndarray:
    """The ring pixels the ground is fitted to: those away from vegetation, unless too few are left."""
    if green is None or options.vegetation_margin_px < 0:
        return ring
    size = 2 * options.vegetation_margin_px + 1
    near_leaves = cv2.dilate(green.astype(np.uint8), np.ones((size, size), np.uint8)) > 0
    soil = ring & ~near_leaves
    return soil if soil.sum() >= options.min_ring_points else ring


def _on_ground(window: DepthWindow, box_valid: np.ndarray, plane: GroundPlane, box, camera: RectifiedStereo,
               options: DepthOptions, green: np.ndarray | None, outer: tuple[slice, slice],
               inner: tuple[slice, slice]) -> tuple[TargetDepth | None, np.ndarray | None]:
    """The canopy, flat or (the box centre's ray missing the plane) box target, given the ground plane.

    green: the vegetation mask of the outer region (None without usable colour). Also the points (N, 3)
    of every plant pixel in the box for the canopy target (for its footprint), else None.
    """
    (outer_rows, outer_cols), (rows, cols) = outer, inner
    if green is not None:
        candidates = green & box_valid
    else:
        threshold = max(options.min_height_m, options.height_sigmas * plane.noise_m)
        candidates = np.zeros(box_valid.shape, bool)
        candidates[box_valid] = plane.height(window.points(box_valid)) > threshold
    plant = _boxed_component(candidates, slice(rows.start - outer_rows.start, rows.stop - outer_rows.start),
                             slice(cols.start - outer_cols.start, cols.stop - outer_cols.start))
    count = int(np.count_nonzero(plant))
    if count >= options.min_plant_pixels:
        # Back-projected once: the plant is one part of the candidates (both in row-major order).
        candidate_points = window.points(candidates)
        plant_points = candidate_points[plant[candidates]]
        z = plant_points[:, 2]
        median = float(np.median(z))
        centroid = plant_points.mean(axis=0)
        base = centroid - plane.height(centroid) * plane.normal
        spread = ROBUST_SIGMA * float(np.median(np.abs(z - median)))
        # The footprint takes every plant pixel in the box, not only the component the aim is taken from:
        # a plant's leaves need not touch one another in the image, and a zone short of a leaf is unsafe.
        return TargetDepth(median, spread, base, count, 'canopy', 0.0), candidate_points
    hit = plane.intersect(camera.ray(*_box_centre(box)))
    if hit is None:
        return _box_median(window.depth, box_valid, box, camera), None
    return TargetDepth(float(hit[2]), plane.noise_m, hit, 0, 'flat', 0.0), None


def footprint_radius(box, aim_camera: np.ndarray, camera: RectifiedStereo) -> float:
    """The plant's footprint radius around its aim point (m): to the box's farthest corner, at the aim's depth."""
    x_min, y_min, x_max, y_max = (float(value) - 0.5 for value in box)   # edge to pixel-centre coordinates
    u, v = camera.project(np.asarray(aim_camera, float))
    du, dv = max(abs(x_min - u), abs(x_max - u)), max(abs(y_min - v), abs(y_max - v))
    return math.hypot(du / camera.fx, dv / camera.fy) * float(aim_camera[2])


def leaf_footprint_radius(leaves: np.ndarray, aim_camera: np.ndarray, up: np.ndarray) -> float:
    """The farthest of the (N, 3) leaf points from the aim point, measured along the ground (normal `up`) (m)."""
    up = np.asarray(up, float) / np.linalg.norm(up)
    offsets = np.asarray(leaves, float) - np.asarray(aim_camera, float)
    along_ground = offsets - np.outer(offsets @ up, up)
    return float(np.sqrt(np.einsum('ij,ij->i', along_ground, along_ground).max()))


def _box_centre(box) -> tuple[float, float]:
    """The box centre in pixel-centre coordinates (u, v)."""
    x_min, y_min, x_max, y_max = (float(value) for value in box)
    return (x_min + x_max) / 2 - 0.5, (y_min + y_max) / 2 - 0.5


def _box_median(depth: np.ndarray, box_valid: np.ndarray, box, camera: RectifiedStereo) -> TargetDepth | None:
    """depth: the window's depth map, box_valid: its valid pixels in the box."""
    z = depth[box_valid]
    if not z.size:
        return None
    median = float(np.median(z))
    base = camera.ray(*_box_centre(box)) * median
    return TargetDepth(median, ROBUST_SIGMA * float(np.median(np.abs(z - median))), base, int(z.size), 'box', 0.0)


def vegetation_mask(rgb: np.ndarray, options: DepthOptions = DepthOptions()) -> np.ndarray | None:
    """Pixels of an RGB region whose excess green is above the region's Otsu threshold.

    None if the region does not split into two classes of distinct greenness.
    """
    red, green, blue = (rgb[..., k].astype(np.float32) for k in range(3))
    excess_green = (2 * green - red - blue) / (red + green + blue + 1e-6)   # in [-1, 2]
    scaled = np.clip((excess_green + 1) * (255 / 3), 0, 255).astype(np.uint8)
    threshold, _ = cv2.threshold(scaled, 0, 255, cv2.THRESH_BINARY + cv2.THRESH_OTSU)
    vegetation = scaled > threshold
    if vegetation.all() or not vegetation.any():
        return None
    if excess_green[vegetation].mean() - excess_green[~vegetation].mean() < options.min_green_contrast:
        return None
    return vegetation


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
