"""YOLOv8's detection loss: task-aligned assignment, BCE classification, IoU box loss, DFL.

Targets are one (K, 6) tensor for the batch: image index, class, x_min, y_min, x_max,
y_max in input pixels. The box loss is the configuration's: Shape-IoU when S is on,
otherwise CIoU (YOLOv8's), or any of box_losses.IOU_LOSSES by name.
"""
from __future__ import annotations

import torch
from torch.nn import functional as F

from weed_detector.assigner import TaskAlignedAssigner
from weed_detector.box_losses import box_loss
from weed_detector.models.yolo import Detector, make_anchors

GAINS = {'box': 7.5, 'cls': 0.5, 'dfl': 1.5}  # YOLOv8's defaults


class DetectionLoss:
    def __init__(self, model: Detector, *, box: str | None = None, topk: int = 10, gains=GAINS) -> None:
        self.config = model.config
        self.strides = model.strides
        self.dfl = model.head.dfl
        self.box_loss_name = box or ('shape_iou' if model.config.shape_iou else 'ciou')
        self.box_loss = box_loss(self.box_loss_name)
        self.assigner = TaskAlignedAssigner(topk=topk)
        self.gains = gains

    def __call__(self, maps: list[torch.Tensor], targets: torch.Tensor) -> tuple[torch.Tensor, dict[str, float]]:
        reg_max, classes = self.config.reg_max, self.config.num_classes
        batch = maps[0].shape[0]
        anchors, strides = make_anchors(maps, self.strides)          # (1, 2, A), (1, 1, A) in stride units
        flat = torch.cat([m.flatten(2) for m in maps], 2)
        box_logits, class_logits = flat.split((4 * reg_max, classes), 1)
        box_logits = box_logits.transpose(1, 2)                       # (B, A, 4 * reg_max)
        class_logits = class_logits.transpose(1, 2)                   # (B, A, C)
        points = (anchors * strides)[0].T                             # (A, 2) pixels
        stride_column = strides[0, 0][:, None]                        # (A, 1)
        distances = self.dfl(box_logits.transpose(1, 2)).transpose(1, 2)  # (B, A, 4) stride units
        pred_boxes = torch.cat([anchors[0].T - distances[..., :2], anchors[0].T + distances[..., 2:]], -1)
        pred_boxes = pred_boxes * stride_column

        gt_labels, gt_boxes, gt_valid = self._pad(targets, batch, flat.device)
        assigned = self.assigner(class_logits.detach().sigmoid(), pred_boxes.detach(), points, gt_labels, gt_boxes,
                                 gt_valid)
        score_sum = assigned.scores.sum().clamp(min=1.0)
        loss_cls = F.binary_cross_entropy_with_logits(class_logits, assigned.scores, reduction='sum') / score_sum
        loss_box = flat.new_zeros(())
        loss_dfl = flat.new_zeros(())
        fg = assigned.foreground
        if fg.any():
            weight = assigned.scores.sum(-1)[fg]
            loss_box = (self.box_loss(pred_boxes[fg], assigned.boxes[fg]) * weight).sum() / score_sum
            target_ltrb = torch.cat([points[None] - assigned.boxes[..., :2], assigned.boxes[..., 2:] - points[None]],
                                    -1)
            target_ltrb = (target_ltrb / stride_column).clamp(0, reg_max - 1 - 0.01)[fg]
            loss_dfl = (distribution_focal_loss(box_logits[fg].view(-1, reg_max), target_ltrb.reshape(-1))
                        .view(-1, 4).mean(-1) * weight).sum() / score_sum
        total = (self.gains['box'] * loss_box + self.gains['cls'] * loss_cls + self.gains['dfl'] * loss_dfl) * batch
        parts = {'box': loss_box.detach().item(), 'cls': loss_cls.detach().item(), 'dfl': loss_dfl.detach().item()}
        return total, parts

    @staticmethod
    def _pad(targets: torch.Tensor, batch: int, device) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """(K, 6) rows to per-image padded (B, M) labels, (B, M, 4) boxes, (B, M) validity."""
        counts = (torch.bincount(targets[:, 0].long(), minlength=batch) if len(targets)
                  else torch.zeros(batch, dtype=torch.long))
        most = int(counts.max()) if len(targets) else 0
        labels = torch.zeros(batch, most, dtype=torch.long, device=device)
        boxes = torch.zeros(batch, most, 4, device=device)
        valid = torch.zeros(batch, most, dtype=torch.bool, device=device)
        for image in range(batch):
            rows = targets[targets[:, 0].long() == image]
            labels[image, :len(rows)] = rows[:, 1].long()
            boxes[image, :len(rows)] = rows[:, 2:6]
            valid[image, :len(rows)] = True
        return labels, boxes, valid


def distribution_focal_loss(logits: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
    """DFL (Li et al., GFL): cross-entropy to the two bins around a continuous target, weighted by nearness."""
    left = target.long()
    right = left + 1
    weight_left = right.float() - target
    return (F.cross_entropy(logits, left, reduction='none') * weight_left
            + F.cross_entropy(logits, right, reduction='none') * (1 - weight_left))


__all__ = ['DetectionLoss', 'distribution_focal_loss']
