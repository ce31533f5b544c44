"""Fixtures of this package's tests."""
from pathlib import Path

import pytest

from weed_bag.testing import BUNDLED_BAG


@pytest.fixture
def bundled_bag() -> Path:
    assert (BUNDLED_BAG / 'metadata.yaml').is_file(), 'the bundled bag is missing; run bags/make_cones_bag.py'
    return BUNDLED_BAG
