"""Whether a package's package.xml says the truth: its declared dependencies against what its files use.

ROS-free (standard library only). For one package directory of the workspace it reads `package.xml`
(`depend`, `exec_depend`, `build_depend`, `test_depend`; `buildtool_depend` is the build system's and not
checked) and finds what the package uses:

- the imports of its Python code, lazy ones inside functions included (the package's modules, `launch/`
  and any other file it ships count as code, `test/` as tests, `setup.py` not at all);
- `find_executable('PKG', ...)` calls with a literal package name (a test or tool that runs another
  package's executable), `get_package_share_directory('PKG')` ones (its installed resources), and
  `package: PKG` keys in its YAML files (the nodes a graph file starts);
- the field types of its `msg/`, `srv/` and `action/` definitions.

Weaker evidence justifies a declared dependency without demanding one: interface type names in code and
YAML (`'sensor_msgs/msg/Image'`, resolved at run time, or only a parameter value, or a made-up type a
test feeds to a tool) and `'package': 'PKG'` entries or `package='PKG'` arguments in Python (a graph node
built in code).

Each import maps to a ROS package key: workspace packages and ROS packages by name (an import of
`X.msg`, `X.srv` or `X.action` names the interface package X), third-party modules by THIRD_PARTY
(rosdep keys; pip-only ones by rosdep's `-pip` convention), the standard library to nothing. A module in
none of these is reported, not ignored: add it to THIRD_PARTY.
"""
from __future__ import annotations

import ast
from collections.abc import Iterable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
import re
import sys
import xml.etree.ElementTree as ElementTree

# Third-party Python modules: import name -> rosdep key.
THIRD_PARTY = {
    'cv2': 'python3-opencv',
    'matplotlib': 'python3-matplotlib',
    'numba': 'python3-numba',
    'numpy': 'python3-numpy',
    'PIL': 'python3-pil',
    'pytest': 'python3-pytest',
    'scipy': 'python3-scipy',
    'serial': 'python3-serial',
    'skimage': 'python3-skimage',
    'torch': 'python3-torch',
    'torchvision': 'python3-torchvision',
    'tqdm': 'python3-tqdm',
    'websockets': 'python3-websockets',
    'yaml': 'python3-yaml',
    # Only on PyPI: rosdep's `-pip` keys.
    'depthai': 'python3-depthai-pip',
    'foxglove': 'python3-foxglove-sdk-pip',
    'mcap': 'python3-mcap-pip',
    'mcap_ros2': 'python3-mcap-ros2-pip',
    'moderngl': 'python3-moderngl-pip',
    'onnx': 'python3-onnx-pip',
    'onnxruntime': 'python3-onnxruntime-pip',
    'pycocotools': 'python3-pycocotools-pip',
    'rosbags': 'python3-rosbags-pip',
}
# Modules imported only where they are installed, never declared: a tool compares against them when present.
OPTIONAL_IMPORTS = {
    'ultralytics': 'weed-detector bench runs YOLOv8n beside ours where it is installed (not a dependency)',
}
# ROS Python packages that are not interface packages (the import name is the package name).
ROS_PYTHON_PACKAGES = frozenset({
    'ament_flake8', 'ament_index_python', 'ament_pep257', 'launch', 'launch_ros', 'rclpy', 'rosidl_runtime_py',
})
INTERFACE_KINDS = ('msg', 'srv', 'action')
# Dependencies declared with nothing in the package's files to show for them, and why that is right.
WITHOUT_IMPORT = {
    'rosidl_default_runtime': 'an interface package needs the runtime of its generated code',
    'python3-pytest': 'the test runner, imported or not',
}
# The packages that run on the robot, and what their code may depend on in the workspace besides itself.
RUNTIME_PACKAGES = ('weed_detector', 'stereo_depth', 'wls_refiner', 'localizer', 'laser_driver')
RUNTIME_MAY_USE = ('weed_common', 'weed_msgs')
# ROS packages a system install has, built in the workspace only because PyPI lacks them: not one of its layers.
ROS_PACKAGES_BUILT_HERE = frozenset({'tf2_msgs'})

