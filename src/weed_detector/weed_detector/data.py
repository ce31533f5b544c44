"""YOLO-format datasets (data.yaml + images/ + labels/) with the paper's augmentations.

A sample is an image letterboxed to the square input (float RGB in [0, 1], CHW) and its
boxes as rows of class, x_min, y_min, x_max, y_max in input pixels. Training
augmentations follow the paper (rotation, horizontal and vertical flips, scaling,
brightness, Gaussian noise; boxes move with the image) plus mosaic.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
import torch
import yaml

IMAGE_SUFFIXES = ('.jpg', '.jpeg', '.png', '.bmp')


class DatasetError(ValueError):
    """A dataset that cannot be read as asked; the message names the file."""


def read_data_yaml(path: str | Path) -> tuple[Path, dict[str, Path], tuple[str, ...], str]:
    """What a data.yaml says.

    Root folder, split folders (train/val/test as present), class names and the optional `source` line
    (where the images come from).
    """
    path = Path(path)
    try:
        spec = yaml.safe_load(path.read_text())
    except (OSError, yaml.YAMLError) as exc:
        raise DatasetError(f'{path}: cannot read data.yaml ({exc})') from None
    names = spec.get('names')
    if isinstance(names, dict):
        names = [names[k] for k in sorted(names)]
    if not names:
        raise DatasetError(f'{path}: no class names')
    root = Path(spec.get('path') or '.')
    root = root if root.is_absolute() else (path.parent / root).resolve()
    splits = {split: root / spec[split] for split in ('train', 'val', 'test') if spec.get(split)}
    return root, splits, tuple(str(n) for n in names), str(spec.get('source', ''))


def label_path(image: Path) -> Path:
    """images/<split>/x.jpg -> labels/<split>/x.txt (the YOLO convention)."""
    parts = list(image.parts)
    index = len(parts) - 1 - parts[::-1].index('images')
    parts[index] = 'labels'
    return Path(*parts).with_suffix('.txt')


def read_labels(path: Path, num_classes: int) -> np.ndarray:
    """(n, 5) class, cx, cy, w, h (normalised); no file means no objects."""
    if not path.is_file() or not path.read_text().strip():  # no file or an empty one: no objects
        return np.zeros((0, 5), np.float32)
    try:
        rows = np.loadtxt(path, dtype=np.float32, ndmin=2)
    except ValueError as exc:
        raise DatasetError(f'{path}: not YOLO label rows ({exc})') from None
    if rows.size == 0:
        return np.zeros((0, 5), np.float32)
    if rows.shape[1] != 5 or (rows[:, 0] < 0).any() or (rows[:, 0] >= num_classes).any():
        raise DatasetError(f'{path}: rows must be "class cx cy w h" with class in 0..{num_classes - 1}')
    return rows


@dataclass(frozen=True)
class Augmentations:
    """The paper's training augmentations; probabilities and ranges."""

    rotation_deg: float = 10.0
    scale: tuple[float, float] = (0.7, 1.3)
    translate: float = 0.1
    flip_horizontal: float = 0.5
    flip_vertical: float = 0.5
    brightness: float = 0.3       # value gain in 1 +- brightness
    noise_sigma: float = 6.0      # Gaussian noise, grey levels, applied with probability noise_probability
    noise_probability: float = 0.3
    mosaic: float = 0.5           # probability of a 4-image mosaic


def _to_xyxy(rows: np.ndarray, width: int, height: int) -> np.ndarray:
    cls, cx, cy, w, h = rows.T
    return np.stack([cls, (cx - w / 2) * width, (cy - h / 2) * height, (cx + w / 2) * width, (cy + h / 2) * height], 1)


def _affine_boxes(boxes: np.ndarray, matrix: np.ndarray, size: int, min_keep: float = 0.2) -> np.ndarray:
    """Move xyxy boxes with a 2x3 affine; keep those with at least `min_keep` of their area visible."""
    if not len(boxes):
        return boxes
    x0, y0, x1, y1 = boxes[:, 1], boxes[:, 2], boxes[:, 3], boxes[:, 4]
    corners = np.stack([np.stack([x0, y0], 1), np.stack([x1, y0], 1), np.stack([x0, y1], 1), np.stack([x1, y1], 1)], 1)
    moved = corners @ matrix[:, :2].T + matrix[:, 2]
    new = np.concatenate([moved.min(1), moved.max(1)], 1)
    unclipped = (new[:, 2] - new[:, 0]) * (new[:, 3] - new[:, 1])
    new = new.clip(0, size)
    area = (new[:, 2] - new[:, 0]) * (new[:, 3] - new[:, 1])
    keep = (area > 4) & (area >= min_keep * np.maximum(unclipped, 1e-6))
    return np.concatenate([boxes[keep, :1], new[keep]], 1).astype(np.float32)


