"""The base refiner: crop geometry both ways, which detections it changes, and that BaseNet learns a base."""
from __future__ import annotations

import json

import cv2
import numpy as np
import pytest
import torch
import yaml

from weed_detector import checkpoint
from weed_detector.base_refiner import BaseRefiner, crop, crop_window
from weed_detector.base_training import (BaseTrainOptions, detector_base_errors, PlantPatches, samples,
                                         train_base_net, validation_errors)
from weed_detector.models import BaseNet, BaseNetConfig


class BrightestPixel(BaseNet):
    """Answers with the centre of the crop's brightest pixel: the crop geometry, without learning."""

    def forward(self, crops: torch.Tensor):
        size = crops.shape[-1]
        flat = crops.sum(1).flatten(1).argmax(1)
        base = torch.stack([(flat % size).float() + 0.5, (flat // size).float() + 0.5], 1) / size
        return base, torch.zeros(len(crops), size // 4, size // 4), torch.full((len(crops),), 3.0)


def dot_image(points, shape=(200, 300)) -> np.ndarray:
    image = np.zeros((*shape, 3), np.uint8)
    for x, y in points:
        image[int(y), int(x)] = 255
    return image


def test_a_crop_window_is_a_context_square_around_the_box():
    x0, y0, side = crop_window((100, 50, 140, 70), context=1.5)
    assert side == 60 and (x0 + side / 2, y0 + side / 2) == (120, 60)


@pytest.mark.parametrize('turns', [1, 2, 4])
def test_the_refiner_maps_the_crop_back_to_image_pixels_inside_and_at_the_border(turns):
    # Turned crops too: each turned crop's answer is turned back before the bases are averaged.
    points = [(121.0, 64.0), (3.0, 197.0)]   # the second box reaches over the image's corner
    image = dot_image(points)
    rows = torch.tensor([[100, 40, 140, 80, 0.9, 0, 0, 0, 0], [0, 180, 20, 200, 0.8, 1, 0, 0, 0]], dtype=torch.float32)
    refined = BaseRefiner(BrightestPixel(BaseNetConfig(input_size=64)), turns=turns).refine(image, rows)
    for row, (x, y) in zip(refined.tolist(), points):
        # edge coordinates: pixel (x, y) spans x..x+1; a crop pixel here is under one image pixel
        assert abs(row[6] - (x + 0.5)) <= 0.6 and abs(row[7] - (y + 0.5)) <= 0.6
        assert row[8] == pytest.approx(torch.sigmoid(torch.tensor(3.0)).item())
    assert torch.equal(refined[:, :6], rows[:, :6])


def test_skipped_classes_keep_the_detectors_keypoint():
    rows = torch.tensor([[10, 10, 30, 30, 0.9, 6, 20, 21, 0.7], [40, 40, 60, 60, 0.9, 2, 50, 50, 0.1]])
    refined = BaseRefiner(BrightestPixel(BaseNetConfig(input_size=32)), skip_classes=(6,)).refine(
        dot_image([(45, 55)]), rows)
    assert refined[0].tolist() == rows[0].tolist()
    assert refined[1, 6:8].tolist() == pytest.approx([45.5, 55.5], abs=0.7)
    assert BaseRefiner(BaseNet(BaseNetConfig(input_size=32))).refine(dot_image([]), rows[:0]).shape == (0, 9)


def test_turns_other_than_one_two_or_four_are_refused():
    with pytest.raises(ValueError, match='turns must be one of'):
        BaseRefiner(BaseNet(BaseNetConfig(input_size=32)), turns=3)


def test_a_crop_outside_the_image_is_grey():
    assert (crop(np.zeros((10, 10, 3), np.uint8), (50, 50, 20), 16) == 114).all()


@pytest.fixture(scope='module')
def plant_set(tmp_path_factory):
    """Plants drawn as leaves around a dark base that sits off the box's centre, with pose labels."""
    root = tmp_path_factory.mktemp('plants')
    rng = np.random.default_rng(5)
    for split, count in (('train', 24), ('val', 8)):
        (root / 'images' / split).mkdir(parents=True)
        (root / 'labels' / split).mkdir(parents=True)
        for k in range(count):
            image = np.full((240, 320, 3), (60, 90, 120), np.uint8)
            lines = []
            for _ in range(3):
                cx, cy = rng.uniform(60, 260), rng.uniform(60, 180)
                bx, by = cx + rng.uniform(-12, 12), cy + rng.uniform(-12, 12)   # the base: off the box centre
                for angle in rng.uniform(0, 2 * np.pi, 4):
                    tip = (int(bx + 30 * np.cos(angle)), int(by + 30 * np.sin(angle)))
                    cv2.line(image, (int(bx), int(by)), tip, (40, 200, 60), 5)
                cv2.circle(image, (int(bx), int(by)), 3, (20, 60, 20), -1)
                leaves = np.argwhere((image[..., 1] == 200))
                near = leaves[np.hypot(leaves[:, 1] - bx, leaves[:, 0] - by) < 34]
                x0, y0, x1, y1 = near[:, 1].min(), near[:, 0].min(), near[:, 1].max() + 1, near[:, 0].max() + 1
                lines.append(f'0 {(x0 + x1) / 640:.6f} {(y0 + y1) / 480:.6f} {(x1 - x0) / 320:.6f} '
                             f'{(y1 - y0) / 240:.6f} {(bx + 0.5) / 320:.6f} {(by + 0.5) / 240:.6f} 2')
            cv2.imwrite(str(root / 'images' / split / f'{k}.png'), image[..., ::-1])
            (root / 'labels' / split / f'{k}.txt').write_text('\n'.join(lines) + '\n')
    (root / 'data.yaml').write_text(yaml.safe_dump({'path': str(root), 'train': 'images/train', 'val': 'images/val',
                                                    'names': ['weed', 'crop'], 'kpt_shape': [1, 3],
                                                    'source': 'test plants'}))
    return root / 'data.yaml'


def test_training_samples_put_the_base_where_the_target_says(plant_set):
    patches = PlantPatches.from_dataset(plant_set, 'train', progress=False)
    for k in range(len(patches)):   # a bright dot at the base instead of the drawn one
        patches.patches[k] = cv2.circle(np.zeros_like(patches.patches[k]), tuple(int(v) for v in patches.bases[k]),
                                        2, (255, 255, 255), -1)
    config = BaseNetConfig(input_size=48)
    crops, targets, _ = samples(patches, np.arange(len(patches)), config, np.random.default_rng(0))  # turned, jittered
    found = BrightestPixel(config)(crops[:, :1].repeat(1, 3, 1, 1))[0]
    assert (found - targets).norm(dim=1).max() * 48 < 3.0


def test_basenet_learns_the_base_better_than_the_box_centre(plant_set, tmp_path):
    output = tmp_path / 'base.pt'
    history = train_base_net(BaseTrainOptions(data=[str(plant_set)], output=str(output), epochs=60, batch=16,
                                              input_size=32, lr=3e-3, threads=1), progress=False)
    model, metadata = checkpoint.load(output)
    assert isinstance(model, BaseNet) and metadata['source'] == 'test plants' and metadata['train_plants'] == 72
    val = PlantPatches.from_dataset(plant_set, 'val', progress=False)
    centre_errors = np.hypot(*((val.boxes[:, :2] + val.boxes[:, 2:]) / 2 - val.bases).T) * val.image_px_per_patch_px
    errors = validation_errors(model, val)
    assert min(row['val_median_px'] for row in history) == pytest.approx(metadata['val_median_px'])
    assert np.median(errors) < 0.6 * np.median(centre_errors), (np.median(errors), np.median(centre_errors))

    true_boxes = {}   # the labelled boxes as detections, their keypoint the box centre: only the refiner is measured
    for image in sorted((plant_set.parent / 'images' / 'val').iterdir()):
        rgb = np.ascontiguousarray(cv2.imread(str(image))[..., ::-1])
        rows = np.loadtxt(plant_set.parent / 'labels' / 'val' / f'{image.stem}.txt', ndmin=2)
        boxes = np.stack([(rows[:, 1] - rows[:, 3] / 2) * 320, (rows[:, 2] - rows[:, 4] / 2) * 240,
                          (rows[:, 1] + rows[:, 3] / 2) * 320, (rows[:, 2] + rows[:, 4] / 2) * 240], 1)
        ones, zeros = np.ones((len(rows), 1)), np.zeros((len(rows), 1))
        detections = np.hstack([boxes, ones, zeros, (boxes[:, :2] + boxes[:, 2:]) / 2, zeros])
        true_boxes[rgb.tobytes()] = torch.tensor(detections, dtype=torch.float32)
    result = detector_base_errors(lambda rgb: true_boxes[rgb.tobytes()], BaseRefiner(model), plant_set, progress=False)
    assert result['all']['bases'] == result['labelled_bases'] == 24
    assert result['all']['refined']['median_px'] < 0.6 * result['all']['box_centre']['median_px'], result['all']


def test_base_val_reports_the_three_estimates_as_json(plant_set, tmp_path, capsys):
    from weed_detector.cli import main

    weights = tmp_path / 'base.pt'
    checkpoint.save(BaseNet(BaseNetConfig(input_size=32)), weights, source='untrained (test)')
    assert main(['base-val', '--weights', str(weights), '--data', str(plant_set), '--json']) == 0
    report = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert report['labelled_bases'] == 24 and report['trained_on'] == 'untrained (test)'
    assert report['all']['bases'] == 0 or set(report['all']) >= {'box_centre', 'detector', 'refined'}
    with pytest.raises(SystemExit, match='is a base refiner checkpoint, not a detector'):
        main(['base-val', '--weights', str(weights), '--detector', str(weights), '--data', str(plant_set)])


def test_a_detectors_boxes_are_kept_as_proposals_and_validation_crops_use_them(plant_set):
    def labelled_boxes(rgb_shape, label_file):
        rows = np.loadtxt(label_file, ndmin=2)
        height, width = rgb_shape[:2]
        return np.stack([(rows[:, 1] - rows[:, 3] / 2) * width, (rows[:, 2] - rows[:, 4] / 2) * height,
                         (rows[:, 1] + rows[:, 3] / 2) * width, (rows[:, 2] + rows[:, 4] / 2) * height], 1)

    by_image = {}   # a detector whose boxes sit 6 px right of the true ones, and that sees nothing in every other image
    for k, image in enumerate(sorted((plant_set.parent / 'images' / 'val').iterdir())):
        rgb = np.ascontiguousarray(cv2.imread(str(image))[..., ::-1])
        boxes = labelled_boxes(rgb.shape, plant_set.parent / 'labels' / 'val' / f'{image.stem}.txt') + [6, 0, 6, 0]
        boxes = boxes if k % 2 == 0 else boxes[:0]
        rows = np.hstack([boxes, np.ones((len(boxes), 1)), np.zeros((len(boxes), 4))])
        by_image[rgb.tobytes()] = torch.tensor(rows, dtype=torch.float32)
    plants = PlantPatches.from_dataset(plant_set, 'val', progress=False, detect=lambda rgb: by_image[rgb.tobytes()])
    assert plants.proposed.tolist() == ([True] * 3 + [False] * 3) * 4
    shift = (plants.proposals - plants.boxes)[plants.proposed] * plants.image_px_per_patch_px[plants.proposed, None]
    assert np.allclose(shift, [6, 0, 6, 0], atol=1e-3)
    both = PlantPatches.joined([plants, PlantPatches.from_dataset(plant_set, 'val', progress=False)])
    assert len(both) == 48 and both.proposed.sum() == 12

    config = BaseNetConfig(input_size=32)
    proposed = np.flatnonzero(plants.proposed)
    _, targets, sides = samples(plants, proposed, config, np.random.default_rng(0), augment=False)
    # Without augmenting, a proposed weed's crop is the detector box's crop: the base where that crop puts it.
    for k, i in enumerate(proposed):
        box = plants.proposals[i]
        side = config.context * (box[2:] - box[:2]).max()
        expected = (plants.bases[i] - ((box[:2] + box[2:]) / 2 - side / 2)) / side
        assert targets[k].numpy() == pytest.approx(expected, abs=1e-4)
        assert sides[k] == pytest.approx(side * plants.image_px_per_patch_px[i])
