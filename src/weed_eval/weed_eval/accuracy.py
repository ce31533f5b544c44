"""`localizer-accuracy`: the paper's Tables 9 and 11 on the simulator's bags, against two references.

Table 9 is the target depth error before and after WLS, Table 11 the 3D error of the target board.

    ./ws run weed_sim sim bags --large --out /tmp/sim_large        # the 1280x800 sequences, once
    ./ws run weed_eval localizer-accuracy --bags /tmp/sim_large --output runs/accuracy

Per plant and frame of sim_static_{300,500,800}mm, the representative depth (target_depth) from:
- `before`: the initial disparity (SGBM by default; `--backend raft --weights W`), no refinement;
- `box median`: the plain median depth of the initial disparity inside the box;
- `fixed WLS`: the same WLS without detections (one λ = lambda_background, one S = s_min);
- `adaptive WLS`: the detection-guided WLS (eq. 8-10);
against the truth: the median true depth over the plant's visible pixels. Boxes and scores
come from the shipped detector (`--boxes detector`, matched to the truth at IoU >= 0.5; the
unmatched are counted, not scored) or from the ground truth (`--boxes truth`, score
`--truth_score`). Table 11: each board target dot in a box of twice its diameter, located
as a flat target after adaptive WLS, errors per axis in the laser frame of the hand-eye file.
Prints both tables beside the paper's, writes metrics.json, tables.md (a markdown fragment) and
depth_mae.png (the paper's Figure 14).
"""
from __future__ import annotations

import argparse
from dataclasses import dataclass, field
import json
from pathlib import Path
import sys
import time

import numpy as np
from tqdm import tqdm

from localizer.hand_eye import HandEye
from localizer.target_depth import box_median_depth, DepthOptions, measure_target
from stereo_depth.estimator import DisparityEstimator
from stereo_depth.sgbm import FARTHEST_DEPTH_M
from weed_common.stereo import box_iou, RectifiedStereo
from weed_eval.perception import load_detector
from wls_refiner import refine
from wls_refiner.refinement import DEFAULT_LAMBDA_BACKGROUND, DEFAULT_LAMBDA_TARGET, DEFAULT_S_MIN

METHODS = ('before', 'box median', 'fixed WLS', 'adaptive WLS')
# The paper's Table 9 (MAE, RMSE, Std, Max in mm; RAFT-Stereo, 10 real pairs a distance) and Table 11
# (mean absolute error per axis and the 3D error's mean and max over its five points, mm).
PAPER_TABLE9 = {
    300: {'before': (12, 12.6, 3.8, 18), 'adaptive WLS': (3, 3.4, 1.6, 6)},
    500: {'before': (25, 26.2, 7.8, 38), 'adaptive WLS': (5, 5.7, 2.4, 9)},
    800: {'before': (50, 52.5, 15.5, 76), 'adaptive WLS': (8, 8.9, 3.8, 14)},
}
PAPER_TABLE11 = {'x': (2.2, None), 'y': (2.6, None), 'z': (3.2, None), '3d': (4.7, 5.8)}
STATIC_BAGS = {300: 'sim_static_300mm', 500: 'sim_static_500mm', 800: 'sim_static_800mm'}
BOARD_BAG = 'sim_board_300mm'
MARKER_RADIUS_M = 0.004    # weed_sim.scene.generate_board's dots


@dataclass(frozen=True)
class RefineSettings:
    """The WLS weights the evaluation refines with; the refiner's own defaults unless given."""

    lambda_background: float = DEFAULT_LAMBDA_BACKGROUND
    lambda_target: float = DEFAULT_LAMBDA_TARGET
    s_min: float = DEFAULT_S_MIN


def error_statistics(errors_m) -> dict[str, float]:
    """MAE, RMSE, Std (of the signed errors) and Max |error| in mm, and the count."""
    errors = np.asarray(errors_m, dtype=np.float64) * 1000
    if errors.size == 0:
        return {'n': 0, 'mae': float('nan'), 'rmse': float('nan'), 'std': float('nan'), 'max': float('nan')}
    return {'n': int(errors.size), 'mae': float(np.mean(np.abs(errors))), 'rmse': float(np.sqrt(np.mean(errors ** 2))),
            'std': float(np.std(errors)), 'max': float(np.max(np.abs(errors)))}


@dataclass
class DepthErrors:
    """Signed depth errors (m) per method, and the targets that could not be scored."""

    errors: dict[str, list[float]] = field(default_factory=lambda: {m: [] for m in METHODS})
    truths_m: list[float] = field(default_factory=list)
    missed: int = 0         # weeds without a matching detection
    no_depth: int = 0       # matched, but some method had no valid depth


