r"""`laser-calibrate`: find the camera-to-laser transform and write the hand-eye YAML the localizer reads.

    ./ws run weed_eval laser-calibrate --live --output hand_eye.yaml [--grid 7 --range 0.3 --passes 2]
    ./ws run weed_eval laser-calibrate --sim --output hand_eye.yaml
    ./ws run weed_eval laser-calibrate --sim --true_position 0.05 -0.01 0.02 --true_rotation_deg 2 -3 1 \
        --true_tilt_offset_deg 1.5 --output /tmp/hand_eye.yaml

The laser unit aims at a `--grid` x `--grid` raster of commanded angles over +-`--range` rad; at
each, the spot is found in the rectified left and right images against a laser-off frame,
triangulated, and the fit (laser_driver.calibration) gives laser_from_camera and the tilt servo's
offset. It prints the recovered transform, the tilt offset for the driver's `tilt_offset`
parameter, the fit's rms and how well the spots pin the transform down, and writes the YAML with
those figures under `calibration:` (the localizer reads the matrix and frames and ignores the rest).

`--live` drives the running laser driver (weed_eval.live_calibration): its calibrating mode and its
`~/calibration_beam` service (laser_driver README), the camera's `stereo/{left,right}/image_rect` and
`camera_info` topics. The spots land on whatever the camera sees; `--passes N` asks between passes
for the camera (or a board under it) to be moved to another height, which pins the transform down
several times better than one surface (see the README).

`--sim` runs the procedure against the simulator without ROS: a unit at the `--true_*` pose (the
laser frame's origin and rotation in the left optical frame, and a tilt servo offset) over a board
seen from three heights, and compares the fit with the truth.

It refuses (exit status 1, nothing written) when the spot is not seen at enough of the angles, when
the spots have no usable depth (no surface in front of the camera), or when the fit is poor (rms
over `--max_rms_mm`) or does not pin the laser's origin down (`--max_origin_sigma_mm`).
"""
from __future__ import annotations

import argparse
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
import sys

import numpy as np
from scipy.spatial.transform import Rotation
from tqdm import tqdm
import yaml

from laser_driver.calibration import angle_grid, find_spot, fit, LaserCalibration, SpotObservation, triangulate
from weed_common.stereo import RectifiedStereo

HEIGHTS_M = (0.28, 0.34, 0.40)   # sim: camera heights over the board, spots at three depths
MIN_SPOTS = 6                    # the fit's 7 unknowns need at least this many spots


class CalibrationFailed(RuntimeError):
    """The procedure cannot give a calibration worth using; the message says why and what to do."""


@dataclass(frozen=True)
class Acceptance:
    """When a calibration is refused."""

    min_seen_fraction: float = 0.5     # of the aimed angles, the spot found in both views
    depth_range_m: tuple[float, float] = (0.1, 1.5)   # a spot's usable depth (the camera's working range)
    max_rms_m: float = 0.0015          # the spots' rms distance from their beams after the fit
    max_origin_sigma_m: float = 0.001  # the laser origin's standard deviation the spots allow


@dataclass
class SpotTally:
    """What became of the aimed angles."""

    aimed: int = 0
    no_frame: int = 0         # live: no frame pair inside the pulse
    missed_left: int = 0      # no spot in the left view
    missed_right: int = 0     # ... in the right view (seen on the left)
    no_depth: int = 0         # seen in both views, but not on one row, behind the camera or outside the depth range
    used: int = 0

    @property
    def seen(self) -> int:
        return self.aimed - self.no_frame - self.missed_left - self.missed_right


