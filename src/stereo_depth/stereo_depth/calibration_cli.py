r"""`stereo-calibrate`: calibrate a stereo pair from board images, write ROS CameraInfo YAML.

    stereo-calibrate --left 'calib/left*.jpg' --right 'calib/right*.jpg' \
        --inner-corners 9x6 --square-size 0.025 --output calib/
    stereo-calibrate --left 'l/*.png' --right 'r/*.png' --charuco 5x7 --square-size 0.04 \
        --marker-size 0.03 --dictionary DICT_5X5_100 --output calib/

Pairs are matched by sorted file name order. Writes OUTPUT/left.yaml, right.yaml (the
camera_calibration_parsers format) and stereo.yaml (RMS, per-view errors, baseline).
"""
from __future__ import annotations

import argparse
import glob
import logging
from pathlib import Path
import sys

from stereo_depth.calibration import calibrate_stereo, CharucoBoardSpec, Chessboard, save_calibration
from stereo_depth.stereo_data import read_image


def _grid(text: str) -> tuple[int, int]:
    try:
        columns, rows = (int(v) for v in text.lower().split('x'))
    except ValueError:
        raise argparse.ArgumentTypeError(f"'{text}' is not COLUMNSxROWS, e.g. 9x6") from None
    return columns, rows


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog='stereo-calibrate', description=__doc__.split('\n\n')[0],
                                     formatter_class=argparse.RawDescriptionHelpFormatter,
                                     epilog=__doc__.split('\n\n', 1)[1])
    parser.add_argument('--left', required=True, help='glob pattern of the left images (quote it)')
    parser.add_argument('--right', required=True, help='glob pattern of the right images (quote it)')
    board = parser.add_mutually_exclusive_group(required=True)
    board.add_argument('--inner-corners', type=_grid, metavar='CxR', help='chessboard inner corners, e.g. 9x6')
    board.add_argument('--charuco', type=_grid, metavar='CxR', help='ChArUco board squares, e.g. 5x7')
    parser.add_argument('--square-size', type=float, required=True, help='board square side in metres')
    parser.add_argument('--marker-size', type=float, help='ChArUco marker side in metres')
    parser.add_argument('--dictionary', default='DICT_4X4_50', help='ChArUco ArUco dictionary (default %(default)s)')
    parser.add_argument('--output', type=Path, required=True, help='folder for left.yaml, right.yaml, stereo.yaml')
    parser.add_argument('--min-views', type=int, default=5, help='fewest usable pairs (default %(default)s)')
    parser.add_argument('--alpha', type=float, default=0.0,
                        help='rectification scaling: 0 = only valid pixels, 1 = all source pixels (default 0)')
    parser.add_argument('--fix-intrinsics', action='store_true',
                        help="keep each camera's own intrinsics in the stereo step (default: refine jointly)")
    parser.add_argument('--camera-names', nargs=2, default=['left', 'right'], metavar=('LEFT', 'RIGHT'),
                        help='camera_name fields of the YAML files')
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    logging.basicConfig(level=logging.INFO, format='%(message)s')
    lefts, rights = sorted(glob.glob(args.left)), sorted(glob.glob(args.right))
    try:
        if not lefts or not rights:
            raise ValueError(f'no images match {args.left if not lefts else args.right}')
        if len(lefts) != len(rights):
            raise ValueError(f'{len(lefts)} left and {len(rights)} right images: pairs need equal counts')
        if args.inner_corners:
            board = Chessboard(*args.inner_corners, args.square_size)
        else:
            if args.marker_size is None:
                raise ValueError('--charuco needs --marker-size')
            board = CharucoBoardSpec(*args.charuco, args.square_size, args.marker_size, args.dictionary)
        views = ((Path(left).stem, read_image(Path(left)), read_image(Path(right)))
                 for left, right in zip(lefts, rights))
        calibration = calibrate_stereo(views, board, min_views=args.min_views, alpha=args.alpha,
                                       refine_intrinsics=not args.fix_intrinsics,
                                       camera_names=tuple(args.camera_names))
    except ValueError as exc:
        print(f'stereo-calibrate: error: {exc}', file=sys.stderr)
        return 2
    files = save_calibration(calibration, args.output)
    print(f'{len(calibration.per_view_errors_px)} pairs used, {len(calibration.skipped)} skipped; '
          f'RMS {calibration.rms_px:.3f} px, baseline {calibration.stereo.baseline_m * 1000:.2f} mm, '
          f'fx {calibration.stereo.fx:.1f} px')
    for name, (left_error, right_error) in calibration.per_view_errors_px.items():
        print(f'  {name}: {left_error:.3f} / {right_error:.3f} px')
    print('wrote ' + ', '.join(map(str, files)))
    return 0


def entry_point() -> None:
    sys.exit(main())
