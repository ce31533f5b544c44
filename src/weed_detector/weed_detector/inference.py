"""From an image to detections.

Letterbox, forward, confidence filter, class-aware NMS, boxes and base keypoints mapped back to the
original image's pixels. A detection is a row x1, y1, x2, y2, score, class, base x, base y, base
confidence (DETECTION_COLUMNS); a detector without a keypoint head gives the box centre with confidence 0.
"""
from __future__ import annotations

from dataclasses import dataclass
import time

import cv2
import numpy as np
import torch

from weed_detector.box_losses import iou

DETECTION_COLUMNS = 9


def keypoint_count(forward) -> int:
    """Keypoints in the output of a Detector, an OnnxDetector or a baseline (0)."""
    config = getattr(forward, 'config', None)
    return int(getattr(config, 'keypoints', 0) if config is not None else getattr(forward, 'keypoints', 0))


@dataclass(frozen=True)
class Letterbox:
    """How an image was fitted into the square network input: scale, then padding."""

    scale: float
    pad_x: float
    pad_y: float
    width: int    # original image size
    height: int

    def to_image(self, rows: torch.Tensor) -> torch.Tensor:
        """Detection rows from network-input pixels to original-image pixels, boxes clipped to the image."""
        out = rows.clone()
        out[:, [0, 2]] = ((rows[:, [0, 2]] - self.pad_x) / self.scale).clamp(0, self.width)
        out[:, [1, 3]] = ((rows[:, [1, 3]] - self.pad_y) / self.scale).clamp(0, self.height)
        if rows.shape[1] >= 8:   # full detection rows: the base keypoint too
            out[:, 6] = (rows[:, 6] - self.pad_x) / self.scale
            out[:, 7] = (rows[:, 7] - self.pad_y) / self.scale
        return out


def letterbox(image: np.ndarray, size: int, fill: int = 114) -> tuple[torch.Tensor, Letterbox]:
    """HxWx3 uint8 RGB (any aspect ratio) to a (1, 3, size, size) float tensor in [0, 1]."""
    height, width = image.shape[:2]
    scale = min(size / width, size / height)
    new_w, new_h = int(round(width * scale)), int(round(height * scale))
    pad_x, pad_y = (size - new_w) / 2, (size - new_h) / 2
    canvas = np.full((size, size, 3), fill, np.uint8)
    left, top = int(round(pad_x - 0.1)), int(round(pad_y - 0.1))
    canvas[top:top + new_h, left:left + new_w] = cv2.resize(image, (new_w, new_h), interpolation=cv2.INTER_LINEAR)
    tensor = torch.from_numpy(canvas).permute(2, 0, 1).float().div_(255.0).unsqueeze(0)
    return tensor, Letterbox(scale, left, top, width, height)


def with_box_centres(rows: torch.Tensor) -> torch.Tensor:
    """(K, 6) rows x1, y1, x2, y2, score, class with the box centre as base keypoint, confidence 0."""
    centres = torch.stack([(rows[:, 0] + rows[:, 2]) / 2, (rows[:, 1] + rows[:, 3]) / 2, torch.zeros(len(rows))], 1)
    return torch.cat([rows[:, :6], centres], 1)


