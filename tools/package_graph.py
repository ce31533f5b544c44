"""Print the workspace's package dependency graph, from what each package's files use.

    ./ws python tools/package_graph.py

For each package in src/: the workspace packages its code uses (imports, lazy ones included, executables
it runs, nodes its graph files start), then those only its tests use. Packages are listed bottom-up (a
package after everything its code uses). Exits 1 if a runtime package's code uses a workspace package
other than weed_common and weed_msgs (an upward or sideways edge).
"""
from __future__ import annotations

from pathlib import Path
import sys

from weed_common.package_check import (CODE, PackageUses, read_manifest, ROS_PACKAGES_BUILT_HERE, RUNTIME_MAY_USE,
                                       RUNTIME_PACKAGES, TEST, workspace_packages)

SRC = Path(__file__).resolve().parents[1] / 'src'


def depth(name: str, edges: dict[str, set[str]], seen: frozenset[str] = frozenset()) -> int:
    """Length of the longest chain of code dependencies below `name` (a cycle is cut where it closes)."""
    below = [depth(d, edges, seen | {name}) + 1 for d in edges[name] if d in edges and d not in seen | {name}]
    return max(below, default=0)


def main() -> int:
    folders = workspace_packages(SRC)
    manifests = {name: read_manifest(folder) for name, folder in folders.items()}
    uses = {name: PackageUses(folder, manifests) for name, folder in folders.items()}
    code = {name: u.workspace_edges(CODE) for name, u in uses.items()}
    tests = {name: u.workspace_edges(TEST) - code[name] for name, u in uses.items()}
    width = max(map(len, folders))
    print(f'{"package":{width}}  -> code uses | tests also use')
    for name in sorted(folders, key=lambda n: (depth(n, code), n)):
        tag = '  (runtime)' if name in RUNTIME_PACKAGES else ''
        used, tested = ', '.join(sorted(code[name])) or '-', ', '.join(sorted(tests[name])) or '-'
        print(f'{name:{width}}  -> {used} | {tested}{tag}')
    wrong = [(name, other) for name in RUNTIME_PACKAGES if name in code
             for other in sorted(code[name] - set(RUNTIME_MAY_USE) - ROS_PACKAGES_BUILT_HERE)]
    for name, other in wrong:
        print(f'upward or sideways: {name} -> {other} (a runtime package may use only '
              f'{", ".join(RUNTIME_MAY_USE)})', file=sys.stderr)
    return 1 if wrong else 0


if __name__ == '__main__':
    sys.exit(main())
