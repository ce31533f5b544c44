"""The MCS-YOLOv8 weights the package ships.

What they say about themselves, and that they find the weeds of the bundled simulated bag.
"""
from __future__ import annotations

from pathlib import Path

import pytest
from rclpy.serialization import deserialize_message
from sensor_msgs.msg import Image
import torch

from weed_bag import BagReader
from weed_common.images import to_rgb
from weed_detector import checkpoint
from weed_detector.box_losses import iou
from weed_detector.inference import detect
from weed_msgs.msg import WeedTargetArray
from weed_sim.ground_truth import CROP_TARGET_CLASS_ID
from weed_sim.plants import CLASS_NAMES

BAG = Path(__file__).resolve().parents[3] / 'bags' / 'sim_static_300mm'


@pytest.fixture(scope='module')
def shipped():
    return checkpoint.load(checkpoint.shipped_weights())


def test_the_file_is_small_and_says_what_it_was_trained_on(shipped):
    model, metadata = shipped
    assert checkpoint.shipped_weights().stat().st_size < 25 * 2 ** 20
    assert model.config.variant == 'mcs-yolov8' and model.config.class_names == CLASS_NAMES
    assert 'weed_sim' in metadata['data_source'] and metadata['val_images'] > 100
    assert metadata['val']['map50'] > 0.5  # held-out simulated scenes; the figures are in MODEL_CARD.md


def test_it_finds_the_weeds_of_the_bundled_bag(shipped):
    model, _ = shipped
    reader = BagReader(BAG)
    images = [to_rgb(deserialize_message(m.data, Image)) for m in reader.messages(['/stereo/left/image_rect'])]
    truths = [deserialize_message(m.data, WeedTargetArray) for m in reader.messages(['/ground_truth/targets'])]
    found = total = detected = true_detections = 0
    for image, truth in zip(images, truths):
        detections = detect(model, image, model.config.image_size, confidence=0.25)
        weeds = [t for t in truth.targets if t.class_id != CROP_TARGET_CLASS_ID]
        boxes = torch.tensor([[t.x_min, t.y_min, t.x_max, t.y_max] for t in weeds])
        total += len(weeds)
        detected += len(detections)
        if len(detections) and len(weeds):
            overlaps = iou(boxes[:, None, :], detections[None, :, :4]) >= 0.5
            found += int(overlaps.any(1).sum())
            true_detections += int(overlaps.any(0).sum())
    # Measured: 18 of 18 weeds found (3 frames of one scene, IoU 0.5, confidence 0.25); 19 of the 22 detections
    # lie on a weed.
    assert total == 18 and found / total >= 0.8, f'{found} of {total} weeds found'
    assert true_detections / max(detected, 1) >= 0.8, f'{true_detections} of {detected} detections are weeds'
