"""KPCA-CAM and the paper's attention measures AAR and TAR (its Figure 11 and Table 8).

KPCA-CAM: Karmani et al., "KPCA-CAM: Visual Explainability of Deep Computer Vision Models using Kernel
PCA", 2024.

A layer's output (C, H, W) is read as H*W samples of dimension C; the map is each
position's projection onto the first principal component of an RBF-kernel PCA of those
samples (kernel matrix centred in feature space): EigenCAM with a kernel. Choices the
method leaves open, and why:

- kernel width: gamma = 1 / the median squared distance between samples (the median
  heuristic), so the kernel follows each layer's and each model's activation scale; one
  fixed gamma would favour whichever model happens to have the smaller activations.
- tractability: the kernel PCA is fitted exactly on at most `landmarks` (1024) positions
  drawn at random (seeded), and every position is projected onto that component by the
  out-of-sample (Nystrom) formula. Up to 1024 positions this is the exact KPCA (at a
  320x320 input the stride-8 map of a 640x400 image has 40 x 25 = 1000 image positions);
  beyond, it costs O(m^3 + N m C) instead of O(N^3) and, unlike downsampling the map,
  keeps the map's full resolution, which small weeds (a few cells) need.
- sign: an eigenvector's sign is arbitrary; we take the one whose projection correlates
  positively with the positions' activation norm (high = where the layer responds
  strongly), clip the negative side to 0 (ReLU, as CAM implementations do) and divide by
  the peak: [0, 1].
- letterbox padding: only the feature cells whose centres lie on the image enter the
  KPCA (the grey padding is a cluster of its own that would otherwise take the first
  component); the map is upsampled (bilinear) to the network input and cut back to the
  original image's pixels.

Measures, on a map in the original image's pixels:

- AAR (activation area ratio): the share of pixels whose normalised response exceeds
  `threshold` (default 0.5, half the peak); lower = more concentrated.
- TAR (target attention ratio): the share of the total response inside the union of the
  weed boxes; higher = better. Boxes: the split's ground truth; a split without any
  labels falls back on each model's own detections. Images without a box have no TAR
  (NaN, left out of the means).
"""
from __future__ import annotations

from contextlib import contextmanager
from dataclasses import dataclass
import json
import math
from pathlib import Path
from typing import Iterator, Sequence

import cv2
import numpy as np
import torch
from torch import nn
import torch.nn.functional as F
from tqdm import tqdm

from weed_detector.data import YoloDataset
from weed_detector.inference import detect, Letterbox, letterbox
from weed_detector.side_by_side import (draw_boxes, ground_truth, load_models, NamedModel, Panel, read_rgb,
                                        save_panel_grid)

DEFAULT_THRESHOLD = 0.5
DEFAULT_LANDMARKS = 1024
MISSING = '–'


@dataclass(frozen=True)
class NeckOutput:
    """A neck output feeding the detection head: its module name and stride."""

    module: str
    stride: int


# The same module names in YOLOv8n and MCS-YOLOv8 (both use models.yolo.PANNeck); channels
# 64 / 128 / 256 in YOLOv8n and 48 / 96 / 192 in MCS-YOLOv8 (YOLOV8N_NECK, MOBILENET_NECK).
NECK_OUTPUTS = {'p3': NeckOutput('neck.top3', 8), 'p4': NeckOutput('neck.bottom4', 16),
                'p5': NeckOutput('neck.bottom5', 32)}
# Figure 11's "two different scales": the two finest maps the head reads.
DEFAULT_LAYERS = ('p3', 'p4')

# Table 8 of the paper, by our variant names.
PAPER_TABLE8 = {'yolov8n': {'aar': 0.386, 'tar': 0.624}, 'mcs-yolov8': {'aar': 0.291, 'tar': 0.713}}


