"""The CPU time of a graph's node processes over a run, read from /proc: who uses the cores.

A stage's own compute time says how long it took, not what it cost the machine: on a CPU with
fewer cores than busy processes every stage also waits for the others. `CpuSampler` reads each
node's user + system time (all its threads) while the graph runs; `usage_between` says how much
of it each node used between two instants of the run (for pipeline-bench: its first and last
frame out), as shares of one core.
"""
from __future__ import annotations

from bisect import bisect_left
import os
import threading
import time
from typing import Callable

CLOCK_TICKS = os.sysconf('SC_CLK_TCK')


def process_cpu_s(pid: int) -> float | None:
    """User + system CPU seconds of a process so far, or None once it is gone (Linux)."""
    try:
        with open(f'/proc/{pid}/stat') as stat:
            fields = stat.read().rpartition(')')[2].split()
    except OSError:
        return None
    return (int(fields[11]) + int(fields[12])) / CLOCK_TICKS   # utime, stime (fields 14 and 15 of stat)


def machine_busy_cpu_s() -> float:
    """CPU seconds all cores have spent busy (not idle, not waiting for I/O) since boot (Linux)."""
    with open('/proc/stat') as stat:
        ticks = [int(v) for v in stat.readline().split()[1:]]
    idle, iowait = ticks[3], ticks[4]
    return (sum(ticks[:8]) - idle - iowait) / CLOCK_TICKS   # user .. steal; guest time is inside user


MACHINE = '(the whole machine)'


class CpuSampler:
    """Samples the CPU time of the processes `pids()` names (node -> pid) every `period_s`, in a thread.

    Also the machine's, as the node `MACHINE`: what else ran beside the graph.
    """

    def __init__(self, pids: Callable[[], dict[str, int]], period_s: float = 0.5) -> None:
        self._pids = pids
        self._period_s = period_s
        # (node, pid) -> [(wall clock ns, CPU s)]: a restarted node is a new process with its own count.
        self.samples: dict[tuple[str, int], list[tuple[int, float]]] = {}
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)

    def sample(self) -> None:
        now_ns = time.time_ns()
        self.samples.setdefault((MACHINE, 0), []).append((now_ns, machine_busy_cpu_s()))
        for node, pid in self._pids().items():
            cpu_s = process_cpu_s(pid)
            if cpu_s is not None:
                self.samples.setdefault((node, pid), []).append((now_ns, cpu_s))

    def _run(self) -> None:
        while not self._stop.wait(self._period_s):
            self.sample()

    def start(self) -> CpuSampler:
        self._thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        self._thread.join()


def _cpu_at(series: list[tuple[int, float]], at_ns: int) -> float:
    """A process's CPU seconds at `at_ns`, interpolated between samples (its first before them, its last after)."""
    times = [t for t, _ in series]
    i = bisect_left(times, at_ns)
    if i == 0:
        return series[0][1]
    if i == len(series):
        return series[-1][1]
    (t0, c0), (t1, c1) = series[i - 1], series[i]
    return c0 + (c1 - c0) * (at_ns - t0) / (t1 - t0)


def usage_between(samples: dict[tuple[str, int], list[tuple[int, float]]], start_ns: int,
                  end_ns: int) -> dict[str, float]:
    """Each node's CPU seconds between two wall-clock instants, all its processes together.

    A process first sampled inside the span counts from its first sample: what it used before (its start
    up) is left out, as is anything after its last sample.
    """
    if end_ns <= start_ns:
        raise ValueError('the span must end after it starts')
    used: dict[str, float] = {}
    for (node, _pid), series in samples.items():
        first = max(start_ns, series[0][0])
        if first >= end_ns:
            continue
        used[node] = used.get(node, 0.0) + _cpu_at(series, end_ns) - _cpu_at(series, first)
    return used
