"""The detection loss: sane values, the right box loss per variant, and it trains."""
from __future__ import annotations

import math

import torch

from weed_detector.loss import DetectionLoss, distribution_focal_loss
from weed_detector.models import ablation_config, Detector

TARGETS = torch.tensor([[0, 1, 20.0, 30.0, 70.0, 90.0], [0, 4, 80.0, 10.0, 120.0, 40.0], [1, 0, 5.0, 5.0, 60.0, 60.0]])


def test_variant_picks_its_box_loss():
    assert DetectionLoss(Detector(ablation_config('S'))).box_loss_name == 'shape_iou'
    assert DetectionLoss(Detector(ablation_config(''))).box_loss_name == 'ciou'
    assert DetectionLoss(Detector(ablation_config('')), box='giou').box_loss_name == 'giou'


def test_dfl_is_smallest_at_the_target():
    target = torch.tensor([3.3])
    near = torch.full((1, 16), -10.0)
    near[0, 3], near[0, 4] = 0.7 * 10, 0.3 * 10
    far = torch.full((1, 16), -10.0)
    far[0, 12] = 10.0
    assert distribution_focal_loss(near, target) < distribution_focal_loss(far, target)
    # Exactly on a bin: the cross-entropy of a one-hot-ish prediction is near zero.
    sharp = torch.full((1, 16), -20.0)
    sharp[0, 5] = 20.0
    assert distribution_focal_loss(sharp, torch.tensor([5.0])).item() < 1e-6


def test_a_few_steps_lower_the_loss_on_a_fixed_batch():
    torch.manual_seed(0)
    model = Detector(ablation_config('MCS'))
    criterion = DetectionLoss(model)
    images = torch.rand(2, 3, 128, 128)
    optimiser = torch.optim.SGD(model.parameters(), lr=0.01, momentum=0.9)
    model.train()
    losses = []
    for _ in range(12):
        loss, parts = criterion(model(images), TARGETS)
        assert math.isfinite(loss.item()) and all(math.isfinite(v) for v in parts.values())
        optimiser.zero_grad()
        loss.backward()
        optimiser.step()
        losses.append(loss.item())
    assert losses[-1] < 0.8 * losses[0]


def test_images_without_targets_only_learn_background():
    model = Detector(ablation_config(''))
    loss, parts = DetectionLoss(model)(model.train()(torch.rand(1, 3, 64, 64)), torch.zeros(0, 6))
    assert parts['box'] == 0 and parts['dfl'] == 0 and parts['cls'] > 0
    loss.backward()