def resolve_layers(model: nn.Module, layers: Sequence[str]) -> dict[str, str]:
    """Layer choices (p3, p4, p5, or any module name of `model`) to module names, in order.

    Raises ValueError naming the choices for anything else.
    """
    modules = dict(model.named_modules())
    resolved = {}
    for layer in layers:
        module = NECK_OUTPUTS[layer].module if layer in NECK_OUTPUTS else layer
        if module not in modules:
            raise ValueError(f"unknown layer '{layer}': choose {', '.join(NECK_OUTPUTS)} or a module name "
                             f"(e.g. {NECK_OUTPUTS['p3'].module})")
        resolved[layer] = module
    return resolved


def layer_title(layer: str, stride: int) -> str:
    return f'{layer.upper()} (stride {stride})' if layer in NECK_OUTPUTS else f'{layer} (stride {stride})'


@contextmanager
def capture_activations(model: nn.Module, modules: Sequence[str]) -> Iterator[dict[str, torch.Tensor]]:
    """While open, each forward pass of `model` stores the output of every named module.

    Detached, under its name (the neck outputs: (N, C, H / stride, W / stride)); the hooks are removed on
    exit.
    """
    found = dict(model.named_modules())
    captured: dict[str, torch.Tensor] = {}

    def store(name: str):
        return lambda module, inputs, output: captured.__setitem__(name, output.detach())

    handles = [found[name].register_forward_hook(store(name)) for name in modules]
    try:
        yield captured
    finally:
        for handle in handles:
            handle.remove()


def first_kernel_component(samples: torch.Tensor, landmarks: int = DEFAULT_LANDMARKS, seed: int = 0) -> torch.Tensor:
    """(N, C) samples -> (N,) projections onto the first principal component of an RBF kernel PCA.

    The kernel PCA (centred kernel, gamma by the median heuristic) is fitted on at most `landmarks` of
    them (a seeded random subset; all when N <= landmarks). Zeros when the samples do not vary.
    """
    samples = samples.double()
    zeros = torch.zeros(len(samples), dtype=samples.dtype)
    if len(samples) > landmarks:
        basis = samples[torch.randperm(len(samples), generator=torch.Generator().manual_seed(seed))[:landmarks]]
    else:
        basis = samples
    squared = torch.cdist(basis, basis).square()
    distinct = squared[squared > 0]  # zero distances (self pairs, repeated samples) would shrink the median
    if not distinct.numel():
        return zeros
    scale = distinct.median()
    kernel = torch.exp(-squared / scale)
    column_mean, grand_mean = kernel.mean(0), kernel.mean()
    centred = kernel - column_mean[None, :] - column_mean[:, None] + grand_mean
    values, vectors = torch.linalg.eigh(centred)  # ascending
    if values[-1] <= 1e-9:
        return zeros
    alpha = vectors[:, -1] / values[-1].sqrt()  # unit-norm component in feature space
    cross = torch.exp(-torch.cdist(samples, basis).square() / scale)
    # A new sample's kernel row, centred with the fitted samples' means (out-of-sample KPCA).
    return (cross - column_mean[None, :] - cross.mean(1, keepdim=True) + grand_mean) @ alpha


def kpca_cam(activations: torch.Tensor, landmarks: int = DEFAULT_LANDMARKS, seed: int = 0) -> torch.Tensor:
    """(C, H, W) activations -> (H, W) float32 KPCA-CAM in [0, 1], peak 1.

    All zeros when the activations are the same everywhere. Sign: positive where the activation norm is
    high.
    """
    channels, height, width = activations.shape
    samples = activations.reshape(channels, -1).T.double()
    projection = first_kernel_component(samples, landmarks, seed)
    strength = samples.norm(dim=1)
    if torch.dot(projection - projection.mean(), strength - strength.mean()) < 0:
        projection = -projection
    projection = projection.clamp(min=0)
    peak = projection.max()
    return (projection / peak if peak > 0 else projection).reshape(height, width).float()


