"""The rectified-stereo geometry against hand-computed values: CameraInfo, Z = f*T/d, points, boxes, scaling."""
from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

from weed_common.stereo import box_iou, box_pixel_slices, OAK_D_SR, RectifiedStereo

STEREO = RectifiedStereo(width=200, height=100, fx=100.0, fy=110.0, cx=99.5, cy=49.5, baseline_m=0.02)


def info(width: int, height: int, p, **other_fields) -> SimpleNamespace:
    """What the module reads of a sensor_msgs/CameraInfo."""
    return SimpleNamespace(width=width, height=height, p=list(p))


def test_camera_info_round_trip_in_the_ros_layout():
    left, right = (info(**STEREO.camera_info_fields(side)) for side in ('left', 'right'))
    assert left.p == [100.0, 0.0, 99.5, 0.0, 0.0, 110.0, 49.5, 0.0, 0.0, 0.0, 1.0, 0.0]
    assert right.p[3] == pytest.approx(-100.0 * 0.02)   # right P[3] = -fx * B
    fields = STEREO.camera_info_fields('right')
    assert fields['k'] == [100.0, 0.0, 99.5, 0.0, 110.0, 49.5, 0.0, 0.0, 1.0] and fields['d'] == [0.0] * 5
    assert fields['r'] == np.eye(3).ravel().tolist() and fields['distortion_model'] == 'plumb_bob'
    assert RectifiedStereo.from_camera_info(left, right) == STEREO
    assert RectifiedStereo.from_left_camera_info(left, 0.02) == STEREO


def test_a_positive_right_tx_is_refused_naming_the_ros_layout():
    left = info(**STEREO.camera_info_fields('left'))
    swapped = info(200, 100, [100.0, 0, 99.5, 2.0, 0, 110.0, 49.5, 0, 0, 0, 1, 0])   # depthai-ros' sign
    with pytest.raises(ValueError, match=r'P\[3\] = 2.0 must be -fx\*B < 0 \(the ROS layout\).*swapped'):
        RectifiedStereo.from_camera_info(left, swapped)
    right = info(**STEREO.camera_info_fields('right'))
    with pytest.raises(ValueError, match=r'left camera_info P\[3\] = -2.0 must be 0'):
        RectifiedStereo.from_camera_info(right, right)


@pytest.mark.parametrize('right_p, problem', [
    ([0.0] * 12, r'right camera_info P\[0\] \(fx\) is 0.0'),
    ([100.0, 0, 99.5, -2.0, 0, 110.0, 49.5, 0.5, 0, 0, 1, 0], 'not a rectified projection'),   # vertical Ty
    ([100.0, 0, 89.5, -2.0, 0, 110.0, 49.5, 0, 0, 0, 1, 0], 'different intrinsics'),
    ([100.0, 0, 99.5, -2.0], 'has 4 values, expected 12'),
])
def test_camera_infos_that_are_not_one_rectified_pair_are_refused(right_p, problem):
    with pytest.raises(ValueError, match=problem):
        RectifiedStereo.from_camera_info(info(**STEREO.camera_info_fields('left')), info(200, 100, right_p))
    with pytest.raises(ValueError, match='left camera_info is 200x100, right 100x50'):
        RectifiedStereo.from_camera_info(info(**STEREO.camera_info_fields('left')),
                                         info(**STEREO.scaled(0.5).camera_info_fields('right')))


def test_depth_is_f_t_over_d_both_ways_and_nan_where_invalid():
    # Z = fx B / d = 100 * 0.02 / 5 = 0.4 m; invalid disparities (0, negative, NaN, inf) give NaN.
    depth = STEREO.depth_from_disparity([5.0, 0.0, -1.0, np.nan, np.inf])
    assert depth[0] == pytest.approx(0.4) and np.all(np.isnan(depth[1:]))
    disparity = STEREO.disparity_from_depth([0.4, 0.0, np.nan])
    assert disparity[0] == pytest.approx(5.0) and np.all(np.isnan(disparity[1:]))
    values = np.array([[1.5, 17.25], [40.0, 3.0]], np.float32)
    np.testing.assert_allclose(STEREO.disparity_from_depth(STEREO.depth_from_disparity(values)), values)


