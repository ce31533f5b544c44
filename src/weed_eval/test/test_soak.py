"""Load: the `soak` command replays the bundled bag looped at 5x the camera's rate.

The lighter 2x load is left to the command: it took as long and found nothing 5x does not.

Through the whole graph: memory flat, queues bounded, nothing lost by the recorder. Each run under
2 minutes here; its table is printed (pytest -s shows it).
"""
from __future__ import annotations

import json
import time

import pytest

from weed_bringup.frame_gate import PARAMETERS as GATE_PARAMETERS
from weed_bringup.pipeline import pipeline_graph, PipelineOptions
from weed_common.ament import find_executable
from weed_common.testing import Process
from weed_eval.fault_injection import theil_sen_slope

SOAK_S = 60
SAMPLE_PERIOD_S = 2
SOAK_TIMEOUT_S = 420.0
# Memory: the robust (Theil-Sen) growth rate of each process's RSS over the second half of the soak. In
# the first minute every process settles (allocator arenas, DDS buffers, the recorder's MCAP index), which
# over a 60 s soak a rate of the whole run would count as growth; a leak keeps its rate after that. A node
# keeping each admitted 320x200 frame would grow by about 0.19 MB x 4 frames/s = 45 MB/min. The rate is
# the smaller of the two quarters' (`sustained_slope`): one late allocation (a 2.6 MB step of the frame
# gate at 48 s, once) lifts one quarter's level only, where a leak grows through both.
MAX_TREND_MB_PER_MIN = 5.0
# The instrument, not a pipeline node: an MCAP writer keeps its chunk and message indexes in memory until
# the bag is closed, so the recorder grows with the recording by design; only MAX_GROWTH_MB bounds it.
RECORDER = 'bag_recorder'
# Whatever the machine does, no process may end the soak this much above its start.
MAX_GROWTH_MB = 120.0
GATE_LIMIT = next(spec.default for spec in GATE_PARAMETERS if spec.name == 'max_in_flight')   # the robot's


def sustained_slope(samples: list[tuple[float, float]]) -> float:
    """The smaller Theil-Sen slope of the samples' two halves: growth that goes on through the window."""
    half = len(samples) // 2
    return min(theil_sen_slope(samples[:half]), theil_sen_slope(samples[half:]))


def test_a_single_step_is_not_a_trend_but_steady_growth_is():
    times = [30.0 + 2 * k for k in range(16)]
    step = [(t, 132_000 + (2_600 if t >= 48 else 0)) for t in times]
    leak = [(t, 132_000 + 100 * (t - 30)) for t in times]   # 5.9 MB/min
    assert sustained_slope(step) == 0.0
    assert 60 * sustained_slope(leak) / 1024 > MAX_TREND_MB_PER_MIN


@pytest.mark.parametrize('rate', [5])
def test_soak_keeps_memory_flat_queues_bounded_and_the_recording_whole(env, tmp_path, rate, monkeypatch):
    started = time.monotonic()
    soak = Process([find_executable('weed_eval', 'soak'), '--rate', rate, '--duration', SOAK_S,
                    '--sample-period', SAMPLE_PERIOD_S, '--output', tmp_path], env)
    status = soak.wait(SOAK_TIMEOUT_S)
    assert (tmp_path / 'soak.json').is_file(), soak.output[-5000:]
    report = json.loads((tmp_path / 'soak.json').read_text())
    print(f"\n{(tmp_path / 'soak.md').read_text()}(soak at {rate}x took {time.monotonic() - started:.0f} s)")
    assert status == 0 and report['status'] == 0 and report['restarted'] == [], soak.output[-3000:]

    # The player kept the rate, the stages could not: the frame gate dropped captures at the entrance,
    # held at most its limit of frames inside, and the latency of what came out did not grow.
    assert report['input_rate_fps'] >= 0.8 * 10 * rate
    frames = report['frames']
    assert frames['dropped_at_gate'] > 0 and frames['reached'] > 0
    # Every admitted frame came out, but perhaps the first: on the robot's QoS (best effort) an image
    # subscriber that has just matched may miss its first message (seen once, at the detector).
    assert frames['lost_inside'] == int(frames['first_admitted_lost'])
    assert 1 <= report['gate_in_flight_max'] <= GATE_LIMIT
    assert report['latency_trend']['grew'] is False

    # Memory flat, per process: every process of the graph.
    for name in ('WEEDBOT_BAG', 'WEEDBOT_OUTPUT', 'WEEDBOT_RATE'):    # pipeline_graph sets them
        monkeypatch.setenv(name, '')
    graph = pipeline_graph(PipelineOptions(output=tmp_path, bag=tmp_path))
    assert {row['node'] for row in report['rss']} == {node.name for node in graph.nodes}
    for row in report['rss']:
        assert row['samples'] >= SOAK_S // SAMPLE_PERIOD_S - 2, row
        settled = [(t, kb) for t, kb in report['rss_samples'][row['node']] if t >= SOAK_S / 2]
        if row['node'] != RECORDER:
            assert 60 * sustained_slope(settled) / 1024 <= MAX_TREND_MB_PER_MIN, (row, settled)
        assert (row['end_kb'] - row['start_kb']) / 1024 <= MAX_GROWTH_MB, row

    # Nothing lost by the recorder: each pipeline topic holds as many messages as its publisher counted,
    # and the bag everything the recorder received.
    for row in report['messages']:
        assert row['published'] and row['lost'] == 0, row
    assert report['recorder']['received'] == report['recorder']['recorded']