INTERFACE_NAME = re.compile(r'([a-z][a-z0-9_]*)/(?:msg|srv|action)/[A-Z][A-Za-z0-9]*')
GRAPH_PACKAGE = re.compile(r'^\s*(?:-\s+)?package:\s*[\'"]?([A-Za-z][A-Za-z0-9_]*)[\'"]?\s*(?:#.*)?$', re.MULTILINE)
INTERFACE_FIELD = re.compile(r'^\s*([a-z][a-z0-9_]*)/[A-Z][A-Za-z0-9]*(?:\[[^\]]*\])?\s', re.MULTILINE)
RESOURCE_CALLS = ('find_executable', 'get_package_share_directory', 'get_package_prefix')

CODE, TEST, INTERFACE = 'code', 'test', 'interface'


@dataclass(frozen=True)
class Use:
    """One use of a dependency: where, and how (an import, an executable run, a graph node, ...)."""

    key: str
    scope: str          # CODE, TEST or INTERFACE (a msg/srv/action definition)
    where: str          # file:line relative to the package
    how: str
    weak: bool = False  # justifies a declaration, does not demand one


@dataclass(frozen=True)
class Problem:
    """One way in which package.xml does not say the truth."""

    kind: str           # 'undeclared', 'unknown', 'unused', 'test only', 'upward', 'cycle'
    message: str

    def __str__(self) -> str:
        return f'{self.kind}: {self.message}'


@dataclass
class Manifest:
    """What a package.xml declares (buildtool_depend left out)."""

    name: str
    run: set[str] = field(default_factory=set)        # exec_depend and depend (colcon's run category)
    build: set[str] = field(default_factory=set)      # build_depend and depend
    test: set[str] = field(default_factory=set)       # test_depend
    declared: list[tuple[str, str]] = field(default_factory=list)   # (tag, key) as written


def read_manifest(package_dir: Path) -> Manifest:
    root = ElementTree.parse(package_dir / 'package.xml').getroot()
    manifest = Manifest(name=(root.findtext('name') or '').strip())
    for element in root:
        key = (element.text or '').strip()
        if element.tag in ('depend', 'exec_depend', 'run_depend'):
            manifest.run.add(key)
        if element.tag in ('depend', 'build_depend'):
            manifest.build.add(key)
        if element.tag == 'test_depend':
            manifest.test.add(key)
        if element.tag in ('depend', 'exec_depend', 'run_depend', 'build_depend', 'test_depend'):
            manifest.declared.append((element.tag, key))
    return manifest


def workspace_packages(src: Path) -> dict[str, Path]:
    """Name -> directory of every package in a workspace's `src` folder."""
    return {read_manifest(p.parent).name: p.parent for p in sorted(src.glob('*/package.xml'))}


def own_modules(package_dir: Path) -> set[str]:
    """Top-level module names the package itself provides: its module folders, and its tests' helpers."""
    names = {p.parent.name for p in package_dir.glob('*/__init__.py')}
    names |= {p.stem for p in package_dir.glob('*.py')} - {'setup'}
    names |= {p.stem for p in (package_dir / 'test').glob('*.py')}
    return names | {read_manifest(package_dir).name}


def python_files(package_dir: Path) -> Iterator[tuple[Path, str]]:
    """(file, CODE or TEST) for every Python file of the package except setup.py."""
    for path in sorted(package_dir.rglob('*.py')):
        relative = path.relative_to(package_dir)
        hidden = any(part.startswith('.') or part == '__pycache__' for part in relative.parts)
        if relative == Path('setup.py') or hidden:
            continue
        yield path, TEST if relative.parts[0] == 'test' else CODE


