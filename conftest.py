"""Fixtures for every package's tests (pytest runs from the workspace root)."""
from __future__ import annotations

import pytest

from weed_common.testing import reserved_domain_id, ros_env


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
