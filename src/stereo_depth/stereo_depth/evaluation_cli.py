"""`stereo-eval`: disparity error of a backend on stereo sets with ground truth.

    stereo-eval --backend sgbm --data cones
    stereo-eval --backend sgbm --data aloe --json
    stereo-eval --backend raft --weights raftstereo-realtime.pth --iters 7 --data /data/weeds_stereo --split val
    stereo-eval --backend sgbm --data cones --output runs/eval     (colourised disparity and error PNGs)
    stereo-eval --backend sgbm raft --data real --iters 7 --output runs/real   (one table each, report.md)

DATA is cones or aloe (shared data stereo-gt/), motorcycle (scikit-image), real (every
folder of stereo-gt/ and Motorcycle), a scene folder in the Middlebury 2014 layout, or
a simulator stereo export folder. Per backend (and per RAFT-Stereo weights: --weights
takes several; none = the shipped ones) prints per scene and the scene mean: EPE (px)
and bad-1/2/3 px and D1 (%) over the pixels with a prediction, bad-2 with missing
predictions counted as bad, density (share of ground-truth pixels predicted), and the
time per frame. Evaluated pixels: ground truth known and, where the set has one,
inside its non-occluded mask. --output writes metrics.json, report.md (bad-2 per scene
of every estimator side by side, then each one's table) and the images under a folder
per estimator.
"""
from __future__ import annotations

import argparse
from collections.abc import Callable, Iterable
from itertools import islice
import json
import os
from pathlib import Path
import sys
import time

import cv2
import numpy as np

from stereo_depth.estimator import DisparityEstimator
from stereo_depth.metrics import disparity_metrics, mean_metrics
from stereo_depth.sgbm import SgbmEstimator
from stereo_depth.stereo_data import open_dataset, StereoSample

ERROR_SCALE_PX = 4.0  # error images saturate here: bad-3 px and worse look the same

COLUMNS = [('EPE px', 'epe', 1.0, '.3f'), ('bad-1 %', 'bad1', 100.0, '.2f'), ('bad-2 %', 'bad2', 100.0, '.2f'),
           ('bad-3 %', 'bad3', 100.0, '.2f'), ('D1 %', 'd1', 100.0, '.2f'), ('bad-2 all %', 'bad2_all', 100.0, '.2f'),
           ('density %', 'density', 100.0, '.1f'), ('ms/frame', 'time_s', 1000.0, '.0f')]


def default_shared_data() -> Path:
    if 'WEEDBOT_SHARED_DATA' in os.environ:
        return Path(os.environ['WEEDBOT_SHARED_DATA'])
    return Path(os.environ.get('WEEDBOT_ROOT', Path.cwd())).resolve().parent / 'shared' / 'data'


def colourise_disparity(disparity: np.ndarray, top: float) -> np.ndarray:
    """BGR turbo image of disparity over 0..top px; invalid pixels black."""
    scaled = np.clip(np.nan_to_num(disparity, nan=0.0) / max(top, 1e-6) * 255.0, 0, 255).astype(np.uint8)
    image = cv2.applyColorMap(scaled, cv2.COLORMAP_TURBO)
    image[~np.isfinite(disparity)] = 0
    return image


def colourise_error(prediction: np.ndarray, truth: np.ndarray) -> np.ndarray:
    """BGR image of |prediction - truth| over 0..ERROR_SCALE_PX; no ground truth black, no prediction white."""
    error = np.abs(prediction - truth)
    scaled = np.clip(np.nan_to_num(error, nan=0.0) / ERROR_SCALE_PX * 255.0, 0, 255).astype(np.uint8)
    image = cv2.applyColorMap(scaled, cv2.COLORMAP_INFERNO)
    image[~np.isfinite(prediction)] = 255
    image[~np.isfinite(truth)] = 0
    return image


