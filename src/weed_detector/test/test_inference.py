"""Letterbox, NMS and checkpoints."""
from __future__ import annotations

import numpy as np
import pytest
import torch

from weed_detector import checkpoint
from weed_detector.inference import letterbox, non_max_suppression
from weed_detector.models import ablation_config, Detector


def test_letterbox_maps_boxes_back_to_the_image():
    image = np.zeros((400, 1280, 3), np.uint8)   # wide: scaled by 0.5, padded top and bottom
    image[100:200, 300:500] = 255
    tensor, box = letterbox(image, 640)
    assert tensor.shape == (1, 3, 640, 640) and box.scale == 0.5 and box.pad_x == 0 and box.pad_y == 220
    # The white patch sits at the mapped place in the network input...
    patch = tensor[0, 0] > 0.9
    rows, cols = patch.nonzero(as_tuple=True)
    assert (cols.min().item(), rows.min().item()) == (150, 270)
    # ...and a box there maps back to the original pixels.
    back = box.to_image(torch.tensor([[150.0, 270.0, 250.0, 320.0]]))
    assert back.tolist() == [[300.0, 100.0, 500.0, 200.0]]


def test_nms_is_class_aware_and_ordered():
    # Three boxes: two overlapping of class 0, one overlapping of class 1; scores per class.
    boxes = torch.tensor([[0, 0, 10, 10], [1, 1, 11, 11], [0, 0, 10, 10], [50, 50, 60, 60]], dtype=torch.float)
    scores = torch.tensor([[0.9, 0.0], [0.8, 0.0], [0.0, 0.7], [0.1, 0.05]])
    decoded = torch.cat([boxes, scores], 1).T
    kept = non_max_suppression(decoded, confidence=0.25, iou_threshold=0.5)
    assert kept[:, 4].tolist() == pytest.approx([0.9, 0.7])
    assert kept[:, 5].tolist() == [0.0, 1.0]       # the class-1 box survives its overlap with class 0
    assert non_max_suppression(decoded, confidence=0.95).shape == (0, 9)


def test_checkpoint_round_trip(tmp_path):
    torch.manual_seed(0)
    model = Detector(ablation_config('MCS', class_names=('crop', 'weed'), image_size=320)).eval()
    checkpoint.save(model, tmp_path / 'model.pt', trained_on='nothing (test)')
    loaded, metadata = checkpoint.load(tmp_path / 'model.pt')
    assert loaded.config == model.config and metadata == {'trained_on': 'nothing (test)'}
    images = torch.rand(1, 3, 320, 320)
    with torch.no_grad():
        reference = model.half().float()(images)   # the same fp16-rounded weights
        assert torch.allclose(loaded(images), reference, atol=1e-4)
    assert (tmp_path / 'model.pt').stat().st_size < 5e6
    (tmp_path / 'other.pt').write_bytes(b'not a checkpoint')
    with pytest.raises(Exception):
        checkpoint.load(tmp_path / 'other.pt')
