"""From an image to detections.

Letterbox, forward, confidence filter, class-aware NMS, boxes mapped back to the original image's pixels.
"""
from __future__ import annotations

from dataclasses import dataclass
import time

import cv2
import numpy as np
import torch

from weed_detector.box_losses import iou


@dataclass(frozen=True)
class Letterbox:
    """How an image was fitted into the square network input: scale, then padding."""

    scale: float
    pad_x: float
    pad_y: float
    width: int    # original image size
    height: int

    def to_image(self, boxes: torch.Tensor) -> torch.Tensor:
        """Network-input xyxy boxes to original-image pixels, clipped to the image."""
        out = boxes.clone()
        out[:, [0, 2]] = ((boxes[:, [0, 2]] - self.pad_x) / self.scale).clamp(0, self.width)
        out[:, [1, 3]] = ((boxes[:, [1, 3]] - self.pad_y) / self.scale).clamp(0, self.height)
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


def non_max_suppression(decoded: torch.Tensor, confidence: float = 0.25, iou_threshold: float = 0.45,
                        max_detections: int = 300) -> torch.Tensor:
    """One image's (4 + C, A) network output to (K, 6) rows: x1, y1, x2, y2, score, class.

    Greedy and class-aware: a box suppresses only lower-scoring boxes of its own class.
    """
    boxes, class_scores = decoded[:4].T, decoded[4:].T
    scores, classes = class_scores.max(1)
    keep = scores > confidence
    boxes, scores, classes = boxes[keep], scores[keep], classes[keep]
    order = scores.argsort(descending=True)[: max_detections * 10]
    boxes, scores, classes = boxes[order], scores[order], classes[order]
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
    return torch.cat([boxes[index], scores[index, None], classes[index, None].float()], 1)


def image_detections(output: torch.Tensor | list[torch.Tensor], index: int, confidence: float = 0.25,
                     iou_threshold: float = 0.45, max_detections: int = 300) -> torch.Tensor:
    """Image `index`'s (K, 6) rows from a batch's eval-mode output.

    Our detectors' decoded (N, 4 + C, A) output is NMS-ed here; a baseline's per-image detections
    (`models.baselines`), NMS-ed inside torchvision, are only cut at `confidence`.
    """
    if isinstance(output, list):
        rows = output[index].cpu()
        return rows[rows[:, 4] > confidence][:max_detections]
    return non_max_suppression(output[index].cpu(), confidence, iou_threshold, max_detections)


def detect(forward, rgb: np.ndarray, image_size: int, *, confidence: float = 0.25, iou_threshold: float = 0.45,
           max_detections: int = 300, device: str = 'cpu', timings: dict[str, float] | None = None) -> torch.Tensor:
    """(K, 6) detections (x1, y1, x2, y2, score, class) in the pixels of an RGB uint8 image.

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
    kept = image_detections(output, 0, confidence, iou_threshold, max_detections)
    kept[:, :4] = fit.to_image(kept[:, :4])
    if timings is not None:
        timings.update(preprocess=prepared - started, forward=forwarded - prepared,
                       nms=time.perf_counter() - forwarded)
    return kept


def draw(rgb: np.ndarray, detections: torch.Tensor, class_names) -> np.ndarray:
    """A copy of the image with each detection's box, label and score drawn in."""
    canvas = np.ascontiguousarray(rgb).copy()
    for x0, y0, x1, y1, score, class_id in detections.tolist():
        cv2.rectangle(canvas, (int(x0), int(y0)), (int(x1), int(y1)), (255, 220, 40), 2)
        cv2.putText(canvas, f'{class_names[int(class_id)]} {score:.2f}', (int(x0), max(int(y0) - 4, 10)),
                    cv2.FONT_HERSHEY_SIMPLEX, 0.45, (255, 220, 40), 1, cv2.LINE_AA)
    return canvas
