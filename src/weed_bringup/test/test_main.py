"""The main command's refusals: each a clear message and a non-zero status, before or instead of a run.

Its replays through the whole graph, and what they find, are test_pipeline_replay's.
"""
from __future__ import annotations

from weed_common.ament import find_executable
from weed_common.testing import Process


def test_live_without_a_camera_fails_naming_the_missing_device(env, tmp_path):
    # A short device search (ms): the camera node gives up after it, and the graph stops with it.
    main = Process([find_executable('weed_bringup', 'main'), '--live', '--output', tmp_path / 'live'],
                   {**env, 'DEPTHAI_SEARCH_TIMEOUT': '500'})
    assert main.wait(120) != 0, main.output
    assert 'no OAK device found' in main.output
    assert 'camera exited with status' in main.output and 'all nodes stopped' in main.output


def test_a_missing_bag_is_a_clear_error(env, tmp_path):
    main = Process([find_executable('weed_bringup', 'main'), '--bag', tmp_path / 'no_such_bag',
                    '--output', tmp_path / 'out'], env)
    assert main.wait(60) == 1
    assert f'main: error: {tmp_path / "no_such_bag"}: no such bag' in main.output
    assert not (tmp_path / 'out').exists()