class Evaluation:
    def __init__(self, estimator: DisparityEstimator, *, boxes: str = 'detector', truth_score: float = 0.9,
                 detector=None, settings: RefineSettings = RefineSettings(),
                 depth_options: DepthOptions = DepthOptions()) -> None:
        self.estimator = estimator
        self.boxes = boxes
        self.truth_score = truth_score
        self.detector = detector      # callable rgb -> (K, 9) rows box, score, class, base; for boxes='detector'
        self.settings = settings
        self.depth_options = depth_options
        self.seconds: dict[str, list[float]] = {'disparity': [], 'fixed WLS': [], 'adaptive WLS': []}

    def _refine(self, name: str, initial, guide, boxes, scores) -> np.ndarray:
        started = time.perf_counter()
        refined = refine(initial, guide, boxes, scores, lambda_background=self.settings.lambda_background,
                         lambda_target=self.settings.lambda_target, s_min=self.settings.s_min)
        self.seconds[name].append(time.perf_counter() - started)
        return refined

    def _disparity(self, frame) -> np.ndarray:
        started = time.perf_counter()
        initial = self.estimator(frame.left, frame.right)
        self.seconds['disparity'].append(time.perf_counter() - started)
        return initial

    def _targets(self, frame) -> tuple[list[tuple[tuple, float, int]], int]:
        """(box, score, truth instance) of each scored weed, and the number of weeds no detection matched."""
        weeds = list(frame.messages['/ground_truth/targets'].targets)
        truth_boxes = [(t.x_min, t.y_min, t.x_max, t.y_max) for t in weeds]
        if self.boxes == 'truth':
            return [(box, self.truth_score, t.track_id - 1) for box, t in zip(truth_boxes, weeds)], 0
        found = [tuple(row) for row in np.asarray(self.detector(frame.left)).tolist()]
        matched, used = [], set()
        for box, t in zip(truth_boxes, weeds):
            best = max(((box_iou(box, d[:4]), k) for k, d in enumerate(found) if k not in used), default=(0.0, -1))
            if best[0] >= 0.5:
                used.add(best[1])
                matched.append((found[best[1]][:4], float(found[best[1]][4]), t.track_id - 1))
        return matched, len(weeds) - len(matched)

    def depth_errors(self, frames) -> DepthErrors:
        result = DepthErrors()
        for frame in frames:
            camera = frame.stereo
            initial = self._disparity(frame)
            targets, missed = self._targets(frame)
            result.missed += missed
            boxes = np.array([box for box, _, _ in targets], dtype=np.float64).reshape(-1, 4)
            scores = np.array([score for _, score, _ in targets], dtype=np.float64)
            fixed = self._refine('fixed WLS', initial, frame.left, [], [])
            adaptive = self._refine('adaptive WLS', initial, frame.left, boxes, scores)
            truth_depth = camera.depth_from_disparity(frame.truth_disparity)
            instances = frame.instances
            for box, _, instance in targets:
                truth = float(np.nanmedian(truth_depth[instances == instance]))
                measured = {name: measure_target(disparity, box, camera, self.depth_options, frame.left)
                            for name, disparity in (('before', initial), ('fixed WLS', fixed),
                                                    ('adaptive WLS', adaptive))}
                estimates = {name: m.depth_m if m is not None else None for name, m in measured.items()}
                estimates['box median'] = box_median_depth(initial, box, camera)
                if any(value is None for value in estimates.values()):
                    result.no_depth += 1
                    continue
                result.truths_m.append(truth)
                for name in METHODS:
                    result.errors[name].append(estimates[name] - truth)
        return result

    def board_errors(self, frames, hand_eye: HandEye) -> dict[str, dict[str, list[float]]]:
        """Per method ('before', 'adaptive WLS'), signed errors (m) of the dots along x, y, z and in 3D."""
        errors = {name: {axis: [] for axis in ('x', 'y', 'z', '3d')} for name in ('before', 'adaptive WLS')}
        for frame in frames:
            camera = frame.stereo
            markers = frame.markers_camera
            pixels = camera.project(markers)
            radius = camera.fx * MARKER_RADIUS_M / markers[:, 2]
            # Edge coordinates: a pixel centre u lies at x = u + 0.5.
            boxes = np.column_stack([pixels - 2 * radius[:, None] + 0.5, pixels + 2 * radius[:, None] + 0.5])
            boxes = boxes[:, [0, 1, 2, 3]]
            initial = self._disparity(frame)
            adaptive = self._refine('adaptive WLS', initial, frame.left, boxes, np.full(len(boxes), self.truth_score))
            for name, disparity in (('before', initial), ('adaptive WLS', adaptive)):
                for box, truth in zip(boxes, markers):
                    measured = measure_target(disparity, box, camera, self.depth_options, frame.left)
                    if measured is None:
                        continue
                    difference = hand_eye.to_laser(measured.base_camera) - hand_eye.to_laser(truth)
                    for axis, value in zip('xyz', difference):
                        errors[name][axis].append(float(value))
                    errors[name]['3d'].append(float(np.linalg.norm(difference)))
        return errors


