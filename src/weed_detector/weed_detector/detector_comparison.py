"""`weed-detector baselines`: the paper's Table 5.

Our detectors beside the ones a user would otherwise pick, all trained here with one recipe and budget.

YOLOv8n and MCS-YOLOv8 (the ablation's `yolov8n` and `MCS` runs) and torchvision's
SSDlite320-MobileNetV3, Faster R-CNN MobileNetV3-FPN and RetinaNet on that backbone
(`models.baselines`, from random initialisation) are trained by the same `train()` with the
same optimiser, schedule, EMA, augmentations, data, input size and budget; each best
checkpoint is measured the same way: COCO mAP on the val split, parameters, GFLOPs (one
counter, at 640 as the paper and at the training size) and CPU frames per second at batch 1
(letterbox, forward and NMS: `profiling.detection_latency`). Point --output at a
`weed-detector ablation` folder of the same data and budget and its YOLOv8n and MCS runs are
reused, not trained again; a run in the folder with another budget is refused.
"""
from __future__ import annotations

from dataclasses import replace
import os
from pathlib import Path

import cv2
import matplotlib

from weed_detector import checkpoint
from weed_detector.ablation import (CONFIDENCE, epochs_text, MISSING, PAPER_IMAGE_SIZE, train_and_evaluate, Variant,
                                    write_report)
from weed_detector.complexity import gflops, parameter_count
from weed_detector.data import YoloDataset
from weed_detector.evaluate import validate
from weed_detector.models import BASELINES
from weed_detector.profiling import detection_latency
from weed_detector.train import TrainOptions

matplotlib.use('Agg')  # files only: no display on robots and CI
import matplotlib.pyplot as plt  # noqa: E402, I100 (after the backend choice)

ENTRIES = (Variant('yolov8n', 'YOLOv8n', 'yolov8n'), Variant('MCS', 'MCS-YOLOv8', 'MCS'),
           *(Variant(name, builder.label, name) for name, builder in BASELINES.items()))
ENTRY_NAMES = tuple(entry.name for entry in ENTRIES)
# The paper's Table 5 rows for the models we train (its Faster R-CNN and SSD backbones are not
# stated; 41.5 M and 26.3 M parameters are those of ResNet-50-FPN and VGG-16 versions).
PAPER_TABLE5 = {
    name: dict(zip(('label', 'map50', 'map50_95', 'params', 'gflops_640', 'fps_rtx4060', 'fps_eat230'), row))
    for name, row in (('yolov8n', ('YOLOv8n', 92.1, 62.3, 3.0, 8.1, 156, 58.1)),
                      ('MCS', ('MCS-YOLOv8', 94.1, 65.0, 1.6, 4.3, 125, 51.0)),
                      ('ssdlite-mobilenet-v3', ('SSD', 88.5, 57.1, 26.3, 62.1, 48, None)),
                      ('faster-rcnn-mobilenet-v3-fpn', ('Faster R-CNN', 91.5, 60.2, 41.5, 370.2, 18, None)))}
LATENCY_IMAGES = 20  # val images the batch-1 timing cycles through


def evaluate_entry(entry: Variant, folder: Path, dataset: YoloDataset, device: str, warmup: int, runs: int) -> dict:
    """One model's Table 5 figures from its best checkpoint."""
    weights = folder / 'best.pt'
    model, best = checkpoint.load(weights, device)
    # FLOPs do not depend on the weights: an untrained copy built for 640 counts the paper's column
    # (a baseline resizes its input to the size it was built for, so the trained one would count 256).
    at_paper_size = type(model)(replace(model.config, image_size=PAPER_IMAGE_SIZE))
    metrics = validate(model, dataset, device=device, confidence=CONFIDENCE)
    images = [cv2.imread(str(path), cv2.IMREAD_COLOR)[..., ::-1] for path in dataset.images[:LATENCY_IMAGES]]
    latency = detection_latency(model, images, dataset.image_size, warmup=warmup, runs=runs, device=device,
                                confidence=CONFIDENCE)
    return {'label': entry.label, 'model': entry.model, 'params': parameter_count(model),
            'gflops_640': round(gflops(at_paper_size, PAPER_IMAGE_SIZE), 3),
            'gflops_at_image_size': round(gflops(model, dataset.image_size), 3),
            'file_size_mb': round(weights.stat().st_size / 2 ** 20, 3),
            **{k: metrics[k] for k in ('map50', 'map50_95', 'precision', 'recall')}, 'per_class': metrics['per_class'],
            'latency_ms': latency['total_ms'], 'fps_cpu': latency['fps'], 'best_epoch': best['epochs'],
            'train_seconds': checkpoint.load(folder / 'last.pt')[1]['train_seconds'], 'weights': str(weights),
            'load_average_at_timing': round(os.getloadavg()[0], 2)}


