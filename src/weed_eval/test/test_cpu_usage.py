"""The CPU time of a graph's processes over a span of its run, from /proc."""
from __future__ import annotations

import os
import subprocess
import sys
import time

import pytest

from weed_eval.cpu_usage import CpuSampler, MACHINE, process_cpu_s, usage_between


def test_a_busy_process_shows_its_cpu_time_and_a_gone_one_none():
    before = process_cpu_s(os.getpid())
    deadline = time.process_time() + 0.3
    while time.process_time() < deadline:
        pass
    assert process_cpu_s(os.getpid()) - before == pytest.approx(0.3, abs=0.1)
    child = subprocess.Popen([sys.executable, '-c', 'pass'])
    child.wait()
    assert process_cpu_s(child.pid) is None


def test_usage_between_interpolates_and_counts_a_restarted_node_once_per_process():
    s = 1_000_000_000
    samples = {
        ('disparity', 10): [(0, 5.0), (2 * s, 6.0), (4 * s, 7.0)],      # half a core
        ('detector', 11): [(0, 1.0), (4 * s, 1.4)],                     # a tenth; it dies at 4 s
        ('detector', 12): [(3 * s, 2.0), (5 * s, 2.4)],                 # restarted at 3 s: its start-up left out
        (MACHINE, 0): [(0, 100.0), (4 * s, 103.0)],
    }
    used = usage_between(samples, 1 * s, 4 * s)
    assert used['disparity'] == pytest.approx(1.5)
    assert used['detector'] == pytest.approx(0.3 + 0.2)
    assert used[MACHINE] == pytest.approx(2.25)
    assert usage_between(samples, 4 * s, 5 * s)['disparity'] == 0.0   # nothing known after its last sample
    with pytest.raises(ValueError):
        usage_between(samples, 2 * s, 2 * s)


def test_the_sampler_follows_the_processes_it_is_given_while_they_run():
    busy = subprocess.Popen([sys.executable, '-c', 'import time\nt = time.time() + 1.2\nwhile time.time() < t: pass'])
    sampler = CpuSampler(lambda: {'busy': busy.pid} if busy.poll() is None else {}, period_s=0.1).start()
    start_ns = time.time_ns()
    busy.wait()
    time.sleep(0.3)
    sampler.stop()
    used = usage_between(sampler.samples, start_ns, time.time_ns())
    assert 0.5 < used['busy'] < 1.5
    assert used[MACHINE] >= 0.9 * used['busy']
