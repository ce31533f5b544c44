"""The package.xml checker on a small made-up workspace: what it finds wrong and what it accepts."""
from __future__ import annotations

from pathlib import Path

from weed_common.package_check import check_package

MANIFEST = """<?xml version="1.0"?>
<package format="3">
  <name>{name}</name>
  <version>0.1.0</version>
  <description>a package of the test</description>
  <maintainer email="test@example.com">test</maintainer>
  <license>Apache-2.0</license>
  {dependencies}
  <export><build_type>ament_python</build_type></export>
</package>
"""


def package(src: Path, name: str, dependencies: dict[str, list[str]], files: dict[str, str]) -> Path:
    """A package `name` in `src` with these <tag>key</tag> dependencies and files (path -> text)."""
    folder = src / name
    (folder / name).mkdir(parents=True)
    (folder / name / '__init__.py').write_text('')
    lines = [f'<{tag}>{key}</{tag}>' for tag, keys in dependencies.items() for key in keys]
    (folder / 'package.xml').write_text(MANIFEST.format(name=name, dependencies='\n  '.join(lines)))
    for relative, text in files.items():
        (folder / relative).parent.mkdir(parents=True, exist_ok=True)
        (folder / relative).write_text(text)
    return folder


def messages(folder: Path) -> list[str]:
    return [str(p) for p in check_package(folder)]


def test_a_package_that_declares_what_it_uses_passes(tmp_path):
    package(tmp_path, 'weed_common', {'exec_depend': ['python3-numpy']}, {'weed_common/a.py': 'import numpy\n'})
    folder = package(tmp_path, 'localizer', {
        'exec_depend': ['rclpy', 'sensor_msgs', 'weed_common', 'python3-numpy'],
        'test_depend': ['python3-pytest', 'python3-yaml'],
    }, {
        'localizer/node.py': ('import os\nimport numpy as np\nfrom rclpy.node import Node\n'
                              'from sensor_msgs.msg import Image\nfrom weed_common.a import x\nfrom . import b\n'
                              'from localizer.node import Node as Same\n'),
        'test/test_node.py': 'import yaml\nimport numpy\nfrom helpers import h\n',
        'test/helpers.py': '',
        'setup.py': 'from setuptools import setup\n',
    })
    assert messages(folder) == []


def test_an_undeclared_import_and_an_unused_dependency_are_reported(tmp_path):
    folder = package(tmp_path, 'wls_refiner', {'exec_depend': ['python3-numpy', 'python3-scipy']}, {
        'wls_refiner/solve.py': 'import numpy\n\n\ndef fast():\n    import numba  # lazy, still a dependency\n',
        'test/test_solve.py': 'import pytest\n',
    })
    assert messages(folder) == [
        'undeclared: wls_refiner/solve.py:5 imports numba: no <exec_depend>python3-numba</exec_depend>',
        'undeclared: test/test_solve.py:1 imports pytest: no <test_depend>python3-pytest</test_depend>',
        'unused: <exec_depend>python3-scipy</exec_depend>: nothing in the package uses it',
    ]


def test_a_code_dependency_that_only_tests_use_should_be_a_test_depend(tmp_path):
    folder = package(tmp_path, 'laser_driver', {'exec_depend': ['python3-yaml'], 'test_depend': ['python3-pytest']},
                     {'test/test_node.py': 'import yaml\n'})
    assert messages(folder) == ['test only: <exec_depend>python3-yaml</exec_depend> is used only by tests '
                                '(test/test_node.py:1 imports yaml): make it a test_depend']


def test_an_unknown_third_party_module_is_reported_not_ignored(tmp_path):
    folder = package(tmp_path, 'weed_eval', {}, {'weed_eval/a.py': 'import somethingnew.sub\n'})
    [problem] = messages(folder)
    assert problem.startswith('unknown: weed_eval/a.py:1 imports somethingnew: not a workspace, ROS')


def test_a_runtime_package_may_not_depend_on_the_simulator_or_the_evaluation(tmp_path):
    package(tmp_path, 'weed_sim', {}, {})
    package(tmp_path, 'weed_eval', {'exec_depend': ['laser_driver']}, {'weed_eval/a.py': 'import laser_driver\n'})
    folder = package(tmp_path, 'laser_driver', {'exec_depend': ['weed_sim'], 'test_depend': ['weed_eval']}, {
        'laser_driver/a.py': 'def f():\n    from weed_sim import scene\n',
        'test/test_a.py': 'import weed_eval\n',
    })
    assert messages(folder) == [
        'upward: laser_driver/a.py:2 imports weed_sim: a runtime package may depend only on weed_common, '
        'weed_msgs and itself',
        'cycle: laser_driver uses weed_eval, which depends on it (weed_eval -> laser_driver): colcon cannot '
        'order them',
    ]


def test_executables_run_graph_nodes_and_message_fields_are_uses(tmp_path):
    for name in ('weed_bag', 'weed_common', 'weed_detector'):
        package(tmp_path, name, {}, {})
    folder = package(tmp_path, 'weed_bringup', {'exec_depend': ['weed_detector', 'weed_common'],
                                                'test_depend': ['weed_bag', 'std_msgs']}, {
        'config/replay.graph.yaml': 'nodes:\n  - name: detector\n    package: weed_detector\n',
        'weed_bringup/main.py': "from weed_common.ament import find_executable\nfind_executable('weed_bag', 'bag')\n",
        # A type name justifies a declared dependency; a made-up one demands nothing.
        'test/test_relay.py': "TYPES = ['std_msgs/msg/String', 'alien_msgs/msg/Thing']\n",
        'msg/Target.msg': 'std_msgs/Header header\ngeometry_msgs/Point[] points\nfloat32 score\n',
    })
    assert messages(folder) == [
        "undeclared: weed_bringup/main.py:2 find_executable('weed_bag'): no <exec_depend>weed_bag</exec_depend>",
        'undeclared: msg/Target.msg:2 a field type of it: no <depend>geometry_msgs</depend>',
        'undeclared: msg/Target.msg:1 a field type of it: no <depend>std_msgs</depend>',
        'unused: <test_depend>weed_bag</test_depend>: no test uses it',
    ]
