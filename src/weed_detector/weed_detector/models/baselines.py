"""The detectors a user would otherwise pick (Table 5), built untrained from torchvision.

They sit behind our detectors' contract, so that one trainer, one evaluator and the detector node run
them all.

Input/output contract (as `yolo.Detector`'s input; outputs already decoded and NMS-ed)
- input: (N, 3, S, S) float RGB in [0, 1], letterboxed to the configured size S; each network
  normalises with its own ImageNet mean and std inside;
- training mode, `forward(images, targets)` with targets (K, 6) rows image index, class,
  x_min, y_min, x_max, y_max in input pixels: a dict of named loss tensors;
- eval mode, `forward(images)`: per image a (K, 6) tensor of rows x_min, y_min, x_max, y_max
  (input pixels), score, class (our class index), at most `MAX_DETECTIONS`, best first.

torchvision is imported by the builders only: the detector node running one of our YOLO models does not
load it. No weights are downloaded: every builder passes `weights=None, weights_backbone=None`, so
backbones train from random initialisation with plain (not frozen) BatchNorm, all layers.
Class 0 of torchvision's softmax detectors (SSD, Faster R-CNN) is their background, so our
class k is their class k + 1; RetinaNet's sigmoid classifier has no background class.
"""
from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Callable

import torch
from torch import nn

from weed_detector.models.yolo import WEED_CLASSES

# What COCO-protocol evaluation needs (as YOLO's val: confidence 0.001, 300 detections);
# the node and `predict` filter by their own confidence on top.
SCORE_FLOOR = 0.001
MAX_DETECTIONS = 300
# torchvision's Faster R-CNN samples 512 proposals per image for its box head; 128 keeps the
# same head and losses at a third of the CPU time a training step takes (6.9 -> 2.4 s at
# 256x256, batch 8, one thread), with ~5 objects an image still far more than the positives.
FASTER_RCNN_BOX_SAMPLES = 128
# Anchors of the RetinaNet on MobileNetV3-FPN's three maps (strides 16, 32, 64 of the input):
# every size on every map, as torchvision's Faster R-CNN on the same backbone does, since the
# smallest of RetinaNet's usual per-level sizes (4x the stride) would miss weeds of 20-40 px.
RETINANET_ANCHOR_SIZES = (16, 32, 64, 128, 256)
ASPECT_RATIOS = (0.5, 1.0, 2.0)


@dataclass(frozen=True)
class BaselineConfig:
    """Everything needed to rebuild a baseline; stored in its checkpoints."""

    builder: str                                 # a key of BUILDERS
    class_names: tuple[str, ...] = WEED_CLASSES
    image_size: int = 640

    @property
    def num_classes(self) -> int:
        return len(self.class_names)

    @property
    def variant(self) -> str:
        return self.builder

    def to_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def from_dict(cls, data: dict) -> BaselineConfig:
        return cls(**{**data, 'class_names': tuple(data['class_names'])})


def ssdlite_mobilenet_v3(num_classes: int, image_size: int) -> nn.Module:
    """SSDlite320-MobileNetV3-Large (torchvision's) at `image_size`.

    Its builder fixes 320; the default boxes are relative to the input, so only the resizing changes.
    """
    from torchvision.models.detection import ssdlite320_mobilenet_v3_large
    from torchvision.models.detection.transform import GeneralizedRCNNTransform

    network = ssdlite320_mobilenet_v3_large(weights=None, weights_backbone=None, num_classes=num_classes + 1,
                                            score_thresh=SCORE_FLOOR, detections_per_img=MAX_DETECTIONS)
    transform = network.transform
    network.transform = GeneralizedRCNNTransform(image_size, image_size, transform.image_mean, transform.image_std,
                                                 size_divisible=1, fixed_size=(image_size, image_size))
    return network


def faster_rcnn_mobilenet_v3_fpn(num_classes: int, image_size: int) -> nn.Module:
    """Faster R-CNN (torchvision's) with a MobileNetV3-Large FPN backbone, not resizing an S x S input."""
    from torchvision.models.detection import fasterrcnn_mobilenet_v3_large_fpn

    return fasterrcnn_mobilenet_v3_large_fpn(weights=None, weights_backbone=None, num_classes=num_classes + 1,
                                             min_size=image_size, max_size=image_size,
                                             box_score_thresh=SCORE_FLOOR, box_detections_per_img=MAX_DETECTIONS,
                                             box_batch_size_per_image=FASTER_RCNN_BOX_SAMPLES)


