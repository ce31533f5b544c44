"""PEP 257 docstring conventions (ament_pep257) on every Python file of the package, with the workspace's settings."""
from __future__ import annotations

import configparser
from pathlib import Path

from ament_pep257.main import main
import pytest

PACKAGE = Path(__file__).resolve().parents[1]
SETTINGS = PACKAGE.parents[1] / 'tools' / 'lint' / 'pep257.ini'


@pytest.mark.linter
@pytest.mark.pep257
def test_pep257():
    settings = configparser.ConfigParser()
    settings.read_string(SETTINGS.read_text())
    rc = main(argv=[str(PACKAGE), '--add-ignore', *settings['pep257']['add-ignore'].split()])
    assert rc == 0, 'Found code style errors / warnings'