class YoloDataset(torch.utils.data.Dataset):
    def __init__(self, data_yaml: str | Path, split: str = 'train', image_size: int = 640,
                 augment: Augmentations | None = None, seed: int = 0) -> None:
        self.root, splits, self.class_names, self.source = read_data_yaml(data_yaml)
        if split not in splits:
            raise DatasetError(f"{data_yaml}: no '{split}' split (it has {', '.join(splits) or 'none'})")
        folder = splits[split]
        self.images = sorted(p for p in folder.rglob('*') if p.suffix.lower() in IMAGE_SUFFIXES)
        if not self.images:
            raise DatasetError(f'{folder}: no images')
        self.labels = [read_labels(label_path(p), len(self.class_names)) for p in self.images]
        self.image_size = image_size
        self.augment = augment
        self.rng = np.random.default_rng(seed)

    def __len__(self) -> int:
        return len(self.images)

    def _load(self, index: int, size: int) -> tuple[np.ndarray, np.ndarray]:
        """Image letterboxed into size x size (RGB uint8) and its boxes (n, 5: class, xyxy) there."""
        image = cv2.imread(str(self.images[index]), cv2.IMREAD_COLOR)
        if image is None:
            raise DatasetError(f'{self.images[index]}: cannot read the image')
        image = image[..., ::-1]
        h, w = image.shape[:2]
        scale = min(size / w, size / h)
        new_w, new_h = int(round(w * scale)), int(round(h * scale))
        left, top = (size - new_w) // 2, (size - new_h) // 2
        canvas = np.full((size, size, 3), 114, np.uint8)
        canvas[top:top + new_h, left:left + new_w] = cv2.resize(image, (new_w, new_h), interpolation=cv2.INTER_LINEAR)
        boxes = _to_xyxy(self.labels[index], w, h)
        boxes[:, [1, 3]] = boxes[:, [1, 3]] * scale + left
        boxes[:, [2, 4]] = boxes[:, [2, 4]] * scale + top
        return canvas, boxes.astype(np.float32)

    def _mosaic(self, index: int) -> tuple[np.ndarray, np.ndarray]:
        """Four images meeting at a random centre of a 2S x 2S canvas (then `_augment` brings it to S)."""
        s = self.image_size
        canvas = np.full((2 * s, 2 * s, 3), 114, np.uint8)
        cx, cy = (int(v) for v in self.rng.uniform(0.5 * s, 1.5 * s, 2))
        all_boxes = []
        for (x0, y0), i in zip([(cx - s, cy - s), (cx, cy - s), (cx - s, cy), (cx, cy)],
                               [index, *self.rng.integers(0, len(self), 3)]):
            image, boxes = self._load(int(i), s)
            dx0, dy0, dx1, dy1 = max(x0, 0), max(y0, 0), min(x0 + s, 2 * s), min(y0 + s, 2 * s)
            canvas[dy0:dy1, dx0:dx1] = image[dy0 - y0:dy1 - y0, dx0 - x0:dx1 - x0]
            boxes[:, [1, 3]] += x0
            boxes[:, [2, 4]] += y0
            all_boxes.append(boxes)
        identity = np.array([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
        return canvas, _affine_boxes(np.concatenate(all_boxes), identity, 2 * s)  # clip to the canvas

    def _augment(self, image: np.ndarray, boxes: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Rotate, scale and shift (into S x S), flip, brighten, add noise; boxes follow."""
        a, s, rng = self.augment, self.image_size, self.rng
        source = image.shape[0]
        angle = rng.uniform(-a.rotation_deg, a.rotation_deg)
        scale = rng.uniform(*a.scale) * (s / source)
        matrix = cv2.getRotationMatrix2D((source / 2, source / 2), angle, scale)
        matrix[:, 2] += (s - source) / 2 + rng.uniform(-a.translate, a.translate, 2) * s
        image = cv2.warpAffine(image, matrix, (s, s), borderValue=(114, 114, 114))
        boxes = _affine_boxes(boxes, matrix, s)
        if rng.random() < a.flip_horizontal:
            image = image[:, ::-1]
            boxes[:, [1, 3]] = s - boxes[:, [3, 1]]
        if rng.random() < a.flip_vertical:
            image = image[::-1]
            boxes[:, [2, 4]] = s - boxes[:, [4, 2]]
        image = image.astype(np.float32) * rng.uniform(1 - a.brightness, 1 + a.brightness)
        if rng.random() < a.noise_probability:
            image += rng.normal(0, a.noise_sigma, image.shape).astype(np.float32)
        return np.clip(image, 0, 255).astype(np.uint8), boxes

    def __getitem__(self, index: int) -> tuple[torch.Tensor, torch.Tensor]:
        if self.augment is not None and self.rng.random() < self.augment.mosaic:
            image, boxes = self._mosaic(index)
            image, boxes = self._augment(image, boxes)
        else:
            image, boxes = self._load(index, self.image_size)
            if self.augment is not None:
                image, boxes = self._augment(image, boxes)
        tensor = torch.from_numpy(np.ascontiguousarray(image)).permute(2, 0, 1).float().div_(255.0)
        return tensor, torch.from_numpy(np.ascontiguousarray(boxes, np.float32))


def collate(batch: list[tuple[torch.Tensor, torch.Tensor]]) -> tuple[torch.Tensor, torch.Tensor]:
    """Images (B, 3, S, S) and targets (K, 6): image index, class, x_min, y_min, x_max, y_max."""
    images = torch.stack([image for image, _ in batch])
    targets = [torch.cat([torch.full((len(b), 1), float(i)), b], 1) for i, (_, b) in enumerate(batch)]
    return images, torch.cat(targets) if targets else torch.zeros(0, 6)
