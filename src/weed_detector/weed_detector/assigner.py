"""YOLOv8's task-aligned assigner (TOOD, Feng et al. 2021, as YOLOv8 uses it).

For every ground-truth box, the anchors whose centres lie inside it are ranked by the
alignment metric t = s^alpha * u^beta (s: the predicted score of the box's class, u: the
CIoU of the predicted box with it, clamped at 0); the top k become its positives. An
anchor claimed by several boxes goes to the one it overlaps most. Positive anchors'
class targets are the alignment metric normalised per box so that its best anchor gets
that anchor's IoU.
"""
from __future__ import annotations

from dataclasses import dataclass

import torch

from weed_detector.box_losses import ciou_loss

EPS = 1e-9


@dataclass
class Assignment:
    labels: torch.Tensor   # (B, A) long: class of the assigned box (0 where background)
    boxes: torch.Tensor    # (B, A, 4) assigned box, xyxy pixels
    scores: torch.Tensor   # (B, A, C) soft class targets (0 for background)
    foreground: torch.Tensor  # (B, A) bool
    gt_index: torch.Tensor    # (B, A) long: which ground-truth box


class TaskAlignedAssigner:
    def __init__(self, topk: int = 10, alpha: float = 0.5, beta: float = 6.0) -> None:
        self.topk, self.alpha, self.beta = topk, alpha, beta

    @torch.no_grad()
    def __call__(self, pred_scores: torch.Tensor, pred_boxes: torch.Tensor, anchor_points: torch.Tensor,
                 gt_labels: torch.Tensor, gt_boxes: torch.Tensor, gt_valid: torch.Tensor) -> Assignment:
        """The task-aligned assignment of ground-truth boxes to anchors.

        pred_scores (B, A, C) probabilities; pred_boxes (B, A, 4) and anchor_points (A, 2) in pixels;
        gt_labels (B, M) long, gt_boxes (B, M, 4), gt_valid (B, M) bool (padding rows False).
        """
        batch, anchors, classes = pred_scores.shape
        if gt_boxes.shape[1] == 0:
            return Assignment(torch.zeros(batch, anchors, dtype=torch.long, device=pred_scores.device),
                              torch.zeros_like(pred_boxes), torch.zeros_like(pred_scores),
                              torch.zeros(batch, anchors, dtype=torch.bool, device=pred_scores.device),
                              torch.zeros(batch, anchors, dtype=torch.long, device=pred_scores.device))
        inside = self._centres_inside(anchor_points, gt_boxes) & gt_valid[..., None]        # (B, M, A)
        overlaps = (1 - ciou_loss(gt_boxes[:, :, None, :], pred_boxes[:, None, :, :])).clamp(min=0) * inside
        class_scores = pred_scores.gather(2, gt_labels[:, None, :].expand(-1, anchors, -1)).transpose(1, 2)
        metric = class_scores.pow(self.alpha) * overlaps.pow(self.beta) * inside                # (B, M, A)
        k = min(self.topk, anchors)
        top = metric.topk(k, dim=-1).indices
        chosen = torch.zeros_like(metric, dtype=torch.bool).scatter_(-1, top, True)
        positive = chosen & inside & (metric > 0)
        # An anchor claimed by several boxes belongs to the one it overlaps most.
        claims = positive.sum(1)
        if (claims > 1).any():
            best = overlaps.argmax(1)                                                           # (B, A)
            sole = torch.zeros_like(positive).scatter_(1, best[:, None, :], True)
            positive = torch.where((claims > 1)[:, None, :], sole & positive.any(1, keepdim=True), positive)
        foreground = positive.any(1)
        gt_index = positive.float().argmax(1)
        labels = gt_labels.gather(1, gt_index)
        boxes = gt_boxes.gather(1, gt_index[..., None].expand(-1, -1, 4))
        metric = metric * positive
        best_metric = metric.amax(-1, keepdim=True)
        best_overlap = (overlaps * positive).amax(-1, keepdim=True)
        normalised = (metric * best_overlap / (best_metric + EPS)).amax(1)                      # (B, A)
        scores = torch.nn.functional.one_hot(labels, classes).float() * (normalised * foreground)[..., None]
        return Assignment(labels * foreground, boxes, scores, foreground, gt_index)

    @staticmethod
    def _centres_inside(points: torch.Tensor, boxes: torch.Tensor) -> torch.Tensor:
        left_top = points[None, None] - boxes[:, :, None, :2]
        right_bottom = boxes[:, :, None, 2:] - points[None, None]
        return torch.cat([left_top, right_bottom], -1).amin(-1) > EPS
