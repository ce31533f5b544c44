"""Fixtures for every package's tests (pytest runs from the workspace root)."""
from __future__ import annotations

import os
from pathlib import Path
import sys

import pytest

from weed_common.testing import kill_leftovers, reserved_domain_id, ros_env

# No test process loads triton (torch's GPU kernel compiler, which no test uses). torch imports it with
# torch._dynamo, and it imports that on an optimizer's first step (any training test); triton's LLVM
# in a process where Mesa's llvmpipe is loaded (the simulator's renderer, through moderngl) crashes it
# with a segmentation fault. Without triton, rendering after an optimizer step works in one process.
sys.modules.setdefault('triton', None)


@pytest.fixture(autouse=True)
def no_leftover_processes():
    """Kill node processes a test started and did not stop (a failed assertion skips its stop())."""
    yield
    kill_leftovers()


@pytest.fixture
def ros_domain_id(monkeypatch) -> int:
    """A ROS domain of this test's own, also set for rclpy used inside the test process."""
    with reserved_domain_id() as domain_id:
        monkeypatch.setenv('ROS_DOMAIN_ID', str(domain_id))
        yield domain_id


@pytest.fixture
def env(ros_domain_id) -> dict[str, str]:
    """The environment for node processes a test starts: its own domain, loopback only."""
    return ros_env(ros_domain_id)


@pytest.fixture(scope='session')
def shared_data() -> Path:
    """The real data beside the checkout (`../shared/data`, or $WEEDBOT_SHARED_DATA).

    Tests on it skip, saying so, in a checkout that has no such folder beside it.
    """
    folder = Path(os.environ.get('WEEDBOT_SHARED_DATA', Path(__file__).resolve().parent.parent / 'shared' / 'data'))
    if not folder.is_dir():
        pytest.skip(f'no shared data at {folder} (set WEEDBOT_SHARED_DATA)')
    return folder
