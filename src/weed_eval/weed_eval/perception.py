"""The perception stages as the nodes chain them, in one process, for the measuring tools.

The detector (the shipped checkpoint or a user's), SGBM with the disparity node's defaults, the
adaptive WLS with the refiner node's defaults, and the localizer (which the tools create with
the options they compare).
"""
from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from localizer.localize import Detection


@dataclass(frozen=True)
class LoadedDetector:
    """A detector checkpoint ready to run: rgb -> (K, 9) detection rows (weed_detector.inference)."""

    detect: Callable[[np.ndarray], np.ndarray]
    class_names: tuple[str, ...]
    path: str

    def detections(self, rgb: np.ndarray) -> list[Detection]:
        """The localizer's detections of an image, labelled with the class names (a crop is told by its label)."""
        return [Detection(int(c), self.class_names[int(c)], float(s), (x0, y0, x1, y1), (bx, by), float(bc))
                for x0, y0, x1, y1, s, c, bx, by, bc in self.detect(rgb).tolist()]


# The detector node's confidence_threshold and crop_confidence_threshold default (weed_detector/config/detector.yaml).
NODE_CONFIDENCE = 0.25


def load_detector(weights: str = '', confidence: float = NODE_CONFIDENCE, image_size: int = 0,
                  base_refiner: str = 'auto', crop_confidence: float = NODE_CONFIDENCE) -> LoadedDetector:
    """The checkpoint `weights` (default: the one weed_detector ships) as the node runs it.

    With the node's confidence threshold, its rectangular letterbox and its `base_refiner`
    parameter (auto, none or a checkpoint).

    image_size: the network input's long side (0: the checkpoint's), as the node's image_size parameter.
    """
    from weed_detector import checkpoint
    from weed_detector.base_refiner import BaseRefiner, crop_class_ids
    from weed_detector.inference import detect

    path = str(checkpoint.resolve(weights))
    model, _ = checkpoint.load(path, kind='detector')
    size = image_size or model.config.image_size
    refiner_path = checkpoint.refiner_for(path, base_refiner)
    refiner = None
    if refiner_path:
        refiner = BaseRefiner(checkpoint.load(refiner_path, kind='base refiner')[0],
                              crop_class_ids(model.config.class_names))

    floors = dict.fromkeys(crop_class_ids(model.config.class_names), crop_confidence)

    def run(rgb: np.ndarray) -> np.ndarray:
        rows = detect(model, rgb, size, confidence=confidence, rect=True, class_floors=floors)
        return (rows if refiner is None else refiner.refine(rgb, rows)).numpy()

    return LoadedDetector(run, tuple(model.config.class_names), path)


def refined(initial: np.ndarray, guide: np.ndarray, detections: list[Detection]) -> np.ndarray:
    """The adaptive WLS of the refiner node, guided by the detections' boxes and scores."""
    from wls_refiner import refine

    boxes = np.array([d.box for d in detections], dtype=np.float64).reshape(-1, 4)
    return refine(initial, guide, boxes, np.array([d.score for d in detections], dtype=np.float64))
