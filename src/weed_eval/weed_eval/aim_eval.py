"""`aim-eval`: where the aim point falls against each plant's true base, on fresh simulated scenes.

    ./ws run weed_eval aim-eval --seed 7100 --scenes 20 --heights 0.3 0.5 0.8 --output runs/aim

Per height, SCENES scenes of `weed_sim.scene_seeds.evaluation_scene(SEED, k, ...)` (1280x800,
straight down; their seeds never reproduce a training scene of `sim yolo`, see that module), each
run through the perception stages as the nodes run them with their default parameters: the
detector (`--boxes detector`: the shipped weights or `--weights`, with the node's base refiner,
`--base-refiner`; `--boxes truth`: the true boxes with the true base as a confident keypoint),
SGBM, the adaptive WLS, the localizer (merging, crops, keypoint or canopy aim point). Every scene
is localised by both aim methods (`canopy`: the localizer's aim.use_keypoint off; merging still
sees the keypoints), on the refined and on the unrefined disparity; `--method` picks the one the JSON line reports.

A target belongs to the true plant whose box it overlaps most (IoU >= 0.3). The weeds counted
are those whose base lies in the frame: a plant whose base is outside the image (its leaves reach
in over the border) has no aim point in this frame, and is counted apart (`base_outside`; the
robot sees it whole in another frame). A weed is found when at least one weed target belongs to
it, and its aim error is the 3D distance from the
highest-scoring such target's aim point to its true base. A crop target is a weed target that
belongs to a crop (must be 0: the laser would be pointed at a crop). The depth bias is the mean
signed error of the aim points' z (positive: too far from the camera).

Writes DIR/report.md (tables per height and method), DIR/aim_errors.png (error distributions,
keypoint against canopy) and DIR/metrics.json; `--json` prints one JSON object as the last line:
{"heights": {"0.3": {"weeds", "found", "median_mm", "mean_mm", "p95_mm", "within_5mm", ...}, ...},
"crop_targets": n, ...}.
"""
from __future__ import annotations

import argparse
from dataclasses import dataclass, field
import json
from pathlib import Path
import sys

import numpy as np
from tqdm import tqdm

from localizer.hand_eye import HandEye
from localizer.localize import Detection, FrameResult, Localizer
from localizer.target_depth import DepthOptions
from weed_common.stereo import box_iou
from weed_eval.perception import load_detector, NODE_CONFIDENCE, refined

METHODS = ('keypoint', 'canopy')
DISPARITIES = ('refined', 'unrefined')
MIN_IOU = 0.3              # a target's box overlaps its plant's true box at least this much
WITHIN_MM = (3, 5, 10)


@dataclass
class Tally:
    """One height, aim method and disparity: what the localizer made of the plants."""

    weeds: int = 0              # weeds whose base lies in the frame
    base_outside: int = 0       # weeds in view whose base lies outside the frame: not counted in `weeds`
    found: int = 0
    errors_m: list[float] = field(default_factory=list)
    z_errors_m: list[float] = field(default_factory=list)
    methods: dict[str, int] = field(default_factory=dict)
    targets_per_found_weed: list[int] = field(default_factory=list)
    crops: int = 0
    crop_detections: int = 0
    crop_targets: int = 0
    false_targets: int = 0

    def summary(self) -> dict:
        errors = np.asarray(self.errors_m) * 1000
        z = np.asarray(self.z_errors_m) * 1000
        stats = {'weeds': self.weeds, 'base_outside': self.base_outside, 'found': self.found,
                 'found_share': round(self.found / self.weeds, 4) if self.weeds else None,
                 'median_mm': _round(np.median(errors)) if errors.size else None,
                 'mean_mm': _round(errors.mean()) if errors.size else None,
                 'p95_mm': _round(np.percentile(errors, 95)) if errors.size else None,
                 'depth_bias_mm': _round(z.mean()) if z.size else None,
                 'crops': self.crops, 'crop_detections': self.crop_detections, 'crop_targets': self.crop_targets,
                 'false_targets': self.false_targets,
                 'targets_per_weed': (round(float(np.mean(self.targets_per_found_weed)), 3)
                                      if self.targets_per_found_weed else None),
                 'aim_methods': dict(sorted(self.methods.items()))}
        for mm in WITHIN_MM:
            stats[f'within_{mm}mm'] = round(float((errors <= mm).mean()), 4) if errors.size else None
        return stats


