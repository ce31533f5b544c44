"""Laser-camera calibration: the fit on exact spots, and the whole procedure on the simulator."""
from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from laser_driver.calibration import angle_grid, find_spot, fit, SpotObservation, triangulate
from laser_driver.geometry import PanTiltGeometry
from weed_common.stereo import RectifiedStereo
from weed_eval.laser_calibration import simulated_observations

POSITION = np.array([0.05, -0.01, 0.02])                               # laser origin, camera frame
ROTATION = Rotation.from_euler('xyz', [2.0, -3.0, 1.0], degrees=True).as_matrix()   # laser axes, camera frame
TILT_OFFSET = np.radians(1.5)


def truth_matrix() -> np.ndarray:
    matrix = np.eye(4)
    matrix[:3, :3], matrix[:3, 3] = ROTATION.T, -ROTATION.T @ POSITION
    return matrix


def errors(result) -> tuple[float, float]:
    """Laser origin error (m) and rotation error (degrees) against the truth."""
    origin = np.linalg.norm(np.linalg.inv(result.matrix)[:3, 3] - POSITION)
    rotation = np.degrees(Rotation.from_matrix(result.matrix[:3, :3] @ ROTATION).magnitude())
    return origin, rotation


def test_exact_spots_give_the_exact_transform():
    geometry = PanTiltGeometry(tilt_offset=TILT_OFFSET)
    observations = []
    for pan, tilt in angle_grid((-0.3, 0.3), (-0.3, 0.3), 4):
        for distance in (0.3, 0.4):
            origin, direction = geometry.ray(pan, tilt)
            point_laser = origin + distance * direction
            observations.append(SpotObservation(pan, tilt, ROTATION @ point_laser + POSITION))
    result = fit(observations)
    np.testing.assert_allclose(result.matrix, truth_matrix(), atol=1e-7)
    assert result.tilt_offset == pytest.approx(TILT_OFFSET, abs=1e-8) and result.rms_m < 1e-8


def test_too_few_spots_are_refused():
    with pytest.raises(ValueError, match='at least 6 spots'):
        fit([SpotObservation(0.0, 0.0, np.array([0.0, 0.0, 0.3]))] * 5)


def test_spot_finding_and_triangulation_by_hand():
    dark = np.full((40, 60, 3), 80, np.uint8)
    lit = dark.copy()
    lit[19:22, 29:32, 0] = 200   # a 3x3 red spot centred on (30, 20)
    assert find_spot(lit, dark) == pytest.approx((30.0, 20.0))
    assert find_spot(dark, dark) is None
    # fx = 100 px, B = 0.02 m, disparity 5 px: z = 0.4 m; 10 px right of cx: x = 0.04 m.
    stereo = RectifiedStereo(width=100, height=40, fx=100.0, fy=100.0, cx=50.0, cy=20.0, baseline_m=0.02)
    np.testing.assert_allclose(triangulate((60.0, 20.0), (55.0, 20.0), stereo), [0.04, 0.0, 0.4])
    assert triangulate((50.0, 20.0), (55.0, 20.0), stereo) is None   # negative disparity
    assert triangulate((60.0, 20.0), (55.0, 23.0), stereo) is None   # not on one row


# The simulator at a quarter of 1280x800, 4 x 4 angles over +-0.3 rad, two heights; the figures are in
# docs/results.md (laser-camera calibration, simulated).
def test_the_simulated_procedure_recovers_the_unit():
    observations = simulated_observations(POSITION, ROTATION, TILT_OFFSET, angle_grid((-0.3, 0.3), (-0.3, 0.3), 4),
                                          heights=(0.30, 0.38), scale=0.25)
    assert len(observations) >= 30
    result = fit(observations)
    origin, rotation = errors(result)
    assert origin < 0.001 and rotation < 0.3
    assert abs(result.tilt_offset - TILT_OFFSET) < np.radians(0.3)
