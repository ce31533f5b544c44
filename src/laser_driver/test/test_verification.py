"""Closed-loop pointing on the simulator (laser-verify), a few trials at a quarter of the resolution."""
from __future__ import annotations

import numpy as np

from laser_driver.verification import HIT_RADIUS_M, run, summary


# Measured (3 trials each, 320x200): static errors 3.8-15.8 mm; conveyor 21.7-62.3 mm without prediction,
# 4.2-14.7 mm with it; responses 0.27-0.76 s with a training job on the other core.
def test_static_targets_are_hit_and_prediction_catches_the_belt():
    trials = run(2, 0.25, ('static', 'conveyor'))
    rows = {(r['condition'], r['prediction']): r for r in summary(trials)}
    assert rows[('static', True)]['mean_error_mm'] < HIT_RADIUS_M * 1000
    predicted, unpredicted = rows[('conveyor', True)], rows[('conveyor', False)]
    assert predicted['mean_error_mm'] < HIT_RADIUS_M * 1000 < unpredicted['mean_error_mm']
    assert all(0.0 < t.device_s < 1.0 and t.processing_s > 0.0 for t in trials)
    assert np.isfinite([t.error_m for t in trials]).all()
