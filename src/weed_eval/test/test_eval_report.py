"""The evaluation report in one command: every step runs and its tables land in report.md."""
from __future__ import annotations

import re

from weed_common.ament import find_executable
from weed_common.testing import Process
from weed_eval.evaluation_report import inline_fragment, plan, QUICK, Step

PAPER_FIGURES = {
    'Table 3': '94.1',        # MCS-YOLOv8's mAP@0.5
    'Table 5': '370.2',       # Faster R-CNN's GFLOPs
    'Table 8': '0.713',       # MCS-YOLOv8's TAR
    'Table 9': '3 / 3.4 / 1.6 / 6',
    'Table 10': '185.37',
    'Table 11': '4.7 / 5.8',
    'Table 12': '96.7 %',
}


def test_fragment_images_are_linked_from_the_report_folder(tmp_path):
    folder = tmp_path / 'accuracy'
    folder.mkdir()
    (folder / 'tables.md').write_text('### Table 9\n\n![depth MAE](depth_mae.png)\n![web](https://example.com/x.png)\n')
    for name in ('depth_mae.png', 'extra.png'):
        (folder / name).write_bytes(b'\x89PNG')
    text = inline_fragment(Step('t', 'weed_bringup', 'main', [], folder, ['tables.md']), tmp_path, 'tables.md')
    assert '![depth MAE](accuracy/depth_mae.png)' in text
    assert '(https://example.com/x.png)' in text
    assert '![extra.png](accuracy/extra.png)' in text          # a plot the fragment did not link
    assert text.count('depth_mae.png') == 1
    chosen = Step('t', 'weed_bringup', 'main', [], folder, ['tables.md'], images=['depth_mae.png', 'missing.png'])
    assert 'extra.png' not in inline_fragment(chosen, tmp_path, 'tables.md')  # another step's plot


def test_plan_runs_every_table_once_per_backend(tmp_path):
    steps = plan(tmp_path / 'out', tmp_path / 'data', QUICK, ['sgbm', 'raft'])
    names = [s.name for s in steps]
    assert [n.split(':')[0] for n in names if n.startswith('Table')] == \
        ['Tables 3, 4, 7', 'Table 5', 'Table 8', 'Tables 9, 11', 'Table 10', 'Table 10', 'Table 12']
    raft = next(s for s in steps if s.name.endswith('raft'))
    assert '--backend' in raft.arguments and 'raft' in raft.arguments


def test_quick_report_regenerates_every_table(env, tmp_path):
    report = Process([find_executable('weed_eval', 'eval-report'), '--quick', '--backends', 'sgbm',
                      '--output', tmp_path], env)
    assert report.wait(900) == 0, report.output[-4000:]
    text = (tmp_path / 'report.md').read_text()
    assert 'simulated data' in text and '## Hardware' in text and 'CPU: ' in text
    for table, paper_figure in PAPER_FIGURES.items():
        assert table in text, table
        assert paper_figure in text, (table, paper_figure)
    # Every step ran (none reused on a fresh folder) and every linked plot exists.
    assert 'failed' not in text and 'reused earlier output' not in text
    images = re.findall(r'!\[[^\]]*\]\(([^)]+\.png)\)', text)
    assert len(images) >= 4
    for image in images:
        assert (tmp_path / image).read_bytes()[:4] == b'\x89PNG', image
