"""Disparity error metrics: end-point error, bad-N px, KITTI D1, density.

All metrics are computed over the evaluated pixels: those with finite ground truth
(NaN or inf = unknown) and, when a mask is given, inside it (e.g. non-occluded).
A prediction of NaN (or inf) is "missing". Missing predictions are reported two ways:

- over valid predictions (`epe`, `bad1`, `bad2`, `bad3`, `d1`): only evaluated pixels
  that have a prediction count, as a sparse method's own accuracy;
- with missing counted as bad (`bad1_all`, `bad2_all`, `bad3_all`, `d1_all`): every
  evaluated pixel counts and a missing one is an error, so a method cannot look
  better by predicting less.

`density` is the share of evaluated pixels with a valid prediction. Rates are fractions
(0..1), EPE is in pixels.
"""
from __future__ import annotations

from collections.abc import Iterable, Mapping
from dataclasses import asdict, dataclass

import numpy as np

BAD_THRESHOLDS_PX = (1.0, 2.0, 3.0)
D1_ABSOLUTE_PX, D1_RELATIVE = 3.0, 0.05  # KITTI 2015: wrong when error > 3 px and > 5 % of the truth


@dataclass(frozen=True)
class DisparityMetrics:
    epe: float  # mean |pred - gt| (px) over evaluated pixels with a prediction
    bad1: float
    bad2: float
    bad3: float
    d1: float
    bad1_all: float
    bad2_all: float
    bad3_all: float
    d1_all: float
    density: float
    evaluated_pixels: int

    def as_dict(self) -> dict[str, float]:
        return asdict(self)


def disparity_metrics(prediction: np.ndarray, truth: np.ndarray, mask: np.ndarray | None = None) -> DisparityMetrics:
    """Metrics of an HxW disparity `prediction` against HxW `truth` (px, left view).

    `mask` (HxW bool, True = evaluate) restricts the pixels further. Raises ValueError
    on mismatched shapes or when no pixel can be evaluated.
    """
    if prediction.shape != truth.shape:
        raise ValueError(f'prediction {prediction.shape} and ground truth {truth.shape} differ in shape')
    evaluated = np.isfinite(truth)
    if mask is not None:
        if mask.shape != truth.shape:
            raise ValueError(f'mask {mask.shape} and ground truth {truth.shape} differ in shape')
        evaluated &= mask.astype(bool)
    count = int(evaluated.sum())
    if count == 0:
        raise ValueError('no pixel has ground truth (inside the mask) to evaluate')
    gt = truth[evaluated].astype(np.float64)
    pred = prediction[evaluated].astype(np.float64)
    predicted = np.isfinite(pred)
    error = np.abs(pred[predicted] - gt[predicted])
    n_predicted = int(predicted.sum())

    def share_over_predicted(wrong: np.ndarray) -> float:
        return float(wrong.sum() / n_predicted) if n_predicted else float('nan')

    def share_over_all(wrong: np.ndarray) -> float:
        return float((wrong.sum() + count - n_predicted) / count)

    bad = {t: error > t for t in BAD_THRESHOLDS_PX}
    d1_wrong = (error > D1_ABSOLUTE_PX) & (error > D1_RELATIVE * np.abs(gt[predicted]))
    return DisparityMetrics(
        epe=float(error.mean()) if n_predicted else float('nan'),
        bad1=share_over_predicted(bad[1.0]), bad2=share_over_predicted(bad[2.0]),
        bad3=share_over_predicted(bad[3.0]), d1=share_over_predicted(d1_wrong),
        bad1_all=share_over_all(bad[1.0]), bad2_all=share_over_all(bad[2.0]),
        bad3_all=share_over_all(bad[3.0]), d1_all=share_over_all(d1_wrong),
        density=n_predicted / count, evaluated_pixels=count)


def mean_metrics(per_scene: Iterable[Mapping[str, float]]) -> dict[str, float]:
    """Scene-averaged metrics (each scene weighs the same, as Middlebury averages)."""
    rows = list(per_scene)
    if not rows:
        raise ValueError('no scenes to average')
    return {key: float(np.nanmean([row[key] for row in rows])) for key in rows[0]}
