"""What the robot installs: the detector node runs our YOLO models without torchvision or the simulator."""
from __future__ import annotations

import subprocess
import sys

BLOCKED = ('torchvision', 'weed_sim', 'weed_eval', 'pycocotools', 'matplotlib')


def test_the_detector_node_imports_without_torchvision_the_simulator_or_the_tools():
    code = (f'import sys; [sys.modules.__setitem__(m, None) for m in {BLOCKED!r}]; '
            'import weed_detector.node, weed_detector.checkpoint, weed_detector.inference')
    result = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True, timeout=120)
    assert result.returncode == 0, result.stderr
