"""Letterbox, NMS and checkpoints."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from rclpy.serialization import deserialize_message
from sensor_msgs.msg import Image
import torch

from weed_bag import BagReader
from weed_common.images import to_rgb
from weed_detector import checkpoint
from weed_detector.box_losses import iou
from weed_detector.inference import detect, letterbox, non_max_suppression
from weed_detector.models import ablation_config, Detector

BAG = Path(__file__).resolve().parents[3] / 'bags' / 'sim_static_300mm'


@pytest.fixture(scope='module')
def shipped_model():
    return checkpoint.load(checkpoint.shipped_weights())[0]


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


def test_a_class_floor_makes_a_doubtful_crop_a_crop_beside_the_weed_it_was_taken_for():
    # Anchor 0: a weed (class 0) at 0.8 that is also crop-like (class 1) at 0.15; anchor 1: a weed with a
    # crop score of 0.05; anchor 2: a crop at 0.2 only, under the threshold of every class.
    boxes = torch.tensor([[0, 0, 10, 10], [40, 40, 50, 50], [80, 80, 90, 90]], dtype=torch.float)
    scores = torch.tensor([[0.8, 0.15], [0.9, 0.05], [0.0, 0.2]])
    decoded = torch.cat([boxes, scores], 1).T
    plain = non_max_suppression(decoded, confidence=0.25)
    assert plain[:, 5].tolist() == [0.0, 0.0]
    floored = non_max_suppression(decoded, confidence=0.25, class_floors={1: 0.1})
    assert [(round(s, 2), int(c)) for s, c in floored[:, 4:6].tolist()] == [(0.9, 0), (0.8, 0), (0.2, 1), (0.15, 1)]
    assert floored[3, :4].tolist() == [0, 0, 10, 10]      # the weed's box, as a crop too
    # A floor at or above the threshold changes nothing.
    assert torch.equal(non_max_suppression(decoded, confidence=0.25, class_floors={1: 0.25}), plain)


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


def reference_nms(decoded: torch.Tensor, confidence: float, iou_threshold: float, max_detections: int) -> list[int]:
    """Anchor indices kept by the plain definition: highest score first, a box suppresses its class's overlaps."""
    scores, classes = decoded[4:].max(0)
    order = [int(i) for i in scores.argsort(descending=True) if scores[i] > confidence]
    kept = []
    for i in order:
        if all(classes[j] != classes[i] or iou(decoded[:4, j], decoded[:4, i]) <= iou_threshold for j in kept):
            kept.append(i)
    return kept[:max_detections]


def test_nms_keeps_what_greedy_suppression_keeps():
    generator = torch.Generator().manual_seed(3)
    corners = torch.rand(2, 400, generator=generator) * 200
    sizes = 10 + torch.rand(2, 400, generator=generator) * 40
    decoded = torch.cat([corners, corners + sizes, torch.rand(3, 400, generator=generator)])
    for max_detections in (300, 5):
        expected = reference_nms(decoded, 0.3, 0.45, max_detections)
        kept = non_max_suppression(decoded, 0.3, 0.45, max_detections)
        assert kept[:, :4].tolist() == decoded[:4, expected].T.tolist()
        assert kept[:, 5].tolist() == decoded[4:, expected].argmax(0).float().tolist()


def test_rect_letterbox_pads_the_short_side_to_the_stride():
    tensor, fit = letterbox(np.zeros((800, 1280, 3), np.uint8), 640, rect=True)
    assert tensor.shape == (1, 3, 416, 640) and fit.scale == 0.5 and (fit.pad_x, fit.pad_y) == (0, 8)
    image = np.zeros((800, 1280, 3), np.uint8)
    image[100:200, 300:500] = 255
    tensor, fit = letterbox(image, 640, rect=True)
    rows, cols = (tensor[0, 0] > 0.9).nonzero(as_tuple=True)
    assert (cols.min().item(), rows.min().item()) == (150, 58)
    assert fit.to_image(torch.tensor([[150.0, 58.0, 250.0, 108.0]])).tolist() == [[300.0, 100.0, 500.0, 200.0]]
    tensor, _ = letterbox(np.zeros((512, 512, 3), np.uint8), 640, rect=True)
    assert tensor.shape == (1, 3, 640, 640)


def test_rect_and_square_letterboxes_find_the_same_boxes(shipped_model):
    size = shipped_model.config.image_size
    differences = []
    for message in BagReader(BAG).messages(['/stereo/left/image_rect']):
        rgb = to_rgb(deserialize_message(message.data, Image))   # 16:10, as the camera
        assert rgb.shape[1] == size   # so that an input pixel is an image pixel
        square = detect(shipped_model, rgb, size, confidence=0.5)
        rect = detect(shipped_model, rgb, size, confidence=0.25, rect=True)
        for box in square:   # each confident square-path box, in the rect path too: same class, same place
            same = rect[rect[:, 5] == box[5]]
            overlaps = iou(box[None, :4], same[:, :4])
            assert len(same) and overlaps.max() > 0.7, (box, same)
            differences += (same[overlaps.argmax(), :4] - box[:4]).abs().tolist()
    # The padding the network sees differs, so a weak edge may move a little; boxes mapped back wrongly
    # would be off by the padding (48 px) on every side.
    assert len(differences) >= 40 and np.median(differences) < 1.0 and np.percentile(differences, 90) < 2.0
