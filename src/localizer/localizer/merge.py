"""One target per plant: overlapping detections merged into plant groups before they are measured (ROS-free).

A detector can box one plant twice: two classes for one weed (non-maximum suppression runs per
class), a leaf cluster boxed apart from its plant, a crop also boxed as a weed. Each box would
become a target, the laser would be sent to one plant twice, and one of those shots could be at a
crop. So detections (of any classes) whose boxes overlap are one plant: pairs with an IoU of at
least `iou`, or whose intersection covers at least `cover` of the smaller box (a part boxed inside
the whole has a small IoU but is covered by it).

Boxes alone cannot tell one plant boxed twice from two plants whose boxes overlap: in a dense
stand a seedling's box lies inside its large neighbour's (a cover of 1). So where both detections
of a pair carry a confident base keypoint (base_confidence >= `min_base_confidence`), the
keypoints decide too: two boxes of one plant point at one base, and the pair is one plant only if
its two bases lie within `base_distance` times the smaller box's diagonal of each other.
`base_distance` 0 turns this off (boxes alone decide, as for a detector without a keypoint head).

Pairs join transitively: A with B and B with C put A, B and C in one group, so a chain of
overlaps can join a patch of plants into one group (whose representative box is one plant's);
the keypoint test above is what keeps neighbours apart.

Crop safety first: a group that holds a crop detection (weed_common.classes.is_crop) is a crop,
never a weed target, whatever the other members say: a weed box on a crop's base is more likely
the crop misread than a weed the laser may fire at. A crop group is represented by its
highest-scoring crop member (so a crop is located on a crop's box and keypoint, and keeps the
crop class for its tracker); a weed group by its highest-scoring member (its box, class, score
and keypoint).
"""
from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Protocol

import numpy as np

from weed_common.classes import is_crop

Box = tuple[float, float, float, float]   # x_min, y_min, x_max, y_max


class Boxed(Protocol):
    """What grouping reads of a detection (localize.Detection has it)."""

    @property
    def label(self) -> str:
        ...

    @property
    def score(self) -> float:
        ...

    @property
    def box(self) -> Box:
        ...

    @property
    def base(self) -> tuple[float, float] | None:
        ...

    @property
    def base_confidence(self) -> float:
        ...


@dataclass(frozen=True)
class MergeOptions:
    iou: float = 0.3     # boxes overlapping by at least this IoU are one plant
    cover: float = 0.6   # or whose intersection covers at least this fraction of the smaller box
    base_distance: float = 0.2        # but not with confident bases further apart than this x the smaller diagonal
    min_base_confidence: float = 0.5  # a base keypoint at least this confident counts (one of 0 never does)

    def __post_init__(self) -> None:
        if not (0 < self.iou <= 1 and 0 < self.cover <= 1 and self.base_distance >= 0
                and 0 <= self.min_base_confidence <= 1):
            raise ValueError(f'invalid merge options: {self} (iou and cover must be in (0, 1], base_distance >= 0, '
                             'min_base_confidence in [0, 1])')


@dataclass(frozen=True)
class PlantGroup:
    """The detections of one plant."""

    representative: Boxed          # the member that stands for the plant (see the module docstring)
    merged: tuple[Boxed, ...]      # the other members, in input order
    is_crop: bool                  # a member is a crop detection: the plant is a crop, never a target


def same_plant_matrix(boxes: Sequence[Box], options: MergeOptions = MergeOptions(),
                      bases: Sequence[tuple[float, float] | None] | None = None) -> np.ndarray:
    """(N, N) bool: which pairs of N boxes are one plant's (see the module docstring).

    bases: per box its confident base keypoint (x, y), or None where it has none; None: no keypoints.
    All pairs at once: a frame may hold hundreds of detections. A box without area is no plant's pair.
    """
    b = np.asarray(boxes, dtype=np.float64).reshape(-1, 4)
    width = np.clip(np.minimum(b[:, None, 2], b[None, :, 2]) - np.maximum(b[:, None, 0], b[None, :, 0]), 0, None)
    height = np.clip(np.minimum(b[:, None, 3], b[None, :, 3]) - np.maximum(b[:, None, 1], b[None, :, 1]), 0, None)
    intersection = width * height
    sides = np.clip(b[:, 2:] - b[:, :2], 0, None)
    area = sides[:, 0] * sides[:, 1]
    union = area[:, None] + area[None, :] - intersection
    smaller = np.minimum(area[:, None], area[None, :])
    with np.errstate(divide='ignore', invalid='ignore'):
        iou = np.where(union > 0, intersection / union, 0.0)
        cover = np.where(smaller > 0, intersection / smaller, 0.0)
    overlapping = (iou >= options.iou) | (cover >= options.cover)
    if bases is None or options.base_distance == 0:
        return overlapping
    points = np.array([(np.nan, np.nan) if base is None else base for base in bases], dtype=np.float64).reshape(-1, 2)
    distance = np.linalg.norm(points[:, None] - points[None, :], axis=-1)   # NaN where either has no base
    diagonal = np.hypot(sides[:, 0], sides[:, 1])
    apart = distance > options.base_distance * np.minimum(diagonal[:, None], diagonal[None, :])   # False for NaN
    return overlapping & ~apart


def confident_base(detection: Boxed, options: MergeOptions = MergeOptions()) -> tuple[float, float] | None:
    """The detection's base keypoint if it is finite and at least options.min_base_confidence sure, else None.

    A confidence of 0 is no keypoint (what a detector without a keypoint head sends), whatever the option.
    """
    base = detection.base
    if base is None or not detection.base_confidence > 0 or detection.base_confidence < options.min_base_confidence:
        return None
    return base if np.all(np.isfinite(base)) else None


def group_detections(detections: Sequence[Boxed], options: MergeOptions = MergeOptions()) -> list[PlantGroup]:
    """The plant groups of one frame's detections, ordered by their first member's position in `detections`."""
    parent = list(range(len(detections)))

    def root(index: int) -> int:
        while parent[index] != index:
            parent[index] = parent[parent[index]]   # path halving keeps the chains short
            index = parent[index]
        return index

    same = same_plant_matrix([d.box for d in detections], options, [confident_base(d, options) for d in detections])
    for i, j in zip(*np.nonzero(np.triu(same, k=1))):
        first, second = root(int(i)), root(int(j))
        parent[max(first, second)] = min(first, second)
    members: dict[int, list[int]] = {}
    for index in range(len(detections)):
        members.setdefault(root(index), []).append(index)
    groups = []
    for indices in members.values():   # dicts keep insertion order: by first member
        crop_indices = [i for i in indices if is_crop(detections[i].label)]
        candidates = crop_indices or indices
        # Highest score first; of equal scores the earliest, so the result does not depend on float ties.
        best = min(candidates, key=lambda i: (-detections[i].score, i))
        groups.append(PlantGroup(detections[best], tuple(detections[i] for i in indices if i != best),
                                 bool(crop_indices)))
    return groups
