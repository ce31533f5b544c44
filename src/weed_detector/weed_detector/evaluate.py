"""COCO-protocol detection metrics through pycocotools (no hand-written AP), and a confusion matrix.

Predictions per image are (K, 9) rows x1, y1, x2, y2, score, class, base x, base y, base
confidence (inference.DETECTION_COLUMNS); ground truth per image (n, 8) rows class, x1, y1, x2,
y2, base x, base y, visibility (data.py); all in the same pixel frame.

Base keypoint accuracy: pycocotools' keypoint AP (OKS with loss.KEYPOINT_SIGMA and the box area
as the object's scale, over the objects whose base is labelled in the image), and the median
distance from each such object's base to the keypoint of the detection matched to it (same
class, IoU >= 0.5, score >= the confidence), in pixels and as a fraction of the box's size
(the square root of its area).
"""
from __future__ import annotations

import contextlib
import io

import numpy as np
from pycocotools.coco import COCO
from pycocotools.cocoeval import COCOeval
import torch

from weed_detector.box_losses import iou
from weed_detector.data import collate, YoloDataset
from weed_detector.inference import image_detections, keypoint_count
from weed_detector.loss import KEYPOINT_SIGMA
from weed_detector.models import BaselineDetector, Detector


def _xywh(box) -> list[float]:
    x0, y0, x1, y1 = (float(v) for v in box)
    return [x0, y0, x1 - x0, y1 - y0]


def coco_metrics(predictions: list[torch.Tensor], targets: list[torch.Tensor], class_names: tuple[str, ...],
                 image_sizes: list[tuple[int, int]], confidence: float = 0.25) -> dict:
    """COCO metrics: mAP@0.5, mAP@0.5:0.95, per-class AP, precision/recall at `confidence` (IoU 0.5).

    Also per class the precision-recall curve at IoU 0.5 (`pr_curves`: precision at recall 0, 0.01 .. 1).
    """
    images = [{'id': i, 'width': w, 'height': h} for i, (w, h) in enumerate(image_sizes)]
    annotations = []
    for i, rows in enumerate(targets):
        for row in rows.tolist():
            box = _xywh(row[1:5])
            annotations.append({'id': len(annotations) + 1, 'image_id': i, 'category_id': int(row[0]), 'bbox': box,
                                'area': box[2] * box[3], 'iscrowd': 0})
    detections = [{'image_id': i, 'category_id': int(row[5]), 'bbox': _xywh(row[:4]), 'score': float(row[4])}
                  for i, rows in enumerate(predictions) for row in rows.tolist()]
    result = {'map50': 0.0, 'map50_95': 0.0, 'precision': 0.0, 'recall': 0.0,
              'per_class': {name: {'ap50': 0.0, 'ap50_95': 0.0} for name in class_names},
              'pr_curves': {name: [0.0] * 101 for name in class_names},
              'images': len(images), 'instances': len(annotations)}
    if not annotations or not detections:
        return result
    ground_truth = COCO()
    ground_truth.dataset = {'images': images, 'annotations': annotations,
                            'categories': [{'id': k, 'name': n} for k, n in enumerate(class_names)]}
    with contextlib.redirect_stdout(io.StringIO()):
        ground_truth.createIndex()
        evaluation = COCOeval(ground_truth, ground_truth.loadRes(detections), 'bbox')
        evaluation.evaluate()
        evaluation.accumulate()
        evaluation.summarize()
    result['map50_95'], result['map50'] = float(evaluation.stats[0]), float(evaluation.stats[1])
    precision = evaluation.eval['precision']  # (IoU thresholds, recall points, classes, areas, max dets)
    for k, name in enumerate(class_names):
        all_iou = precision[:, :, k, 0, -1]
        at_50 = precision[0, :, k, 0, -1]
        result['per_class'][name] = {'ap50': float(at_50[at_50 > -1].mean()) if (at_50 > -1).any() else 0.0,
                                     'ap50_95': float(all_iou[all_iou > -1].mean()) if (all_iou > -1).any() else 0.0}
        result['pr_curves'][name] = [round(float(p), 4) for p in np.clip(at_50, 0, None)]
    # Precision and recall at one confidence, from pycocotools' own IoU-0.5 matches.
    true_positive = false_positive = matched_gt = total_gt = 0
    for record in evaluation.evalImgs:
        if record is None or record['aRng'] != evaluation.params.areaRng[0]:
            continue
        scores = np.asarray(record['dtScores'])
        confident = scores >= confidence
        matches = np.asarray(record['dtMatches'][0]) > 0
        ignored = np.asarray(record['dtIgnore'][0]).astype(bool)
        true_positive += int((matches & confident & ~ignored).sum())
        false_positive += int((~matches & confident & ~ignored).sum())
        gt_ignored = np.asarray(record['gtIgnore']).astype(bool)
        total_gt += int((~gt_ignored).sum())
        gt_matched_ids = set(np.asarray(record['dtMatches'][0])[matches & confident].tolist())
        matched_gt += len(gt_matched_ids)
    result['precision'] = true_positive / max(true_positive + false_positive, 1)
    result['recall'] = matched_gt / max(total_gt, 1)
    return result