def retinanet_mobilenet_v3_fpn(num_classes: int, image_size: int) -> nn.Module:
    """A RetinaNet (torchvision's heads and focal loss) on the MobileNetV3-Large FPN backbone above.

    That is the Faster R-CNN's backbone: torchvision's only RetinaNet builder uses ResNet-50 (32 M
    parameters, 5.9 s a training step here), out of reach of the budget our models train with.
    """
    from torchvision.models.detection import RetinaNet
    from torchvision.models.detection.anchor_utils import AnchorGenerator
    from torchvision.models.detection.backbone_utils import mobilenet_backbone

    backbone = mobilenet_backbone(backbone_name='mobilenet_v3_large', weights=None, fpn=True, trainable_layers=6)
    levels = 3  # two backbone stages and FPN's max-pooled extra level
    anchors = AnchorGenerator((RETINANET_ANCHOR_SIZES,) * levels, (ASPECT_RATIOS,) * levels)
    return RetinaNet(backbone, num_classes, min_size=image_size, max_size=image_size, anchor_generator=anchors,
                     score_thresh=SCORE_FLOOR, detections_per_img=MAX_DETECTIONS)


@dataclass(frozen=True)
class Builder:
    build: Callable[[int, int], nn.Module]  # (our number of classes, input size) -> untrained network
    label: str                              # the row's name in Table 5
    label_offset: int                       # its class index of our class 0 (1 past a background class)


BUILDERS: dict[str, Builder] = {
    'ssdlite-mobilenet-v3': Builder(ssdlite_mobilenet_v3, 'SSDlite320-MobileNetV3', 1),
    'faster-rcnn-mobilenet-v3-fpn': Builder(faster_rcnn_mobilenet_v3_fpn, 'Faster R-CNN MobileNetV3-FPN', 1),
    'retinanet-mobilenet-v3-fpn': Builder(retinanet_mobilenet_v3_fpn, 'RetinaNet MobileNetV3-FPN', 0),
}


def _torchvision_targets(targets: torch.Tensor, batch: int, label_offset: int) -> list[dict[str, torch.Tensor]]:
    """Our (K, 9) target rows to torchvision's per-image boxes and labels.

    Boxes an augmentation squeezed to no width or height are left out: torchvision refuses them.
    """
    result = []
    for index in range(batch):
        rows = targets[targets[:, 0] == index]
        boxes = rows[:, 2:6]
        proper = (boxes[:, 2] > boxes[:, 0] + 1e-3) & (boxes[:, 3] > boxes[:, 1] + 1e-3)
        result.append({'boxes': boxes[proper], 'labels': rows[proper, 1].long() + label_offset})
    return result


class BaselineDetector(nn.Module):
    """A torchvision detector under the contract in the module docstring."""

    def __init__(self, config: BaselineConfig) -> None:
        super().__init__()
        if config.builder not in BUILDERS:
            raise ValueError(f"unknown baseline '{config.builder}' (known: {', '.join(BUILDERS)})")
        self.config = config
        self.label_offset = BUILDERS[config.builder].label_offset
        self.network = BUILDERS[config.builder].build(config.num_classes, config.image_size)

    def forward(self, images: torch.Tensor, targets: torch.Tensor | None = None
                ) -> dict[str, torch.Tensor] | list[torch.Tensor]:
        if self.training:
            if targets is None:
                raise ValueError('a baseline in training mode needs targets: it returns its losses')
            return self.network(list(images), _torchvision_targets(targets, len(images), self.label_offset))
        return [torch.cat([found['boxes'], found['scores'][:, None],
                           (found['labels'] - self.label_offset).float()[:, None]], 1)
                for found in self.network(list(images))]


def baseline(builder: str, class_names: tuple[str, ...] = WEED_CLASSES, image_size: int = 640) -> BaselineDetector:
    return BaselineDetector(BaselineConfig(builder, tuple(class_names), image_size))
