"""Closed-loop pointing on the simulator (laser-verify), a few trials at a quarter of the resolution."""
from __future__ import annotations

import numpy as np

from weed_eval.pointing import HIT_RADIUS_M, run


# Measured (320x200), loaded machine: static 3.8, 6.4, 15.8 mm; belt without prediction 27.9, 44.9, 76.4 mm,
# with it 3.9, 16.4, 40.8 mm. Idle machine (fresh clone): without 24.4, 27.2, 45.7 mm, with 4.5, 16.8, 37.9 mm.
# How far the belt moves before the shot depends on the CPU's speed; the middle trial's aim-point error
# (an asymmetric plant) is there either way, so the medians are compared.
def test_static_targets_are_hit_and_prediction_catches_the_belt():
    trials = run(3, 0.25, ('static', 'conveyor'))
    errors = {key: [t.error_m for t in trials if (t.condition, t.predict) == key]
              for key in (('static', True), ('conveyor', False), ('conveyor', True))}
    assert all(len(value) == 3 for value in errors.values())
    assert np.median(errors[('static', True)]) < HIT_RADIUS_M
    # Without prediction the belt carries the plant 20-40 mm on during the response; with it the
    # error is about that of a static target.
    assert np.median(errors[('conveyor', True)]) < min(HIT_RADIUS_M, np.median(errors[('conveyor', False)]))
    assert all(0.0 < t.device_s < 1.0 and t.processing_s > 0.0 for t in trials)