def evaluate(samples: Iterable[StereoSample], estimator_for: Callable[[StereoSample], DisparityEstimator],
             output: Path | None = None) -> list[dict]:
    """One row per sample: its name, every metric of `disparity_metrics`, and the estimator's time (s)."""
    rows = []
    for sample in samples:
        estimator = estimator_for(sample)
        started = time.perf_counter()
        prediction = estimator(sample.left, sample.right)
        elapsed = time.perf_counter() - started
        if prediction.shape != sample.disparity.shape:
            raise ValueError(f'{estimator.name} returned {prediction.shape} for {sample.name}, '
                             f'expected {sample.disparity.shape}')
        rows.append({'name': sample.name, **disparity_metrics(prediction, sample.disparity, sample.mask).as_dict(),
                     'time_s': elapsed})
        if output is not None:
            output.mkdir(parents=True, exist_ok=True)
            top = float(np.nanmax(sample.disparity))
            cv2.imwrite(str(output / f'{sample.name}_disparity.png'), colourise_disparity(prediction, top))
            cv2.imwrite(str(output / f'{sample.name}_error.png'), colourise_error(prediction, sample.disparity))
    if not rows:
        raise ValueError('the data set holds no samples')
    return rows


def format_table(rows: list[dict], mean: dict) -> str:
    width = max(len('mean'), *(len(row['name']) for row in rows))
    lines = ['  '.join([f'{"scene":<{width}}', *(f'{title:>{len(title) + 1}}' for title, *_ in COLUMNS)])]
    for row in [*rows, {'name': 'mean', **mean}]:
        cells = [f'{row[key] * scale:>{len(title) + 1}{fmt}}' for title, key, scale, fmt in COLUMNS]
        lines.append('  '.join([f'{row["name"]:<{width}}', *cells]))
    return '\n'.join(lines)


def sgbm_factory(num_disparities: int) -> Callable[[StereoSample], DisparityEstimator]:
    """SGBM with the default parameters; the search range fixed, or per scene from its data set when 0."""
    cache: dict[int, SgbmEstimator] = {}

    def estimator_for(sample: StereoSample) -> DisparityEstimator:
        width = num_disparities or sample.search_range()
        if width not in cache:
            cache[width] = SgbmEstimator(num_disparities=width)
        return cache[width]

    return estimator_for


def raft_factory(weights: Path, args: argparse.Namespace) -> Callable[[StereoSample], DisparityEstimator]:
    # Imported here so that SGBM evaluation never pays for (or needs) torch.
    from stereo_depth.raft import RAFTStereoEstimator

    estimator = RAFTStereoEstimator(weights, iters=args.iters, device=args.device, threads=args.threads)
    return lambda sample: estimator


def estimators(args: argparse.Namespace) -> list[tuple[str, dict, Callable[[StereoSample], DisparityEstimator]]]:
    """(label, settings, factory) for each backend and, for RAFT-Stereo, each weights file, in the order given."""
    chosen = []
    for backend in dict.fromkeys(args.backend):
        if backend == 'sgbm':
            chosen.append(('sgbm', {'backend': 'sgbm'}, sgbm_factory(args.num_disparities)))
            continue
        if args.weights:
            weights = [Path(w) for w in args.weights]
        else:
            from stereo_depth.raft.checkpoint import shipped_weights
            weights = [shipped_weights()]
        for path in weights:
            if not path.is_file():
                raise ValueError(f'RAFT-Stereo weights {path} not found')
            chosen.append((f'raft-{path.stem}-{args.iters}it',
                           {'backend': 'raft', 'weights': str(path), 'iters': args.iters}, raft_factory(path, args)))
    return chosen