def _round(value) -> float:
    return round(float(value), 2)


def truth_detections(frame, width: int, height: int) -> list[Detection]:
    """The frame's plants as a perfect detector with a keypoint head would report them (crops labelled crop)."""
    found = []
    for plant in frame.truth.plants:
        base = tuple(plant.reference_pixel + 0.5) if plant.base_in_image(width, height) else None
        found.append(Detection(max(plant.class_id, 0), plant.label, 1.0, tuple(float(v) for v in plant.box), base,
                               1.0 if base is not None else 0.0))
    return found


def judge(result: FrameResult, plants, tally: Tally, width: int, height: int) -> None:
    """Match one frame (`width` x `height` pixels)'s targets and crops to the true plants and count into `tally`."""
    in_view = [p for p in plants if p.is_weed]
    weeds = [p for p in in_view if p.base_in_image(width, height)]
    tally.weeds += len(weeds)
    tally.base_outside += len(in_view) - len(weeds)
    tally.crops += len(plants) - len(in_view)

    def owner(box):
        overlaps = [(box_iou(box, p.box), k) for k, p in enumerate(plants)]
        best, index = max(overlaps, default=(0.0, -1))
        return plants[index] if best >= MIN_IOU else None

    by_plant: dict[int, list] = {}
    for target in result.targets:
        plant = owner(target.detection.box)
        if plant is None:
            tally.false_targets += 1
        elif not plant.is_weed:
            tally.crop_targets += 1
        else:
            by_plant.setdefault(plant.instance, []).append(target)
    for crop in result.crops:
        plant = owner(crop.detection.box)
        tally.crop_detections += int(plant is not None and not plant.is_weed)
    for plant in weeds:
        targets = by_plant.get(plant.instance)
        if not targets:
            continue
        tally.found += 1
        tally.targets_per_found_weed.append(len(targets))
        best = max(targets, key=lambda t: t.detection.score)
        tally.errors_m.append(float(np.linalg.norm(best.position_camera - plant.reference_camera)))
        tally.z_errors_m.append(float(best.position_camera[2] - plant.reference_camera[2]))
        tally.methods[best.depth.method] = tally.methods.get(best.depth.method, 0) + 1