def non_max_suppression(decoded: torch.Tensor, confidence: float = 0.25, iou_threshold: float = 0.45,
                        max_detections: int = 300, keypoints: int = 0) -> torch.Tensor:
    """One image's (4 + C + 3 * keypoints, A) network output to (K, DETECTION_COLUMNS) rows.

    Greedy and class-aware: a box suppresses only lower-scoring boxes of its own class.
    """
    extra = 3 * keypoints
    boxes, class_scores = decoded[:4].T, decoded[4:len(decoded) - extra].T
    points = decoded[len(decoded) - extra:].T if keypoints else None
    scores, classes = class_scores.max(1)
    keep = scores > confidence
    boxes, scores, classes = boxes[keep], scores[keep], classes[keep]
    order = scores.argsort(descending=True)[: max_detections * 10]
    boxes, scores, classes = boxes[order], scores[order], classes[order]
    if points is not None:
        points = points[keep][order]
    kept = []
    suppressed = torch.zeros(len(boxes), dtype=torch.bool)
    overlaps = iou(boxes[:, None, :], boxes[None, :, :]) if len(boxes) else torch.zeros(0, 0)
    same_class = classes[:, None] == classes[None, :]
    for i in range(len(boxes)):
        if suppressed[i]:
            continue
        kept.append(i)
        if len(kept) == max_detections:
            break
        suppressed |= (overlaps[i] > iou_threshold) & same_class[i]
    index = torch.tensor(kept, dtype=torch.long)
    rows = torch.cat([boxes[index], scores[index, None], classes[index, None].float()], 1)
    return torch.cat([rows, points[index, :3]], 1) if points is not None else with_box_centres(rows)


def image_detections(output: torch.Tensor | list[torch.Tensor], index: int, confidence: float = 0.25,
                     iou_threshold: float = 0.45, max_detections: int = 300, keypoints: int = 0) -> torch.Tensor:
    """Image `index`'s (K, DETECTION_COLUMNS) rows from a batch's eval-mode output.

    Our detectors' decoded (N, 4 + C + 3 * keypoints, A) output is NMS-ed here; a baseline's per-image
    detections (`models.baselines`), NMS-ed inside torchvision, are only cut at `confidence`.
    """
    if isinstance(output, list):
        rows = output[index].cpu()
        return with_box_centres(rows[rows[:, 4] > confidence][:max_detections])
    return non_max_suppression(output[index].cpu(), confidence, iou_threshold, max_detections, keypoints)


def detect(forward, rgb: np.ndarray, image_size: int, *, confidence: float = 0.25, iou_threshold: float = 0.45,
           max_detections: int = 300, device: str = 'cpu', timings: dict[str, float] | None = None) -> torch.Tensor:
    """(K, DETECTION_COLUMNS) detections (box, score, class, base keypoint) in the pixels of an RGB uint8 image.

    `forward` is an eval-mode Detector, BaselineDetector or an OnnxDetector. With `timings`, the seconds of
    the three stages the paper's latency sums are stored there: preprocess, forward, nms.
    """
    started = time.perf_counter()
    tensor, fit = letterbox(rgb, image_size)
    tensor = tensor.to(device)
    prepared = time.perf_counter()
    with torch.no_grad():
        output = forward(tensor)
        output = [rows.cpu() for rows in output] if isinstance(output, list) else output.cpu()  # waits for a GPU
    forwarded = time.perf_counter()
    keypoints = keypoint_count(forward)
    kept = fit.to_image(image_detections(output, 0, confidence, iou_threshold, max_detections, keypoints))
    if not keypoints:   # the centres of the boxes as clipped to the image
        kept = with_box_centres(kept)
    if timings is not None:
        timings.update(preprocess=prepared - started, forward=forwarded - prepared,
                       nms=time.perf_counter() - forwarded)
    return kept


def draw(rgb: np.ndarray, detections: torch.Tensor, class_names) -> np.ndarray:
    """A copy of the image with each detection's box, label, score and base keypoint (when confident) drawn in."""
    canvas = np.ascontiguousarray(rgb).copy()
    for x0, y0, x1, y1, score, class_id, base_x, base_y, base_confidence in detections.tolist():
        cv2.rectangle(canvas, (int(x0), int(y0)), (int(x1), int(y1)), (255, 220, 40), 2)
        if base_confidence >= 0.5:
            cv2.drawMarker(canvas, (int(base_x), int(base_y)), (255, 60, 60), cv2.MARKER_CROSS, 10, 2)
        cv2.putText(canvas, f'{class_names[int(class_id)]} {score:.2f}', (int(x0), max(int(y0) - 4, 10)),
                    cv2.FONT_HERSHEY_SIMPLEX, 0.45, (255, 220, 40), 1, cv2.LINE_AA)
    return canvas
