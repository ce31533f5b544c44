"""package.xml says the truth: it declares every dependency the package's files use, and nothing more."""
from __future__ import annotations

from pathlib import Path

from weed_common.package_check import check_package, report

PACKAGE = Path(__file__).resolve().parents[1]


def test_package_xml_declares_what_the_package_uses():
    problems = check_package(PACKAGE)
    assert not problems, f'{PACKAGE.name}/package.xml is wrong:\n{report(problems)}'
