"""`stereo-bench`: per-frame time and peak memory of each disparity backend on this machine.

    stereo-bench [--sizes 640x400 1280x800] [--iters 7 32] [--presets realtime middlebury] [--repeats 2]
    stereo-bench --speed-presets full fast realtime-7 [--sizes 1280x800] [--repeats 5]

Each configuration runs in a fresh process, so its peak resident memory (ru_maxrss) is
its own: Python, the libraries, the model and one frame's working memory. The pair is
Middlebury's Motorcycle (scikit-image) resized to each size; RAFT-Stereo runs with
untrained weights of each preset's shape (time does not depend on the weights). Beside
our times it prints the official implementation's, measured on this machine kind (CPU,
2 threads, float32; noisy, about +-2x) and given in the project's issue 5.

With --speed-presets it times the named speed presets (stereo_depth.presets: the whole
disparity stage, resizing included; RAFT-Stereo with the shipped weights) in one process,
interleaved call by call, so that other load on the machine slows them alike; medians.
"""
from __future__ import annotations

import argparse
import json
import multiprocessing
import resource
import statistics
import sys
import time

import cv2
import numpy as np

from stereo_depth.estimator import median_seconds
from stereo_depth.presets import preset_names, PRESETS

# (preset, width, iterations) -> seconds of the official RAFT-Stereo on this machine kind.
OFFICIAL_SECONDS = {('realtime', 640, 7): 1.4, ('realtime', 640, 32): 3.7, ('realtime', 1280, 7): 5.5,
                    ('realtime', 1280, 32): 14.8, ('middlebury', 640, 7): 7.9, ('middlebury', 640, 32): 19.0,
                    ('middlebury', 1280, 7): 30.8, ('middlebury', 1280, 32): 77.0}


def _pair(width: int, height: int) -> tuple[np.ndarray, np.ndarray]:
    from skimage.data import stereo_motorcycle

    left, right, _ = stereo_motorcycle()
    return tuple(cv2.resize(np.ascontiguousarray(image), (width, height), interpolation=cv2.INTER_AREA)
                 for image in (left, right))


def _measure(job: dict, threads: int, repeats: int) -> dict:
    """Runs in a child process: build the backend, one warm-up call, then `repeats` timed calls."""
    cv2.setNumThreads(threads)
    left, right = _pair(job['width'], job['height'])
    if job['backend'] == 'sgbm':
        from stereo_depth.sgbm import search_window, SgbmConfig, SgbmEstimator
        from weed_common.stereo import OAK_D_SR

        # The disparity node's search window (the OAK-D-SR's working range), at this size.
        estimator = SgbmEstimator(SgbmConfig(*search_window(OAK_D_SR.resized(job['width'], job['height']))))
    else:
        from stereo_depth.raft import build, preset, RAFTStereoEstimator  # torch only here: SGBM's memory is its own

        estimator = RAFTStereoEstimator(build(preset(job['preset'])).eval(), iters=job['iters'], threads=threads)
    return {**job, 'seconds': median_seconds(estimator, left, right, repeats),
            'peak_rss_mb': resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024}


def preset_seconds(names: list[str], width: int, height: int, threads: int, repeats: int) -> dict[str, float]:
    """Median seconds a pair of each speed preset, timed in turn (A, B, A, B, ...) after one warm-up each."""
    from stereo_depth.presets import PRESETS, preset_stage
    from weed_common.stereo import OAK_D_SR

    cv2.setNumThreads(threads)
    left, right = _pair(width, height)
    stages = {}
    for name in names:
        stages[name] = preset_stage(PRESETS[name], threads=threads)
        stages[name].set_stereo(OAK_D_SR.resized(width, height))
        stages[name](left, right)
    times = {name: [] for name in names}
    for _ in range(repeats):
        for name, stage in stages.items():
            started = time.perf_counter()
            stage(left, right)
            times[name].append(time.perf_counter() - started)
    return {name: statistics.median(values) for name, values in times.items()}


def _run_isolated(job: dict, threads: int, repeats: int) -> dict:
    with multiprocessing.get_context('spawn').Pool(1) as pool:
        return pool.apply(_measure, (job, threads, repeats))


def jobs(sizes: list[tuple[int, int]], presets: list[str], iterations: list[int]) -> list[dict]:
    listed = [{'backend': 'sgbm', 'width': w, 'height': h, 'preset': '', 'iters': 0} for w, h in sizes]
    listed += [{'backend': 'raft', 'width': w, 'height': h, 'preset': name, 'iters': n}
               for name in presets for w, h in sizes for n in iterations]
    return listed


def _size(text: str) -> tuple[int, int]:
    width, _, height = text.partition('x')
    if not (width.isdigit() and height.isdigit()):
        raise argparse.ArgumentTypeError(f"'{text}' is not WIDTHxHEIGHT")
    return int(width), int(height)


def main(argv: list[str] | None = None) -> int:
    summary, details = __doc__.split('\n\n', 1)
    parser = argparse.ArgumentParser(prog='stereo-bench', description=summary, epilog=details,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument('--sizes', nargs='+', type=_size, default=[(640, 400), (1280, 800)])
    parser.add_argument('--presets', nargs='*', default=['realtime', 'middlebury'],
                        choices=['realtime', 'middlebury'], help='RAFT-Stereo presets (none: SGBM only)')
    parser.add_argument('--iters', nargs='+', type=int, default=[7, 32], help='RAFT-Stereo iterations')
    parser.add_argument('--repeats', type=int, default=2, help='timed calls per configuration (median)')
    parser.add_argument('--threads', type=int, default=2)
    parser.add_argument('--json', action='store_true', help='also print one JSON line per configuration')
    parser.add_argument('--speed-presets', nargs='+', choices=preset_names(), metavar='PRESET',
                        help='time these speed presets instead, interleaved in one process')
    args = parser.parse_args(argv)
    if args.speed_presets:
        print(f"{'preset':<12} {'backend':<7} {'size':>9} {'s/frame':>8}")
        for width, height in args.sizes:
            seconds = preset_seconds(args.speed_presets, width, height, args.threads, args.repeats)
            for name, value in seconds.items():
                print(f'{name:<12} {PRESETS[name].backend:<7} {width:>4}x{height:<4} {value:>8.3f}', flush=True)
                if args.json:
                    print(json.dumps({'preset': name, 'width': width, 'height': height, 'seconds': value}))
        return 0
    print(f"{'backend':<16} {'size':>9} {'iters':>5} {'s/frame':>8} {'official s':>10} {'speed-up':>8} "
          f"{'peak RSS MB':>11}")
    for job in jobs(args.sizes, args.presets, args.iters):
        result = _run_isolated(job, args.threads, args.repeats)
        official = OFFICIAL_SECONDS.get((job['preset'], job['width'], job['iters']))
        name = 'sgbm' if job['backend'] == 'sgbm' else f"raft-{job['preset']}"
        speed_up = f"x{official / result['seconds']:.2f}" if official else ''
        print(f"{name:<16} {job['width']:>4}x{job['height']:<4} {job['iters'] or '':>5} {result['seconds']:>8.3f} "
              f"{official or '':>10} {speed_up:>8} {result['peak_rss_mb']:>11.0f}", flush=True)
        if args.json:
            print(json.dumps({**result, 'official_seconds': official}), flush=True)
    return 0


def entry_point() -> None:
    sys.exit(main())
