"""Training: it overfits a tiny generated set, writes checkpoints, and resumes."""
from __future__ import annotations

import json
import os
import socket
import subprocess
import sys

import cv2
import numpy as np
import pytest

from weed_detector import checkpoint
from weed_detector.cli import main as cli_main
from weed_detector.train import train, TrainOptions


def test_training_overfits_a_tiny_set(tiny_set, tmp_path):
    # 200 steps: enough for BatchNorm's running statistics (momentum 0.03) to catch up with the weights.
    best = train(TrainOptions(data=str(tiny_set), model='mcs-yolov8', image_size=128, epochs=200, batch=6,
                              augment=False, workers=0, output=str(tmp_path), val_interval=100))
    history = json.loads((tmp_path / 'history.json').read_text())
    assert history[-1]['loss_box'] < 0.5 * history[0]['loss_box']
    assert best['map50'] >= 0.9
    model, metadata = checkpoint.load(tmp_path / 'best.pt')
    assert model.config.class_names == ('red', 'blue') and model.config.variant == 'mcs-yolov8'
    assert metadata['val']['map50'] == pytest.approx(best['map50'])
    assert metadata['trained_on'] == str(tiny_set) and metadata['epochs'] == best['epoch']


def test_resume_continues_where_it_stopped(tiny_set, tmp_path):
    options = {'data': str(tiny_set), 'model': 'yolov8n', 'image_size': 64, 'batch': 6, 'augment': True,
               'workers': 0, 'output': str(tmp_path)}
    train(TrainOptions(epochs=2, **options))
    train(TrainOptions(epochs=3, resume=True, **options))
    history = json.loads((tmp_path / 'history.json').read_text())
    assert [row['epoch'] for row in history] == [3]  # only the epoch the resumed run trained
    assert checkpoint.load(tmp_path / 'last.pt')[1]['epochs'] == 3


def test_train_and_val_commands(tiny_set, tmp_path, capsys):
    cli_main(['train', '--data', str(tiny_set), '--model', 'yolov8n', '--imgsz', '64', '--epochs', '1',
              '--batch', '6', '--workers', '0', '--output', str(tmp_path)])
    weights = tmp_path / 'last.pt'
    cli_main(['val', '--weights', str(weights), '--data', str(tiny_set), '--warmup', '2', '--runs', '3',
              '--output', str(tmp_path / 'val'), '--json'])
    report = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert {'map50', 'map50_95', 'precision', 'recall', 'per_class', 'pr_curves'} <= set(report)
    assert report['params'] > 2e6 and report['gflops'] > 0 and report['variant'] == 'yolov8n'
    assert report['file_size_mb'] == pytest.approx(weights.stat().st_size / 2 ** 20, abs=1e-3)
    latency = report['latency']
    assert latency['runs'] == 3 and latency['warmup'] == 2
    stages = latency['preprocess_ms'] + latency['forward_ms'] + latency['nms_ms']
    assert latency['total_ms'] == pytest.approx(stages, abs=2e-3) and latency['forward_ms'] > 0
    assert report['peak_rss_mb'] > 100  # Python + torch + the model
    matrix = np.array(report['confusion_matrix'])
    assert matrix.shape == (3, 3) and matrix[:, :2].sum() == 12  # every one of the 12 objects in a column
    for name in ('pr_curves.png', 'confusion_matrix.png'):
        image = cv2.imread(str(tmp_path / 'val' / name))
        assert image is not None and image.shape[0] > 300 and image.std() > 10  # a real picture, not blank
    assert json.loads((tmp_path / 'val' / 'metrics.json').read_text())['map50'] == report['map50']


def test_distributed_training_with_torchrun(tiny_set, tmp_path):
    """Two CPU processes (gloo over loopback) split each batch; rank 0 alone writes the results."""
    environment = {**os.environ, 'GLOO_SOCKET_IFNAME': 'lo', 'OMP_NUM_THREADS': '1'}
    result = subprocess.run(
        [sys.executable, '-m', 'torch.distributed.run', '--nproc_per_node', '2', '--master_addr', '127.0.0.1',
         '--master_port', str(_free_port()), '-m', 'weed_detector.cli', 'train', '--data', str(tiny_set),
         '--model', 'yolov8n', '--imgsz', '64', '--epochs', '2', '--batch', '6', '--workers', '0',
         '--threads', '1', '--output', str(tmp_path)],
        env=environment, capture_output=True, text=True, timeout=240)
    assert result.returncode == 0, result.stderr[-3000:]
    printed = [line for line in result.stdout.splitlines() if line.startswith('{"epoch": ')]
    assert len(printed) == 3  # two epochs' validation records and the best one: from rank 0 only
    model, metadata = checkpoint.load(tmp_path / 'last.pt')
    assert metadata['processes'] == 2 and metadata['epochs'] == 2
    assert [row['epoch'] for row in json.loads((tmp_path / 'history.json').read_text())] == [1, 2]


def _free_port() -> int:
    with socket.socket() as probe:
        probe.bind(('127.0.0.1', 0))
        return probe.getsockname()[1]


def test_predict_writes_annotated_images_and_json(tiny_set, tmp_path):
    train(TrainOptions(data=str(tiny_set), model='yolov8n', image_size=64, epochs=1, batch=6, augment=False,
                       workers=0, output=str(tmp_path / 'run')))
    cli_main(['predict', '--weights', str(tmp_path / 'run' / 'last.pt'), '--source', str(tiny_set.parent / 'images'),
              '--output', str(tmp_path / 'out'), '--conf', '0.0'])
    lines = [json.loads(line) for line in (tmp_path / 'out' / 'detections.jsonl').read_text().splitlines()]
    assert len(lines) == 6 and len(list((tmp_path / 'out').glob('*.png'))) == 6
    for line in lines:
        for detection in line['detections']:
            x0, y0, x1, y1 = detection['box']
            assert 0 <= x0 <= x1 <= 128 and 0 <= y0 <= y1 <= 128 and detection['label'] in ('red', 'blue')
