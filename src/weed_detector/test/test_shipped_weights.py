"""The MCS-YOLOv8 weights the package ships.

What they say about themselves, and that they find the weeds of the bundled simulated bag.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from rclpy.serialization import deserialize_message
from sensor_msgs.msg import CameraInfo, Image
import torch

from weed_bag import BagReader
from weed_common.images import to_rgb
from weed_detector import checkpoint
from weed_detector.box_losses import iou
from weed_detector.inference import detect
from weed_msgs.msg import WeedTargetArray
from weed_sim.export import DATASET_CLASSES

BAG = Path(__file__).resolve().parents[3] / 'bags' / 'sim_static_300mm'


@pytest.fixture(scope='module')
def shipped():
    return checkpoint.load(checkpoint.shipped_weights())


def test_the_file_is_small_and_says_what_it_was_trained_on(shipped):
    model, metadata = shipped
    assert checkpoint.shipped_weights().stat().st_size < 25 * 2 ** 20
    assert model.config.variant == 'mcs-yolov8' and model.config.class_names == DATASET_CLASSES
    assert model.config.keypoints == 1 and metadata['scene_seeds'][0] >= 10_000   # weed_sim.scene_seeds
    assert 'weed_sim' in metadata['data_source'] and metadata['val_images'] > 100
    assert metadata['val']['keypoints']['median_px'] < 6   # base keypoint on held-out scenes, 320 px input
    assert metadata['val']['map50'] > 0.5  # held-out simulated scenes; the figures are in MODEL_CARD.md


def test_it_finds_the_plants_of_the_bundled_bag_and_their_bases(shipped):
    model, _ = shipped
    reader = BagReader(BAG)
    images = [to_rgb(deserialize_message(m.data, Image)) for m in reader.messages(['/stereo/left/image_rect'])]
    truths = [deserialize_message(m.data, WeedTargetArray) for m in reader.messages(['/ground_truth/targets'])]
    info = deserialize_message(next(iter(reader.messages(['/stereo/left/camera_info']))).data, CameraInfo)
    fx, cx, fy, cy = info.k[0], info.k[2], info.k[4], info.k[5]
    found = total = detected = true_detections = 0
    base_errors, centre_errors = [], []
    for image, truth in zip(images, truths):
        detections = detect(model, image, model.config.image_size, confidence=0.25)
        plants = [*truth.targets, *truth.crops]
        boxes = torch.tensor([[t.x_min, t.y_min, t.x_max, t.y_max] for t in plants])
        total += len(truth.targets)
        detected += len(detections)
        if len(detections) and len(plants):
            overlaps = iou(boxes[:, None, :], detections[None, :, :4]) >= 0.5
            found += int(overlaps[:len(truth.targets)].any(1).sum())
            true_detections += int(overlaps.any(0).sum())
            for k, plant in enumerate(truth.targets):
                if overlaps[k].any():
                    best = detections[int(torch.nonzero(overlaps[k])[0])]
                    p = plant.position_camera
                    u, v = fx * p.x / p.z + cx + 0.5, fy * p.y / p.z + cy + 0.5   # edge coordinates
                    base_errors.append(float(torch.hypot(best[6] - u, best[7] - v)))
                    centre_errors.append(float(torch.hypot((best[0] + best[2]) / 2 - u, (best[1] + best[3]) / 2 - v)))
    assert total == 18 and found / total >= 0.8, f'{found} of {total} weeds found'
    assert true_detections / max(detected, 1) >= 0.8, f'{true_detections} of {detected} detections are plants'
    # 320x200 images at 0.3 m: fx 190 px, a pixel is 1.6 mm on the ground.
    median_base, median_centre = np.median(base_errors), np.median(centre_errors)
    assert median_base < 6.0, f'median base error {median_base} px (box centres: {median_centre} px)'


def test_weights_are_chosen_by_short_name():
    assert checkpoint.resolve('') == checkpoint.resolve('sim') == checkpoint.shipped_weights()
    assert checkpoint.resolve('sesame').name == checkpoint.SHIPPED_WEIGHTS['sesame']
    assert checkpoint.resolve('runs/x/best.pt') == Path('runs/x/best.pt')   # a path stays a path
    with pytest.raises(ValueError, match='neither a checkpoint file nor a shipped weights name'):
        checkpoint.resolve('sesam')


@pytest.fixture(scope='module')
def sesame():
    return checkpoint.load('sesame')


def test_the_real_photo_weights_say_what_they_were_trained_on(sesame):
    model, metadata = sesame
    assert checkpoint.shipped_weights('sesame').stat().st_size < 25 * 2 ** 20
    assert model.config.variant == 'mcs-yolov8' and model.config.class_names == ('crop', 'weed')
    assert model.config.keypoints == 0   # the photos label boxes only
    assert 'weeds-sesame-crop' in metadata['data_source'] and 'held out' in metadata['data_source']
    assert metadata['train_images'] == 800 and metadata['val_images'] == 100   # choices made on part of train


def test_the_real_photo_weights_find_crops_and_weeds_in_the_valid_photos(sesame, shared_data):
    """The valid split's first 80 photos (none trained on, none used for a choice); the card has all 260."""
    from weed_detector.data import YoloDataset
    from weed_detector.evaluate import coco_metrics, predict_dataset

    model, _ = sesame
    size = model.config.image_size
    photos = YoloDataset(shared_data / 'weeds-sesame-crop' / 'data.yaml', 'val', size)
    photos.images, photos.labels = photos.images[:80], photos.labels[:80]
    with torch.inference_mode():
        predictions, targets = predict_dataset(model, photos, batch=8)
    metrics = coco_metrics(predictions, targets, model.config.class_names, [(size, size)] * len(photos))
    assert metrics['map50'] >= 0.75, metrics['per_class']
    assert min(c['ap50'] for c in metrics['per_class'].values()) >= 0.7, metrics['per_class']


