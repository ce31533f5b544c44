"""Fixtures of the weed_common tests."""
import pytest
import rclpy


@pytest.fixture
def context(ros_domain_id):
    """An rclpy context of the test's own, on its own domain id."""
    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    yield ctx
    rclpy.shutdown(context=ctx)
