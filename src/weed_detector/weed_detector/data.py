"""YOLO-format datasets (data.yaml + images/ + labels/) with the paper's augmentations.

A sample is an image letterboxed to the square input (float RGB in [0, 1], CHW) and its
objects as rows of class, x_min, y_min, x_max, y_max, then the base keypoint's x, y and
visibility, all in input pixels. Label files are YOLO detection rows (`class cx cy w h`,
the keypoint then unlabelled: visibility -1) or ultralytics pose rows with one keypoint
(`class cx cy w h kx ky v`, v 2 seen, 1 covered, 0 not labelled). Training augmentations
follow the paper (rotation, horizontal and vertical flips, scaling, brightness, Gaussian
noise; boxes and keypoints move with the image) plus mosaic; a keypoint moved out of the
image gets visibility 0.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
import random

import cv2
import numpy as np
import torch
import yaml

IMAGE_SUFFIXES = ('.jpg', '.jpeg', '.png', '.bmp')
UNLABELLED = -1.0   # keypoint visibility of a detection-only row
ROW_COLUMNS = 8     # class, x_min, y_min, x_max, y_max, keypoint x, y, visibility


class DatasetError(ValueError):
    """A dataset that cannot be read as asked; the message names the file."""


def read_data_yaml(path: str | Path) -> tuple[Path, dict[str, Path], tuple[str, ...], str, dict]:
    """What a data.yaml says.

    Root folder, split folders (train/val/test as present), class names, the optional `source` line
    (where the images come from) and the whole spec (kpt_shape, scene_seeds, ... as present).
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
    shape = spec.get('kpt_shape')
    if shape is not None and list(shape)[:1] != [1]:
        raise DatasetError(f'{path}: kpt_shape {shape}: only one keypoint (the plant base) is supported')
    return root, splits, tuple(str(n) for n in names), str(spec.get('source', '')), spec


def label_path(image: Path) -> Path:
    """images/<split>/x.jpg -> labels/<split>/x.txt (the YOLO convention)."""
    parts = list(image.parts)
    index = len(parts) - 1 - parts[::-1].index('images')
    parts[index] = 'labels'
    return Path(*parts).with_suffix('.txt')


def read_labels(path: Path, num_classes: int) -> np.ndarray:
    """(n, 8) class, cx, cy, w, h, kx, ky, v (normalised; v -1 for rows without a keypoint); no file: no objects."""
    if not path.is_file() or not path.read_text().strip():  # no file or an empty one: no objects
        return np.zeros((0, ROW_COLUMNS), np.float32)
    try:
        rows = np.loadtxt(path, dtype=np.float32, ndmin=2)
    except ValueError as exc:
        raise DatasetError(f'{path}: not YOLO label rows ({exc})') from None
    if rows.size == 0:
        return np.zeros((0, ROW_COLUMNS), np.float32)
    if rows.shape[1] not in (5, 8) or (rows[:, 0] < 0).any() or (rows[:, 0] >= num_classes).any():
        raise DatasetError(f'{path}: rows must be "class cx cy w h" or "class cx cy w h kx ky v" with class in '
                           f'0..{num_classes - 1}')
    if rows.shape[1] == 5:
        return np.concatenate([rows, np.zeros((len(rows), 2), np.float32),
                               np.full((len(rows), 1), UNLABELLED, np.float32)], 1)
    if not np.isin(rows[:, 7], (0, 1, 2)).all():
        raise DatasetError(f'{path}: keypoint visibility must be 0, 1 or 2')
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
    """Normalised label rows to class, x_min, y_min, x_max, y_max, kx, ky, v in the pixels of the image."""
    cls, cx, cy, w, h, kx, ky, v = rows.T
    return np.stack([cls, (cx - w / 2) * width, (cy - h / 2) * height, (cx + w / 2) * width, (cy + h / 2) * height,
                     kx * width, ky * height, v], 1).reshape(-1, ROW_COLUMNS)


def _move_rows(rows: np.ndarray, scale_x: float, scale_y: float, shift_x: float, shift_y: float) -> np.ndarray:
    """Boxes and keypoints of pixel rows scaled, then shifted."""
    rows = rows.copy()
    rows[:, [1, 3, 5]] = rows[:, [1, 3, 5]] * scale_x + shift_x
    rows[:, [2, 4, 6]] = rows[:, [2, 4, 6]] * scale_y + shift_y
    return rows