def evaluate(seed: int, scenes: int, heights: list[float], *, boxes: str = 'detector', weights: str = '',
             lighting: str | None = None, scale: float = 1.0, image_size: int = 0, base_refiner: str = 'auto',
             confidence: float = NODE_CONFIDENCE, crop_confidence: float = NODE_CONFIDENCE,
             progress: bool = True) -> tuple[dict, dict]:
    """The report and the aim errors behind its plot.

    The report: per height, aim method and disparity a `summary`, and the run's description; the
    errors: the refined disparity's aim errors (m) per height and method.
    """
    from localizer.node import default_hand_eye_file
    from stereo_depth.presets import preset_stage, speed_preset
    from weed_sim.camera import StereoCamera
    from weed_sim.render import StereoRenderer
    from weed_sim.scene_seeds import evaluation_scene
    from weed_sim.sequences import render_sequence

    detector = (load_detector(weights, confidence, image_size=image_size, base_refiner=base_refiner,
                              crop_confidence=crop_confidence) if boxes == 'detector' else None)
    hand_eye = HandEye.load(default_hand_eye_file())
    base = StereoCamera().scaled(scale)
    renderer = StereoRenderer(base)
    tallies = {h: {m: {d: Tally() for d in DISPARITIES} for m in METHODS} for h in heights}
    steps = tqdm(total=scenes * len(heights), desc='aim-eval', unit='scene', disable=not progress)
    for height in heights:
        camera = base.at(height)
        estimator = preset_stage(speed_preset('sgbm'))   # the disparity node's default preset and window
        estimator.set_stereo(camera.stereo)
        for index in range(scenes):
            spec = evaluation_scene(seed, index, base, height, lighting=lighting)
            frame = next(render_sequence(spec, renderer=renderer))
            detections = (detector.detections(frame.left) if detector is not None
                          else truth_detections(frame, camera.stereo.width, camera.stereo.height))
            initial = estimator(frame.left, frame.right)
            for name, disparity in (('refined', refined(initial, frame.left, detections)), ('unrefined', initial)):
                for method in METHODS:
                    localizer = Localizer(hand_eye, DepthOptions(use_keypoint=method == 'keypoint'))
                    result = localizer.process(frame.stamp_ns, disparity, camera.stereo, detections, frame.left)
                    judge(result, frame.truth.plants, tallies[height][method][name], camera.stereo.width,
                          camera.stereo.height)
            steps.update()
    steps.close()
    report = {'seed': seed, 'scenes': scenes, 'boxes': boxes,
              'weights': detector.path if detector is not None else 'ground truth',
              'base_refiner': base_refiner if detector is not None else 'none',
              'confidence_threshold': confidence if detector is not None else None,
              'crop_confidence_threshold': crop_confidence if detector is not None else None,
              'lighting': lighting or 'cycled', 'resolution': f'{base.stereo.width}x{base.stereo.height}',
              'results': {f'{h:g}': {m: {d: tallies[h][m][d].summary() for d in DISPARITIES} for m in METHODS}
                          for h in heights}}
    errors = {f'{h:g}': {m: tallies[h][m]['refined'].errors_m for m in METHODS} for h in heights}
    return report, errors


def headline(report: dict, method: str, disparity: str = 'refined') -> dict:
    """The JSON line: per height the chosen method's figures, and the crop targets over every run."""
    keys = ('weeds', 'base_outside', 'found', 'median_mm', 'mean_mm', 'p95_mm', 'within_3mm', 'within_5mm',
            'within_10mm',
            'depth_bias_mm', 'crops', 'crop_detections', 'crop_targets', 'targets_per_weed')
    heights = {h: {k: per[method][disparity][k] for k in keys} for h, per in report['results'].items()}
    crop_targets = sum(per[m][d]['crop_targets'] for per in report['results'].values()
                       for m in METHODS for d in DISPARITIES)
    return {'seed': report['seed'], 'scenes': report['scenes'], 'boxes': report['boxes'], 'method': method,
            'disparity': disparity, 'heights': heights, 'crop_targets': crop_targets}


def markdown(report: dict) -> str:
    lines = [f"# aim-eval: seed {report['seed']}, {report['scenes']} scenes per height, boxes from "
             f"{report['boxes']} ({report['weights']}, base refiner {report.get('base_refiner', 'none')}), "
             f"{report['resolution']}, lighting {report['lighting']}", '',
             '| height | method | disparity | weeds | base outside | found | median (mm) | mean (mm) | p95 (mm) '
             '| <= 3 mm | <= 5 mm '
             '| <= 10 mm | depth bias (mm) | targets per weed | crops | crop detections | crop targets |',
             '| --- | --- | --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: '
             '| ---: | ---: |']
    for height, per in report['results'].items():
        for method in METHODS:
            for disparity in DISPARITIES:
                s = per[method][disparity]
                lines.append(
                    f"| {height} m | {method} | {disparity} | {s['weeds']} | {s['base_outside']} | {s['found']} "
                    f"| {_text(s['median_mm'])} "
                    f"| {_text(s['mean_mm'])} | {_text(s['p95_mm'])} | {_share(s['within_3mm'])} "
                    f"| {_share(s['within_5mm'])} | {_share(s['within_10mm'])} | {_text(s['depth_bias_mm'])} "
                    f"| {_text(s['targets_per_weed'])} | {s['crops']} | {s['crop_detections']} | {s['crop_targets']} |")
    return '\n'.join(lines) + '\n'


