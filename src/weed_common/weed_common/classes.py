"""The class name that marks a crop plant: a detector trained with crops has a class of this name.

Crop detections are never weed targets: the localizer publishes them as `crops` of its target
array, and the laser driver keeps its beam a margin away from each.
"""
from __future__ import annotations

CROP_LABEL = 'crop'


def is_crop(label: str) -> bool:
    return label == CROP_LABEL
