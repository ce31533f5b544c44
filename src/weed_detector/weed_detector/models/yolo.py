"""YOLOv8n and MCS-YOLOv8 as configurations of one detector builder.

Input/output contract
- input: (N, 3, H, W) float RGB in [0, 1], H and W multiples of 32 (letterboxed);
- training mode: a list of three raw maps, strides 8/16/32, each
  (N, 4 * reg_max + num_classes + 3 * keypoints, H/s, W/s): DFL box logits, class logits,
  then per keypoint its raw x, y offsets and visibility logit;
- eval mode: (N, 4 + num_classes + 3 * keypoints, A) with A = sum over levels of (H/s)(W/s)
  anchors: boxes as x_min, y_min, x_max, y_max in input pixels, class probabilities (sigmoid),
  then per keypoint x, y in input pixels and its confidence (sigmoid).

`keypoints` is 0 (boxes only) or 1: the plant's base, the growing point a laser aims at
(YOLOv8-pose's head and decoding: x = (2 t_x + c_x - 0.5) * stride from the anchor centre c_x).

Variants (Table 3): M swaps the C2f backbone for MobileNetV3 bnecks (with a neck and
head slimmed to fit the paper's budget, see MOBILENET_NECK); C adds CBAM after each of
the four neck concatenations; S changes only the training loss (Shape-IoU), so it is a
field of the configuration but not of the network.
"""
from __future__ import annotations

from dataclasses import asdict, dataclass

import torch
from torch import nn

from weed_detector.models.blocks import C2f, CBAM, ConvBNAct, DepthwiseSeparable, Detect, InvertedResidual, SPPF

# The paper's six weed classes (Table 7 order).
WEED_CLASSES = ('barnyard_grass', 'crabgrass', 'canada_thistle', 'shepherds_purse', 'carolina_geranium',
                'roundleaf_toothcup')

# YOLOv8 n scale (depth 0.33, width 0.25): backbone stage widths and C2f repeats.
YOLOV8N_WIDTHS = (16, 32, 64, 128, 256)
YOLOV8N_REPEATS = (1, 2, 2, 1)
YOLOV8N_NECK = (64, 128, 256)

# MobileNetV3-Small bnecks (kernel, expanded, out, SE, activation, stride), after a CBH stem
# and a DCBH block; taps after the 3rd (stride 8), 8th (16) and last (32) bneck. The last
# two blocks expand 3x (288) rather than MobileNetV3-Small's 6x (576): at 576 their SE and
# pointwise convs alone held 0.75 M parameters, half the paper's budget for the whole model.
MOBILENET_BNECKS = (
    (3, 16, 16, True, 'relu', 2),
    (3, 72, 24, False, 'relu', 2),
    (3, 88, 24, False, 'relu', 1),
    (5, 96, 40, True, 'hswish', 2),
    (5, 240, 40, True, 'hswish', 1),
    (5, 240, 40, True, 'hswish', 1),
    (5, 120, 48, True, 'hswish', 1),
    (5, 144, 48, True, 'hswish', 1),
    (5, 288, 96, True, 'hswish', 2),
    (5, 288, 96, True, 'hswish', 1),
    (5, 288, 96, True, 'hswish', 1),
)
MOBILENET_TAPS = (2, 7, 10)
# Neck widths with the MobileNetV3 backbone: YOLOv8n's neck and head alone hold 1.74 M
# parameters, more than the paper's whole 1.6 M model, so M runs the same PAN topology
# at 3/4 of YOLOv8n's widths (chosen by counting; see README).
MOBILENET_NECK = (48, 96, 192)


@dataclass(frozen=True)
class DetectorConfig:
    """Everything needed to rebuild a detector; stored in every checkpoint."""

    variant: str = 'yolov8n'
    class_names: tuple[str, ...] = WEED_CLASSES
    image_size: int = 640
    mobilenet: bool = False
    cbam: bool = False
    shape_iou: bool = False
    reg_max: int = 16
    cbam_reduction: int = 16
    keypoints: int = 0      # 1: the base keypoint head

    @property
    def num_classes(self) -> int:
        return len(self.class_names)

    @property
    def outputs(self) -> int:
        """Rows per anchor of the eval-mode output: box, classes, keypoints."""
        return 4 + self.num_classes + 3 * self.keypoints

    def to_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def from_dict(cls, data: dict) -> DetectorConfig:
        return cls(**{**data, 'class_names': tuple(data['class_names'])})


