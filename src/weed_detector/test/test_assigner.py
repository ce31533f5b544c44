"""The task-aligned assigner on a hand-made case."""
from __future__ import annotations

import torch

from weed_detector.assigner import TaskAlignedAssigner


def grid(n: int, stride: float) -> torch.Tensor:
    ys, xs = torch.meshgrid(torch.arange(n) + 0.5, torch.arange(n) + 0.5, indexing='ij')
    return torch.stack([xs.flatten(), ys.flatten()], 1) * stride


def test_hand_made_case():
    points = grid(4, 10.0)              # anchor centres at 5, 15, 25, 35 (16 anchors)
    gt_boxes = torch.tensor([[[0.0, 0.0, 20.0, 20.0], [20.0, 20.0, 40.0, 40.0], [0, 0, 0, 0]]])
    gt_labels = torch.tensor([[1, 2, 0]])
    gt_valid = torch.tensor([[True, True, False]])  # the third row is padding
    # Every anchor predicts the box of the ground truth it sits in, slightly off; anchor 0
    # predicts box 0 exactly and is the most confident.
    pred_boxes = torch.zeros(1, 16, 4)
    for a, (x, y) in enumerate(points):
        pred_boxes[0, a] = gt_boxes[0, 0] + 1.0 if x < 20 and y < 20 else gt_boxes[0, 1] + 1.0
    pred_boxes[0, 0] = gt_boxes[0, 0]
    scores = torch.full((1, 16, 3), 0.1)
    scores[0, 0, 1] = 0.9
    result = TaskAlignedAssigner(topk=2)(scores, pred_boxes, points, gt_labels, gt_boxes, gt_valid)
    # Box 0 contains anchors 0, 1, 4, 5; top 2 by score^0.5 * iou^6: anchor 0 first, then a tie.
    foreground = result.foreground[0].nonzero().flatten().tolist()
    assert len(foreground) == 4 and 0 in foreground
    assert all(a in (0, 1, 4, 5) or a in (10, 11, 14, 15) for a in foreground)
    assert result.labels[0, 0] == 1 and torch.equal(result.boxes[0, 0], gt_boxes[0, 0])
    box1 = [a for a in foreground if a in (10, 11, 14, 15)]
    assert len(box1) == 2 and all(result.labels[0, a] == 2 for a in box1)
    # Soft targets: only the assigned class, and box 0's best anchor gets its IoU (1.0).
    assert result.scores[0, 0].tolist() == [0.0, 1.0, 0.0]
    assert result.scores[0][~result.foreground[0]].abs().sum() == 0
    assert torch.all(result.scores[0, box1, 2] > 0)


def test_an_anchor_in_two_boxes_goes_to_the_one_it_overlaps_most():
    points = torch.tensor([[10.0, 10.0]])
    gt_boxes = torch.tensor([[[0.0, 0.0, 20.0, 20.0], [5.0, 5.0, 40.0, 40.0]]])
    pred = torch.tensor([[[1.0, 1.0, 19.0, 19.0]]])  # close to the first box
    scores = torch.full((1, 1, 2), 0.5)
    result = TaskAlignedAssigner(topk=1)(scores, pred, points, torch.tensor([[0, 1]]), gt_boxes,
                                         torch.tensor([[True, True]]))
    assert result.foreground[0, 0] and result.gt_index[0, 0] == 0 and result.labels[0, 0] == 0


def test_no_ground_truth_means_all_background():
    result = TaskAlignedAssigner()(torch.rand(2, 5, 3), torch.rand(2, 5, 4), torch.rand(5, 2),
                                   torch.zeros(2, 0, dtype=torch.long), torch.zeros(2, 0, 4),
                                   torch.zeros(2, 0, dtype=torch.bool))
    assert not result.foreground.any() and result.scores.sum() == 0