def keypoint_metrics(predictions: list[torch.Tensor], targets: list[torch.Tensor], class_names: tuple[str, ...],
                     image_sizes: list[tuple[int, int]], confidence: float = 0.25,
                     sigma: float = KEYPOINT_SIGMA) -> dict:
    """Base keypoint AP (OKS, pycocotools) and the median base error of matched detections, overall and per class."""
    result = {'sigma': sigma, 'kpt_ap': 0.0, 'kpt_ap50': 0.0, 'median_px': None, 'median_relative': None,
              'per_class': {name: {'kpt_ap': 0.0, 'median_px': None, 'median_relative': None, 'bases': 0}
                            for name in class_names}}
    images = [{'id': i, 'width': w, 'height': h} for i, (w, h) in enumerate(image_sizes)]
    annotations, errors = [], {name: [] for name in class_names}
    for i, (rows, found) in enumerate(zip(targets, predictions)):
        found = found[found[:, 4] >= confidence]
        for row in rows.tolist():
            box = _xywh(row[1:5])
            labelled = row[7] >= 1
            annotations.append({'id': len(annotations) + 1, 'image_id': i, 'category_id': int(row[0]), 'bbox': box,
                                'area': box[2] * box[3], 'iscrowd': 0, 'num_keypoints': int(labelled),
                                'keypoints': [row[5], row[6], 2] if labelled else [0.0, 0.0, 0]})
            same = found[found[:, 5] == row[0]]
            if not labelled or not len(same):
                continue
            overlaps = iou(torch.tensor(row[1:5])[None], same[:, :4])   # (detections,)
            best = int(overlaps.argmax())
            if overlaps[best] >= 0.5:
                distance = float(np.hypot(same[best, 6].item() - row[5], same[best, 7].item() - row[6]))
                errors[class_names[int(row[0])]].append((distance, distance / max(np.sqrt(box[2] * box[3]), 1.0)))
    for name, pairs in errors.items():
        result['per_class'][name]['bases'] = len(pairs)
        if pairs:
            result['per_class'][name]['median_px'] = float(np.median([p for p, _ in pairs]))
            result['per_class'][name]['median_relative'] = float(np.median([r for _, r in pairs]))
    every = [pair for pairs in errors.values() for pair in pairs]
    if every:
        result['median_px'] = float(np.median([p for p, _ in every]))
        result['median_relative'] = float(np.median([r for _, r in every]))
    detections = [{'image_id': i, 'category_id': int(row[5]), 'bbox': _xywh(row[:4]), 'score': float(row[4]),
                   'keypoints': [row[6], row[7], 1]}
                  for i, rows in enumerate(predictions) for row in rows.tolist()]
    if not any(a['num_keypoints'] for a in annotations) or not detections:
        return result
    ground_truth = COCO()
    ground_truth.dataset = {'images': images, 'annotations': annotations,
                            'categories': [{'id': k, 'name': n, 'keypoints': ['base'], 'skeleton': []}
                                           for k, n in enumerate(class_names)]}
    with contextlib.redirect_stdout(io.StringIO()):
        ground_truth.createIndex()
        evaluation = COCOeval(ground_truth, ground_truth.loadRes(detections), 'keypoints')
        evaluation.params.kpt_oks_sigmas = np.array([sigma])
        evaluation.evaluate()
        evaluation.accumulate()
        evaluation.summarize()
    result['kpt_ap'], result['kpt_ap50'] = float(max(evaluation.stats[0], 0.0)), float(max(evaluation.stats[1], 0.0))
    precision = evaluation.eval['precision']
    for k, name in enumerate(class_names):
        all_oks = precision[:, :, k, 0, -1]
        result['per_class'][name]['kpt_ap'] = float(all_oks[all_oks > -1].mean()) if (all_oks > -1).any() else 0.0
    return result


