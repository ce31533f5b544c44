"""`wls-bench`: time the refiner's solvers at the camera's resolutions and print the figures.

    ./ws run weed_eval wls-bench                   # 1280x800 and 640x400, 2 threads
    ./ws run weed_eval wls-bench --exact_full      # also the exact solver at 1280x800 (slow, GBs)

Input: the first frame of the bundled simulated bag (left image, its SGBM disparity and its true
weed boxes at score 0.9) resized to each size. Per size: the fast solver with detections
(the node's path), the same without detections (a non-adaptive fast smoother: one λ, one S),
and the exact sparse solve (by default only up to 640x400); median of --repeats runs after one
warm-up, in ms and ms per megapixel, and the fast result's median relative difference from
the exact one inside the boxes.
"""
from __future__ import annotations

import argparse
from pathlib import Path
import sys
import time

import cv2
import numba
import numpy as np

from weed_common.stereo import box_pixel_slices
from wls_refiner.refinement import refine

SIZES = ((1280, 800), (640, 400))
BAG = Path(__file__).resolve().parents[3] / 'bags' / 'sim_static_300mm'


def bench_input(bag: Path) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Left image, SGBM disparity and weed boxes (edge pixels) of the bag's first frame."""
    from stereo_depth.sgbm import SgbmConfig, SgbmEstimator
    from weed_sim.bag_frames import read_frames

    frame = next(read_frames(bag))
    disparity = SgbmEstimator(SgbmConfig(num_disparities=32))(frame.left, frame.right)
    boxes = np.array([[t.x_min, t.y_min, t.x_max, t.y_max] for t in frame.messages['/ground_truth/targets'].targets],
                     dtype=np.float64).reshape(-1, 4)
    return frame.left, disparity, boxes


def resized(left: np.ndarray, disparity: np.ndarray, boxes: np.ndarray, size: tuple[int, int]):
    width, height = size
    factor = width / left.shape[1]
    # Nearest neighbour keeps the invalid (NaN) pattern of the disparity intact.
    return (cv2.resize(left, size, interpolation=cv2.INTER_LINEAR),
            cv2.resize(disparity, size, interpolation=cv2.INTER_NEAREST) * np.float32(factor), boxes * factor)


def median_ms(run, repeats: int) -> tuple[float, np.ndarray]:
    result = run()   # warm-up (and the first call compiles the fast solver)
    times = []
    for _ in range(repeats):
        started = time.perf_counter()
        result = run()
        times.append(time.perf_counter() - started)
    return float(np.median(times)) * 1000, result


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog='wls-bench', description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument('--repeats', type=int, default=10)
    p.add_argument('--threads', type=int, default=2, help='numba threads of the fast solver')
    p.add_argument('--exact_full', action='store_true', help='run the exact solver at 1280x800 too')
    p.add_argument('--bag', type=Path, default=BAG)
    args = p.parse_args(argv)
    numba.set_num_threads(min(args.threads, numba.config.NUMBA_NUM_THREADS))
    left, disparity, boxes = bench_input(args.bag)
    scores = np.full(len(boxes), 0.9)
    print(f'{len(boxes)} boxes, {numba.get_num_threads()} solver threads, median of {args.repeats}\n')
    print('| size | solver | ms | ms/MP | fast vs exact in boxes |')
    print('| --- | --- | ---: | ---: | ---: |')
    for size in SIZES:
        guide, initial, scaled = resized(left, disparity, boxes, size)
        megapixels = size[0] * size[1] / 1e6
        inside = np.zeros(initial.shape, bool)
        for box in scaled:
            inside[box_pixel_slices(box, *size)] = True
        fast_ms, fast = median_ms(lambda: refine(initial, guide, scaled, scores), args.repeats)
        plain_ms, _ = median_ms(lambda: refine(initial, guide, [], []), args.repeats)
        exact_text = ''
        rows = [('fast, adaptive (node)', fast_ms), ('fast, no detections (one λ)', plain_ms)]
        if args.exact_full or size[0] <= 640:
            exact_ms, exact = median_ms(lambda: refine(initial, guide, scaled, scores, solver='exact'), 1)
            rows.append(('exact (sparse direct)', exact_ms))
            difference = np.abs(fast[inside] - exact[inside]) / np.abs(exact[inside])
            exact_text = f'{np.median(difference) * 100:.3f} %'
        for k, (name, ms) in enumerate(rows):
            print(f'| {size[0]}x{size[1]} | {name} | {ms:.1f} | {ms / megapixels:.1f} '
                  f'| {exact_text if k == 0 else ""} |')
    return 0


def entry_point() -> None:
    sys.exit(main())
