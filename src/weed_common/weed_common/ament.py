"""Where ROS tools look for a package's executables: `<prefix>/lib/<package>/` on AMENT_PREFIX_PATH."""
from __future__ import annotations

import os
from pathlib import Path


def find_executable(package: str, executable: str) -> Path:
    """`<prefix>/lib/<package>/<executable>` on AMENT_PREFIX_PATH, as `ros2 run` finds it."""
    prefixes = [Path(p) for p in os.environ.get('AMENT_PREFIX_PATH', '').split(os.pathsep) if p]
    package_dirs = [p / 'lib' / package for p in prefixes if (p / 'lib' / package).is_dir()]
    known = [p for p in prefixes if (p / 'share' / 'ament_index' / 'resource_index' / 'packages' / package).exists()]
    for directory in package_dirs:
        candidate = directory / executable
        if candidate.is_file() and os.access(candidate, os.X_OK):
            return candidate
    if not known and not package_dirs:
        raise FileNotFoundError(f"package '{package}' is not installed (not on AMENT_PREFIX_PATH)")
    available = sorted({f.name for d in package_dirs for f in d.iterdir() if os.access(f, os.X_OK)})
    hint = f"; it has: {', '.join(available)}" if available else ''
    raise FileNotFoundError(f"package '{package}' has no executable '{executable}'{hint}")