def observe(pan: float, tilt: float, lit: tuple[np.ndarray, np.ndarray], dark: tuple[np.ndarray, np.ndarray],
            stereo: RectifiedStereo, tally: SpotTally, acceptance: Acceptance) -> SpotObservation | None:
    """The spot of one aimed angle from its laser-on and laser-off (left, right) pairs, counted in `tally`."""
    left, right = find_spot(lit[0], dark[0]), find_spot(lit[1], dark[1])
    if left is None:
        tally.missed_left += 1
        return None
    if right is None:
        tally.missed_right += 1
        return None
    point = triangulate(left, right, stereo)
    near, far = acceptance.depth_range_m
    if point is None or not near <= point[2] <= far:
        tally.no_depth += 1
        return None
    tally.used += 1
    return SpotObservation(pan, tilt, point)


def calibrate(observations: Sequence[SpotObservation], tally: SpotTally, acceptance: Acceptance) -> LaserCalibration:
    """The fit, or CalibrationFailed saying why it is not worth using."""
    if tally.seen < max(acceptance.min_seen_fraction * tally.aimed, MIN_SPOTS):
        frames = f', {tally.no_frame} without a camera frame inside the pulse' if tally.no_frame else ''
        raise CalibrationFailed(
            f'the laser spot was not seen at {tally.aimed - tally.seen} of {tally.aimed} aimed angles (missing in the '
            f'left view at {tally.missed_left}, in the right view at {tally.missed_right}{frames}): check that the '
            'beam reaches the part of the scene both cameras see (a smaller --range), that the camera is not '
            'overexposed, and that the surface does not swallow the spot')
    if len(observations) < max(tally.seen / 2, MIN_SPOTS):
        near, far = acceptance.depth_range_m
        raise CalibrationFailed(
            f'the spot was seen at {tally.seen} angles but had usable depth at only {len(observations)}: no common '
            f'surface (bed or board) {near:g}-{far:g} m in front of the camera where both views see the spot on '
            'one row; put a board under the camera, or check the stereo rectification')
    result = fit(observations)
    if not result.rms_m <= acceptance.max_rms_m:
        raise CalibrationFailed(
            f'the fit is poor: the spots lie {result.rms_m * 1000:.2f} mm rms from their beams (over '
            f'--max_rms_mm {acceptance.max_rms_m * 1000:g}; the worst {result.residuals_m.max() * 1000:.1f} mm): '
            'something moved during the run (camera, board, bed), or spots were found on the wrong thing')
    if not result.origin_sigma_m <= acceptance.max_origin_sigma_m:
        raise CalibrationFailed(
            f"the spots do not pin the laser's position down: its standard deviation is "
            f'{result.origin_sigma_m * 1000:.2f} mm (over --max_origin_sigma_mm '
            f'{acceptance.max_origin_sigma_m * 1000:g}): spread the spots over more depth (--passes 2 or 3 with the '
            'camera or a board at another height each time) or over a wider --range')
    return result


def residual_summary(result: LaserCalibration, tally: SpotTally) -> dict:
    """The `calibration:` block of the YAML: how good the fit is, in mm and degrees."""
    mm = result.residuals_m * 1000
    return {
        'spots_used': result.spots, 'angles_aimed': tally.aimed,
        'rms_mm': round(float(result.rms_m * 1000), 4),
        'residual_mm': {'median': round(float(np.median(mm)), 4), 'p95': round(float(np.percentile(mm, 95)), 4),
                        'max': round(float(mm.max()), 4)},
        'origin_sigma_mm': round(result.origin_sigma_m * 1000, 4),
        'rotation_sigma_deg': round(float(np.degrees(result.rotation_sigma_rad)), 5),
        'tilt_offset_rad': round(result.tilt_offset, 7),
    }


def write_hand_eye(result: LaserCalibration, tally: SpotTally, path: Path, parent_frame: str, child_frame: str) -> None:
    """The localizer's hand-eye YAML (localizer.hand_eye.HandEye writes it), the fit's figures appended."""
    from localizer.hand_eye import HandEye

    HandEye(result.matrix, parent_frame, child_frame).save(path)
    with Path(path).open('a') as out:
        out.write(yaml.safe_dump({'calibration': residual_summary(result, tally)}, sort_keys=False))


