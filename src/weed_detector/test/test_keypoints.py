"""The base keypoint: pose labels, augmentations, the head, its loss, NMS, metrics and fine-tuning."""
from __future__ import annotations

import cv2
import numpy as np
import pytest
import torch

from weed_detector import checkpoint
from weed_detector.data import Augmentations, YoloDataset
from weed_detector.evaluate import keypoint_metrics
from weed_detector.export import export_onnx, OnnxDetector
from weed_detector.inference import detect, DETECTION_COLUMNS, Letterbox, non_max_suppression
from weed_detector.loss import DetectionLoss
from weed_detector.models import ablation_config, Detector
from weed_detector.train import initialise_from

GREEN = (0, 255, 0)   # BGR


@pytest.fixture
def pose_set(tmp_path):
    """200x100 images: a grey box (class 0) with a green dot at its labelled base, plus one boxes-only image."""
    for split in ('train', 'val'):
        (tmp_path / 'images' / split).mkdir(parents=True)
        (tmp_path / 'labels' / split).mkdir(parents=True)
    rng = np.random.default_rng(3)
    for i in range(4):
        image = np.full((100, 200, 3), 60, np.uint8)
        x, y = int(rng.integers(20, 120)), int(rng.integers(10, 40))
        cv2.rectangle(image, (x, y), (x + 49, y + 39), (120, 120, 120), -1)
        base = (x + 12, y + 30)   # off-centre, as a plant's base is
        cv2.circle(image, base, 4, GREEN, -1)
        cv2.imwrite(str(tmp_path / 'images' / 'train' / f'{i}.png'), image)
        (tmp_path / 'labels' / 'train' / f'{i}.txt').write_text(
            f'0 {(x + 25) / 200} {(y + 20) / 100} {50 / 200} {40 / 100} '
            f'{(base[0] + 0.5) / 200} {(base[1] + 0.5) / 100} 2\n')
    cv2.imwrite(str(tmp_path / 'images' / 'train' / 'boxes_only.png'), np.full((100, 200, 3), 60, np.uint8))
    (tmp_path / 'labels' / 'train' / 'boxes_only.txt').write_text('0 0.5 0.5 0.2 0.2\n')
    cv2.imwrite(str(tmp_path / 'images' / 'val' / '0.png'), np.full((100, 200, 3), 60, np.uint8))
    (tmp_path / 'data.yaml').write_text('path: .\ntrain: images/train\nval: images/val\nnames: [plant, crop]\n'
                                        'kpt_shape: [1, 3]\nscene_seeds: [5, 8]\n')
    return tmp_path


def test_pose_and_box_rows_read_side_by_side(pose_set):
    data = YoloDataset(pose_set / 'data.yaml', 'train', image_size=128)
    assert data.keypoints == 1 and data.spec['scene_seeds'] == [5, 8]
    by_name = dict(zip((p.stem for p in data.images), data.labels))
    assert by_name['boxes_only'][0, 7] == -1           # no keypoint column: unlabelled
    assert by_name['0'].shape == (1, 8) and by_name['0'][0, 7] == 2


def test_keypoints_follow_every_augmentation(pose_set):
    data = YoloDataset(pose_set / 'data.yaml', 'train', image_size=160, augment=Augmentations(noise_probability=0.0),
                       seed=4)
    checked = 0
    for _ in range(30):
        for index in range(4):
            image, rows = data[index]
            rgb = (image.permute(1, 2, 0).numpy() * 255).astype(int)
            green = rgb[..., 1] - np.maximum(rgb[..., 0], rgb[..., 2]) > 50
            for row in rows.numpy():
                if row[7] < 1:
                    continue
                u, v = row[5:7]
                near = green[max(int(v) - 4, 0):int(v) + 5, max(int(u) - 4, 0):int(u) + 5]
                assert near.any(), f'no green dot near the keypoint {u:.1f}, {v:.1f}'
                checked += 1
    assert checked > 60


def test_head_decodes_keypoints_in_input_pixels():
    model = Detector(ablation_config('MCS', ('plant', 'crop'), 128, keypoints=1)).eval()
    with torch.no_grad():
        for layer in model.head.keypoint:
            layer[-1].weight.zero_()
            layer[-1].bias.zero_()
        output = model(torch.rand(1, 3, 128, 128))
    assert output.shape[1] == 4 + 2 + 3 == model.config.outputs
    # Raw offsets 0: each anchor's keypoint at its cell's top-left corner, confidence 0.5.
    assert output[0, 6, 0].item() == pytest.approx(0.0) and output[0, 7, 1].item() == pytest.approx(0.0)
    assert output[0, 6, 1].item() == pytest.approx(8.0) and output[0, 8].unique().tolist() == [0.5]


