"""From an image to detections.

Letterbox, forward, confidence filter, class-aware NMS, boxes and base keypoints mapped back to the
original image's pixels. A detection is a row x1, y1, x2, y2, score, class, base x, base y, base
confidence (DETECTION_COLUMNS); a detector without a keypoint head gives the box centre with confidence 0.
"""
from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
import time

import cv2
import numpy as np
import torch

from weed_detector.box_losses import iou
from weed_detector.models import Detector

DETECTION_COLUMNS = 9


def keypoint_count(forward) -> int:
    """Keypoints in the output of a Detector, an OnnxDetector or a baseline (0)."""
    config = getattr(forward, 'config', None)
    return int(getattr(config, 'keypoints', 0) if config is not None else getattr(forward, 'keypoints', 0))


STRIDE = 32   # the detectors' coarsest feature stride: network input sides are multiples of it


@dataclass(frozen=True)
class Letterbox:
    """How an image was fitted into the network input: scale, then padding."""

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


def letterbox(image: np.ndarray, size: int, fill: int = 114, rect: bool = False) -> tuple[torch.Tensor, Letterbox]:
    """HxWx3 uint8 RGB (any aspect ratio) to a (1, 3, H, W) float tensor in [0, 1], channels-last in memory.

    The long side is scaled to `size`. Square (H = W = `size`) by default; with `rect`, the short side is
    padded only up to the next multiple of STRIDE (ultralytics' rectangular 'auto' letterbox: a 1280x800
    frame at 640 is 640x416), which spares the network the padding rows.
    """
    height, width = image.shape[:2]
    scale = min(size / width, size / height)
    new_w, new_h = int(round(width * scale)), int(round(height * scale))
    canvas_w, canvas_h = (-(-new_w // STRIDE) * STRIDE, -(-new_h // STRIDE) * STRIDE) if rect else (size, size)
    pad_x, pad_y = (canvas_w - new_w) / 2, (canvas_h - new_h) / 2
    left, top = int(round(pad_x - 0.1)), int(round(pad_y - 0.1))
    resized = image if (new_w, new_h) == (width, height) else cv2.resize(image, (new_w, new_h),
                                                                         interpolation=cv2.INTER_LINEAR)
    canvas = cv2.copyMakeBorder(np.ascontiguousarray(resized), top, canvas_h - new_h - top, left,
                                canvas_w - new_w - left, cv2.BORDER_CONSTANT, value=(fill, fill, fill))
    # The HWC buffer viewed as NCHW is torch's channels-last layout: no transposing copy here.
    tensor = torch.from_numpy(canvas).permute(2, 0, 1).float().div_(255.0).unsqueeze(0)
    return tensor, Letterbox(scale, left, top, width, height)


def takes_any_shape(forward) -> bool:
    """Whether `forward` runs inputs of any stride-aligned shape (our detectors, a shape-dynamic ONNX graph).

    torchvision baselines and ONNX graphs exported with a fixed input take only their square size.
    """
    return isinstance(forward, Detector) or getattr(forward, 'input_size', 0) is None


def with_box_centres(rows: torch.Tensor) -> torch.Tensor:
    """(K, 6) rows x1, y1, x2, y2, score, class with the box centre as base keypoint, confidence 0."""
    centres = torch.stack([(rows[:, 0] + rows[:, 2]) / 2, (rows[:, 1] + rows[:, 3]) / 2, torch.zeros(len(rows))], 1)
    return torch.cat([rows[:, :6], centres], 1)


def non_max_suppression(decoded: torch.Tensor, confidence: float = 0.25, iou_threshold: float = 0.45,
                        max_detections: int = 300, keypoints: int = 0,
                        class_floors: Mapping[int, float] | None = None) -> torch.Tensor:
    """One image's (4 + C + 3 * keypoints, A) network output to (K, DETECTION_COLUMNS) rows, highest score first.

    Greedy and class-aware: a box suppresses only lower-scoring boxes of its own class. Only the anchors
    above `confidence` are gathered and each class is suppressed on its own: the IoU matrices stay small.
    An anchor is a candidate of its best class; with `class_floors` (class id -> score), also of each
    such class whose score reaches that floor, however another class scores: a crop seen with some
    doubt still comes out as a crop (beside the weed it may also be taken for), so that it can be kept
    clear.
    """
    classes_end = len(decoded) - 3 * keypoints
    class_scores = decoded[4:classes_end]
    scores, classes = class_scores.max(0)
    anchors = [torch.nonzero(scores > confidence).squeeze(1)]
    anchor_classes = [classes[anchors[0]]]
    for class_id, floor in (class_floors or {}).items():
        also = torch.nonzero((class_scores[class_id] > floor) & ~((classes == class_id) & (scores > confidence)))
        anchors.append(also.squeeze(1))
        anchor_classes.append(torch.full((len(also),), class_id, dtype=classes.dtype))
    anchors, classes = torch.cat(anchors), torch.cat(anchor_classes)
    scores = class_scores[classes, anchors]
    order = scores.argsort(descending=True)[: max_detections * 10]
    anchors, classes, scores = anchors[order], classes[order], scores[order]
    rows = decoded[:, anchors].T
    boxes = rows[:, :4]
    kept = np.zeros(len(rows), bool)
    class_ids = classes.numpy()
    for class_id in np.unique(class_ids):
        members = np.flatnonzero(class_ids == class_id)   # in descending score order
        same = boxes[torch.from_numpy(members)]
        overlapping = (iou(same[:, None, :], same[None, :, :]) > iou_threshold).numpy()
        suppressed = np.zeros(len(members), bool)
        count = 0
        for i in range(len(members)):
            if suppressed[i]:
                continue
            kept[members[i]] = True
            count += 1
            if count == max_detections:
                break
            suppressed |= overlapping[i]
    index = torch.from_numpy(np.flatnonzero(kept)[:max_detections])
    out = torch.cat([boxes[index], scores[index, None], classes[index, None].float()], 1)
    return torch.cat([out, rows[index, classes_end:classes_end + 3]], 1) if keypoints else with_box_centres(out)


def image_detections(output: torch.Tensor | list[torch.Tensor], index: int, confidence: float = 0.25,
                     iou_threshold: float = 0.45, max_detections: int = 300, keypoints: int = 0,
                     class_floors: Mapping[int, float] | None = None) -> torch.Tensor:
    """Image `index`'s (K, DETECTION_COLUMNS) rows from a batch's eval-mode output.

    Our detectors' decoded (N, 4 + C + 3 * keypoints, A) output is NMS-ed here (`class_floors`: see
    non_max_suppression); a baseline's per-image detections (`models.baselines`), NMS-ed inside
    torchvision, are only cut at `confidence`.
    """
    if isinstance(output, list):
        rows = output[index].cpu()
        return with_box_centres(rows[rows[:, 4] > confidence][:max_detections])
    return non_max_suppression(output[index].cpu(), confidence, iou_threshold, max_detections, keypoints,
                               class_floors)


def detect(forward, rgb: np.ndarray, image_size: int, *, confidence: float = 0.25, iou_threshold: float = 0.45,
           max_detections: int = 300, device: str = 'cpu', rect: bool = False,
           timings: dict[str, float] | None = None, class_floors: Mapping[int, float] | None = None) -> torch.Tensor:
    """(K, DETECTION_COLUMNS) detections (box, score, class, base keypoint) in the pixels of an RGB uint8 image.

    `forward` is an eval-mode Detector, BaselineDetector or an OnnxDetector. `rect`: the rectangular
    letterbox where `forward` takes it (`takes_any_shape`), else the square one. With `timings`, the
    seconds of the three stages the paper's latency sums are stored there: preprocess, forward, nms.
    `class_floors`: lower score thresholds of some classes (non_max_suppression).
    """
    started = time.perf_counter()
    tensor, fit = letterbox(rgb, image_size, rect=rect and takes_any_shape(forward))
    tensor = tensor.to(device)
    prepared = time.perf_counter()
    with torch.inference_mode():
        output = forward(tensor)
        output = [rows.cpu() for rows in output] if isinstance(output, list) else output.cpu()  # waits for a GPU
    forwarded = time.perf_counter()
    keypoints = keypoint_count(forward)
    kept = fit.to_image(image_detections(output, 0, confidence, iou_threshold, max_detections, keypoints,
                                         class_floors))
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