class YOLOv8Backbone(nn.Module):
    """C2f/SPPF backbone, outputs at strides 8, 16, 32."""

    def __init__(self, widths=YOLOV8N_WIDTHS, repeats=YOLOV8N_REPEATS) -> None:
        super().__init__()
        w = widths
        self.stem = nn.Sequential(ConvBNAct(3, w[0], 3, 2), ConvBNAct(w[0], w[1], 3, 2),
                                  C2f(w[1], w[1], repeats[0], True))
        self.stage3 = nn.Sequential(ConvBNAct(w[1], w[2], 3, 2), C2f(w[2], w[2], repeats[1], True))
        self.stage4 = nn.Sequential(ConvBNAct(w[2], w[3], 3, 2), C2f(w[3], w[3], repeats[2], True))
        self.stage5 = nn.Sequential(ConvBNAct(w[3], w[4], 3, 2), C2f(w[4], w[4], repeats[3], True), SPPF(w[4], w[4]))
        self.channels = (w[2], w[3], w[4])

    def forward(self, x: torch.Tensor) -> list[torch.Tensor]:
        p3 = self.stage3(self.stem(x))
        p4 = self.stage4(p3)
        return [p3, p4, self.stage5(p4)]


class MobileNetV3Backbone(nn.Module):
    """CBH stem, DCBH, MobileNetV3-Small bnecks, SPPF on the stride-32 output."""

    def __init__(self, bnecks=MOBILENET_BNECKS, taps=MOBILENET_TAPS, out_channels: int = 192) -> None:
        super().__init__()
        self.stem = nn.Sequential(ConvBNAct(3, 16, 3, 2, act='hswish'), DepthwiseSeparable(16, 16))
        blocks, channels = [], 16
        for kernel, expanded, out, se, act, stride in bnecks:
            blocks.append(InvertedResidual(channels, out, kernel, stride, expanded, se, act))
            channels = out
        self.blocks = nn.ModuleList(blocks)
        self.taps = taps
        self.sppf = SPPF(channels, out_channels)
        self.channels = (bnecks[taps[0]][2], bnecks[taps[1]][2], out_channels)

    def forward(self, x: torch.Tensor) -> list[torch.Tensor]:
        x = self.stem(x)
        outputs = []
        for index, block in enumerate(self.blocks):
            x = block(x)
            if index in self.taps:
                outputs.append(x)
        outputs[-1] = self.sppf(outputs[-1])
        return outputs


class PANNeck(nn.Module):
    """YOLOv8's PAN-FPN.

    Top-down (two upsamplings), bottom-up (two stride-2 convs), a C2f after each of the four
    concatenations, and optionally CBAM right after each concat.
    """

    def __init__(self, in_channels: tuple[int, int, int], widths: tuple[int, int, int], cbam: bool,
                 reduction: int = 16) -> None:
        super().__init__()
        c3, c4, c5 = in_channels
        n3, n4, n5 = widths
        concat = (c5 + c4, n4 + c3, n3 + n4, n4 + c5)
        self.attention = nn.ModuleList(CBAM(c, reduction) if cbam else nn.Identity() for c in concat)
        self.up = nn.Upsample(scale_factor=2, mode='nearest')
        self.top4 = C2f(concat[0], n4)
        self.top3 = C2f(concat[1], n3)
        self.down3 = ConvBNAct(n3, n3, 3, 2)
        self.bottom4 = C2f(concat[2], n4)
        self.down4 = ConvBNAct(n4, n4, 3, 2)
        self.bottom5 = C2f(concat[3], n5)
        self.channels = widths

    def forward(self, features: list[torch.Tensor]) -> list[torch.Tensor]:
        p3, p4, p5 = features
        t4 = self.top4(self.attention[0](torch.cat([self.up(p5), p4], 1)))
        o3 = self.top3(self.attention[1](torch.cat([self.up(t4), p3], 1)))
        o4 = self.bottom4(self.attention[2](torch.cat([self.down3(o3), t4], 1)))
        o5 = self.bottom5(self.attention[3](torch.cat([self.down4(o4), p5], 1)))
        return [o3, o4, o5]


