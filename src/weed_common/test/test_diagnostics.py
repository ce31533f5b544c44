"""NodeDiagnostics' per-stage compute times: the newest and a rolling median that spans periods."""
from __future__ import annotations

import time

from diagnostic_msgs.msg import DiagnosticArray
import pytest
import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import Parameter

from weed_common.diagnostics import DURATION_WINDOW, NodeDiagnostics


@pytest.fixture
def diagnostics(context):
    node = rclpy.create_node('diagnostics_durations', context=context)
    # A long period: the test takes each status itself, the timer must not end a period in between.
    yield NodeDiagnostics(node, period_s=3600.0)
    node.destroy_node()


def values(diagnostics: NodeDiagnostics) -> dict[str, str]:
    return {v.key: v.value for v in diagnostics.status().values}


def test_duration_reports_the_newest_and_the_median(diagnostics):
    for milliseconds in (30.0, 10.0, 20.0, 500.0, 15.0):
        diagnostics.duration('compute', milliseconds)
    diagnostics.duration('refine', 0.04)
    reported = values(diagnostics)
    assert reported['compute (ms)'] == '15.00'
    assert reported['compute median (ms)'] == '20.00'     # one slow frame does not move it
    assert reported['refine median (ms)'] == '0.04'       # a sub-millisecond stage still reads above 0


def test_the_median_spans_periods_and_forgets_beyond_its_window(diagnostics):
    diagnostics.duration('compute', 100.0)
    values(diagnostics)                                    # a period ends
    reported = values(diagnostics)
    assert reported['compute median (ms)'] == '100.00'    # unlike the latency, not cleared per period
    assert 'latency median (ms)' not in reported
    for _ in range(DURATION_WINDOW):
        diagnostics.duration('compute', 5.0)
    assert values(diagnostics)['compute median (ms)'] == '5.00'


def test_statuses_keep_coming_on_a_replay_clock_that_stands_still(context):
    # use_sim_time with no /clock: the node's clock stays at zero, as with a paused bag.
    node = rclpy.create_node('diagnostics_sim_time', context=context,
                             parameter_overrides=[Parameter('use_sim_time', value=True)])
    try:
        received: list[DiagnosticArray] = []
        node.create_subscription(DiagnosticArray, '/diagnostics', received.append, 10)
        NodeDiagnostics(node, period_s=0.05)
        executor = SingleThreadedExecutor(context=context)
        executor.add_node(node)
        deadline = time.monotonic() + 10.0
        while len(received) < 2 and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.05)
        assert len(received) >= 2 and received[0].status[0].name == '/diagnostics_sim_time'
    finally:
        node.destroy_node()
