"""COCO metrics on hand-made predictions."""
from __future__ import annotations

import numpy as np
import pytest
import torch

from weed_detector.evaluate import coco_metrics, confusion_matrix

NAMES = ('crop', 'weed')
TARGETS = [torch.tensor([[0, 10.0, 10, 50, 50], [1, 60, 60, 90, 100]]), torch.tensor([[1, 5.0, 5, 40, 30]])]
SIZES = [(128, 128), (128, 128)]


def test_perfect_predictions_score_one():
    predictions = [torch.tensor([[10.0, 10, 50, 50, 0.9, 0], [60, 60, 90, 100, 0.8, 1]]),
                   torch.tensor([[5.0, 5, 40, 30, 0.7, 1]])]
    metrics = coco_metrics(predictions, TARGETS, NAMES, SIZES)
    assert metrics['map50'] == pytest.approx(1.0) and metrics['map50_95'] == pytest.approx(1.0)
    assert metrics['precision'] == 1.0 and metrics['recall'] == 1.0
    assert metrics['per_class']['weed']['ap50'] == pytest.approx(1.0)
    assert metrics['pr_curves']['weed'] == [1.0] * 101  # precision 1 at every recall


def test_confusion_matrix_counts_swaps_misses_and_false_alarms():
    predictions = [torch.tensor([[10.0, 10, 50, 50, 0.9, 1],      # the crop, called a weed
                                 [60, 60, 90, 100, 0.8, 1],       # the weed, right
                                 [100, 0, 120, 20, 0.6, 0],       # nothing there: a false crop
                                 [60, 60, 90, 100, 0.1, 0]]),     # below the confidence: ignored
                   torch.zeros(0, 6)]                             # the second image's weed missed
    matrix = confusion_matrix(predictions, TARGETS, 2, confidence=0.25)
    # rows predicted (crop, weed, background), columns true
    assert matrix.tolist() == [[0, 0, 1],
                               [1, 1, 0],
                               [0, 1, 0]]
    assert matrix.sum() == 4 and np.trace(matrix) == 1


def test_a_missed_object_and_a_false_alarm():
    predictions = [torch.tensor([[10.0, 10, 50, 50, 0.9, 0], [100, 0, 120, 20, 0.6, 1]]),  # second is wrong
                   torch.tensor([[5.0, 5, 40, 30, 0.7, 1]])]
    metrics = coco_metrics(predictions, TARGETS, NAMES, SIZES)
    assert metrics['precision'] == pytest.approx(2 / 3) and metrics['recall'] == pytest.approx(2 / 3)
    assert metrics['per_class']['crop']['ap50'] == pytest.approx(1.0)
    assert metrics['per_class']['weed']['ap50'] < 1.0 and metrics['map50'] < 1.0


def test_nothing_predicted_scores_zero():
    metrics = coco_metrics([torch.zeros(0, 6), torch.zeros(0, 6)], TARGETS, NAMES, SIZES)
    assert metrics['map50'] == 0.0 and metrics['recall'] == 0.0 and metrics['instances'] == 3