class PackageUses:
    """Every use of a dependency in one package's files."""

    def __init__(self, package_dir: Path, workspace: dict[str, Manifest]) -> None:
        self.package_dir = package_dir
        self.name = read_manifest(package_dir).name
        self.workspace = set(workspace)
        self.own = own_modules(package_dir)
        self.uses: list[Use] = []
        self.unknown: list[Use] = []     # imports mapped to no key
        for path, scope in python_files(package_dir):
            self._scan_python(path, scope)
        for path in sorted(package_dir.rglob('*.yaml')):
            scope = TEST if path.relative_to(package_dir).parts[0] == 'test' else CODE
            self._scan_yaml(path, scope)
        for kind in INTERFACE_KINDS:
            for path in sorted((package_dir / kind).glob(f'*.{kind}')):
                self._scan_interface(path)

    def keys(self, scope: str, *, weak: bool = False) -> set[str]:
        """Keys used in `scope`: by strong evidence only, or (weak) by any."""
        return {u.key for u in self.uses if u.scope == scope and (weak or not u.weak)}

    def first(self, key: str, scope: str) -> Use:
        return min((u for u in self.uses if u.key == key and u.scope == scope), key=lambda u: u.weak)

    def workspace_edges(self, scope: str) -> set[str]:
        """Workspace packages (besides itself) this package uses in CODE or TEST."""
        return (self.keys(scope) & self.workspace) - {self.name}

    def _add(self, key: str, scope: str, path: Path, line: int, how: str, *, weak: bool = False) -> None:
        if key != self.name:
            self.uses.append(Use(key, scope, f'{path.relative_to(self.package_dir)}:{line}', how, weak))

    def _scan_python(self, path: Path, scope: str) -> None:
        tree = ast.parse(path.read_text(), filename=str(path))
        for node in ast.walk(tree):
            if isinstance(node, ast.Import):
                for alias in node.names:
                    self._add_import(alias.name, scope, path, node.lineno)
            elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                for alias in node.names:   # `from sensor_msgs import msg` names the interface package too
                    self._add_import(f'{node.module}.{alias.name}', scope, path, node.lineno)
            elif isinstance(node, ast.Call):
                self._scan_call(node, scope, path)
            elif isinstance(node, ast.Dict):
                for key, value in zip(node.keys, node.values):
                    if _literal(key) == 'package' and _literal(value):
                        self._add(_literal(value), scope, path, node.lineno, "names it as a node's package", weak=True)
            elif isinstance(node, ast.Constant) and isinstance(node.value, str):
                match = INTERFACE_NAME.fullmatch(node.value)
                if match:
                    self._add(match.group(1), scope, path, node.lineno, f"names the type '{node.value}'", weak=True)

    def _scan_call(self, node: ast.Call, scope: str, path: Path) -> None:
        function = node.func.attr if isinstance(node.func, ast.Attribute) else getattr(node.func, 'id', None)
        for keyword in node.keywords:
            if keyword.arg == 'package' and _literal(keyword.value):
                self._add(_literal(keyword.value), scope, path, node.lineno, "names it as a node's package", weak=True)
        first = _literal(node.args[0]) if node.args else None
        if first and function in RESOURCE_CALLS:
            self._add(first, scope, path, node.lineno, f"{function}('{first}')")
        elif first and function in ('import_module', '__import__'):
            self._add_import(first, scope, path, node.lineno)

    def _add_import(self, dotted: str, scope: str, path: Path, line: int) -> None:
        parts = dotted.split('.')
        top = parts[0]
        if top in self.own or top in sys.stdlib_module_names or top in OPTIONAL_IMPORTS:
            return
        if top in self.workspace or top in ROS_PYTHON_PACKAGES or (len(parts) > 1 and parts[1] in INTERFACE_KINDS):
            key = top
        elif top in THIRD_PARTY:
            key = THIRD_PARTY[top]
        else:
            self.unknown.append(Use(top, scope, f'{path.relative_to(self.package_dir)}:{line}', f'imports {top}'))
            return
        self._add(key, scope, path, line, f'imports {top}')

    def _scan_yaml(self, path: Path, scope: str) -> None:
        text = path.read_text()
        for match in GRAPH_PACKAGE.finditer(text):
            self._add(match.group(1), scope, path, _line_of(text, match.start(1)), 'starts a node of it')
        for match in INTERFACE_NAME.finditer(text):
            self._add(match.group(1), scope, path, _line_of(text, match.start()), f"names the type '{match.group()}'",
                      weak=True)

    def _scan_interface(self, path: Path) -> None:
        text = path.read_text()
        for match in INTERFACE_FIELD.finditer(text):
            self._add(match.group(1), INTERFACE, path, _line_of(text, match.start(1)), 'a field type of it')


def _literal(node: ast.expr | None) -> str | None:
    """The value of a string literal, else None."""
    return node.value if isinstance(node, ast.Constant) and isinstance(node.value, str) else None


def _line_of(text: str, offset: int) -> int:
    return text.count('\n', 0, offset) + 1


