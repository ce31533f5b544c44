"""`weed-detector ablation` on a tiny simulated set.

Two configurations, one epoch each, their figures against `weed-detector info`, the tables, and a re-run
that trains nothing.
"""
from __future__ import annotations

import json

import cv2
import pytest

from weed_detector.cli import main as cli_main
from weed_sim.cli import main as sim_main
from weed_sim.export import DATASET_CLASSES

VARIANTS = {'yolov8n': 'yolov8n', 'MCS': 'mcs-yolov8'}  # ablation variant -> `info --model`


@pytest.fixture(scope='module')
def ablation_run(tmp_path_factory):
    """Six simulated scenes at 320x200 (four train, two val), the ablation of two variants."""
    root = tmp_path_factory.mktemp('ablation')
    sim_main(['yolo', '--scenes', '6', '--scale', '0.25', '--out', str(root / 'data')])
    command = ['ablation', '--data', str(root / 'data' / 'data.yaml'), '--output', str(root / 'run'), '--epochs', '1',
               '--imgsz', '96', '--batch', '4', '--workers', '0', '--variants', *VARIANTS]
    assert cli_main(command) == 0
    return root / 'run', command


def _info(model: str, size: int, capsys) -> dict:
    capsys.readouterr()
    # The simulated set: six weeds and the crop, with the base keypoint.
    cli_main(['info', '--model', model, '--imgsz', str(size), '--classes', str(len(DATASET_CLASSES)),
              '--keypoints', '1', '--json'])
    return json.loads(capsys.readouterr().out)


def test_the_report_holds_both_variants_with_their_complexity(ablation_run, capsys):
    run, _ = ablation_run
    report = json.loads((run / 'ablation.json').read_text())
    assert set(report['variants']) == set(VARIANTS)
    assert report['budget']['epochs'] == 1 and report['budget']['image_size'] == 96
    assert report['class_names'] == list(DATASET_CLASSES) and report['train_images'] == 4 and report['val_images'] == 2
    for name, model in VARIANTS.items():
        record = report['variants'][name]
        for size, key in ((640, 'gflops_640'), (96, 'gflops_at_image_size')):
            info = _info(model, size, capsys)
            assert record['params'] == info['params'] and record[key] == pytest.approx(info['gflops'], abs=1e-3)
        assert set(record['per_class']) == set(DATASET_CLASSES)
        assert 0 <= record['map50_95'] <= record['map50'] <= 1 and record['train_seconds'] > 0
    yolo, mcs = report['variants']['yolov8n'], report['variants']['MCS']
    assert 0.45 < mcs['params'] / yolo['params'] < 0.6 and mcs['file_size_mb'] < yolo['file_size_mb']
    # Table 4 reuses Table 3's runs because the loss without S is CIoU and MCS's is Shape-IoU.
    assert (yolo['box_loss'], mcs['box_loss']) == ('ciou', 'shape_iou') and mcs['modules'] == 'MCS'


def test_tables_hold_the_papers_rows_and_ours(ablation_run):
    run, _ = ablation_run
    tables = (run / 'tables.md').read_text()
    report = json.loads((run / 'ablation.json').read_text())
    mcs = report['variants']['MCS']
    for row in ('| YOLOv8n | ', '| +M | — / 92.0 |', '| M + C | — / 93.3 |', '| GIoU | — / 93.5 |',
                f"| M + C + S | {100 * mcs['map50']:.1f} / 94.1 |", f"| Shape-IoU | {100 * mcs['map50']:.1f} / 94.1 |",
                '| Barnyard grass | ', ' / 84.2 | ', ' / 88.2 |'):
        assert row in tables
    assert 'weed_sim synthetic scenes' in tables and '1 epoch at 96x96' in tables


def test_a_rerun_trains_nothing(ablation_run, capsys):
    run, command = ablation_run
    checkpoints = sorted(run.rglob('*.pt'))
    assert len(checkpoints) == 3 * len(VARIANTS)  # best, last and the resume state of each
    stamps = [path.stat().st_mtime_ns for path in checkpoints]
    capsys.readouterr()
    cli_main(command)
    # Nothing written again and every run said so: no timing bound, which a busy machine would break.
    assert [path.stat().st_mtime_ns for path in checkpoints] == stamps
    assert capsys.readouterr().out.count('not trained again') == len(VARIANTS)


def test_the_plot_is_a_png(ablation_run):
    run, _ = ablation_run
    path = run / 'ablation.png'
    assert path.read_bytes()[:8] == b'\x89PNG\r\n\x1a\n'
    image = cv2.imread(str(path))
    assert image.shape[1] > 1000 and image.std() > 10


def test_a_folder_trained_with_another_budget_is_refused(ablation_run, capsys):
    run, command = ablation_run
    longer = [*command[:command.index('--epochs') + 1], '2', *command[command.index('--epochs') + 2:]]
    with pytest.raises(SystemExit):
        cli_main(longer)
    assert 'another recipe: epochs 1 (now 2)' in capsys.readouterr().err