def _cells_on(start: float, length: int, stride: float, count: int) -> slice:
    """Cells i of a row of `count` whose centres (i + 0.5) * stride lie in [start, start + length); at least one."""
    first = min(max(math.ceil(start / stride - 0.5), 0), count - 1)
    return slice(first, max(min(math.ceil((start + length) / stride - 0.5), count), first + 1))


def image_cells(fit: Letterbox, size: int, grid: tuple[int, int]) -> tuple[slice, slice]:
    """Rows and columns of an (h, w) feature grid over the size x size input that lie on the image.

    Those whose cell centres lie on the image rather than on the letterbox padding.
    """
    new_w, new_h = int(round(fit.width * fit.scale)), int(round(fit.height * fit.scale))
    return (_cells_on(fit.pad_y, new_h, size / grid[0], grid[0]), _cells_on(fit.pad_x, new_w, size / grid[1], grid[1]))


def heatmap_on_image(cells: torch.Tensor, window: tuple[slice, slice], grid: tuple[int, int], fit: Letterbox,
                     size: int) -> np.ndarray:
    """A map over the `window` cells of an (h, w) grid, resampled to the original image.

    (height, width) float32 in [0, 1]. The padding cells repeat the nearest image cell, so the image's edge
    is neither dimmed nor shifted by the bilinear upsampling.
    """
    rows, columns = window
    padded = F.pad(cells[None, None], (columns.start, grid[1] - columns.stop, rows.start, grid[0] - rows.stop),
                   mode='replicate')
    network = F.interpolate(padded, size=(size, size), mode='bilinear', align_corners=False)[0, 0]
    new_w, new_h = int(round(fit.width * fit.scale)), int(round(fit.height * fit.scale))
    top, left = int(fit.pad_y), int(fit.pad_x)
    on_image = np.ascontiguousarray(network[top:top + new_h, left:left + new_w].numpy())
    return cv2.resize(on_image, (fit.width, fit.height), interpolation=cv2.INTER_LINEAR).clip(0, 1)


