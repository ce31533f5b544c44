"""KPCA-CAM and the paper's AAR / TAR (Table 8), and the `cam` and `compare` commands (Figures 11, 12)."""
from __future__ import annotations

import json
import math
from types import SimpleNamespace

import numpy as np
import pytest
import torch

from weed_detector import checkpoint
from weed_detector import kpca_cam as kpca_cam_module
from weed_detector.cli import main as cli_main
from weed_detector.inference import letterbox
from weed_detector.kpca_cam import (activation_area_ratio, capture_activations, first_kernel_component,
                                    heatmap_on_image, image_cells, kpca_cam, NECK_OUTPUTS, resolve_layers,
                                    target_attention_ratio)
from weed_detector.models import mcs_yolov8, yolov8n
from weed_detector.side_by_side import class_examples
from weed_sim.export import DATASET_CLASSES

PNG_SIGNATURE = b'\x89PNG\r\n\x1a\n'
SQUARE = (slice(4, 10), slice(8, 14))  # rows, columns of the strong region in a 16 x 20 map


def patterned_activations(seed: int = 0) -> torch.Tensor:
    """(16, 16, 20): noise everywhere, plus one channel pattern inside SQUARE."""
    generator = torch.Generator().manual_seed(seed)
    activations = 0.3 * torch.randn(16, 16, 20, generator=generator)
    activations[:, SQUARE[0], SQUARE[1]] += 1.5 * torch.randn(16, 1, 1, generator=generator)
    return activations


def inside_square() -> torch.Tensor:
    mask = torch.zeros(16, 20, dtype=torch.bool)
    mask[SQUARE] = True
    return mask


@pytest.mark.parametrize('landmarks', [1024, 100])  # exact (320 positions), and fitted on a subsample (Nystrom)
def test_the_map_peaks_in_the_strong_region(landmarks):
    heatmap = kpca_cam(patterned_activations(), landmarks=landmarks)
    inside = inside_square()
    assert heatmap.shape == (16, 20) and heatmap.min() >= 0 and heatmap.max() == pytest.approx(1.0)
    row, column = divmod(int(heatmap.argmax()), 20)
    assert inside[row, column]
    assert heatmap[inside].mean() > 0.6 and heatmap[inside].mean() > 10 * heatmap[~inside].mean()


@pytest.mark.parametrize('flip', [1.0, -1.0])
def test_the_sign_follows_the_activation_strength(flip, monkeypatch):
    """An eigenvector's sign is arbitrary: whichever the solver returns, the map marks the square."""
    monkeypatch.setattr(kpca_cam_module, 'first_kernel_component',
                        lambda *args, **kwargs: flip * first_kernel_component(*args, **kwargs))
    heatmap = kpca_cam(patterned_activations(), landmarks=100)
    assert heatmap[inside_square()].mean() > 10 * heatmap[~inside_square()].mean()


def test_constant_activations_give_an_empty_map():
    assert kpca_cam(torch.ones(8, 5, 7)).eq(0).all()


def test_aar_and_tar_of_a_box_map():
    heatmap = np.zeros((100, 100), np.float32)
    heatmap[:50, :50] = 1.0  # a box covering a quarter of the image
    box = np.array([[0.0, 0.0, 50.0, 50.0]])
    assert activation_area_ratio(heatmap) == pytest.approx(0.25)
    assert target_attention_ratio(heatmap, box) == pytest.approx(1.0)
    assert target_attention_ratio(heatmap, np.array([[50.0, 50.0, 100.0, 100.0]])) == pytest.approx(0.0)


def test_aar_and_tar_of_a_uniform_map():
    uniform = np.full((100, 200), 0.8, np.float32)
    boxes = np.array([[0.0, 0.0, 100.0, 50.0], [50.0, 0.0, 150.0, 50.0]])  # overlapping: union 150 x 50
    assert activation_area_ratio(uniform) == 1.0 and activation_area_ratio(uniform, threshold=0.9) == 0.0
    assert target_attention_ratio(uniform, boxes) == pytest.approx(150 * 50 / (100 * 200))
    assert math.isnan(target_attention_ratio(uniform, np.zeros((0, 4))))


