"""Closed-loop pointing on the simulator (laser-verify), a few trials at a quarter of the resolution."""
from __future__ import annotations

import numpy as np

from weed_eval.pointing import HIT_RADIUS_M, run


# The driver's controller chooses the most confident plant first: at this quarter resolution the localizer
# measures the aim points of small, half-hidden plants worse, and this is a test of pointing and prediction,
# not of which plant a policy reaches first. How far the belt moves before the shot depends on the CPU's
# speed, and one plant's aim point may be off either way, so the medians are compared.
def test_static_targets_are_hit_and_prediction_catches_the_belt():
    trials = run(3, 0.25, ('static', 'conveyor'), policy='highest_score')
    errors = {key: [t.error_m for t in trials if (t.condition, t.predict) == key]
              for key in (('static', True), ('conveyor', False), ('conveyor', True))}
    assert all(len(value) == 3 for value in errors.values())
    assert np.median(errors[('static', True)]) < HIT_RADIUS_M
    # Without prediction the belt carries the plant on by its speed times the response; with it the
    # error is about that of a static target.
    assert np.median(errors[('conveyor', True)]) < min(HIT_RADIUS_M, np.median(errors[('conveyor', False)]))
    assert all(0.0 < t.device_s < 1.0 and t.processing_s > 0.0 for t in trials)