def markdown_report(data: str, tables: list[dict]) -> str:
    """bad-2 of every scene by estimator side by side, then each estimator's full table."""
    labels = [t['label'] for t in tables]
    scenes = [row['name'] for row in tables[0]['scenes']]
    lines = [f'# stereo-eval on {data}', '', 'bad-2 px (%) over the evaluated pixels with a prediction '
             '(density % in brackets):', '', '| scene | ' + ' | '.join(labels) + ' |',
             '| --- |' + ' ---: |' * len(labels)]
    for index, name in enumerate([*scenes, 'mean']):
        cells = [t['mean'] if name == 'mean' else t['scenes'][index] for t in tables]
        lines.append(f'| {name} | ' + ' | '.join(f"{c['bad2'] * 100:.2f} ({c['density'] * 100:.1f})" for c in cells)
                     + ' |')
    for table in tables:
        lines += ['', f"## {table['label']}", '', '| scene | ' + ' | '.join(t for t, *_ in COLUMNS) + ' |',
                  '| --- |' + ' ---: |' * len(COLUMNS)]
        for row in [*table['scenes'], {'name': 'mean', **table['mean']}]:
            cells = [f'{row[key] * scale:{fmt}}' for _, key, scale, fmt in COLUMNS]
            lines.append(f"| {row['name']} | " + ' | '.join(cells) + ' |')
    return '\n'.join(lines) + '\n'


def build_parser() -> argparse.ArgumentParser:
    summary, details = __doc__.split('\n\n', 1)
    parser = argparse.ArgumentParser(prog='stereo-eval', description=summary, epilog=details,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument('--backend', choices=['sgbm', 'raft'], nargs='+', required=True,
                        help='one or both: a table each')
    parser.add_argument('--data', required=True,
                        help='cones, aloe, motorcycle, real, a Middlebury 2014 scene folder or a simulator export')
    parser.add_argument('--split', default='val', help='split of a simulator export (default %(default)s)')
    parser.add_argument('--limit', type=int, help='evaluate at most this many samples')
    parser.add_argument('--weights', nargs='+', default=[],
                        help='RAFT-Stereo checkpoints (ours or official .pth), a table each (default: the shipped one)')
    parser.add_argument('--iters', type=int, default=32, help='RAFT-Stereo update iterations (default %(default)s)')
    parser.add_argument('--device', default='cpu', help='torch device for RAFT-Stereo (default %(default)s)')
    parser.add_argument('--threads', type=int, default=2,
                        help='torch CPU threads for RAFT-Stereo (default %(default)s)')
    parser.add_argument('--num-disparities', type=int, default=0,
                        help='SGBM search range (px, multiple of 16); 0 = per scene from its data set (default)')
    parser.add_argument('--shared-data', type=Path, default=None,
                        help='shared data folder holding stereo-gt/ (default $WEEDBOT_SHARED_DATA or ../shared/data)')
    parser.add_argument('--json', action='store_true', help='print JSON instead of the table')
    parser.add_argument('--output', type=Path, help='folder for metrics.json and colourised disparity/error PNGs')
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    shared_data = args.shared_data or default_shared_data()
    if args.data == 'real' and not (shared_data / 'stereo-gt').is_dir():
        print(f'stereo-eval: no stereo-gt/ under {shared_data}: Motorcycle alone', file=sys.stderr)
    tables = []
    try:
        for label, settings, factory in estimators(args):
            samples = open_dataset(args.data, shared_data, args.split)
            if args.limit is not None:
                samples = islice(samples, args.limit)
            images = None if args.output is None else args.output / label
            rows = evaluate(samples, factory, images)
            tables.append({'label': label, **settings, 'scenes': rows,
                           'mean': mean_metrics({k: v for k, v in row.items() if k != 'name'} for row in rows)})
    except ValueError as exc:
        print(f'stereo-eval: error: {exc}', file=sys.stderr)
        return 2
    report = {'data': args.data, 'tables': tables}
    if args.output is not None:
        (args.output / 'metrics.json').write_text(json.dumps(report, indent=2))
        (args.output / 'report.md').write_text(markdown_report(args.data, tables))
    if args.json:
        print(json.dumps(report, indent=2))
    else:
        print('\n\n'.join(f"{t['label']}\n{format_table(t['scenes'], t['mean'])}" for t in tables))
    return 0


def entry_point() -> None:
    sys.exit(main())
