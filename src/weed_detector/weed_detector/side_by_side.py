"""Detections side by side, as the paper's Figure 12.

Per class, a row of the input with its ground-truth boxes and each model's detections, boxes and labels
in the class colours of `weed_common.colours`.

The pieces the KPCA-CAM figures (`kpca_cam`) share live here too: models loaded under
unique display names, ground-truth boxes in image pixels, class-coloured boxes, and a
grid of titled panels saved as PNG.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Sequence

import cv2
import matplotlib
import numpy as np

from weed_common.colours import class_colour
from weed_detector import checkpoint
from weed_detector.data import _to_xyxy, DatasetError, YoloDataset
from weed_detector.inference import detect
from weed_detector.models import Detector

matplotlib.use('Agg')  # files only: no display on robots and CI
import matplotlib.pyplot as plt  # noqa: E402, I100 (after the backend choice)

# The paper's names of its two models, by our variant names.
PAPER_NAMES = {'yolov8n': 'YOLOv8n', 'mcs-yolov8': 'MCS-YOLOv8'}

Panel = tuple[np.ndarray, str]  # an RGB uint8 image and its title


@dataclass(frozen=True)
class NamedModel:
    """A loaded checkpoint, the name figures and tables give it, and its input size."""

    label: str
    weights: Path
    model: Detector
    image_size: int


def load_models(weights: Sequence[str | Path], class_names: tuple[str, ...], image_size: int = 0,
                device: str = 'cpu') -> list[NamedModel]:
    """Each checkpoint in eval mode on `device`, named by the paper's name for its variant.

    Names are made unique with '#k' when a variant repeats; each model runs at `image_size` or the
    checkpoint's own.

    Raises ValueError for a checkpoint whose classes are not `class_names` (the dataset's):
    class ids would then mean different weeds in the boxes and the labels.
    """
    loaded = []
    for path in map(Path, weights):
        model, _ = checkpoint.load(path, device)
        if model.config.class_names != tuple(class_names):
            raise ValueError(f"{path}: classes {list(model.config.class_names)} are not the dataset's "
                             f'{list(class_names)}')
        loaded.append((path, model))
    names = [PAPER_NAMES.get(m.config.variant, m.config.variant) for _, m in loaded]
    return [NamedModel(f'{name} #{k + 1}' if names.count(name) > 1 else name, path, model,
                       image_size or model.config.image_size)
            for k, (name, (path, model)) in enumerate(zip(names, loaded))]


def read_rgb(path: Path) -> np.ndarray:
    """HxWx3 uint8 RGB; DatasetError naming the file if it cannot be read."""
    image = cv2.imread(str(path), cv2.IMREAD_COLOR)
    if image is None:
        raise DatasetError(f'{path}: cannot read the image')
    return np.ascontiguousarray(image[..., ::-1])


def ground_truth(dataset: YoloDataset, index: int, width: int, height: int) -> np.ndarray:
    """(n, 5) rows class, x_min, y_min, x_max, y_max in the pixels of the (width x height) image."""
    return _to_xyxy(dataset.labels[index], width, height)


def draw_boxes(rgb: np.ndarray, boxes: np.ndarray, classes: np.ndarray, class_names: Sequence[str],
               scores: np.ndarray | None = None) -> np.ndarray:
    """A copy of the image with each xyxy box outlined in its class colour and labelled.

    The label, on a filled tab of that colour: the class name, and the score where `scores` is given.

    Line width and text size follow the image width, so labels stay legible at any resolution.
    """
    canvas = np.ascontiguousarray(rgb).copy()
    width = canvas.shape[1]
    font_scale, thickness = max(0.35, width / 1100), max(1, round(width / 400))
    for k, (x0, y0, x1, y1) in enumerate(np.asarray(boxes, float).round().astype(int).tolist()):
        colour = class_colour(int(classes[k]))
        text = class_names[int(classes[k])] + ('' if scores is None else f' {float(scores[k]):.2f}')
        cv2.rectangle(canvas, (x0, y0), (x1, y1), colour, thickness)
        (text_w, text_h), baseline = cv2.getTextSize(text, cv2.FONT_HERSHEY_SIMPLEX, font_scale, 1)
        top = y0 - text_h - baseline - 2 if y0 - text_h - baseline - 2 >= 0 else y0  # inside the box at the top edge
        left = max(min(x0, width - text_w - 4), 0)  # a box at the right edge keeps its whole label
        cv2.rectangle(canvas, (left, top), (left + text_w + 4, top + text_h + baseline + 2), colour, -1)
        ink = (0, 0, 0) if 0.299 * colour[0] + 0.587 * colour[1] + 0.114 * colour[2] > 140 else (255, 255, 255)
        cv2.putText(canvas, text, (left + 2, top + text_h + 1), cv2.FONT_HERSHEY_SIMPLEX, font_scale, ink, 1,
                    cv2.LINE_AA)
    return canvas


def save_panel_grid(rows: Sequence[Sequence[Panel]], path: str | Path, title: str = '', dpi: int = 100) -> Path:
    """Rows of titled images as one PNG, each panel at about its native resolution.

    Between 3 and 6.4 inches wide at `dpi`, so that box labels stay readable.
    """
    height, width = rows[0][0][0].shape[:2]
    panel_w = float(np.clip(width / dpi, 3.0, 6.4))
    panel_h = panel_w * height / width
    columns = max(len(row) for row in rows)
    figure, axes = plt.subplots(len(rows), columns, squeeze=False, dpi=dpi, layout='constrained',  # room for suptitle
                                figsize=(columns * panel_w, len(rows) * (panel_h + 0.55) + (0.4 if title else 0)))
    for axis in axes.flat:
        axis.axis('off')
    for r, row in enumerate(rows):
        for c, (image, panel_title) in enumerate(row):
            axes[r, c].imshow(image)
            axes[r, c].set_title(panel_title, fontsize=10)
    if title:
        figure.suptitle(title, fontsize=12)
    figure.savefig(path)
    plt.close(figure)
    return Path(path)


def class_examples(dataset: YoloDataset, class_id: int, count: int) -> list[int]:
    """Indices of the `count` images that best show class `class_id`.

    Those holding it, the largest share of their objects being of that class first (so the row shows
    that weed, not a crowd of others), then the most instances of it, then file order. Deterministic.
    """
    ranked = []
    for index, rows in enumerate(dataset.labels):
        instances = int((rows[:, 0] == class_id).sum())
        if instances:
            ranked.append((-instances / len(rows), -instances, index))
    return [index for *_, index in sorted(ranked)[:count]]


def _detections_panel(named: NamedModel, rgb: np.ndarray, class_names: Sequence[str], confidence: float,
                      iou_threshold: float, device: str) -> Panel:
    found = detect(named.model, rgb, named.image_size, confidence=confidence, iou_threshold=iou_threshold,
                   device=device).numpy()
    drawn = draw_boxes(rgb, found[:, :4], found[:, 5], class_names, found[:, 4])
    return drawn, f'{named.label}: {len(found)} detection{"s" * (len(found) != 1)} (score >= {confidence:g})'


def run_compare(weights: Sequence[str | Path], data: str | Path, output: str | Path, *, split: str = 'val',
                per_class: int = 1, confidence: float = 0.25, iou_threshold: float = 0.45, image_size: int = 0,
                device: str = 'cpu') -> dict[str, list[Path]]:
    """Figure 12: per class of the dataset, `per_class` rows of the input and each model's detections.

    Each row: the input with its ground truth, then each model's detections; one PNG per class
    (OUTPUT/<id>_<class>.png) and all rows in OUTPUT/compare_grid.png. Classes absent from the split get
    no row (a line says so).

    Returns {'classes': per-class PNGs, 'grid': [the grid PNG]}.
    """
    if per_class < 1:
        raise ValueError(f'need at least one image per class, got {per_class}')
    output = Path(output)
    output.mkdir(parents=True, exist_ok=True)
    dataset = YoloDataset(data, split)
    names = dataset.class_names
    models = load_models(weights, names, image_size, device)
    rows_by_image: dict[int, list[Panel]] = {}  # an image picked for two classes is detected once
    class_files, grid_rows = [], []
    for class_id, class_name in enumerate(names):
        picks = class_examples(dataset, class_id, per_class)
        if not picks:
            print(f'{class_name}: not in the {split} split, no row')
            continue
        rows = []
        for index in picks:
            if index not in rows_by_image:
                rgb = read_rgb(dataset.images[index])
                truth = ground_truth(dataset, index, rgb.shape[1], rgb.shape[0])
                rows_by_image[index] = [(draw_boxes(rgb, truth[:, 1:5], truth[:, 0], names), '')] + [
                    _detections_panel(m, rgb, names, confidence, iou_threshold, device) for m in models]
            (truth_image, _), *detections = rows_by_image[index]
            shown = int((dataset.labels[index][:, 0] == class_id).sum())
            rows.append([(truth_image, f'{class_name}: {dataset.images[index].name}\nground truth, {shown} of '
                                       f'{len(dataset.labels[index])} objects of this class'), *detections])
            print(f'{class_name}: {dataset.images[index].name}; ' + ', '.join(title for _, title in detections))
        class_files.append(save_panel_grid(rows, output / f'{class_id}_{class_name}.png'))
        grid_rows += rows
    grid = save_panel_grid(grid_rows, output / 'compare_grid.png',
                           f"Detections per class, {' vs '.join(m.label for m in models)} ({Path(data).parent.name}/"
                           f'{split})') if grid_rows else None
    print(f'wrote {len(class_files)} class PNGs' + (f' and {grid}' if grid else '') + f' in {output}')
    return {'classes': class_files, 'grid': [grid] if grid else []}