def model_heatmaps(named: NamedModel, rgb: np.ndarray, layers: dict[str, str], *, landmarks: int = DEFAULT_LANDMARKS,
                   confidence: float = 0.25,
                   device: str = 'cpu') -> tuple[dict[str, tuple[np.ndarray, int]], torch.Tensor]:
    """Per layer, the KPCA-CAM of one RGB image in its own pixels, and the model's detections.

    The maps are (H, W) in [0, 1], each with its layer's stride; the detections (K, 6) come from the same
    forward pass.
    """
    _, fit = letterbox(rgb, named.image_size)
    with capture_activations(named.model, list(layers.values())) as captured:
        found = detect(named.model, rgb, named.image_size, confidence=confidence, device=device)
    heatmaps = {}
    for layer, module in layers.items():
        maps = captured[module][0].float().cpu()
        grid = tuple(maps.shape[1:])
        rows, columns = image_cells(fit, named.image_size, grid)
        heatmaps[layer] = (heatmap_on_image(kpca_cam(maps[:, rows, columns], landmarks), (rows, columns), grid, fit,
                                            named.image_size), named.image_size // grid[0])
    return heatmaps, found


def activation_area_ratio(heatmap: np.ndarray, threshold: float = DEFAULT_THRESHOLD) -> float:
    """AAR: the share of pixels whose normalised response exceeds `threshold`."""
    return float((np.asarray(heatmap) > threshold).mean())


def box_mask(shape: tuple[int, int], boxes: np.ndarray) -> np.ndarray:
    """(H, W) bool: the pixels whose centres lie inside at least one xyxy box."""
    mask = np.zeros(shape, bool)
    for x0, y0, x1, y1 in np.asarray(boxes, float).reshape(-1, 4):
        # pixel (r, c) has its centre at (c + 0.5, r + 0.5): inside when x0 <= c + 0.5 < x1
        mask[max(math.ceil(y0 - 0.5), 0):max(math.ceil(y1 - 0.5), 0),
             max(math.ceil(x0 - 0.5), 0):max(math.ceil(x1 - 0.5), 0)] = True
    return mask


def target_attention_ratio(heatmap: np.ndarray, boxes: np.ndarray) -> float:
    """TAR: the share of the map's total response inside the union of the xyxy boxes (map pixels).

    NaN without boxes or without any response.
    """
    heatmap = np.asarray(heatmap, np.float64)
    total = heatmap.sum()
    if not len(boxes) or total <= 0:
        return math.nan
    return float(heatmap[box_mask(heatmap.shape, boxes)].sum() / total)


def overlay(rgb: np.ndarray, heatmap: np.ndarray, boxes: np.ndarray, alpha: float = 0.5) -> np.ndarray:
    """The heatmap (jet colours) blended on the image, the measured boxes outlined in white."""
    colours = cv2.applyColorMap((heatmap * 255).astype(np.uint8), cv2.COLORMAP_JET)[..., ::-1]
    blended = cv2.addWeighted(np.ascontiguousarray(rgb), 1 - alpha, np.ascontiguousarray(colours), alpha, 0)
    thickness = max(1, round(rgb.shape[1] / 500))
    for x0, y0, x1, y1 in np.asarray(boxes, float).round().astype(int).tolist():
        cv2.rectangle(blended, (x0, y0), (x1, y1), (255, 255, 255), thickness)
    return blended


def _mean(values: list[float]) -> float | None:
    finite = [v for v in values if v is not None and not math.isnan(v)]
    return float(np.mean(finite)) if finite else None


def _summary(rows: list[dict], layers: Sequence[str]) -> dict:
    """Means over the images per layer, then over the layers (TAR over images with boxes)."""
    per_layer = {layer: {key: _mean([row[layer][key] for row in rows]) for key in ('aar', 'tar')} for layer in layers}
    return {key: _mean([per_layer[layer][key] for layer in layers]) for key in ('aar', 'tar')} | {
        'per_layer': per_layer}


def run_cam(weights: Sequence[str | Path], data: str | Path, output: str | Path, *, split: str = 'val',
            limit: int = 0, layers: Sequence[str] = DEFAULT_LAYERS, threshold: float = DEFAULT_THRESHOLD,
            landmarks: int = DEFAULT_LANDMARKS, confidence: float = 0.25, image_size: int = 0,
            device: str = 'cpu') -> dict:
    """KPCA-CAM of every model on the first `limit` (0: all) images of a split.

    Per image OUTPUT/<image>.png (rows: layers; columns: the input with its ground truth, then each
    model's overlay with its AAR and TAR), and OUTPUT/table8.md and OUTPUT/cam.json with the means beside
    the paper's Table 8. Returns the report that cam.json holds.
    """
    if not 0 <= threshold < 1 or landmarks < 2:
        raise ValueError(f'need 0 <= threshold < 1 and landmarks >= 2, got {threshold} and {landmarks}')
    output = Path(output)
    output.mkdir(parents=True, exist_ok=True)
    dataset = YoloDataset(data, split)
    names = dataset.class_names
    models = load_models(weights, names, image_size, device)
    resolved = [resolve_layers(named.model, layers) for named in models]
    labelled = any(len(rows) for rows in dataset.labels)
    records: dict[str, list[dict]] = {named.label: [] for named in models}
    indices = range(len(dataset))[:limit or None]
    for index in tqdm(indices, desc='cam', unit='image'):
        path = dataset.images[index]
        rgb = read_rgb(path)
        truth = ground_truth(dataset, index, rgb.shape[1], rgb.shape[0])
        rows: dict[str, list[Panel]] = {layer: [(draw_boxes(rgb, truth[:, 1:5], truth[:, 0], names),
                                                 f'input: {path.name}\nground truth, {len(truth)} objects')]
                                        for layer in layers}
        for named, modules in zip(models, resolved):
            heatmaps, found = model_heatmaps(named, rgb, modules, landmarks=landmarks, confidence=confidence,
                                             device=device)
            boxes = truth[:, 1:5] if labelled else found[:, :4].numpy()
            record = {'image': path.name}
            for layer, (heatmap, stride) in heatmaps.items():
                aar, tar = activation_area_ratio(heatmap, threshold), target_attention_ratio(heatmap, boxes)
                record[layer] = {'aar': aar, 'tar': None if math.isnan(tar) else tar}
                rows[layer].append((overlay(rgb, heatmap, boxes), f'{named.label}, {layer_title(layer, stride)}\n'
                                    f"AAR {aar:.3f}  TAR {MISSING if math.isnan(tar) else f'{tar:.3f}'}"))
            records[named.label].append(record)
        save_panel_grid(list(rows.values()), output / f'{path.stem}.png', f'KPCA-CAM, {Path(data).parent.name}/{split}')
    report = {
        'data': str(data), 'split': split, 'images': len(indices),
        'objects': int(sum(len(dataset.labels[i]) for i in indices)),
        'boxes': 'ground truth' if labelled else f'detections (score >= {confidence})', 'threshold': threshold,
        'layers': dict(resolved[0]),
        'kpca': {'kernel': 'rbf', 'gamma': '1 / median squared distance', 'landmarks': landmarks, 'seed': 0},
        'paper': PAPER_TABLE8,
        'models': [{'label': named.label, 'weights': str(named.weights), 'variant': named.model.config.variant,
                    'image_size': named.image_size, **_summary(records[named.label], layers),
                    'per_image': records[named.label]} for named in models]}
    (output / 'cam.json').write_text(json.dumps(report, indent=1))
    markdown = table8_markdown(report)
    (output / 'table8.md').write_text(markdown)
    print(markdown)
    print(f'wrote {len(indices)} PNGs, {output / "table8.md"} and {output / "cam.json"}')
    return report


def _number(value: float | None) -> str:
    return MISSING if value is None else f'{value:.3f}'


def table8_markdown(report: dict) -> str:
    """Table 8 as a markdown fragment: per model AAR and TAR (ours / the paper's), per layer ours."""
    layers = list(report['layers'])
    headers = ['Model', 'AAR ↓', 'TAR ↑', *(f'{k} {layer}' for layer in layers for k in ('AAR', 'TAR')), 'input',
               'weights']
    lines = ['| ' + ' | '.join(headers) + ' |', '| --- |' + ' ---: |' * (len(headers) - 2) + ' --- |']
    for model in report['models']:
        paper = report['paper'].get(model['variant'], {})
        cells = [f'{_number(model[k])} / {_number(paper.get(k))}' for k in ('aar', 'tar')]
        cells += [_number(model['per_layer'][layer][k]) for layer in layers for k in ('aar', 'tar')]
        lines.append('| ' + ' | '.join([model['label'], *cells, str(model['image_size']),
                                        f"`{model['weights']}`"]) + ' |')
    described = ', '.join(f'{layer} (`{module}`)' for layer, module in report['layers'].items())
    return '\n'.join([
        '### Table 8: KPCA-CAM attention distribution (`weed-detector cam`) beside the paper', '',
        f"AAR and TAR cells are ours / the paper's. Ours: `{report['data']}` [{report['split']}], {report['images']} "
        f"images, {report['objects']} objects; AAR = share of pixels above {report['threshold']} of the peak "
        f"response, TAR = share of the response inside the weed boxes ({report['boxes']}); means over the images "
        f'(TAR: those with boxes) and over the layers {described}. KPCA: RBF kernel, gamma = 1 / median squared '
        f"distance, fitted on up to {report['kpca']['landmarks']} positions per map. The paper's figures are on its "
        'own field photographs and fully trained models.', '', *lines, ''])
