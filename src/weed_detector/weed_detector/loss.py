"""YOLOv8's detection loss: task-aligned assignment, BCE classification, IoU box loss, DFL; YOLOv8-pose's keypoint loss.

Targets are one (K, 9) tensor for the batch: image index, class, x_min, y_min, x_max,
y_max, then the base keypoint's x, y (input pixels) and visibility (2 seen, 1 covered, 0
not in the image, -1 not labelled). The box loss is the configuration's: Shape-IoU when S
is on, otherwise CIoU (YOLOv8's), or any of box_losses.IOU_LOSSES by name.

With a keypoint head, each positive anchor also learns its box's keypoint: an OKS-shaped
location loss 1 - exp(-d^2 / (2 (2 s)^2 area)) where the keypoint is labelled in the image
(v >= 1), and the keypoint confidence (BCE) towards 1 there and 0 where it is not in the image
(v = 0); unlabelled keypoints (v = -1: a boxes-only data set) add no keypoint loss.
"""
from __future__ import annotations

import torch
from torch.nn import functional as F

from weed_detector.assigner import TaskAlignedAssigner
from weed_detector.box_losses import box_loss
from weed_detector.models.yolo import decode_keypoints, Detector, make_anchors

GAINS = {'box': 7.5, 'cls': 0.5, 'dfl': 1.5, 'kpt': 12.0, 'kobj': 1.0}  # YOLOv8(-pose)'s defaults
# s of the keypoint loss: YOLOv8-pose's for a data set without COCO's sigmas (1 / keypoints). A loose
# s keeps the loss from saturating while a small plant's keypoint is still pixels off (with s at an
# evaluation tolerance it is flat there); near the point it is the squared error over the box area.
LOSS_SIGMA = 1.0
# OKS sigma of the base keypoint for val's keypoint AP, a fraction of the box's size (the square
# root of its area): COCO's wrists (0.062) to hips (0.107), a point a few pixels wide on a small plant.
KEYPOINT_SIGMA = 0.1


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
        reg_max, classes, keypoints = self.config.reg_max, self.config.num_classes, self.config.keypoints
        batch = maps[0].shape[0]
        anchors, strides = make_anchors(maps, self.strides)          # (1, 2, A), (1, 1, A) in stride units
        flat = torch.cat([m.flatten(2) for m in maps], 2)
        box_logits, class_logits, keypoint_raw = flat.split((4 * reg_max, classes, 3 * keypoints), 1)
        box_logits = box_logits.transpose(1, 2)                       # (B, A, 4 * reg_max)
        class_logits = class_logits.transpose(1, 2)                   # (B, A, C)
        points = (anchors * strides)[0].T                             # (A, 2) pixels
        stride_column = strides[0, 0][:, None]                        # (A, 1)
        distances = self.dfl(box_logits.transpose(1, 2)).transpose(1, 2)  # (B, A, 4) stride units
        pred_boxes = torch.cat([anchors[0].T - distances[..., :2], anchors[0].T + distances[..., 2:]], -1)
        pred_boxes = pred_boxes * stride_column

        gt_labels, gt_boxes, gt_keypoints, gt_valid = self._pad(targets, batch, flat.device)
        assigned = self.assigner(class_logits.detach().sigmoid(), pred_boxes.detach(), points, gt_labels, gt_boxes,
                                 gt_valid)
        score_sum = assigned.scores.sum().clamp(min=1.0)
        loss_cls = F.binary_cross_entropy_with_logits(class_logits, assigned.scores, reduction='sum') / score_sum
        loss_box = flat.new_zeros(())
        loss_dfl = flat.new_zeros(())
        fg = assigned.foreground
        loss_kpt = flat.new_zeros(())
        loss_kobj = flat.new_zeros(())
        if keypoints and fg.any():
            decoded = decode_keypoints(keypoint_raw, anchors, strides).transpose(1, 2)    # (B, A, 3)
            truth = gt_keypoints.gather(1, assigned.gt_index[..., None].expand(-1, -1, 3))[fg]
            predicted = decoded[fg]
            labelled = truth[:, 2] >= 0
            present = truth[:, 2] >= 1
            if present.any():
                box = assigned.boxes[fg][present]
                area = ((box[:, 2] - box[:, 0]) * (box[:, 3] - box[:, 1])).clamp(min=1.0)
                squared = ((predicted[present, :2] - truth[present, :2]) ** 2).sum(-1)
                loss_kpt = (1 - torch.exp(-squared / (2 * (2 * LOSS_SIGMA) ** 2 * area))).mean()
            if labelled.any():
                logits = keypoint_raw.view(batch, keypoints, 3, -1)[:, 0, 2][fg][labelled]
                loss_kobj = F.binary_cross_entropy_with_logits(logits, present[labelled].float())
        if fg.any():
            weight = assigned.scores.sum(-1)[fg]
            loss_box = (self.box_loss(pred_boxes[fg], assigned.boxes[fg]) * weight).sum() / score_sum
            target_ltrb = torch.cat([points[None] - assigned.boxes[..., :2], assigned.boxes[..., 2:] - points[None]],
                                    -1)
            target_ltrb = (target_ltrb / stride_column).clamp(0, reg_max - 1 - 0.01)[fg]
            loss_dfl = (distribution_focal_loss(box_logits[fg].view(-1, reg_max), target_ltrb.reshape(-1))
                        .view(-1, 4).mean(-1) * weight).sum() / score_sum
        total = (self.gains['box'] * loss_box + self.gains['cls'] * loss_cls + self.gains['dfl'] * loss_dfl
                 + self.gains['kpt'] * loss_kpt + self.gains['kobj'] * loss_kobj) * batch
        parts = {'box': loss_box.detach().item(), 'cls': loss_cls.detach().item(), 'dfl': loss_dfl.detach().item()}
        if keypoints:
            parts.update(kpt=loss_kpt.detach().item(), kobj=loss_kobj.detach().item())
        return total, parts

    @staticmethod
    def _pad(targets: torch.Tensor, batch: int,
             device) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
        """(K, 9) rows to per-image padded (B, M) labels, (B, M, 4) boxes, (B, M, 3) keypoints, (B, M) validity."""
        if targets.shape[1] == 6:   # boxes only: every keypoint unlabelled
            targets = torch.cat([targets, targets.new_tensor([0.0, 0.0, -1.0]).expand(len(targets), 3)], 1)
        counts = (torch.bincount(targets[:, 0].long(), minlength=batch) if len(targets)
                  else torch.zeros(batch, dtype=torch.long))
        most = int(counts.max()) if len(targets) else 0
        labels = torch.zeros(batch, most, dtype=torch.long, device=device)
        boxes = torch.zeros(batch, most, 4, device=device)
        keypoints = torch.full((batch, most, 3), -1.0, device=device)
        valid = torch.zeros(batch, most, dtype=torch.bool, device=device)
        for image in range(batch):
            rows = targets[targets[:, 0].long() == image]
            labels[image, :len(rows)] = rows[:, 1].long()
            boxes[image, :len(rows)] = rows[:, 2:6]
            keypoints[image, :len(rows)] = rows[:, 6:9]
            valid[image, :len(rows)] = True
        return labels, boxes, keypoints, valid


def distribution_focal_loss(logits: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
    """DFL (Li et al., GFL): cross-entropy to the two bins around a continuous target, weighted by nearness."""
    left = target.long()
    right = left + 1
    weight_left = right.float() - target
    return (F.cross_entropy(logits, left, reduction='none') * weight_left
            + F.cross_entropy(logits, right, reduction='none') * (1 - weight_left))


__all__ = ['DetectionLoss', 'distribution_focal_loss', 'KEYPOINT_SIGMA']