def run_closure(start: Iterable[str], manifests: dict[str, Manifest]) -> dict[str, list[str]]:
    """Workspace packages reachable through declared exec dependencies (colcon's `run` category), with a path."""
    paths = {name: [name] for name in start if name in manifests}
    queue = list(paths)
    while queue:
        name = queue.pop()
        for dependency in sorted(manifests[name].run & manifests.keys()):
            if dependency not in paths:
                paths[dependency] = [*paths[name], dependency]
                queue.append(dependency)
    return paths


def check_package(package_dir: Path) -> list[Problem]:
    """Every way in which the package.xml in `package_dir` (a package of a workspace's src/) is wrong."""
    package_dir = package_dir.resolve()
    manifests = {name: read_manifest(directory) for name, directory in workspace_packages(package_dir.parent).items()}
    manifest = manifests[read_manifest(package_dir).name]
    found = PackageUses(package_dir, manifests)
    code, test, interface = found.keys(CODE), found.keys(TEST), found.keys(INTERFACE)
    code_or_weak, test_or_weak = found.keys(CODE, weak=True), found.keys(TEST, weak=True)
    problems = [Problem('unknown', f'{u.where} {u.how}: not a workspace, ROS, standard-library or known '
                                   'third-party module (add it to THIRD_PARTY in weed_common.package_check)')
                for u in found.unknown]
    for key in sorted(code - manifest.run):
        use = found.first(key, CODE)
        problems.append(Problem('undeclared', f'{use.where} {use.how}: no <exec_depend>{key}</exec_depend>'))
    for key in sorted(test - code - manifest.run - manifest.test):
        use = found.first(key, TEST)
        problems.append(Problem('undeclared', f'{use.where} {use.how}: no <test_depend>{key}</test_depend>'))
    for key in sorted(interface - (manifest.build & manifest.run)):
        use = found.first(key, INTERFACE)
        problems.append(Problem('undeclared', f'{use.where} {use.how}: no <depend>{key}</depend>'))
    for tag, key in manifest.declared:
        if key in WITHOUT_IMPORT:
            continue
        if tag == 'test_depend':
            if key not in test_or_weak:
                problems.append(Problem('unused', f'<{tag}>{key}</{tag}>: no test uses it'))
            elif key in manifest.run:
                problems.append(Problem('unused', f'<{tag}>{key}</{tag}>: already an exec dependency'))
        elif tag == 'build_depend' and key not in interface:
            problems.append(Problem('unused', f'<{tag}>{key}</{tag}>: no interface definition uses it'))
        elif tag != 'build_depend' and key not in code_or_weak | interface:
            if key in test_or_weak:
                use = found.first(key, TEST)
                problems.append(Problem('test only', f'<{tag}>{key}</{tag}> is used only by tests ({use.where} '
                                                     f'{use.how}): make it a test_depend'))
            else:
                problems.append(Problem('unused', f'<{tag}>{key}</{tag}>: nothing in the package uses it'))
    if manifest.name in RUNTIME_PACKAGES:
        allowed = {*RUNTIME_MAY_USE, *ROS_PACKAGES_BUILT_HERE, manifest.name}
        for key in sorted(found.workspace_edges(CODE) - allowed):
            use = found.first(key, CODE)
            problems.append(Problem('upward', f'{use.where} {use.how}: a runtime package may depend only on '
                                              f'{", ".join(RUNTIME_MAY_USE)} and itself'))
        for key in sorted((manifest.run & manifests.keys()) - allowed - found.workspace_edges(CODE)):
            problems.append(Problem('upward', f'<exec_depend>{key}</exec_depend>: a runtime package may depend only '
                                              f'on {", ".join(RUNTIME_MAY_USE)} and itself'))
    declared = (manifest.run | manifest.build | manifest.test) & manifests.keys()
    used = found.workspace_edges(CODE) | found.workspace_edges(TEST) | (interface & manifests.keys()) | declared
    for key, path in sorted(run_closure(used, manifests).items()):
        if key == manifest.name:
            problems.append(Problem('cycle', f'{manifest.name} uses {path[0]}, which depends on it '
                                             f'({" -> ".join(path)}): colcon cannot order them'))
    return problems


def report(problems: list[Problem]) -> str:
    return '\n'.join(str(p) for p in problems)