class Detector(nn.Module):
    """Backbone, PAN neck, decoupled DFL head; see the module docstring for the contract."""

    def __init__(self, config: DetectorConfig) -> None:
        super().__init__()
        self.config = config
        if config.mobilenet:
            self.backbone = MobileNetV3Backbone(out_channels=MOBILENET_NECK[2])
            neck_widths = MOBILENET_NECK
        else:
            self.backbone = YOLOv8Backbone()
            neck_widths = YOLOV8N_NECK
        self.neck = PANNeck(self.backbone.channels, neck_widths, config.cbam, config.cbam_reduction)
        self.head = Detect(config.num_classes, neck_widths, config.reg_max, keypoints=config.keypoints)
        self.strides = self.head.strides

    def forward(self, images: torch.Tensor) -> list[torch.Tensor] | torch.Tensor:
        maps = self.head(self.neck(self.backbone(images)))
        return maps if self.training else self.decode(maps)

    def decode(self, maps: list[torch.Tensor]) -> torch.Tensor:
        """Raw maps to (N, outputs, A): xyxy boxes in input pixels, class probabilities, keypoints."""
        anchors, strides = make_anchors(maps, self.strides)
        flat = torch.cat([m.flatten(2) for m in maps], 2)
        box_logits, class_logits, keypoint_raw = flat.split(
            (4 * self.config.reg_max, self.config.num_classes, 3 * self.config.keypoints), 1)
        distances = self.head.dfl(box_logits)  # left, top, right, bottom in stride units
        boxes = torch.cat([anchors - distances[:, :2], anchors + distances[:, 2:]], 1) * strides
        if not self.config.keypoints:
            return torch.cat([boxes, class_logits.sigmoid()], 1)
        return torch.cat([boxes, class_logits.sigmoid(), decode_keypoints(keypoint_raw, anchors, strides)], 1)


def decode_keypoints(raw: torch.Tensor, anchors: torch.Tensor, strides: torch.Tensor) -> torch.Tensor:
    """(N, 3K, A) raw keypoint outputs to x, y in input pixels and a confidence, per keypoint (YOLOv8-pose)."""
    batch, channels, count = raw.shape
    raw = raw.view(batch, channels // 3, 3, count)
    x = (raw[:, :, 0] * 2.0 + (anchors[:, 0:1] - 0.5)) * strides
    y = (raw[:, :, 1] * 2.0 + (anchors[:, 1:2] - 0.5)) * strides
    return torch.stack([x, y, raw[:, :, 2].sigmoid()], 2).view(batch, channels, count)


def make_anchors(maps: list[torch.Tensor], strides: tuple[int, ...], offset: float = 0.5):
    """Anchor centres (1, 2, A) in stride units per level, and each anchor's stride (1, 1, A)."""
    points, stride_rows = [], []
    for feature, stride in zip(maps, strides):
        _, _, h, w = feature.shape
        ys = torch.arange(h, device=feature.device, dtype=feature.dtype) + offset
        xs = torch.arange(w, device=feature.device, dtype=feature.dtype) + offset
        grid_y, grid_x = torch.meshgrid(ys, xs, indexing='ij')
        points.append(torch.stack([grid_x, grid_y], 0).view(2, -1))
        stride_rows.append(torch.full((1, h * w), float(stride), device=feature.device, dtype=feature.dtype))
    return torch.cat(points, 1).unsqueeze(0), torch.cat(stride_rows, 1).unsqueeze(0)


ABLATION_FLAGS = {'M': 'mobilenet', 'C': 'cbam', 'S': 'shape_iou'}


def ablation_config(modules: str, class_names=WEED_CLASSES, image_size: int = 640,
                    keypoints: int = 0) -> DetectorConfig:
    """Table 3's rows: '' is YOLOv8n, 'M', 'C', 'S', 'MC', 'MS', 'MCS' (= MCS-YOLOv8); `keypoints` 1 adds the base."""
    unknown = set(modules.upper()) - set(ABLATION_FLAGS)
    if unknown:
        raise ValueError(f"unknown ablation module(s) {''.join(sorted(unknown))}: choose from M, C, S")
    flags = {flag: key in modules.upper() for key, flag in ABLATION_FLAGS.items()}
    chosen = ''.join(f'+{k}' for k in 'MCS' if k in modules.upper())
    name = 'mcs-yolov8' if all(flags.values()) else f'yolov8n{chosen}'
    if keypoints not in (0, 1):
        raise ValueError(f'keypoints must be 0 or 1 (the base), got {keypoints}')
    return DetectorConfig(variant=name, class_names=tuple(class_names), image_size=image_size, keypoints=keypoints,
                          **flags)


def yolov8n(class_names=WEED_CLASSES, image_size: int = 640, keypoints: int = 0) -> Detector:
    return Detector(ablation_config('', class_names, image_size, keypoints))


def mcs_yolov8(class_names=WEED_CLASSES, image_size: int = 640, keypoints: int = 0) -> Detector:
    return Detector(ablation_config('MCS', class_names, image_size, keypoints))
