"""pipeline-bench on the bundled conveyor bag, looped: Table 10, and throughput and latency apart."""
from __future__ import annotations

import json

from weed_bag.reader import BagReader
from weed_bag.recorder import HEADER_TYPE as HEADER
from weed_bag.testing import BUNDLED_BAGS
from weed_common.ament import find_executable
from weed_common.cdr import header_stamp_ns
from weed_common.testing import Process

PNG_SIGNATURE = b'\x89PNG\r\n\x1a\n'


def test_pipeline_bench_reports_stage_times_throughput_and_latency_over_a_looped_bag(env, tmp_path):
    # A frame a second: on a busy 2-core CPU most frames get through, so the figures rest on several.
    bench = Process([find_executable('weed_eval', 'pipeline-bench'), '--bag', BUNDLED_BAGS / 'sim_conveyor',
                     '--backend', 'sgbm', '--output', tmp_path, '--rate', '0.1', '--drain', '3', '--loop', '2'], env)
    assert bench.wait(180) == 0, bench.output
    report = json.loads((tmp_path / 'bench.json').read_text())

    frames = report['frames']
    assert frames['played'] == frames['sent_by_the_player'] == 12 and report['passes'] == 2   # the bag's 6 frames twice
    # Played as a camera: each frame stamped with the wall clock as it went out, the images recorded as headers.
    recorded = BagReader(tmp_path / 'bag')
    assert {recorded.topics[t].type for t in ('/stereo/left/image_rect', '/stereo/disparity')} == {HEADER}
    assert '/camera/left/image_rect' not in recorded.topics   # the captures' times from their camera_info
    for message in recorded.messages(['/camera/left/camera_info']):
        assert 0 <= message.log_time_ns - header_stamp_ns(message.data) < 1e9
    capture_s = [frame['capture_s'] for frame in report['per_frame']]
    assert capture_s == sorted(set(capture_s)) and capture_s[-1] > 0.6   # frames of the second pass came through
    assert report['frame_gate'] == {'max_in_flight': 2, 'wait_for_first_stages': True}   # the robot's gate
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
    # Throughput from the completions' receipt times, apart from the latency; the paper's FPS stays 1000 / Total.
    throughput = report['throughput']
    assert throughput['frames_completed'] == frames['reached_targets'] >= 2 and throughput['seconds'] > 0
    assert abs(throughput['frames_per_s'] - (throughput['frames_completed'] - 1) / throughput['seconds']) < 0.02
    assert report['table10'][1]['measured_fps'] == throughput['frames_per_s']
    assert report['table10'][1]['fps'] == round(1000 / report['table10'][1]['total_ms'], 2)
    # Who used the cores from the first frame out to the last: every stage worked, the graph within the machine.
    cpu = report['cpu']
    assert {'detector', 'disparity', 'wls_refiner', 'localizer', 'frame_gate'} <= set(cpu['nodes'])
    assert all(cpu['nodes'][stage]['ms_per_frame_out'] > 0 for stage in ('detector', 'disparity', 'localizer'))
    assert 0 < cpu['graph_cores_busy'] <= 1.1 * cpu['machine_cores_busy'] <= 1.1 * cpu['cores']
    trend = report['latency_trend']
    assert trend['first_third_median_ms'] > 0 and trend['last_third_median_ms'] > 0

    table = (tmp_path / 'table10.md').read_text()
    assert "| FPS = 1000 / Total (the paper's) | measured throughput (frames/s) |" in table
    for paper_row in ('| RTX 4060 (paper) | No WLS | 8.00 | 168.40 | 0.00 | 1.12 | 177.52 | 5.63 | n/a |',
                      '| RTX 4060 (paper) | WLS | 8.00 | 168.40 | 7.85 | 1.12 | 185.37 | 5.39 | n/a |',
                      '| EAT230 (paper) | No WLS | 19.60 | 718.60 | 0.00 | 2.45 | 740.65 | 1.35 | n/a |',
                      '| EAT230 (paper) | WLS | 19.60 | 718.60 | 18.40 | 2.45 | 759.05 | 1.32 | n/a |'):
        assert paper_row in table
    ours = [line for line in table.splitlines() if line.startswith('| this CPU')]
    with_wls = report['table10'][1]
    assert len(ours) == 2 and ours[1].endswith(
        f"| {with_wls['total_ms']:.2f} | {with_wls['fps']:.2f} | {throughput['frames_per_s']:.2f} |")
    for printed in (table, bench.output):
        assert 'Transport overhead' in printed and f"- Throughput: {throughput['frames_per_s']:.2f} frames/s" in printed
        assert '- CPU from the first frame out to the last' in printed
        assert '- End-to-end latency' in printed and '- Latency over the run: median of the first third' in printed
    assert (tmp_path / 'latency.png').read_bytes().startswith(PNG_SIGNATURE)
