"""hop-bench: one image hop between real processes, typed messages against the raw codec."""
from __future__ import annotations

import json

from weed_common.ament import find_executable
from weed_common.testing import Process
from weed_eval.hop_bench import parse_latency, summarise


def test_hop_bench_times_every_mode_on_both_paths(env):
    bench = Process([find_executable('weed_eval', 'hop-bench'), '--size', '64x40', '--frames', '4', '--period',
                     '0.02', '--json'], env)
    assert bench.wait(120) == 0, bench.output
    report = json.loads(bench.output[bench.output.index('{'):])
    assert report['image'] == {'width': 64, 'height': 40, 'encoding': 'rgb8', 'bytes': 64 * 40 * 3}
    for mode in ('typed', 'raw'):
        for path in ('direct', 'relay'):
            figures = report['hops'][mode][path]
            # Best-effort subscriptions may lose a frame on a busy machine, not all of them.
            assert 1 <= figures['received'] <= figures['sent'] == 4, (mode, path, figures)
            assert 0 < figures['median_ms'] <= figures['p95_ms'], (mode, path, figures)
    assert report['freed_memory'] == 'kept (weed_common.memory)'


def test_latencies_are_summarised_per_mode_and_path():
    assert parse_latency('hop-bench latency raw relay 12.500') == (('raw', 'relay'), 12.5)
    assert parse_latency('[INFO] something else') is None
    summary = summarise({('raw', 'direct'): [1.0, 2.0, 3.0, 4.0, 100.0]}, sent=6)
    assert summary['raw']['direct'] == {'median_ms': 3.0, 'p95_ms': 80.8, 'received': 5, 'sent': 6}
    assert summary['typed']['relay'] == {'median_ms': None, 'p95_ms': None, 'received': 0, 'sent': 6}
