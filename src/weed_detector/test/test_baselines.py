"""Table 5's torchvision baselines.

Our contract, training through our trainer, checkpoints, and `weed-detector baselines` writing the table
beside the paper's.
"""
from __future__ import annotations

import json

import pytest
import torch

from weed_detector import checkpoint
from weed_detector.cli import main as cli_main
from weed_detector.detector_comparison import ENTRY_NAMES, PAPER_TABLE5
from weed_detector.export import export_onnx
from weed_detector.inference import detect, DETECTION_COLUMNS
from weed_detector.models import baseline, BaselineDetector, BASELINES
from weed_detector.models.baselines import _torchvision_targets, MAX_DETECTIONS
from weed_detector.train import train, TrainOptions

SIZE = 128


@pytest.mark.parametrize('builder', sorted(BASELINES))
def test_an_untrained_baseline_keeps_the_detector_contract(builder):
    torch.manual_seed(0)
    model = baseline(builder, ('red', 'blue'), SIZE)
    images = torch.rand(2, 3, SIZE, SIZE)
    targets = torch.tensor([[0, 0, 10, 10, 50, 60], [1, 1, 30, 40, 90, 100.0]])
    losses = model.train()(images, targets)
    assert losses and all(torch.isfinite(value) and value >= 0 for value in losses.values())
    with pytest.raises(ValueError, match='needs targets'):
        model(images)
    with torch.no_grad():
        detections = model.eval()(images)
    assert len(detections) == 2
    for rows in detections:
        assert rows.shape[1] == 6 and len(rows) <= MAX_DETECTIONS
        assert ((rows[:, 5] >= 0) & (rows[:, 5] < 2)).all()  # our class indices: background is not a class
        assert (rows[:, :4] >= 0).all() and (rows[:, :4] <= SIZE).all()
        assert (rows[:-1, 4] >= rows[1:, 4]).all()  # best first


def test_targets_shift_past_a_background_class_and_drop_squeezed_boxes():
    rows = torch.tensor([[0, 0, 10, 10, 20, 20], [0, 1, 5, 5, 5, 30], [1, 1, 0, 0, 8, 8.0]])
    first, second = _torchvision_targets(rows, 2, label_offset=1)
    assert first['labels'].tolist() == [1] and first['boxes'].tolist() == [[10, 10, 20, 20]]
    assert second['labels'].tolist() == [2]
    assert _torchvision_targets(rows, 2, label_offset=0)[1]['labels'].tolist() == [1]


def test_an_unknown_baseline_is_named():
    with pytest.raises(ValueError, match="unknown baseline 'yolo-x'"):
        baseline('yolo-x')


def test_onnx_export_says_it_covers_our_detectors_only(tmp_path):
    with pytest.raises(ValueError, match='ONNX export covers YOLOv8n and MCS-YOLOv8'):
        export_onnx(baseline('ssdlite-mobilenet-v3', image_size=64), tmp_path / 'ssdlite.onnx')


def test_a_baseline_trains_with_our_trainer_and_its_checkpoint_reloads(tiny_set, tmp_path):
    # Whether it detects well is what Table 5 measures; here: it fits the six images and the path
    # from our trainer through a checkpoint to the node's detect() holds.
    train(TrainOptions(data=str(tiny_set), model='ssdlite-mobilenet-v3', image_size=SIZE, epochs=30, batch=6,
                       augment=False, workers=0, threads=2, output=str(tmp_path)))
    history = json.loads((tmp_path / 'history.json').read_text())
    assert set(history[-1]) >= {'loss_classification', 'loss_bbox_regression', 'map50'}
    assert history[-1]['loss_classification'] < 0.5 * history[0]['loss_classification']
    model, metadata = checkpoint.load(tmp_path / 'last.pt')
    assert isinstance(model, BaselineDetector) and model.config.class_names == ('red', 'blue')
    assert model.config.builder == 'ssdlite-mobilenet-v3' and metadata['epochs'] == 30
    image = (torch.rand(SIZE, SIZE, 3) * 255).to(torch.uint8).numpy()
    found = detect(model, image, SIZE, confidence=0.0)
    assert found.shape[1] == DETECTION_COLUMNS and len(found) > 0 and (found[:, 8] == 0).all()  # no keypoint head


def test_baselines_command_writes_table5_beside_the_paper(tiny_set, tmp_path, capsys):
    output = tmp_path / 'table5'
    assert cli_main(['baselines', '--data', str(tiny_set), '--output', str(output), '--imgsz', '64', '--epochs', '1',
                     '--batch', '6', '--workers', '0', '--warmup', '1', '--runs', '2']) == 0
    report = json.loads((output / 'table5.json').read_text())
    assert list(report['models']) == list(ENTRY_NAMES)
    for name, record in report['models'].items():
        assert record['params'] > 0 and record['gflops_640'] > record['gflops_at_image_size'] > 0
        assert record['fps_cpu'] > 0 and 0 <= record['map50'] <= 1
    assert report['models']['MCS']['params'] < report['models']['yolov8n']['params']
    assert report['models']['faster-rcnn-mobilenet-v3-fpn']['params'] > 10e6  # torchvision's, not a stand-in
    table = (output / 'table5.md').read_text()
    for name, paper in PAPER_TABLE5.items():
        assert f"/ {paper['map50']:.1f}" in table
    assert 'RetinaNet MobileNetV3-FPN' in table and (output / 'table5.png').stat().st_size > 10_000
    assert 'Table 5' in capsys.readouterr().out
    # A second run with another budget refuses the folder instead of mixing budgets.
    with pytest.raises(SystemExit):
        cli_main(['baselines', '--data', str(tiny_set), '--output', str(output), '--imgsz', '64', '--epochs', '2',
                  '--batch', '6', '--workers', '0', '--models', 'yolov8n'])
