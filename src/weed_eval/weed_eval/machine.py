"""The machine a measurement ran on, for the reports: CPU model and the load beside the run."""
from __future__ import annotations

import os
from pathlib import Path


def cpu_model() -> str:
    try:
        lines = Path('/proc/cpuinfo').read_text().splitlines()
    except OSError:
        return 'unknown'
    return next((line.split(':', 1)[1].strip() for line in lines if line.startswith('model name')), 'unknown')


def load_average() -> float:
    return round(os.getloadavg()[0], 2)