def test_keypoint_loss_learns_the_point_and_ignores_unlabelled_rows():
    torch.manual_seed(0)
    model = Detector(ablation_config('', ('plant',), 96, keypoints=1))
    criterion = DetectionLoss(model)
    images = torch.rand(1, 3, 96, 96)
    labelled = torch.tensor([[0, 0, 20, 20, 70, 70, 30, 60, 2]], dtype=torch.float)
    optimiser = torch.optim.Adam(model.parameters(), 2e-3)
    model.train()
    first = None
    for _ in range(40):
        loss, parts = criterion(model(images), labelled)
        first = first if first is not None else parts['kpt']
        optimiser.zero_grad()
        loss.backward()
        optimiser.step()
    assert parts['kpt'] < 0.5 * first
    unlabelled = labelled.clone()
    unlabelled[0, 8] = -1
    _, parts = criterion(model(images), unlabelled)
    assert parts['kpt'] == 0 and parts['kobj'] == 0 and parts['box'] > 0


def test_nms_carries_the_keypoint_and_letterbox_maps_it_back():
    boxes = torch.tensor([[0, 0, 10, 10], [1, 1, 11, 11]], dtype=torch.float)
    scores = torch.tensor([[0.9], [0.8]])
    points = torch.tensor([[3.0, 7.0, 0.95], [4.0, 8.0, 0.2]])
    kept = non_max_suppression(torch.cat([boxes, scores, points], 1).T, confidence=0.25, keypoints=1)
    assert kept.shape == (1, DETECTION_COLUMNS) and kept[0, 6:].tolist() == pytest.approx([3.0, 7.0, 0.95])
    plain = non_max_suppression(torch.cat([boxes, scores], 1).T, confidence=0.25)
    assert plain[0, 6:].tolist() == [5.0, 5.0, 0.0]     # no head: the box centre, confidence 0
    back = Letterbox(0.5, 0, 20, 40, 20).to_image(kept)
    assert back[0, 6:8].tolist() == [6.0, -26.0]


def test_keypoint_metrics_reward_the_right_point():
    truth = [torch.tensor([[0.0, 10, 10, 50, 50, 20, 40, 2], [1.0, 60, 60, 90, 90, 0, 0, 0]])]
    exact = [torch.tensor([[10.0, 10, 50, 50, 0.9, 0, 20, 40, 0.9], [60, 60, 90, 90, 0.9, 1, 75, 75, 0.1]])]
    off = [torch.tensor([[10.0, 10, 50, 50, 0.9, 0, 32, 28, 0.9]])]
    good = keypoint_metrics(exact, truth, ('weed', 'crop'), [(100, 100)])
    bad = keypoint_metrics(off, truth, ('weed', 'crop'), [(100, 100)])
    assert good['kpt_ap'] == pytest.approx(1.0) and good['median_px'] == 0.0
    assert good['per_class']['weed']['bases'] == 1 and good['per_class']['crop']['bases'] == 0
    assert bad['kpt_ap'] < 0.2 and bad['median_px'] == pytest.approx(12 * 2 ** 0.5)
    assert bad['median_relative'] == pytest.approx(12 * 2 ** 0.5 / 40)


def test_onnx_keeps_the_keypoints(tmp_path):
    torch.manual_seed(1)
    model = Detector(ablation_config('MCS', ('plant', 'crop'), 96, keypoints=1)).eval()
    onnx_model = OnnxDetector(export_onnx(model, tmp_path / 'pose.onnx'), keypoints=1)
    images = torch.rand(2, 3, 96, 96)
    with torch.no_grad():
        expected = model(images)
    assert torch.allclose(onnx_model(images), expected, atol=1e-4, rtol=0)
    rgb = (np.random.default_rng(0).random((60, 80, 3)) * 255).astype(np.uint8)
    assert torch.allclose(detect(onnx_model, rgb, 96, confidence=0.0), detect(model, rgb, 96, confidence=0.0),
                          atol=1e-3)


def test_fine_tuning_starts_from_a_checkpoint_with_other_classes(tmp_path):
    old = Detector(ablation_config('MCS', ('a', 'b', 'c'), 96))
    checkpoint.save(old, tmp_path / 'old.pt')
    new = Detector(ablation_config('MCS', ('a', 'b', 'c', 'crop'), 96, keypoints=1))
    copied = initialise_from(new, str(tmp_path / 'old.pt'))
    assert 'backbone.stem.0.conv.weight' in copied and not any(name.startswith('head.keypoint') for name in copied)
    assert not any(name.startswith('head.cls.0.2') for name in copied)   # the class layer has another size
    state = new.state_dict()
    assert torch.equal(state['backbone.stem.0.conv.weight'], old.state_dict()['backbone.stem.0.conv.weight'].half()
                       .float())