@pytest.mark.parametrize('build, widths', [(yolov8n, (64, 128, 256)), (mcs_yolov8, (48, 96, 192))])
def test_the_hooks_return_the_neck_outputs(build, widths):
    model = build(image_size=64).eval()
    modules = resolve_layers(model, list(NECK_OUTPUTS))
    with capture_activations(model, list(modules.values())) as captured, torch.no_grad():
        model(torch.rand(1, 3, 64, 64))
    for (layer, module), channels in zip(modules.items(), widths):
        side = 64 // NECK_OUTPUTS[layer].stride
        assert captured[module].shape == (1, channels, side, side)
    assert not any(m._forward_hooks for m in model.modules())  # removed on exit
    with pytest.raises(ValueError, match='unknown layer'):
        resolve_layers(model, ['p9'])


def test_the_map_lands_on_the_image_not_on_the_padding():
    rgb = np.zeros((100, 200, 3), np.uint8)  # letterboxed into 64 x 64: 64 x 32 image, 16 rows of padding above
    _, fit = letterbox(rgb, 64)
    rows, columns = image_cells(fit, 64, (8, 8))
    assert (rows, columns) == (slice(2, 6), slice(0, 8))
    cells = torch.zeros(4, 8)
    cells[:, :4] = 1.0  # the left half of the image
    heatmap = heatmap_on_image(cells, (rows, columns), (8, 8), fit, 64)
    assert heatmap.shape == (100, 200)
    assert heatmap[:, :85].min() > 0.99 and heatmap[:, 115:].max() < 0.01  # ramp between cell centres 87.5, 112.5


def test_class_examples_prefer_images_that_show_the_class():
    labels = [np.array([[0, .5, .5, .1, .1], [1, .2, .2, .1, .1]]), np.array([[1, .5, .5, .1, .1]]),
              np.zeros((0, 5)), np.array([[1, .5, .5, .1, .1], [1, .1, .1, .1, .1]])]
    dataset = SimpleNamespace(labels=labels)
    assert class_examples(dataset, 1, 3) == [3, 1, 0] and class_examples(dataset, 0, 2) == [0]
    assert class_examples(dataset, 2, 1) == []


@pytest.fixture(scope='module')
def simulated(tmp_path_factory):
    """Two rendered scenes at 320 x 200 (the second in the val split) and two checkpoints.

    The checkpoints: an untrained YOLOv8n one and the shipped MCS-YOLOv8 weights.
    """
    from weed_sim.cli import main as sim_main

    root = tmp_path_factory.mktemp('cam')
    sim_main(['yolo', '--scenes', '2', '--scale', '0.25', '--out', str(root / 'data')])
    checkpoint.save(yolov8n(DATASET_CLASSES, image_size=160, keypoints=1), root / 'yolov8n.pt')
    return root / 'data' / 'data.yaml', [str(root / 'yolov8n.pt'), str(checkpoint.shipped_weights())]


def test_the_cam_command_writes_figures_and_table8(simulated, tmp_path, capsys):
    data, weights = simulated
    cli_main(['cam', '--weights', *weights, '--data', str(data), '--limit', '1', '--landmarks', '256',
              '--output', str(tmp_path)])
    table = (tmp_path / 'table8.md').read_text()
    assert table in capsys.readouterr().out
    rows = {line.split(' | ')[0].lstrip('| '): line for line in table.splitlines() if line.startswith('| ')}
    assert '/ 0.386 |' in rows['YOLOv8n'] and '/ 0.624 |' in rows['YOLOv8n']
    assert '/ 0.291 |' in rows['MCS-YOLOv8'] and '/ 0.713 |' in rows['MCS-YOLOv8']
    report = json.loads((tmp_path / 'cam.json').read_text())
    assert report['images'] == 1 and report['boxes'] == 'ground truth'
    for model in report['models']:
        assert 0 <= model['aar'] <= 1 and 0 <= model['tar'] <= 1 and set(model['per_layer']) == {'p3', 'p4'}
    pictures = sorted(tmp_path.glob('*.png'))
    assert len(pictures) == 1 and pictures[0].read_bytes()[:8] == PNG_SIGNATURE


def test_the_compare_command_writes_one_row_per_class(simulated, tmp_path):
    data, weights = simulated
    cli_main(['compare', '--weights', *weights, '--data', str(data), '--output', str(tmp_path)])
    names = checkpoint.load(weights[1])[0].config.class_names
    present = sorted({int(line.split()[0]) for path in (data.parent / 'labels' / 'val').glob('*.txt')
                      for line in path.read_text().splitlines()})
    assert present and sorted(p.name for p in tmp_path.glob('*.png')) == sorted(
        [f'{c}_{names[c]}.png' for c in present] + ['compare_grid.png'])
    assert all(p.read_bytes()[:8] == PNG_SIGNATURE for p in tmp_path.glob('*.png'))