def test_the_shipped_base_refiner_says_what_it_was_trained_on():
    model, metadata = checkpoint.load('sim-base', kind='base refiner')
    assert checkpoint.shipped_weights('sim-base').stat().st_size < 5 * 2 ** 20
    assert 'weed_sim' in metadata['source'] and metadata['scene_seeds'][0] >= 10_000   # weed_sim.scene_seeds
    assert metadata['val_plants'] > 500 and metadata['val_median_px'] < 6   # held-out scenes, 1280x800 pixels
    assert checkpoint.refiner_for('sim', 'auto') == 'sim-base' and checkpoint.refiner_for('sesame', 'auto') == ''


def test_the_base_refiner_puts_the_bundled_bags_bases_closer_than_the_detector(shipped):
    """At 320x200 (a quarter of the full resolution it was trained at), 0.3 m: a pixel is 1.6 mm on the ground."""
    from weed_detector.base_refiner import BaseRefiner

    model, _ = shipped
    refiner = BaseRefiner(checkpoint.load('sim-base', kind='base refiner')[0],
                          skip_classes=(DATASET_CLASSES.index('crop'),))
    reader = BagReader(BAG)
    images = [to_rgb(deserialize_message(m.data, Image)) for m in reader.messages(['/stereo/left/image_rect'])]
    truths = [deserialize_message(m.data, WeedTargetArray) for m in reader.messages(['/ground_truth/targets'])]
    info = deserialize_message(next(iter(reader.messages(['/stereo/left/camera_info']))).data, CameraInfo)
    fx, cx, fy, cy = info.k[0], info.k[2], info.k[4], info.k[5]
    detector_errors, refined_errors = [], []
    for image, truth in zip(images, truths):
        detections = detect(model, image, model.config.image_size, confidence=0.25, rect=True)
        refined = refiner.refine(image, detections)
        for plant in truth.targets:
            overlaps = iou(torch.tensor([[plant.x_min, plant.y_min, plant.x_max, plant.y_max]]), detections[:, :4])
            best = int(overlaps.argmax())
            if overlaps[best] < 0.5:
                continue
            p = plant.position_camera
            u, v = fx * p.x / p.z + cx + 0.5, fy * p.y / p.z + cy + 0.5   # edge coordinates
            detector_errors.append(float(torch.hypot(detections[best, 6] - u, detections[best, 7] - v)))
            refined_errors.append(float(torch.hypot(refined[best, 6] - u, refined[best, 7] - v)))
    assert len(refined_errors) >= 14
    assert np.median(refined_errors) < min(4.0, 0.85 * np.median(detector_errors)), (refined_errors, detector_errors)