def confusion_matrix(predictions: list[torch.Tensor], targets: list[torch.Tensor], num_classes: int,
                     confidence: float = 0.25, iou_threshold: float = 0.45) -> np.ndarray:
    """(C + 1) x (C + 1) counts, rows the predicted class, columns the true one; index C is background.

    Detections above `confidence` are matched one-to-one to ground truth by IoU regardless
    of class, best pairs first: a matched pair counts at (predicted, true), an unmatched
    detection at (predicted, background), an unmatched object at (background, true).
    """
    matrix = np.zeros((num_classes + 1, num_classes + 1), np.int64)
    for detections, truth in zip(predictions, targets):
        detections = detections[detections[:, 4] >= confidence]
        overlaps = (iou(detections[:, None, :4], truth[None, :, 1:5]) if len(detections) and len(truth)
                    else torch.zeros(len(detections), len(truth)))
        matches = zip(*torch.nonzero(overlaps > iou_threshold).T.tolist())
        pairs = sorted(((float(overlaps[d, t]), d, t) for d, t in matches), reverse=True)
        used_detections, used_truth = set(), set()
        for _, d, t in pairs:
            if d not in used_detections and t not in used_truth:
                used_detections.add(d)
                used_truth.add(t)
                matrix[int(detections[d, 5]), int(truth[t, 0])] += 1
        for d in set(range(len(detections))) - used_detections:
            matrix[int(detections[d, 5]), num_classes] += 1
        for t in set(range(len(truth))) - used_truth:
            matrix[num_classes, int(truth[t, 0])] += 1
    return matrix


@torch.no_grad()
def predict_dataset(model: Detector | BaselineDetector, dataset: YoloDataset, *, batch: int = 8,
                    confidence: float = 0.001, iou_threshold: float = 0.6,
                    device: str = 'cpu') -> tuple[list[torch.Tensor], list[torch.Tensor]]:
    """Per image the NMS-ed detections and the ground truth, both in the letterboxed input frame."""
    model.eval()
    loader = torch.utils.data.DataLoader(dataset, batch_size=batch, shuffle=False, collate_fn=collate)
    predictions, targets = [], []
    keypoints = keypoint_count(model)
    for images, rows in loader:
        output = model(images.to(device))
        for i in range(len(images)):
            predictions.append(image_detections(output, i, confidence, iou_threshold, keypoints=keypoints))
            targets.append(rows[rows[:, 0] == i, 1:])
    return predictions, targets


def validate(model: Detector | BaselineDetector, dataset: YoloDataset, *, device: str = 'cpu', confidence: float = 0.25,
             **options) -> dict:
    """COCO metrics of `model` on `dataset`, precision and recall at `confidence` (options as `predict_dataset`'s).

    With a keypoint head and a data set that labels the base, `keypoints` holds keypoint_metrics'.
    """
    predictions, targets = predict_dataset(model, dataset, device=device, **options)
    size = dataset.image_size
    sizes = [(size, size)] * len(predictions)
    metrics = coco_metrics(predictions, targets, dataset.class_names, sizes, confidence=confidence)
    if keypoint_count(model) and dataset.keypoints:
        metrics['keypoints'] = keypoint_metrics(predictions, targets, dataset.class_names, sizes, confidence)
    return metrics
