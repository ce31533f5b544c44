"""Pointing math of the pan/tilt unit and the galvo scanner against hand-computed cases."""
from __future__ import annotations

import math

import numpy as np
import pytest

from laser_driver.geometry import GalvoGeometry, OutOfReach, PanTiltGeometry

DEG45 = math.pi / 4


def test_pan_tilt_hand_cases():
    unit = PanTiltGeometry()
    z = 0.3
    assert unit.angles_for((z, 0.0, z)) == pytest.approx((DEG45, 0.0))        # right: pan +45 degrees
    assert unit.angles_for((0.0, -z, z)) == pytest.approx((0.0, DEG45))       # up (y down): tilt +45 degrees
    assert unit.angles_for((0.0, 0.0, z)) == (0.0, 0.0)
    # d = (sin p cos t, -sin t, cos p cos t): pan 30, tilt 30 degrees gives (sqrt3/4, -1/2, 3/4).
    np.testing.assert_allclose(unit.direction(math.pi / 6, math.pi / 6), [math.sqrt(3) / 4, -0.5, 0.75], atol=1e-15)
    assert unit.angles_for((math.sqrt(3) / 4, -0.5, 0.75)) == pytest.approx((math.pi / 6, math.pi / 6))


def test_pan_tilt_with_the_tilt_axis_along_the_beam():
    # Tilt axis 50 mm out along the beam: a point 100 mm up and 150 mm out from the pan axis is
    # 100 mm out from the tilt axis, so tilt 45 degrees (without the offset: atan(100/150) = 33.7).
    unit = PanTiltGeometry(tilt_axis_offset_m=0.05)
    assert unit.angles_for((0.0, -0.1, 0.15)) == pytest.approx((0.0, DEG45))
    # The same point turned 30 degrees about y: pan 30 degrees, tilt unchanged.
    turned = (0.15 * math.sin(math.pi / 6), -0.1, 0.15 * math.cos(math.pi / 6))
    assert unit.angles_for(turned) == pytest.approx((math.pi / 6, DEG45))
    origin, direction = unit.ray(math.pi / 6, DEG45)
    np.testing.assert_allclose(origin, [0.025, 0.0, 0.05 * math.cos(math.pi / 6)], atol=1e-15)
    np.testing.assert_allclose(origin + math.sqrt(2) * 0.1 * direction, turned, atol=1e-15)


def test_galvo_hand_cases():
    galvo = GalvoGeometry(0.01)
    # At tilt 0 the beam leaves the second mirror at x = e tan p: x = (z + e) tan p, so 210 mm over 200 mm
    # is pan 45 degrees, where a unit without the separation would need atan(210 / 200) = 46.4 degrees.
    assert galvo.angles_for((0.21, 0.0, 0.2)) == pytest.approx((DEG45, 0.0))
    assert galvo.angles_for((0.0, -0.2, 0.2)) == pytest.approx((0.0, DEG45))
    # Tilted 45 degrees, the path from the second mirror is 0.2 sqrt2 long: x = (0.01 + 0.2 sqrt2) tan 0.3.
    x = (0.01 + 0.2 * math.sqrt(2)) * math.tan(0.3)
    assert galvo.angles_for((x, -0.2, 0.2)) == pytest.approx((0.3, DEG45))
    np.testing.assert_allclose(galvo.direction(0.3, 0.0), [math.sin(0.3), 0.0, math.cos(0.3)])
    assert GalvoGeometry(0.0).angles_for((0.21, 0.0, 0.2))[0] == pytest.approx(math.atan(0.21 / 0.2))


@pytest.mark.parametrize('unit', [
    PanTiltGeometry(pan_offset=0.05, tilt_offset=-0.03, pan_limits=(-1.2, 1.2), tilt_limits=(-1.2, 1.2)),
    PanTiltGeometry(tilt_axis_offset_m=0.04, pan_limits=(-1.2, 1.2), tilt_limits=(-1.2, 1.2)),
    GalvoGeometry(0.012, pan_offset=-0.02, tilt_offset=0.04, pan_limits=(-0.8, 0.8), tilt_limits=(-0.8, 0.8)),
], ids=['pan_tilt_offsets', 'pan_tilt_axis_offset', 'galvo'])
def test_angles_to_beam_to_angles_round_trip(unit):
    rng = np.random.default_rng(0)
    for pan, tilt, distance in zip(rng.uniform(-0.7, 0.7, 50), rng.uniform(-0.7, 0.7, 50), rng.uniform(0.1, 1.0, 50)):
        origin, direction = unit.ray(pan, tilt)
        assert np.linalg.norm(direction) == pytest.approx(1.0)
        assert unit.angles_for(origin + distance * direction) == pytest.approx((pan, tilt), abs=1e-12)


def test_offsets_shift_the_commanded_angles():
    unit = PanTiltGeometry(pan_offset=0.1, tilt_offset=-0.2)
    assert unit.angles_for((0.3, 0.0, 0.3)) == pytest.approx((DEG45 + 0.1, -0.2))
    np.testing.assert_allclose(unit.direction(0.1, -0.2), [0.0, 0.0, 1.0], atol=1e-15)   # the mechanical zero


@pytest.mark.parametrize('unit, pan_needed', [
    (PanTiltGeometry(pan_limits=(-0.6, 0.6), tilt_limits=(-0.6, 0.6)), '0.7854'),           # atan(300 / 300)
    (GalvoGeometry(0.01, pan_limits=(-0.6, 0.6), tilt_limits=(-0.6, 0.6)), '0.7690'),      # atan(300 / 310)
])
def test_unreachable_points_are_refused(unit, pan_needed):
    with pytest.raises(OutOfReach, match=rf'point \(300.0, 0.0, 300.0\) mm needs pan {pan_needed} rad'):
        unit.angles_for((0.3, 0.0, 0.3))
    with pytest.raises(OutOfReach, match='needs tilt -0.78'):
        unit.angles_for((0.0, 0.3, 0.3))
    with pytest.raises(OutOfReach, match='behind the unit'):
        unit.angles_for((0.0, 0.0, -0.3))
    with pytest.raises(OutOfReach, match='not finite'):
        unit.angles_for((0.0, math.nan, 0.3))
    with pytest.raises(ValueError, match='3 coordinates'):
        unit.angles_for((0.0, 0.3))


def test_invalid_geometry_is_refused():
    with pytest.raises(ValueError, match='pan_limits must be'):
        PanTiltGeometry(pan_limits=(0.5, -0.5))
    with pytest.raises(ValueError, match='tilt_limits must be'):
        GalvoGeometry(0.01, tilt_limits=(-2.0, 2.0))               # beyond the forward hemisphere
    with pytest.raises(ValueError, match='tilt_axis_offset_m must be a distance'):
        PanTiltGeometry(tilt_axis_offset_m=-0.01)
    with pytest.raises(ValueError, match='mirror_separation_m must be a distance'):
        GalvoGeometry(math.inf)