def run_comparison(base: TrainOptions, output: Path, names: list[str] | tuple[str, ...] = ENTRY_NAMES, *,
                   warmup: int = 10, runs: int = 50) -> dict:
    """Train (or reuse) and evaluate the named models; returns the table5.json content.

    Writes table5.json, table5.md and table5.png into `output` and prints the table.
    """
    records, shared = train_and_evaluate(
        base, output, [entry for entry in ENTRIES if entry.name in names],
        lambda entry, folder, dataset: evaluate_entry(entry, folder, dataset, base.device, warmup, runs))
    report = {**shared, 'models': records, 'paper': PAPER_TABLE5,
              'timing': {'batch': 1, 'warmup': warmup, 'runs': runs,
                         'images': min(shared['val_images'], LATENCY_IMAGES),
                         'stages': 'letterbox, forward, NMS (torchvision: inside its forward)'}}
    write_report(output, report, ('table5.json', 'table5.md', 'table5.png'), table5_markdown, save_comparison_plot)
    return report


def _figure(value: float | None, digits: int) -> str:
    return MISSING if value is None else f'{value:.{digits}f}'


def table5_markdown(report: dict) -> str:
    """Table 5 as a markdown fragment: per model ours / the paper's where the paper has the model."""
    b, timing = report['budget'], report['timing']
    size = b['image_size']
    lines = ['| Model | mAP@0.5 (%) | mAP@0.5:0.95 (%) | Params (M) | FLOPs (G) at 640 | '
             f'FLOPs (G) at {size} | CPU FPS (ours) | paper FPS RTX 4060 / EAT230 | best epoch | training (s) |',
             '| --- |' + ' ---: |' * 9]
    for name, record in report['models'].items():
        paper = report['paper'].get(name, {})
        label = record['label'] + (f" (paper: {paper['label']})" if paper and paper['label'] != record['label'] else '')
        pair = [f'{_figure(record[key] * factor, digits)} / {_figure(paper.get(key), digits)}'
                for key, factor, digits in (('map50', 100, 1), ('map50_95', 100, 1), ('params', 1e-6, 2),
                                            ('gflops_640', 1, 1))]
        lines.append('| ' + ' | '.join([
            label, *pair, f"{record['gflops_at_image_size']:.2f}", f"{record['fps_cpu']:.1f}",
            f"{_figure(paper.get('fps_rtx4060'), 0)} / {_figure(paper.get('fps_eat230'), 1)}",
            str(record['best_epoch']), f"{record['train_seconds']:.0f}"]) + ' |')
    loads = sorted({record['load_average_at_timing'] for record in report['models'].values()})
    return '\n'.join([
        '### Table 5 (`weed-detector baselines`): detectors trained with one recipe and budget', '',
        f"Each pair is ours / the paper's. Ours: {report['data_source'] or 'images'} from `{report['data']}`, "
        f"{report['train_images']} training and {report['val_images']} validation images "
        f"({report['val_objects']} validation objects); every model trained from random initialisation (no "
        f"downloaded weights) with the same recipe and budget ({epochs_text(b['epochs'])} at {size}x{size}, batch "
        f"{b['batch']}, SGD lr0 {b['lr0']}, momentum {b['momentum']}, weight decay {b['weight_decay']}, "
        f"augmentations {'on' if b['augment'] else 'off'}, seed {b['seed']}) and its best checkpoint evaluated on "
        f"the validation split (COCO protocol). CPU FPS: batch 1 at {size}x{size}, {timing['stages']}, mean of "
        f"{timing['runs']} runs after {timing['warmup']} over {timing['images']} val images, "
        f"{report['run_settings']['threads']} torch threads (load average {', '.join(map(str, loads))} while timed). "
        'The paper trained 300 epochs at 640 on its photographs; its FPS are a desktop GPU and an edge '
        'controller. The torchvision models are the ones a user would build without downloaded weights; the '
        "paper's Faster R-CNN and SSD are larger versions (41.5 M and 26.3 M parameters).", '', *lines, ''])


def save_comparison_plot(report: dict, path: Path) -> Path:
    """mAP@0.5 against CPU FPS per model, the marker's area growing with its parameters."""
    figure, axes = plt.subplots(figsize=(7.5, 5), dpi=110)
    for index, record in enumerate(report['models'].values()):
        axes.scatter(record['fps_cpu'], record['map50'] * 100, s=40 + record['params'] / 1e5, alpha=0.7)
        # Labels alternate above and below their points: models of similar speed and mAP stay legible.
        axes.annotate(f"{record['label']}\n{record['params'] / 1e6:.1f} M, {record['gflops_640']:.1f} G@640",
                      (record['fps_cpu'], record['map50'] * 100), fontsize=7, xytext=(6, 4 if index % 2 else -18),
                      textcoords='offset points')
    b = report['budget']
    axes.set(xlabel=f"CPU frames per second (batch 1, {b['image_size']}x{b['image_size']})", ylabel='mAP@0.5 (%)',
             title=f"Table 5: {Path(report['data']).parent.name}, {epochs_text(b['epochs'])} at {b['image_size']}, "
                   f"batch {b['batch']}")
    axes.grid(alpha=0.3)
    axes.margins(0.25)
    axes.set_xlim(left=0)
    axes.set_ylim(bottom=-1.5)  # mAP is never negative; room for the markers at 0
    figure.tight_layout()
    figure.savefig(path)
    plt.close(figure)
    return path