def test_back_projection_and_projection_by_hand_and_round_trip():
    # u = cx + 100 px is x = Z at fx = 100; v = cy - 55 px is y = -Z / 2 at fy = 110.
    np.testing.assert_allclose(STEREO.back_project(199.5, -5.5, 2.0), [2.0, -1.0, 2.0])
    np.testing.assert_allclose(STEREO.ray(99.5, 49.5), [0.0, 0.0, 1.0])
    v, u = np.mgrid[0:100:7, 0:200:9].astype(float)
    depth = 0.2 + 0.01 * u + 0.002 * v
    points = STEREO.back_project(u, v, depth)
    assert points.shape == u.shape + (3,)
    np.testing.assert_allclose(STEREO.project(points), np.stack([u, v], axis=-1), atol=1e-9)


def test_triangulating_a_synthetic_point_gives_it_back():
    point = np.array([0.05, -0.03, 0.35, 1.0])
    left, right = (STEREO.projection(side) @ point for side in ('left', 'right'))
    left_uv, right_uv = left[:2] / left[2], right[:2] / right[2]
    assert left_uv[1] == pytest.approx(right_uv[1])   # rectified: one row
    assert left_uv[0] - right_uv[0] == pytest.approx(100.0 * 0.02 / 0.35)   # d = x_l - x_r = fx B / Z
    np.testing.assert_allclose(STEREO.triangulate(left_uv, right_uv), point[:3])
    assert np.all(np.isnan(STEREO.triangulate(right_uv, left_uv)))   # negative disparity: no point


def test_box_pixels_use_centre_membership_and_are_clipped_at_the_image_edge():
    rows, cols = box_pixel_slices((10.0, 20.0, 14.0, 22.0), 200, 100)   # centres 10.5 .. 13.5, 20.5 .. 21.5
    assert (cols.start, cols.stop, rows.start, rows.stop) == (10, 14, 20, 22)
    rows, cols = box_pixel_slices((-5.0, 90.0, 3.0, 130.0), 200, 100)   # over the left and bottom edges
    assert (cols.start, cols.stop, rows.start, rows.stop) == (0, 3, 90, 100)
    rows, cols = box_pixel_slices((195.4, 0.6, 200.0, 1.4), 200, 100)   # x 195.4 holds centre 195.5; y no centre
    assert (cols.start, cols.stop) == (195, 200) and rows.start == rows.stop
    rows, cols = box_pixel_slices((250.0, 10.0, 260.0, 20.0), 200, 100)   # off the image: empty
    assert cols.start == cols.stop


def test_scaling_keeps_pixel_centres_and_the_baseline():
    half = OAK_D_SR.scaled(0.5)
    assert (half.width, half.height, half.fx, half.fy, half.cx, half.cy) == (640, 400, 380.0, 380.0, 319.5, 199.5)
    assert half.baseline_m == OAK_D_SR.baseline_m
    # A point lands at the same place of the image at either resolution (u + 0.5 scales with the image).
    point = np.array([0.03, 0.02, 0.3])
    np.testing.assert_allclose(half.project(point) + 0.5, (OAK_D_SR.project(point) + 0.5) / 2)
    # Disparities scale with the image: the same depth at half the resolution is half the disparity.
    assert half.disparity_from_depth(0.3) == pytest.approx(OAK_D_SR.disparity_from_depth(0.3) / 2)
    odd = OAK_D_SR.resized(427, 267)
    assert odd.fx == pytest.approx(760.0 * 427 / 1280) and odd.fy == pytest.approx(760.0 * 267 / 800)
    assert OAK_D_SR.scaled(1 / 3) == odd
    with pytest.raises(ValueError, match='positive'):
        OAK_D_SR.scaled(0.0)


def test_an_impossible_geometry_is_refused():
    with pytest.raises(ValueError, match='baseline must be positive'):
        RectifiedStereo(200, 100, 100.0, 100.0, 99.5, 49.5, -0.02)
    with pytest.raises(ValueError, match='focal lengths'):
        RectifiedStereo(200, 100, 0.0, 100.0, 99.5, 49.5, 0.02)
    with pytest.raises(ValueError, match='image size'):
        RectifiedStereo(0, 100, 100.0, 100.0, 99.5, 49.5, 0.02)
    with pytest.raises(ValueError, match='baseline must be positive'):   # a DisparityImage's T of the wrong sign
        RectifiedStereo.from_left_camera_info(info(**STEREO.camera_info_fields('left')), -0.02)


def test_box_iou_of_identical_overlapping_disjoint_and_empty_boxes():
    assert box_iou((0, 0, 10, 10), (0, 0, 10, 10)) == 1.0
    assert box_iou((0, 0, 10, 10), (5, 0, 15, 10)) == pytest.approx(50 / 150)
    assert box_iou((0, 0, 10, 10), (20, 20, 30, 30)) == 0.0
    assert box_iou((0, 0, 0, 0), (0, 0, 0, 0)) == 0.0
