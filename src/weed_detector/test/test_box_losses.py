"""IoU losses on hand-checked box pairs."""
from __future__ import annotations

import math

import pytest
import torch

from weed_detector.box_losses import box_loss, ciou_loss, diou_loss, giou_loss, iou, IOU_LOSSES, shape_iou_loss


def boxes(*rows):
    return torch.tensor(rows, dtype=torch.float64)


@pytest.mark.parametrize('name', IOU_LOSSES)
def test_identical_boxes_cost_nothing(name):
    b = boxes([10, 20, 50, 45], [0, 0, 1, 3])
    assert torch.allclose(box_loss(name)(b, b), torch.zeros(2, dtype=torch.float64), atol=1e-6)


def test_disjoint_boxes():
    pred, target = boxes([0, 0, 2, 2]), boxes([4, 0, 6, 2])
    assert iou(pred, target).item() == pytest.approx(0.0, abs=1e-9)
    # GIoU: hull 6x2 = 12, union 8 -> 1 - (0 - 4/12)
    assert giou_loss(pred, target).item() == pytest.approx(1 + 4 / 12)
    # DIoU: centres 4 apart, hull diagonal^2 = 36 + 4 -> 1 + 16/40
    assert diou_loss(pred, target).item() == pytest.approx(1 + 16 / 40)
    # CIoU: same aspect ratio, so v = 0 and it equals DIoU
    assert ciou_loss(pred, target).item() == pytest.approx(1 + 16 / 40)


def test_shape_iou_worked_example_offset_along_the_long_side():
    # Ground truth 4 wide, 2 high; the prediction is the same box moved 1 to the right.
    target, pred = boxes([0, 0, 4, 2]), boxes([1, 0, 5, 2])
    # IoU = 6 / 10; enclosing box 5 x 2, c^2 = 29; widths and heights equal: Omega = 0.
    # scale 0: ww = hh = 1, d = 1 / 29.
    assert shape_iou_loss(pred, target).item() == pytest.approx(1 - 0.6 + 1 / 29)
    # scale 1: hh = 2 * 2 / (4 + 2) = 2/3 weights the horizontal offset: d = (2/3) / 29.
    assert shape_iou_loss(pred, target, scale=1.0).item() == pytest.approx(1 - 0.6 + (2 / 3) / 29)


def test_shape_iou_worked_example_wrong_width():
    target, pred = boxes([0, 0, 4, 2]), boxes([0, 0, 2, 2])
    # IoU = 4 / 8; c^2 = 16 + 4; centre offset 1 -> d = 1/20;
    # omega_w = |2 - 4| / 4 = 0.5 -> (1 - e^-0.5)^4, omega_h = 0; beta = 0.5.
    expected = 1 - 0.5 + 1 / 20 + 0.5 * (1 - math.exp(-0.5)) ** 4
    assert shape_iou_loss(pred, target).item() == pytest.approx(expected)
    assert expected == pytest.approx(0.5619845, abs=1e-6)


def test_shape_iou_cares_about_the_targets_shape():
    # For a wide target (scale 1), the same offset costs more vertically than horizontally.
    target = boxes([0, 0, 8, 2])
    right, down = boxes([0.5, 0, 8.5, 2]), boxes([0, 0.5, 8, 2.5])
    horizontal = shape_iou_loss(right, target, scale=1.0) - (1 - iou(right, target))
    vertical = shape_iou_loss(down, target, scale=1.0) - (1 - iou(down, target))
    # Same enclosing diagonal up to the offset direction; weights hh = 0.4 (x), ww = 1.6 (y).
    assert vertical.item() > horizontal.item()


def test_losses_are_differentiable():
    pred = boxes([1.0, 1.0, 3.0, 4.0]).requires_grad_()
    for name in IOU_LOSSES:
        pred.grad = None
        box_loss(name)(pred, boxes([0.0, 0.0, 4.0, 4.0])).sum().backward()
        assert torch.isfinite(pred.grad).all() and pred.grad.abs().sum() > 0
    with pytest.raises(ValueError, match='unknown box loss'):
        box_loss('eiou')