def _affine_boxes(boxes: np.ndarray, matrix: np.ndarray, size: int, min_keep: float = 0.2) -> np.ndarray:
    """Move rows (boxes and keypoints) with a 2x3 affine; keep boxes with at least `min_keep` of their area visible.

    A labelled keypoint that leaves the size x size image becomes visibility 0.
    """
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
    keypoints = boxes[:, 5:7] @ matrix[:, :2].T + matrix[:, 2]
    visibility = boxes[:, 7].copy()
    outside = ((keypoints < 0) | (keypoints >= size)).any(1) & (visibility > 0)
    visibility[outside] = 0
    keypoints[visibility <= 0] = 0
    return np.concatenate([boxes[keep, :1], new[keep], keypoints[keep], visibility[keep, None]], 1).astype(np.float32)


class YoloDataset(torch.utils.data.Dataset):
    def __init__(self, data_yaml: str | Path, split: str = 'train', image_size: int = 640,
                 augment: Augmentations | None = None, seed: int = 0) -> None:
        self.root, splits, self.class_names, self.source, self.spec = read_data_yaml(data_yaml)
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

    @property
    def keypoints(self) -> int:
        """1 when the data set labels the base keypoint (data.yaml's kpt_shape), else 0."""
        return 1 if self.spec.get('kpt_shape') else 0

    def _load(self, index: int, size: int) -> tuple[np.ndarray, np.ndarray]:
        """Image letterboxed into size x size (RGB uint8) and its rows (n, 8: class, xyxy, keypoint) there."""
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
        boxes = _move_rows(_to_xyxy(self.labels[index], w, h), scale, scale, left, top)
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
            all_boxes.append(_move_rows(boxes, 1.0, 1.0, x0, y0))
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
        labelled = boxes[:, 7] > 0
        if rng.random() < a.flip_horizontal:
            image = image[:, ::-1]
            boxes[:, [1, 3]] = s - boxes[:, [3, 1]]
            boxes[labelled, 5] = s - boxes[labelled, 5]
        if rng.random() < a.flip_vertical:
            image = image[::-1]
            boxes[:, [2, 4]] = s - boxes[:, [4, 2]]
            boxes[labelled, 6] = s - boxes[labelled, 6]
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
    """Images (B, 3, S, S) and targets (K, 9): image index, class, x_min, y_min, x_max, y_max, kx, ky, v."""
    images = torch.stack([image for image, _ in batch])
    targets = [torch.cat([torch.full((len(b), 1), float(i)), b], 1) for i, (_, b) in enumerate(batch)]
    return images, torch.cat(targets) if targets else torch.zeros(0, 1 + ROW_COLUMNS)


def holdout_split(data_yaml: str | Path, output: str | Path, holdout: int, seed: int = 0) -> Path:
    """A data set of the train split alone, `holdout` of its images set apart as its val split.

    For choices (epochs, thresholds, which checkpoint to keep) without looking at the real val
    split, which then stays a fair test. Images and labels are symbolic links into the original
    (`OUTPUT/images/{train,holdout}`, `OUTPUT/labels/...`); returns OUTPUT/data.yaml. The same
    data set, count and seed give the same split.
    """
    root, splits, names, source, _ = read_data_yaml(data_yaml)
    if 'train' not in splits:
        raise DatasetError(f"{data_yaml}: no 'train' split")
    images = sorted(p for p in splits['train'].rglob('*') if p.suffix.lower() in IMAGE_SUFFIXES)
    if not 0 < holdout < len(images):
        raise DatasetError(f'--holdout must be between 1 and {len(images) - 1} (the train split has {len(images)} '
                           f'images), got {holdout}')
    held = set(random.Random(seed).sample(range(len(images)), holdout))
    output = Path(output)
    for index, image in enumerate(images):
        split = 'holdout' if index in held else 'train'
        relative = image.relative_to(splits['train'])
        for source_path, link in ((image, output / 'images' / split / relative),
                                  (label_path(image), output / 'labels' / split / relative.with_suffix('.txt'))):
            if source_path.is_file():   # (an image without objects may have no label file)
                link.parent.mkdir(parents=True, exist_ok=True)
                link.unlink(missing_ok=True)
                link.symlink_to(source_path.resolve())
    spec = {'path': '.', 'train': 'images/train', 'val': 'images/holdout',
            'names': dict(enumerate(names)),
            'source': f'{Path(data_yaml).resolve()} train split, {holdout} images held out (seed {seed})'
                      + (f'; {source}' if source else '')}
    (output / 'data.yaml').write_text(yaml.safe_dump(spec, sort_keys=False))
    return output / 'data.yaml'