def _text(value) -> str:
    return '' if value is None else f'{value:g}'


def _share(value) -> str:
    return '' if value is None else f'{100 * value:.0f} %'


def plot(errors: dict[str, dict[str, list[float]]], path: Path) -> Path:
    """Cumulative distributions of the aim error per height, keypoint against canopy (refined disparity)."""
    import matplotlib
    matplotlib.use('Agg')
    from matplotlib import pyplot as plt

    figure, axes = plt.subplots(1, len(errors), figsize=(4.2 * len(errors), 3.6), squeeze=False, sharey=True)
    for axis, (height, per_method) in zip(axes[0], errors.items()):
        for method, style in zip(METHODS, ('-', '--')):
            values = np.sort(np.asarray(per_method[method]) * 1000)
            if values.size:
                axis.plot(values, np.arange(1, values.size + 1) / values.size, style, label=method)
        axis.set_xlim(0, 40)
        axis.set_title(f'{height} m')
        axis.set_xlabel('aim error to the true base (mm)')
        axis.grid(alpha=0.3)
    axes[0][0].set_ylabel('share of found weeds')
    axes[0][0].legend()
    figure.tight_layout()
    figure.savefig(path, dpi=110)
    plt.close(figure)
    return path


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog='aim-eval', description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument('--seed', type=int, required=True, help='evaluation seed (any integer)')
    parser.add_argument('--scenes', type=int, default=20, help='scenes per height')
    parser.add_argument('--heights', type=float, nargs='+', default=[0.3, 0.5, 0.8], help='camera heights (m)')
    parser.add_argument('--boxes', choices=['detector', 'truth'], default='detector')
    parser.add_argument('--method', choices=METHODS, default='keypoint', help='aim method of the JSON line')
    parser.add_argument('--weights', default='', help='detector checkpoint (default: the shipped one)')
    parser.add_argument('--imgsz', type=int, default=0, help="detector input size (default: the checkpoint's)")
    parser.add_argument('--conf', type=float, default=NODE_CONFIDENCE,
                        help=f"the detector node's confidence_threshold (default {NODE_CONFIDENCE}, the node's)")
    parser.add_argument('--crop-conf', type=float, default=NODE_CONFIDENCE,
                        help=f"the detector node's crop_confidence_threshold (default {NODE_CONFIDENCE}, the node's)")
    parser.add_argument('--base-refiner', default='auto',
                        help="the detector node's base_refiner: auto (the shipped one for the shipped detector), "
                             'none, or a checkpoint')
    parser.add_argument('--light', choices=['sunny', 'overcast', 'rainy', 'night'], default=None,
                        help='one lighting for every scene (default: the four in turn)')
    parser.add_argument('--scale', type=float, default=1.0, help='resolution factor (1 = 1280x800)')
    parser.add_argument('--output', type=Path, required=True)
    parser.add_argument('--json', action='store_true', help='print one JSON object as the last line')
    args = parser.parse_args(argv)
    if args.scenes < 1 or any(not 0.1 <= h <= 2.0 for h in args.heights):
        parser.error('--scenes must be >= 1 and every height within 0.1..2 m')
    report, errors = evaluate(args.seed, args.scenes, args.heights, boxes=args.boxes, weights=args.weights,
                              lighting=args.light, scale=args.scale, image_size=args.imgsz,
                              base_refiner=args.base_refiner, confidence=args.conf, crop_confidence=args.crop_conf)
    args.output.mkdir(parents=True, exist_ok=True)
    (args.output / 'metrics.json').write_text(json.dumps(report, indent=1))
    (args.output / 'report.md').write_text(markdown(report))
    plot(errors, args.output / 'aim_errors.png')
    line = headline(report, args.method)
    print(markdown(report))
    print(f'wrote {args.output / "report.md"}, {args.output / "aim_errors.png"}, {args.output / "metrics.json"}')
    if args.json:
        print(json.dumps(line))
    return 0


def entry_point() -> None:
    sys.exit(main())
