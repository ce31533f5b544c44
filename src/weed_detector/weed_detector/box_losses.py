"""IoU-family box regression losses: GIoU, DIoU, CIoU and Shape-IoU (Table 4).

Boxes are (..., 4) tensors of x_min, y_min, x_max, y_max; every function returns the
per-box loss (1 - IoU plus its penalty terms), so identical boxes cost 0.

Shape-IoU (Zhang and Zhang, arXiv:2312.17663; the paper's eq. 1 with alpha = 1.0, beta = 0.5):

    L = 1 - IoU + alpha * d_shape + beta * Omega_shape
    ww = 2 w_gt^s / (w_gt^s + h_gt^s),   hh = 2 h_gt^s / (w_gt^s + h_gt^s)       (s: `scale`)
    d_shape = (hh * (x_c - x_c_gt)^2 + ww * (y_c - y_c_gt)^2) / c^2               (c: enclosing diagonal)
    Omega_shape = sum over t in (w, h) of (1 - exp(-omega_t))^4,
    omega_w = hh |w - w_gt| / max(w, w_gt),   omega_h = ww |h - h_gt| / max(h, h_gt)

The weights come from the ground-truth box's shape: for a wide target, a vertical centre
offset and a height error cost more than the same horizontal ones. `scale` is the
authors' scale factor (0 makes ww = hh = 1, as their reference code defaults).
"""
from __future__ import annotations

import math

import torch

EPS = 1e-7
IOU_LOSSES = ('giou', 'diou', 'ciou', 'shape_iou')


def _parts(pred: torch.Tensor, target: torch.Tensor):
    px1, py1, px2, py2 = pred.unbind(-1)
    tx1, ty1, tx2, ty2 = target.unbind(-1)
    pw, ph = (px2 - px1).clamp(min=EPS), (py2 - py1).clamp(min=EPS)
    tw, th = (tx2 - tx1).clamp(min=EPS), (ty2 - ty1).clamp(min=EPS)
    inter = ((torch.minimum(px2, tx2) - torch.maximum(px1, tx1)).clamp(min=0)
             * (torch.minimum(py2, ty2) - torch.maximum(py1, ty1)).clamp(min=0))
    union = pw * ph + tw * th - inter + EPS
    cw = torch.maximum(px2, tx2) - torch.minimum(px1, tx1)
    ch = torch.maximum(py2, ty2) - torch.minimum(py1, ty1)
    dx = (px1 + px2 - tx1 - tx2) / 2
    dy = (py1 + py2 - ty1 - ty2) / 2
    return inter / union, pw, ph, tw, th, cw, ch, dx, dy, union


def iou(pred: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
    return _parts(pred, target)[0]


def giou_loss(pred: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
    overlap, *_, cw, ch, _, _, union = _parts(pred, target)
    hull = cw * ch + EPS
    return 1 - (overlap - (hull - union) / hull)


def diou_loss(pred: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
    overlap, _, _, _, _, cw, ch, dx, dy, _ = _parts(pred, target)
    return 1 - overlap + (dx ** 2 + dy ** 2) / (cw ** 2 + ch ** 2 + EPS)


def ciou_loss(pred: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
    overlap, pw, ph, tw, th, cw, ch, dx, dy, _ = _parts(pred, target)
    v = (4 / math.pi ** 2) * (torch.atan(tw / th) - torch.atan(pw / ph)) ** 2
    with torch.no_grad():
        alpha = v / (v - overlap + (1 + EPS))
    return 1 - overlap + (dx ** 2 + dy ** 2) / (cw ** 2 + ch ** 2 + EPS) + alpha * v


def shape_iou_loss(pred: torch.Tensor, target: torch.Tensor, *, scale: float = 0.0, alpha: float = 1.0,
                   beta: float = 0.5) -> torch.Tensor:
    overlap, pw, ph, tw, th, cw, ch, dx, dy, _ = _parts(pred, target)
    tws, ths = tw ** scale, th ** scale
    ww, hh = 2 * tws / (tws + ths), 2 * ths / (tws + ths)
    distance = (hh * dx ** 2 + ww * dy ** 2) / (cw ** 2 + ch ** 2 + EPS)
    omega_w = hh * (pw - tw).abs() / torch.maximum(pw, tw)
    omega_h = ww * (ph - th).abs() / torch.maximum(ph, th)
    shape = (1 - torch.exp(-omega_w)) ** 4 + (1 - torch.exp(-omega_h)) ** 4
    return 1 - overlap + alpha * distance + beta * shape


def box_loss(name: str):
    """The loss function for a name of IOU_LOSSES."""
    losses = {'giou': giou_loss, 'diou': diou_loss, 'ciou': ciou_loss, 'shape_iou': shape_iou_loss}
    if name not in losses:
        raise ValueError(f"unknown box loss '{name}' (choose from {', '.join(IOU_LOSSES)})")
    return losses[name]
