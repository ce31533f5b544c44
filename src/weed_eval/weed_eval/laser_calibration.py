r"""`laser-calibrate`: find the camera-to-laser transform and write the hand-eye YAML the localizer reads.

    ./ws run weed_eval laser-calibrate --sim --output hand_eye.yaml
    ./ws run weed_eval laser-calibrate --sim --true_position 0.05 -0.01 0.02 --true_rotation_deg 2 -3 1 \
        --true_tilt_offset_deg 1.5 --output /tmp/hand_eye.yaml

`--sim` runs the procedure against the simulator: a laser unit at the `--true_*` pose (the
laser frame's origin and rotation in the left optical frame, and a tilt servo offset) aims at
a `--grid` x `--grid` raster of commanded angles over +-`--range` rad, over a board seen from
three heights so the spots lie at three depths; each spot is found against a laser-off frame and
triangulated, and the fit (laser_driver.calibration) is compared with the truth. It prints
the recovered transform, the tilt offset for the driver's `tilt_offset` parameter, the fit's
rms and the errors against the truth, and writes the YAML.
"""
from __future__ import annotations

import argparse
from pathlib import Path
import sys

import numpy as np
from scipy.spatial.transform import Rotation
from tqdm import tqdm

from laser_driver.calibration import angle_grid, find_spot, fit, SpotObservation, triangulate

HEIGHTS_M = (0.28, 0.34, 0.40)   # camera heights over the board: spots at three depths


def simulated_observations(position: np.ndarray, rotation: np.ndarray, tilt_offset: float,
                           angles: list[tuple[float, float]], heights=HEIGHTS_M, scale: float = 0.5,
                           seed: int = 700) -> list[SpotObservation]:
    """Spots of a simulated unit (laser frame at `position`, axes `rotation`, in the camera frame)."""
    from weed_sim.camera import StereoCamera
    from weed_sim.laser import LaserUnit
    from weed_sim.sequences import board_sequence, render_sequence

    unit = LaserUnit(position_camera=position, rotation_camera=rotation)
    camera = StereoCamera().scaled(scale)
    observations = []
    progress = tqdm(total=len(heights) * len(angles), desc='spots', unit='spot')
    for height in heights:
        spec = board_sequence(seed, camera, height, frames=len(angles) + 1)

        # Frame 0 with the laser off; frame k aims at angles[k - 1]. The servo's tilt offset means
        # the beam's geometric tilt is the commanded one minus that offset.
        def command(index, _truth):
            return None if index == 0 else (angles[index - 1][0], angles[index - 1][1] - tilt_offset)

        frames = render_sequence(spec, laser=unit, command=command)
        dark = next(frames)
        for (pan, tilt), frame in zip(angles, frames):
            progress.update()
            left, right = find_spot(frame.left, dark.left), find_spot(frame.right, dark.right)
            if left is None or right is None:
                continue
            point = triangulate(left, right, spec.camera.stereo)
            if point is not None:
                observations.append(SpotObservation(pan, tilt, point))
    progress.close()
    return observations


def parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog='laser-calibrate', description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument('--sim', action='store_true', required=True,
                   help='calibrate a simulated unit (the only source so far; see the README)')
    p.add_argument('--output', type=Path, default=Path('hand_eye.yaml'), help='hand-eye YAML to write')
    p.add_argument('--grid', type=int, default=7, help='commanded angles per axis')
    p.add_argument('--range', type=float, default=0.3, help='largest commanded |pan| and |tilt| (rad)')
    p.add_argument('--true_position', type=float, nargs=3, default=[0.06, 0.0, 0.0], metavar=('X', 'Y', 'Z'),
                   help='sim: laser frame origin in the left optical frame (m)')
    p.add_argument('--true_rotation_deg', type=float, nargs=3, default=[0.0, 0.0, 0.0], metavar=('RX', 'RY', 'RZ'),
                   help='sim: laser axes in the camera frame, xyz Euler angles (degrees)')
    p.add_argument('--true_tilt_offset_deg', type=float, default=0.0, help='sim: tilt servo offset (degrees)')
    p.add_argument('--scale', type=float, default=0.5, help='sim: camera resolution factor (1 = 1280x800; '
                   'measured no more accurate than 0.5, at 4x the time)')
    p.add_argument('--parent_frame', default='laser_link')
    p.add_argument('--child_frame', default='oak_left_camera_optical_frame')
    return p


def main(argv: list[str] | None = None) -> int:
    args = parser().parse_args(argv)
    from localizer.hand_eye import HandEye

    rotation = Rotation.from_euler('xyz', args.true_rotation_deg, degrees=True).as_matrix()
    position = np.asarray(args.true_position, dtype=np.float64)
    tilt_offset = np.radians(args.true_tilt_offset_deg)
    angles = angle_grid((-args.range, args.range), (-args.range, args.range), args.grid)
    observations = simulated_observations(position, rotation, tilt_offset, angles, scale=args.scale)
    result = fit(observations)
    truth = np.eye(4)
    truth[:3, :3], truth[:3, 3] = rotation.T, -rotation.T @ position
    rotation_error = np.degrees(Rotation.from_matrix(result.matrix[:3, :3] @ truth[:3, :3].T).magnitude())
    # Where the fitted and the true transform put the laser's origin, in the camera frame.
    origin_error = np.linalg.norm(np.linalg.inv(result.matrix)[:3, 3] - position)
    np.set_printoptions(precision=5, suppress=True)
    print(f'{result.spots} spots of {len(HEIGHTS_M) * len(angles)} aimed; beam rms after the fit '
          f'{result.rms_m * 1000:.3f} mm')
    print(f'laser_from_camera:\n{result.matrix}')
    print(f'tilt offset {np.degrees(result.tilt_offset):.4f} deg (true {args.true_tilt_offset_deg:.4f}): '
          f"set the driver's tilt_offset to {result.tilt_offset:.6f} rad")
    print(f'against the truth: laser origin {origin_error * 1000:.3f} mm, rotation {rotation_error:.4f} deg, '
          f'tilt offset {abs(np.degrees(result.tilt_offset - tilt_offset)):.4f} deg')
    HandEye(result.matrix, args.parent_frame, args.child_frame).save(args.output)
    print(f'wrote {args.output}')
    return 0


def entry_point() -> None:
    sys.exit(main())
