"""The base refiner: each detection's base keypoint estimated again, by BaseNet, from a crop around its box.

The detector sees the whole frame at its input size (at 320, one input pixel is four of a
1280x800 frame), so its keypoint is coarse where the plant is large. The refiner looks at every
detected plant at one crop size, whatever the plant's size in the image: a square of
`context` times the box's longer side, centred on the box, resampled from the full-resolution
image (area interpolation) to `input_size`. Detections of the classes it skips (crops: never
aimed at) keep the detector's keypoint. With `turns` 4 (the default), each crop is also seen turned
by 90, 180 and 270 degrees (BaseNet trained on all eight turns and flips) and the four bases, turned
back, are averaged: a test-time augmentation that costs four forward passes per crop instead of one.
"""
from __future__ import annotations

import math

import cv2
import numpy as np
import torch

from weed_common.classes import is_crop
from weed_detector.models import BaseNet

CROP_FILL = 114           # grey outside the image, as the detector's letterbox
MIN_BOX_SIDE_PX = 4.0     # a degenerate box still gets a crop of this side (times the context)
TURNS = (1, 2, 4)         # quarter turns averaged per crop: none, 0 and 90 degrees, all four
DEFAULT_TURNS = 4


def crop_window(box, context: float) -> tuple[int, int, int]:
    """The integer square (x0, y0, side) of the crop of `box` (x_min, y_min, x_max, y_max) in image pixels."""
    x_min, y_min, x_max, y_max = (float(v) for v in box)
    side = max(int(math.ceil(context * max(x_max - x_min, y_max - y_min, MIN_BOX_SIDE_PX))), 2)
    x0 = int(math.floor((x_min + x_max) / 2 - side / 2))
    y0 = int(math.floor((y_min + y_max) / 2 - side / 2))
    return x0, y0, side


def crop(rgb: np.ndarray, window: tuple[int, int, int], size: int) -> np.ndarray:
    """The square `window` of an HxWx3 image resampled to size x size (grey where it leaves the image)."""
    x0, y0, side = window
    height, width = rgb.shape[:2]
    left, top = max(x0, 0), max(y0, 0)
    right, bottom = min(x0 + side, width), min(y0 + side, height)
    if right <= left or bottom <= top:
        return np.full((size, size, 3), CROP_FILL, np.uint8)
    inside = rgb[top:bottom, left:right]
    square = cv2.copyMakeBorder(np.ascontiguousarray(inside), top - y0, y0 + side - bottom, left - x0,
                                x0 + side - right, cv2.BORDER_CONSTANT, value=(CROP_FILL,) * 3)
    interpolation = cv2.INTER_AREA if side > size else cv2.INTER_LINEAR
    return cv2.resize(square, (size, size), interpolation=interpolation)


def crop_class_ids(class_names) -> tuple[int, ...]:
    """The ids of a detector's crop classes (weed_common.classes): the refiner leaves their keypoint."""
    return tuple(k for k, name in enumerate(class_names) if is_crop(name))


def to_tensor(crops: np.ndarray) -> torch.Tensor:
    """(N, S, S, 3) uint8 -> (N, 3, S, S) float in [0, 1]."""
    return torch.from_numpy(np.ascontiguousarray(crops)).permute(0, 3, 1, 2).float().div_(255.0)


class BaseRefiner:
    """Detection rows (weed_detector.inference) in, the same rows with BaseNet's base and confidence out."""

    def __init__(self, model: BaseNet, skip_classes: tuple[int, ...] = (), turns: int = DEFAULT_TURNS) -> None:
        if turns not in TURNS:
            raise ValueError(f'turns must be one of {TURNS}, got {turns!r}')
        self.model = model.eval()
        self.skip_classes = tuple(skip_classes)
        self.turns = turns

    @property
    def input_size(self) -> int:
        return self.model.config.input_size

    def bases(self, rgb: np.ndarray, boxes: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(K, 2) base pixels and (K,) confidences in [0, 1] for (K, 4) boxes of an RGB image."""
        if not len(boxes):
            return np.zeros((0, 2)), np.zeros(0)
        config = self.model.config
        windows = [crop_window(box, config.context) for box in boxes]
        crops = np.stack([crop(rgb, window, config.input_size) for window in windows])
        base, confidence = self._turned_forward(to_tensor(crops))
        origin = np.array([(x0, y0) for x0, y0, _ in windows], np.float64)
        sides = np.array([side for _, _, side in windows], np.float64)[:, None]
        return origin + base.double().numpy() * sides, torch.sigmoid(confidence).double().numpy()

    def _turned_forward(self, crops: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Bases (N, 2) in crop sides and confidence logits (N,), averaged over `turns` quarter turns."""
        count = len(crops)
        with torch.inference_mode():
            turned = torch.cat([torch.rot90(crops, k, (2, 3)) for k in range(self.turns)])
            bases, _, confidences = self.model(turned)
        estimates = []
        for k in range(self.turns):
            base = bases[k * count:(k + 1) * count]
            for _ in range(k):   # rot90 moved crop point (x, y) to (y, 1 - x): undo one quarter turn
                base = torch.stack([1 - base[:, 1], base[:, 0]], 1)
            estimates.append(base)
        return torch.stack(estimates).mean(0), confidences.view(self.turns, count).mean(0)

    def refine(self, rgb: np.ndarray, rows: torch.Tensor) -> torch.Tensor:
        """(K, 9) detections with columns 6-8 (base x, y, confidence) from BaseNet, except for skipped classes."""
        chosen = [i for i, class_id in enumerate(rows[:, 5].tolist()) if int(class_id) not in self.skip_classes]
        if not chosen:
            return rows
        bases, confidences = self.bases(rgb, rows[chosen, :4].double().numpy())
        out = rows.clone()
        out[chosen, 6:8] = torch.from_numpy(bases).to(out.dtype)
        out[chosen, 8] = torch.from_numpy(confidences).to(out.dtype)
        return out
