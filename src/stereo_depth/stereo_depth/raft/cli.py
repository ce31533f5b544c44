r"""`raft-stereo`: disparity for stereo pairs with RAFT-Stereo weights (official demo's options).

    raft-stereo --left 'scenes/*/im0.png' --right 'scenes/*/im1.png' --weights raftstereo-realtime.pth \
        --output out/ [--iters 7] [--preset realtime] [--device cpu] [--threads 2]

Writes per pair <name>.npy (HxW float32 positive disparity in px, full input resolution) and
<name>.png (colourised). <name> is the left file's folder name, as in the official demo, or
its stem when all left files share one folder.
"""
from __future__ import annotations

import argparse
import glob
from pathlib import Path
import sys

import numpy as np

from .config import preset, PRESETS, RAFTStereoConfig

ARCH_OPTIONS = ('hidden_dims', 'corr_levels', 'corr_radius', 'n_downsample', 'n_gru_layers',
                'shared_backbone', 'slow_fast_gru', 'context_norm')


def parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog='raft-stereo', description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument('-l', '--left', '--left_imgs', required=True, help='left image file or glob')
    p.add_argument('-r', '--right', '--right_imgs', required=True, help='right image file or glob')
    p.add_argument('--weights', '--restore_ckpt', help='official .pth or weedbot checkpoint (required)')
    p.add_argument('--output', '--output_directory', type=Path, default=Path('demo_output'), help='output folder')
    p.add_argument('--iters', '--valid_iters', type=int, help='update iterations (default: 32, realtime 7)')
    p.add_argument('--preset', choices=['middlebury', 'realtime'],
                   help='architecture of the weights (default: inferred from the file)')
    p.add_argument('--hidden_dims', nargs=3, type=int)
    p.add_argument('--corr_levels', type=int)
    p.add_argument('--corr_radius', type=int)
    p.add_argument('--n_downsample', type=int)
    p.add_argument('--n_gru_layers', type=int)
    p.add_argument('--shared_backbone', action='store_true', default=None)
    p.add_argument('--slow_fast_gru', action='store_true', default=None)
    p.add_argument('--context_norm', choices=['batch', 'instance', 'group', 'none'])
    p.add_argument('--device', default='cpu', help='torch device (default cpu)')
    p.add_argument('--threads', type=int, help='torch CPU threads')
    return p


def _config(args: argparse.Namespace) -> RAFTStereoConfig | str | None:
    options = {name: getattr(args, name) for name in ARCH_OPTIONS if getattr(args, name) is not None}
    if not options:
        return args.preset
    config = (preset(args.preset) if args.preset else RAFTStereoConfig()).with_options(**options)
    # Flags that spell out a released architecture get its preset, iterations included (realtime: 7).
    return next((p for p in PRESETS.values() if p.with_options(iters=config.iters) == config), config)


def _pairs(left: str, right: str) -> list[tuple[Path, Path]]:
    lefts, rights = sorted(glob.glob(left, recursive=True)), sorted(glob.glob(right, recursive=True))
    if not lefts:
        raise ValueError(f'no left images match {left!r}')
    if len(lefts) != len(rights):
        raise ValueError(f'{len(lefts)} left images ({left!r}) but {len(rights)} right images ({right!r})')
    return [(Path(a), Path(b)) for a, b in zip(lefts, rights)]


def _names(lefts: list[Path]) -> list[str]:
    folders = [p.parent.name for p in lefts]
    return folders if len(set(folders)) == len(folders) and all(folders) else [p.stem for p in lefts]


def _read_rgb(path: Path) -> np.ndarray:
    from PIL import Image
    with Image.open(path) as image:
        return np.asarray(image.convert('RGB' if image.mode not in ('L', 'RGB') else image.mode))


def _write_colour(path: Path, disparity: np.ndarray) -> None:
    from matplotlib import colormaps
    from PIL import Image
    low, high = np.percentile(disparity, [1, 99])
    scaled = np.clip((disparity - low) / max(high - low, 1e-6), 0, 1)
    Image.fromarray((colormaps['jet'](scaled)[..., :3] * 255).astype(np.uint8)).save(path)


def run(args: argparse.Namespace) -> list[Path]:
    """Process every pair; returns the .npy files written."""
    from .estimator import RAFTStereoEstimator
    if not args.weights:
        raise ValueError('--weights is required: RAFT-Stereo with untrained weights gives meaningless '
                         'disparity (pass an official raftstereo-*.pth or a weedbot checkpoint)')
    pairs = _pairs(args.left, args.right)
    estimator = RAFTStereoEstimator(args.weights, config=_config(args), iters=args.iters,
                                    device=args.device, threads=args.threads)
    args.output.mkdir(parents=True, exist_ok=True)
    written = []
    for (left, right), name in zip(pairs, _names([a for a, _ in pairs])):
        disparity = estimator(_read_rgb(left), _read_rgb(right))
        np.save(args.output / f'{name}.npy', disparity)
        _write_colour(args.output / f'{name}.png', disparity)
        written.append(args.output / f'{name}.npy')
        print(f'{left} -> {args.output / name}.npy  disparity {disparity.min():.2f} .. {disparity.max():.2f} px')
    return written


def entry_point(argv: list[str] | None = None) -> int:
    args = parser().parse_args(argv)
    try:
        run(args)
    except ValueError as error:
        print(f'raft-stereo: error: {error}', file=sys.stderr)
        return 2
    return 0


if __name__ == '__main__':
    sys.exit(entry_point())