def print_result(result: LaserCalibration, tally: SpotTally) -> None:
    np.set_printoptions(precision=5, suppress=True)
    print(f'{result.spots} spots of {tally.aimed} aimed; beam rms after the fit {result.rms_m * 1000:.3f} mm '
          f'(worst {result.residuals_m.max() * 1000:.3f} mm); laser origin known to {result.origin_sigma_m * 1000:.3f} '
          f'mm, rotation to {np.degrees(result.rotation_sigma_rad):.4f} deg (one standard deviation)')
    print(f'laser_from_camera:\n{result.matrix}')
    print(f"tilt offset {np.degrees(result.tilt_offset):.4f} deg: set the driver's tilt_offset to "
          f'{result.tilt_offset:.6f} rad')


def transform_errors(result: LaserCalibration, position: np.ndarray, rotation: np.ndarray) -> tuple[float, float]:
    """How far the fit is from a known unit: laser origin (m, camera frame) and rotation (degrees)."""
    origin_error = float(np.linalg.norm(np.linalg.inv(result.matrix)[:3, 3] - position))
    rotation_error = float(np.degrees(Rotation.from_matrix(result.matrix[:3, :3] @ rotation).magnitude()))
    return origin_error, rotation_error


def simulated_observations(position: np.ndarray, rotation: np.ndarray, tilt_offset: float,
                           angles: list[tuple[float, float]], heights=HEIGHTS_M, scale: float = 0.5,
                           tally: SpotTally | None = None,
                           acceptance: Acceptance = Acceptance()) -> list[SpotObservation]:
    """Spots of a simulated unit (laser frame at `position`, axes `rotation`, in the camera frame)."""
    from weed_sim.camera import StereoCamera
    from weed_sim.laser import LaserUnit
    from weed_sim.sequences import board_sequence, render_sequence

    tally = SpotTally() if tally is None else tally
    unit = LaserUnit(position_camera=position, rotation_camera=rotation)
    camera = StereoCamera().scaled(scale)
    observations = []
    progress = tqdm(total=len(heights) * len(angles), desc='spots', unit='spot')
    for height in heights:
        spec = board_sequence(700, camera, height, frames=len(angles) + 1)

        # Frame 0 with the laser off; frame k aims at angles[k - 1]. The servo's tilt offset means
        # the beam's geometric tilt is the commanded one minus that offset.
        def command(index, _truth):
            return None if index == 0 else (angles[index - 1][0], angles[index - 1][1] - tilt_offset)

        frames = render_sequence(spec, laser=unit, command=command)
        dark = next(frames)
        for (pan, tilt), frame in zip(angles, frames):
            progress.update()
            tally.aimed += 1
            found = observe(pan, tilt, (frame.left, frame.right), (dark.left, dark.right), spec.camera.stereo,
                            tally, acceptance)
            if found is not None:
                observations.append(found)
    progress.close()
    return observations


def parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog='laser-calibrate', description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    source = p.add_mutually_exclusive_group(required=True)
    source.add_argument('--live', action='store_true', help='drive the running laser driver and read the camera')
    source.add_argument('--sim', action='store_true', help='calibrate a simulated unit, without ROS')
    p.add_argument('--output', type=Path, default=Path('hand_eye.yaml'), help='hand-eye YAML to write')
    p.add_argument('--grid', type=int, default=7, help='commanded angles per axis')
    p.add_argument('--range', type=float, default=0.3, help='largest commanded |pan| and |tilt| (rad)')
    p.add_argument('--parent_frame', default='laser_link')
    p.add_argument('--child_frame', default='oak_left_camera_optical_frame')
    p.add_argument('--min_seen', type=float, default=Acceptance.min_seen_fraction,
                   help='refuse unless the spot is found in both views at this fraction of the angles')
    p.add_argument('--depth_range', type=float, nargs=2, default=Acceptance.depth_range_m, metavar=('NEAR', 'FAR'),
                   help="a spot's usable depth (m)")
    p.add_argument('--max_rms_mm', type=float, default=Acceptance.max_rms_m * 1000,
                   help="refuse a fit whose spots' rms distance from their beams is larger (mm)")
    p.add_argument('--max_origin_sigma_mm', type=float, default=Acceptance.max_origin_sigma_m * 1000,
                   help="refuse a fit that leaves the laser origin's standard deviation larger (mm)")
    live = p.add_argument_group('--live')
    live.add_argument('--passes', type=int, default=1,
                      help='passes over the grid; before each after the first, a prompt to move the camera or '
                           'a board to another height')
    live.add_argument('--driver', default='/laser_driver', help="the laser driver node's name")
    live.add_argument('--pulse_s', type=float, default=0.0,
                      help="beam pulse per angle (s), at most the driver's calibration_pulse_max_s; 0: the "
                           "shortest that surely holds a camera frame (from the camera's rate) with --frame_margin_s "
                           'to spare at each end')
    live.add_argument('--frame_margin_s', type=float, default=0.04,
                      help="a lit frame's stamp must lie this far inside the pulse, a dark one this far after "
                           "the beam went off (s): exposure time and the stamps' jitter")
    live.add_argument('--timeout_s', type=float, default=10.0, help='longest wait for a frame or the driver (s)')
    sim = p.add_argument_group('--sim')
    sim.add_argument('--true_position', type=float, nargs=3, default=[0.06, 0.0, 0.0], metavar=('X', 'Y', 'Z'),
                     help='laser frame origin in the left optical frame (m)')
    sim.add_argument('--true_rotation_deg', type=float, nargs=3, default=[0.0, 0.0, 0.0],
                     metavar=('RX', 'RY', 'RZ'), help='laser axes in the camera frame, xyz Euler angles (degrees)')
    sim.add_argument('--true_tilt_offset_deg', type=float, default=0.0, help='tilt servo offset (degrees)')
    sim.add_argument('--scale', type=float, default=0.5, help='camera resolution factor (1 = 1280x800; '
                     'measured no more accurate than 0.5, at 4x the time)')
    return p


def main(argv: list[str] | None = None) -> int:
    args = parser().parse_args(argv)
    if args.grid < 3 or args.passes < 1:
        print('laser-calibrate: --grid must be 3 or more and --passes 1 or more', file=sys.stderr)
        return 2
    acceptance = Acceptance(args.min_seen, tuple(args.depth_range), args.max_rms_mm / 1000,
                            args.max_origin_sigma_mm / 1000)
    angles = angle_grid((-args.range, args.range), (-args.range, args.range), args.grid)
    tally = SpotTally()
    truth = None
    try:
        if args.live:
            from weed_eval.live_calibration import live_observations, LiveSettings

            observations = live_observations(angles, LiveSettings(args.driver, args.pulse_s, args.frame_margin_s,
                                                                  args.timeout_s, args.passes), tally, acceptance)
        else:
            rotation = Rotation.from_euler('xyz', args.true_rotation_deg, degrees=True).as_matrix()
            truth = (np.asarray(args.true_position, dtype=np.float64), rotation, np.radians(args.true_tilt_offset_deg))
            observations = simulated_observations(*truth, angles, scale=args.scale, tally=tally,
                                                  acceptance=acceptance)
        result = calibrate(observations, tally, acceptance)
    except CalibrationFailed as exc:
        print(f'laser-calibrate: refused: {exc}', file=sys.stderr)
        return 1
    print_result(result, tally)
    if truth is not None:
        origin_error, rotation_error = transform_errors(result, truth[0], truth[1])
        print(f'against the truth: laser origin {origin_error * 1000:.3f} mm, rotation {rotation_error:.4f} deg, '
              f'tilt offset {abs(np.degrees(result.tilt_offset - truth[2])):.4f} deg')
    write_hand_eye(result, tally, args.output, args.parent_frame, args.child_frame)
    print(f'wrote {args.output}')
    return 0


def entry_point() -> None:
    sys.exit(main())
