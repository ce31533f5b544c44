"""YOLO datasets and augmentations: boxes stay on what they box."""
from __future__ import annotations

import cv2
import numpy as np
import pytest
import torch

from weed_detector.data import Augmentations, collate, DatasetError, holdout_split, label_path, YoloDataset

RED, BLUE = (0, 0, 255), (255, 0, 0)  # BGR for cv2.imwrite


@pytest.fixture
def dataset_dir(tmp_path):
    """Three 200x100 images with a red (class 0) and a blue (class 1) rectangle each."""
    for split in ('train', 'val'):
        (tmp_path / 'images' / split).mkdir(parents=True)
        (tmp_path / 'labels' / split).mkdir(parents=True)
    rng = np.random.default_rng(1)
    for i in range(3):
        image = np.full((100, 200, 3), 90, np.uint8)
        x, y = int(rng.integers(10, 60)), int(rng.integers(10, 40))
        cv2.rectangle(image, (x, y), (x + 39, y + 29), RED, -1)          # pixels x..x+39, y..y+29
        cv2.rectangle(image, (120, 50), (169, 89), BLUE, -1)
        cv2.imwrite(str(tmp_path / 'images' / 'train' / f'{i}.png'), image)
        rows = [(0, (x + 20) / 200, (y + 15) / 100, 40 / 200, 30 / 100), (1, 145 / 200, 70 / 100, 50 / 200, 40 / 100)]
        labels = ''.join(f'{c} {a} {b} {w} {h}\n' for c, a, b, w, h in rows)
        (tmp_path / 'labels' / 'train' / f'{i}.txt').write_text(labels)
    cv2.imwrite(str(tmp_path / 'images' / 'val' / 'empty.png'), np.zeros((64, 64, 3), np.uint8))  # no label file
    (tmp_path / 'data.yaml').write_text('path: .\ntrain: images/train\nval: images/val\nnames: {0: red, 1: blue}\n')
    return tmp_path


def colour_mask(image: torch.Tensor, channel: int) -> np.ndarray:
    rgb = (image.permute(1, 2, 0).numpy() * 255).astype(int)
    others = [c for c in range(3) if c != channel]
    return (rgb[..., channel] > 150) & (rgb[..., others[0]] < 100) & (rgb[..., others[1]] < 100)


def inside_any(mask: np.ndarray, boxes) -> float:
    """Fraction of the mask's pixels that lie inside at least one of the boxes."""
    rows, cols = np.nonzero(mask)
    if not len(rows):
        return 1.0
    hit = np.zeros(len(rows), bool)
    for x0, y0, x1, y1 in boxes:
        hit |= (cols >= x0 - 1.5) & (cols <= x1 + 0.5) & (rows >= y0 - 1.5) & (rows <= y1 + 0.5)
    return hit.mean()


def colour_inside(image: torch.Tensor, box, channel: int) -> float:
    return inside_any(colour_mask(image, channel), [box])


def test_letterboxed_boxes_match_the_pixels(dataset_dir):
    data = YoloDataset(dataset_dir / 'data.yaml', 'train', image_size=128)
    assert data.class_names == ('red', 'blue') and len(data) == 3
    image, boxes = data[0]
    assert image.shape == (3, 128, 128) and boxes.shape == (2, 8)
    # 200x100 scaled by 0.64 into 128x64, padded 32 above: the blue box is at 120..170, 50..90 -> exact.
    assert boxes[1, :5].tolist() == pytest.approx([1, 120 * 0.64, 50 * 0.64 + 32, 170 * 0.64, 90 * 0.64 + 32])
    assert boxes[:, 7].tolist() == [-1, -1]   # detection rows: no keypoint labelled
    assert colour_inside(image, boxes[0, 1:5].tolist(), 0) > 0.98
    val = YoloDataset(dataset_dir / 'data.yaml', 'val', image_size=64)
    assert val[0][1].shape == (0, 8)  # an image without a label file has no boxes


# In a mosaic, a tile's rectangle cut to under 20 % of its area loses its box (as in YOLOv8),
# so some coloured pixels have none.
@pytest.mark.parametrize('mosaic, covered', [(0.0, 0.95), (1.0, 0.85)])
def test_augmented_boxes_follow_the_image(dataset_dir, mosaic, covered):
    data = YoloDataset(dataset_dir / 'data.yaml', 'train', image_size=160,
                       augment=Augmentations(noise_probability=0.0, mosaic=mosaic), seed=3)
    seen = 0
    for _ in range(20):
        for index in range(len(data)):
            image, boxes = data[index]
            assert image.shape == (3, 160, 160)
            assert torch.all(boxes[:, 1:5] >= 0) and torch.all(boxes[:, 1:5] <= 160)
            for class_id, channel in ((0, 0), (1, 2)):
                mask = colour_mask(image, channel)
                own = boxes[boxes[:, 0] == class_id, 1:5].tolist()
                # Every pixel of the colour lies in a box of its class (rotation grows the box)...
                assert inside_any(mask, own) > covered
                # ...and every box of the class covers its colour (rectangles rotated by <= 10 degrees).
                for x0, y0, x1, y1 in own:
                    patch = mask[int(y0):int(np.ceil(y1)), int(x0):int(np.ceil(x1))]
                    assert patch.mean() > 0.3
                seen += len(own)
    assert seen > 60


def test_collate_adds_the_image_index(dataset_dir):
    data = YoloDataset(dataset_dir / 'data.yaml', 'train', image_size=64)
    images, targets = collate([data[0], data[1]])
    assert images.shape == (2, 3, 64, 64) and targets.shape == (4, 9)
    assert targets[:, 0].tolist() == [0, 0, 1, 1]


def test_broken_datasets_fail_with_the_file_named(dataset_dir):
    (dataset_dir / 'labels' / 'train' / '1.txt').write_text('7 0.5 0.5 0.1 0.1\n')
    with pytest.raises(DatasetError, match='1.txt'):
        YoloDataset(dataset_dir / 'data.yaml', 'train')
    with pytest.raises(DatasetError, match="no 'test' split"):
        YoloDataset(dataset_dir / 'data.yaml', 'test')
    assert label_path(dataset_dir / 'images' / 'train' / 'x.jpg') == dataset_dir / 'labels' / 'train' / 'x.txt'


def test_a_holdout_split_sets_train_images_apart_with_their_labels(dataset_dir, tmp_path_factory):
    output = tmp_path_factory.mktemp('split')
    data_yaml = holdout_split(dataset_dir / 'data.yaml', output, holdout=1, seed=3)
    train, held = YoloDataset(data_yaml, 'train'), YoloDataset(data_yaml, 'val')
    names = {p.name for p in train.images} | {p.name for p in held.images}
    assert len(train) == 2 and len(held) == 1 and names == {'0.png', '1.png', '2.png'}
    assert train.class_names == ('red', 'blue') and all(len(labels) == 2 for labels in train.labels + held.labels)
    again = tmp_path_factory.mktemp('again')
    assert [p.name for p in YoloDataset(holdout_split(dataset_dir / 'data.yaml', again, 1, seed=3), 'val').images] \
        == [p.name for p in held.images]
    with pytest.raises(DatasetError, match='--holdout must be between 1 and 2'):
        holdout_split(dataset_dir / 'data.yaml', again, holdout=3)