def format_table9(rows: dict[int, dict[str, dict]]) -> str:
    lines = ['| distance | method | n | MAE (mm) | RMSE (mm) | Std (mm) | Max (mm) '
             '| paper MAE / RMSE / Std / Max (mm) |',
             '| --- | --- | ---: | ---: | ---: | ---: | ---: | --- |']
    for distance, methods in rows.items():
        for name in METHODS:
            s = methods[name]
            paper = PAPER_TABLE9.get(distance, {}).get(name)
            paper_text = ' / '.join(f'{v:g}' for v in paper) if paper else ''
            lines.append(f"| {distance} mm | {name} | {s['n']} | {s['mae']:.1f} | {s['rmse']:.1f} | {s['std']:.1f} | "
                         f"{s['max']:.1f} | {paper_text} |")
    return '\n'.join(lines)


def format_table11(board: dict[str, dict[str, dict]]) -> str:
    lines = ['| method | axis | n | MAE (mm) | RMSE (mm) | Std (mm) | Max (mm) | paper MAE / Max (mm) |',
             '| --- | --- | ---: | ---: | ---: | ---: | ---: | --- |']
    for name, axes in board.items():
        for axis, s in axes.items():
            paper = PAPER_TABLE11[axis] if name == 'adaptive WLS' else None
            paper_text = ' / '.join('' if v is None else f'{v:g}' for v in paper) if paper else ''
            lines.append(f"| {name} | {axis} | {s['n']} | {s['mae']:.1f} | {s['rmse']:.1f} | {s['std']:.1f} | "
                         f"{s['max']:.1f} | {paper_text} |")
    return '\n'.join(lines)


def tables_markdown(table9: dict, details: dict, table11: dict, backend: str, boxes: str, laser_frame: str,
                    camera: RectifiedStereo) -> str:
    """Tables 9 and 11 as a markdown fragment, with what they were measured on."""
    detail_lines = [f'- {d} mm: weeds the detector missed {detail["missed weeds"]}, without a depth '
                    f'{detail["no depth"]}' for d, detail in details.items()]
    return '\n'.join([
        f'### Table 9: target depth error before and after WLS ({backend} initial disparity, {boxes} boxes)', '',
        f'Per plant and frame of the simulated {camera.width}x{camera.height} static bags, the representative '
        'depth against the median '
        "true depth of the plant's visible pixels. The paper's figures (RAFT-Stereo on 10 real pairs a distance) "
        "are beside ours: its 'Before WLS' row beside `before`, 'After WLS' beside `adaptive WLS`.", '',
        format_table9(table9), '', *detail_lines, '', '![depth MAE](depth_mae.png)', '',
        f'### Table 11: static target 3D error (simulated board, laser frame `{laser_frame}`)', '',
        "Each board dot located as a flat target; signed errors per axis and the 3D error. The paper's five real "
        'points: mean absolute error per axis, and the mean and max of the 3D error.', '',
        format_table11(table11), '',
    ])


def plot_mae(rows: dict[int, dict[str, dict]], path: Path) -> None:
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    distances = list(rows)
    width = 0.2
    figure, axes = plt.subplots(figsize=(7, 4))
    for k, name in enumerate(METHODS):
        values = [rows[d][name]['mae'] for d in distances]
        axes.bar(np.arange(len(distances)) + (k - 1.5) * width, values, width, label=name)
    axes.set_xticks(np.arange(len(distances)), [f'{d} mm' for d in distances])
    axes.set_ylabel('target depth MAE (mm)')
    axes.set_title('Depth MAE before and after WLS (simulated bags)')
    axes.legend()
    figure.tight_layout()
    figure.savefig(path, dpi=120)
    plt.close(figure)


def parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog='localizer-accuracy', description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument('--bags', type=Path, required=True, help='folder with the sim_static_*mm and sim_board_300mm bags')
    p.add_argument('--output', type=Path, default=Path('runs/accuracy'), help='where metrics.json and the plot go')
    p.add_argument('--boxes', choices=['detector', 'truth'], default='detector')
    p.add_argument('--truth_score', type=float, default=0.9, help='score given to ground-truth boxes and board dots')
    p.add_argument('--backend', choices=['sgbm', 'raft'], default='sgbm', help='initial disparity')
    p.add_argument('--weights', help='RAFT-Stereo weights (backend raft)')
    p.add_argument('--preset', default='', help="disparity speed preset (stereo_depth.presets; '' = the backend's "
                   'default): processing scale, SGBM mode and block size, RAFT-Stereo iterations')
    p.add_argument('--iters', type=int, default=0, help="RAFT-Stereo iterations (0 = the preset's)")
    p.add_argument('--max-depth', type=float, default=FARTHEST_DEPTH_M, metavar='M',
                   help="SGBM: farthest depth searched, as the disparity node's max_depth_m (0 = no far limit)")
    p.add_argument('--lambda_background', type=float, default=RefineSettings.lambda_background)
    p.add_argument('--lambda_target', type=float, default=RefineSettings.lambda_target)
    p.add_argument('--s_min', type=float, default=RefineSettings.s_min)
    p.add_argument('--hand_eye', type=Path, help="hand-eye YAML (default: the package's example)")
    p.add_argument('--frames', type=int, default=0, help='frames per bag (0 = all)')
    return p


def main(argv: list[str] | None = None) -> int:
    args = parser().parse_args(argv)
    from weed_sim.bag_frames import read_frames

    missing = [name for name in [*STATIC_BAGS.values(), BOARD_BAG]
               if not (args.bags / name / 'metadata.yaml').is_file()]
    if missing:
        print(f"error: {args.bags} lacks {', '.join(missing)}; make them with "
              f'`./ws run weed_sim sim bags --large --out {args.bags}`', file=sys.stderr)
        return 2

    def frames(name: str):
        for index, frame in enumerate(read_frames(args.bags / name)):
            if args.frames and index >= args.frames:
                return
            yield frame

    camera = next(read_frames(args.bags / BOARD_BAG)).stereo
    from stereo_depth.presets import preset_stage, speed_preset
    try:
        preset = speed_preset(args.backend, args.preset).with_overrides(iterations=args.iters)
    except ValueError as exc:
        print(f'error: {exc}', file=sys.stderr)
        return 2
    estimator = preset_stage(preset, max_depth_m=args.max_depth, weights=args.weights)
    estimator.set_stereo(camera)
    hand_eye = HandEye.load(args.hand_eye) if args.hand_eye else HandEye.load(_default_hand_eye())
    evaluation = Evaluation(estimator, boxes=args.boxes, truth_score=args.truth_score,
                            detector=load_detector().detect if args.boxes == 'detector' else None,
                            settings=RefineSettings(args.lambda_background, args.lambda_target, args.s_min))
    table9, details = {}, {}
    for distance, name in tqdm(STATIC_BAGS.items(), desc='Table 9', unit='bag'):
        result = evaluation.depth_errors(frames(name))
        table9[distance] = {method: error_statistics(result.errors[method]) for method in METHODS}
        details[distance] = {'missed weeds': result.missed, 'no depth': result.no_depth,
                             'truth depth median (mm)': (float(np.median(result.truths_m) * 1000)
                                                         if result.truths_m else None)}
    board = evaluation.board_errors(frames(BOARD_BAG), hand_eye)
    table11 = {name: {axis: error_statistics(values) for axis, values in axes.items()} for name, axes in board.items()}
    timing = {name: float(np.median(values)) * 1000 for name, values in evaluation.seconds.items() if values}

    print(f'\nTable 9: target depth error ({args.backend} initial disparity, preset {preset.name}, '
          f'{args.boxes} boxes)\n')
    print(format_table9(table9))
    for distance, detail in details.items():
        print(f'  {distance} mm: {detail}')
    print(f'\nTable 11: board target 3D error, laser frame ({hand_eye.parent_frame})\n')
    print(format_table11(table11))
    print('\nmedian time per frame (ms): ' + ', '.join(f'{k} {v:.0f}' for k, v in timing.items()))
    args.output.mkdir(parents=True, exist_ok=True)
    (args.output / 'metrics.json').write_text(json.dumps(
        {'table9': table9, 'table9_details': details, 'table11': table11, 'median_ms': timing,
         'options': {k: str(v) for k, v in vars(args).items()}}, indent=2))
    plot_mae(table9, args.output / 'depth_mae.png')
    (args.output / 'tables.md').write_text(tables_markdown(table9, details, table11, args.backend, args.boxes,
                                                           hand_eye.parent_frame, camera))
    print(f'\nwrote {args.output / "metrics.json"}, {args.output / "tables.md"} and {args.output / "depth_mae.png"}')
    return 0


def _default_hand_eye() -> Path:
    from localizer.node import default_hand_eye_file
    return default_hand_eye_file()


def entry_point() -> None:
    sys.exit(main())
