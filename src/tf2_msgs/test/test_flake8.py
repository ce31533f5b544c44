"""flake8 (ament_flake8) on every Python file of the package, with the workspace's one configuration."""
from __future__ import annotations

from pathlib import Path

from ament_flake8.main import main_with_errors
import pytest

PACKAGE = Path(__file__).resolve().parents[1]
CONFIG = PACKAGE.parents[1] / 'tools' / 'lint' / 'flake8.ini'


@pytest.mark.flake8
@pytest.mark.linter
def test_flake8():
    rc, errors = main_with_errors(argv=['--config', str(CONFIG), str(PACKAGE)])
    assert rc == 0, f'Found {len(errors)} code style errors / warnings:\n' + '\n'.join(errors)
