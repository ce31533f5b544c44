"""pipeline-bench on the bundled conveyor bag: the graph's overhead over its stages' compute (Table 10)."""
from __future__ import annotations

import json

from weed_bag.testing import BUNDLED_BAGS
from weed_common.ament import find_executable
from weed_common.testing import Process

PNG_SIGNATURE = b'\x89PNG\r\n\x1a\n'


def test_pipeline_bench_reports_stage_times_beside_the_end_to_end_latency(env, tmp_path):
    # A frame a second: on a busy 2-core CPU most frames get through, so the figures rest on several.
    bench = Process([find_executable('weed_eval', 'pipeline-bench'), '--bag', BUNDLED_BAGS / 'sim_conveyor',
                     '--backend', 'sgbm', '--output', tmp_path, '--rate', '0.1', '--drain', '3'], env)
    assert bench.wait(120) == 0, bench.output
    report = json.loads((tmp_path / 'bench.json').read_text())

    frames = report['frames']
    assert frames['played'] == 6
    assert 0 < frames['reached_targets'] == report['end_to_end_ms']['frames'] == len(report['per_frame'])
    assert frames['reached_targets'] + frames['dropped'] == frames['played']
    stages = report['stages_median_ms']
    assert set(stages) == {'Det.', 'disparity', 'WLS', 'Calc.'} and all(ms > 0 for ms in stages.values())
    critical = max(stages['Det.'], stages['disparity']) + stages['WLS'] + stages['Calc.']
    assert report['critical_path_ms'] == round(critical, 2)
    # A frame cannot come out sooner than its own compute; the tolerance covers medians of differing frames.
    assert report['end_to_end_ms']['median'] >= 0.9 * critical
    assert report['transport_overhead']['ms'] == round(report['end_to_end_ms']['median'] - critical, 2)
    assert report['image_size'] == [320, 200] and report['backend'] == 'sgbm' and report['hardware']['cores'] >= 1
    assert [row['model'] for row in report['table10']] == ['No WLS (same run, WLS time left out)', 'WLS']

    table = (tmp_path / 'table10.md').read_text()
    for paper_row in ('| RTX 4060 (paper) | No WLS | 8.00 | 168.40 | 0.00 | 1.12 | 177.52 | 5.63 |',
                      '| RTX 4060 (paper) | WLS | 8.00 | 168.40 | 7.85 | 1.12 | 185.37 | 5.39 |',
                      '| EAT230 (paper) | No WLS | 19.60 | 718.60 | 0.00 | 2.45 | 740.65 | 1.35 |',
                      '| EAT230 (paper) | WLS | 19.60 | 718.60 | 18.40 | 2.45 | 759.05 | 1.32 |'):
        assert paper_row in table
    ours = [line for line in table.splitlines() if line.startswith('| this CPU')]
    assert len(ours) == 2 and f"| {report['table10'][1]['total_ms']:.2f} |" in ours[1]
    assert 'Transport overhead' in table and 'Transport overhead' in bench.output   # printed too
    assert (tmp_path / 'latency.png').read_bytes().startswith(PNG_SIGNATURE)
