"""`weed-detector bench`: one row per engine, and ultralytics' rows skipped with a message when it is absent."""
from __future__ import annotations

import importlib.util

from weed_detector import checkpoint
from weed_detector.cli import main as cli_main
from weed_detector.models import ablation_config, Detector


def test_bench_times_each_engine_stage_by_stage(tmp_path, tiny_set, capsys):
    checkpoint.save(Detector(ablation_config('MCS', ('red', 'blue'), 64)), tmp_path / 'model.pt')
    images = tiny_set.parent / 'images' / 'train'
    cli_main(['bench', '--weights', str(tmp_path / 'model.pt'), '--source', str(images), '--imgsz', '64',
              '--runs', '3', '--warmup', '1', '--data', str(tiny_set), '--ultralytics-weights', 'yolov8n.pt'])
    out = capsys.readouterr().out
    rows = {line.split('|')[1].strip(): line for line in out.splitlines() if line.startswith('| ours')}
    assert set(rows) == {'ours, torch', 'ours, onnxruntime', 'ours, onnxruntime int8'}
    for row in rows.values():   # preprocess, forward, NMS, total: each a time in ms
        assert all(cell.strip().endswith('ms') for cell in row.split('|')[2:6])
    if importlib.util.find_spec('ultralytics') is None:
        assert 'ultralytics is not installed' in out
    assert not list(tmp_path.glob('*.onnx'))   # the exports stay out of the weights' folder
