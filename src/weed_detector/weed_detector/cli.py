"""`weed-detector`: the detector's user command.

Its commands:

    weed-detector info --model mcs-yolov8 --imgsz 640 --json
    weed-detector info --ablation MC            (any of M, C, S on the YOLOv8n base)
    weed-detector split --data data.yaml --holdout 100 --output DIR   part of train held out (DIR/data.yaml)
    weed-detector train --data data.yaml [--model mcs-yolov8] [--epochs 300] ...
    torchrun --nproc_per_node 4 -m weed_detector.cli train --data data.yaml --device cuda   (DDP)
    weed-detector val --weights best.pt --data data.yaml [--json]   COCO metrics, latency, memory, plots
    weed-detector predict --weights best.pt --source images/ [--output runs/predict] [--backend onnxruntime [--int8]]
    weed-detector base-train --data data.yaml [more.yaml] --output base.pt [--proposals sim]   the base refiner
    weed-detector base-val --weights base.pt --data data.yaml [--detector sim]   base error on the detector's boxes:
                                   box centre, the detector's keypoint, the refiner's
    weed-detector export --weights best.pt [--output best.onnx] [--int8 --data data.yaml]   (int8: best.int8.onnx)
    weed-detector bench --source images/ [--data data.yaml] [--ultralytics-weights yolov8n.pt]   predict time per
                                   image, stage by stage: ours in torch, ONNX Runtime and int8, ultralytics' YOLOv8n
    weed-detector ablation --data data.yaml --output DIR [--epochs 300] [--variants ...]   the paper's Tables 3, 4, 7
    weed-detector baselines --data data.yaml --output DIR [--epochs 300] [--models ...]   Table 5: ours beside
                                   torchvision's SSDlite, Faster R-CNN and RetinaNet, trained with one budget
    weed-detector cam --weights A.pt B.pt --data data.yaml --output DIR [--layers p3 p4]   KPCA-CAM, Figure 11, Table 8
    weed-detector compare --weights A.pt B.pt --data data.yaml --output DIR [--per-class 1]   Figure 12
"""
from __future__ import annotations

import argparse
import json
from pathlib import Path
import sys
import tempfile

import cv2
import numpy as np
import torch

from weed_detector import checkpoint
from weed_detector.ablation import run_ablation, VARIANT_NAMES
from weed_detector.base_refiner import BaseRefiner, crop_class_ids
from weed_detector.base_training import BaseTrainOptions, detector_base_errors, ESTIMATES, train_base_net
from weed_detector.complexity import gflops, parameter_count
from weed_detector.data import DatasetError, holdout_split, IMAGE_SUFFIXES, YoloDataset
from weed_detector.detector_comparison import ENTRY_NAMES, run_comparison
from weed_detector.evaluate import coco_metrics, confusion_matrix, keypoint_metrics, predict_dataset
from weed_detector.export import export_onnx, onnx_beside, OnnxDetector, quantize_int8
from weed_detector.inference import detect, draw, keypoint_count
from weed_detector.kpca_cam import DEFAULT_LANDMARKS, DEFAULT_LAYERS, DEFAULT_THRESHOLD, NECK_OUTPUTS, run_cam
from weed_detector.models import ablation_config, BASELINES, Detector, WEED_CLASSES
from weed_detector.plots import save_confusion_matrix, save_pr_curves
from weed_detector.profiling import detection_latency, peak_memory_mb
from weed_detector.side_by_side import run_compare
from weed_detector.speed_bench import bench_table, our_engines, run_bench, ultralytics_engine
from weed_detector.train import Distributed, train, TrainOptions

MODELS = {'yolov8n': '', 'mcs-yolov8': 'MCS'}
WEIGHTS_HELP = f"checkpoint file or a shipped one's short name ({', '.join(checkpoint.SHIPPED_WEIGHTS)})"


def command_info(args: argparse.Namespace) -> None:
    modules = args.ablation if args.ablation is not None else MODELS[args.model]
    class_names = tuple(f'class{i}' for i in range(args.classes)) if args.classes else WEED_CLASSES
    config = ablation_config(modules.replace(',', ''), class_names, args.imgsz, args.keypoints)
    torch.set_num_threads(args.threads)
    model = Detector(config)
    info = {'variant': config.variant, 'image_size': args.imgsz, 'num_classes': config.num_classes,
            'mobilenet': config.mobilenet, 'cbam': config.cbam, 'shape_iou': config.shape_iou,
            'keypoints': config.keypoints,
            'params': parameter_count(model), 'gflops': round(gflops(model, args.imgsz), 3)}
    if args.json:
        print(json.dumps(info))
    else:
        print(f"{info['variant']}: {info['params'] / 1e6:.3f} M parameters, {info['gflops']:.2f} GFLOPs at "
              f"{args.imgsz}x{args.imgsz}, {info['num_classes']} classes")


def command_predict(args: argparse.Namespace) -> None:
    torch.set_num_threads(args.threads)
    model, _ = checkpoint.load(args.weights, kind='detector')
    size = args.imgsz or model.config.image_size
    output = Path(args.output)
    output.mkdir(parents=True, exist_ok=True)
    count = 0
    with tempfile.TemporaryDirectory() as folder, (output / 'detections.jsonl').open('w') as lines:
        forward = inference_engine(args, model.eval(), size, Path(folder))
        for rgb, path in read_images(args.source):
            count += 1
            found = detect(forward, rgb, size, confidence=args.conf, iou_threshold=args.iou, rect=not args.square)
            cv2.imwrite(str(output / f'{path.stem}.png'), draw(rgb, found, model.config.class_names)[..., ::-1])
            lines.write(json.dumps({'image': str(path), 'detections': [
                {'label': model.config.class_names[int(c)], 'class_id': int(c), 'score': round(sc, 4),
                 'box': [round(v, 1) for v in (x0, y0, x1, y1)], 'base': [round(bx, 1), round(by, 1)],
                 'base_confidence': round(bc, 4)}
                for x0, y0, x1, y1, sc, c, bx, by, bc in found.tolist()]}) + '\n')
    print(f'{count} images -> {output}')


def command_val(args: argparse.Namespace) -> None:
    torch.set_num_threads(args.threads)
    model, metadata = checkpoint.load(args.weights, kind='detector')
    size = args.imgsz or model.config.image_size
    dataset = YoloDataset(args.data, args.split, size)
    names = model.config.class_names
    report = {'weights': str(args.weights), 'data': str(args.data), 'split': args.split,
              'variant': model.config.variant, 'image_size': size, 'params': parameter_count(model),
              'gflops': round(gflops(model, size), 3),
              'file_size_mb': round(Path(args.weights).stat().st_size / 2 ** 20, 3),
              'device': args.device, 'threads': args.threads, 'trained_on': metadata.get('trained_on')}
    model.to(args.device)
    with tempfile.TemporaryDirectory() as folder:
        forward = inference_engine(args, model.eval(), size, Path(folder))
        report['backend'] = args.backend + ' int8' * args.int8
        if args.runs:  # before the batched evaluation, so the peak memory is that of batch-1 detection
            images = [cv2.imread(str(path), cv2.IMREAD_COLOR)[..., ::-1].copy() for path in dataset.images[:20]]
            report['latency'] = detection_latency(forward, images, size, warmup=args.warmup, runs=args.runs,
                                                  device=args.device, confidence=args.conf, iou_threshold=args.iou)
            report.update(peak_memory_mb(args.device))
        predictions, targets = predict_dataset(forward, dataset, batch=args.batch, device=args.device)
    metrics = coco_metrics(predictions, targets, names, [(size, size)] * len(predictions), confidence=args.conf)
    if keypoint_count(model) and dataset.keypoints:
        metrics['keypoints'] = keypoint_metrics(predictions, targets, names, [(size, size)] * len(predictions),
                                                confidence=args.conf)
    matrix = confusion_matrix(predictions, targets, len(names), confidence=args.conf, iou_threshold=args.iou)
    output = Path(args.output)
    output.mkdir(parents=True, exist_ok=True)
    title = f'{model.config.variant}, {Path(args.data).parent.name}/{args.split}'
    report.update(metrics, confidence=args.conf, confusion_matrix=matrix.tolist(), files={
        'pr_curves': str(save_pr_curves(metrics['pr_curves'], metrics['per_class'], output / 'pr_curves.png',
                                        f'{title}\nprecision-recall at IoU 0.5')),
        'confusion_matrix': str(save_confusion_matrix(matrix, names, output / 'confusion_matrix.png',
                                                      f'{title}\nconfusion at conf >= {args.conf}, IoU {args.iou}')),
        'metrics': str(output / 'metrics.json')})
    (output / 'metrics.json').write_text(json.dumps(report, indent=1))
    if args.json:
        print(json.dumps(report))
        return
    print(f"{report['variant']} on {args.data} [{args.split}]: {metrics['images']} images, "
          f"{metrics['instances']} objects")
    print(f"  mAP@0.5 {metrics['map50']:.3f}  mAP@0.5:0.95 {metrics['map50_95']:.3f}  "
          f"P {metrics['precision']:.3f}  R {metrics['recall']:.3f} (conf >= {args.conf})")
    for name, ap in metrics['per_class'].items():
        print(f"  {name:>20}: AP@0.5 {ap['ap50']:.3f}  AP@0.5:0.95 {ap['ap50_95']:.3f}")
    if 'keypoints' in metrics:
        kp = metrics['keypoints']
        print(f"  base keypoint (OKS sigma {kp['sigma']}): AP {kp['kpt_ap']:.3f}  AP@0.5 {kp['kpt_ap50']:.3f}  "
              f"median error {_number(kp['median_px'])} px = {_number(kp['median_relative'])} of the box size")
        for name, per in kp['per_class'].items():
            print(f"  {name:>20}: keypoint AP {per['kpt_ap']:.3f}  median {_number(per['median_px'])} px "
                  f"({_number(per['median_relative'])} of the box, {per['bases']} bases)")
    print(f"  {report['params']:,} parameters, {report['gflops']:.2f} GFLOPs at {size}, "
          f"{report['file_size_mb']:.2f} MB file")
    if args.runs:
        latency = report['latency']
        print(f"  latency {latency['total_ms']:.1f} ms = pre {latency['preprocess_ms']:.1f} + forward "
              f"{latency['forward_ms']:.1f} + NMS {latency['nms_ms']:.1f} ({latency['fps']:.1f} FPS; batch 1, "
              f'mean of {args.runs} after {args.warmup} warm-ups, {args.device}, {args.threads} threads); '
              f"peak RSS {report['peak_rss_mb']:.0f} MB")
    print(f'  plots and metrics.json in {output}')


def command_base_val(args: argparse.Namespace) -> None:
    """The base error on the detector's boxes of a split: box centre, detector keypoint, refined."""
    torch.set_num_threads(args.threads)
    try:
        refiner_model, metadata = checkpoint.load(args.weights, kind='base refiner')
        detector, _ = checkpoint.load(args.detector, kind='detector')
    except ValueError as exc:
        raise SystemExit(f'weed-detector base-val: {exc}') from None
    size = args.imgsz or detector.config.image_size
    skip = crop_class_ids(detector.config.class_names)
    result = detector_base_errors(lambda rgb: detect(detector, rgb, size, confidence=args.conf, rect=True),
                                  BaseRefiner(refiner_model, skip), args.data, args.split)
    result.update(weights=args.weights, detector=args.detector, data=args.data, split=args.split,
                  trained_on=metadata.get('source', ''))
    if args.json:
        print(json.dumps(result))
        return
    found = result['all']['bases']
    print(f"base error on {args.data} [{args.split}]: {found} of {result['labelled_bases']} labelled weed bases in a "
          f'detected box (IoU >= 0.5), detector {args.detector} at {size}, refiner {args.weights}')
    print(f"{'class':>20} {'bases':>6} " + ' '.join(f'{name + " median (p90)":>26}' for name in ESTIMATES))
    for name, row in [('all', result['all'])] + list(result['per_class'].items()):
        if not row['bases']:
            continue
        cells = [f"{row[e]['median_px']:6.2f} ({row[e]['p90_px']:6.2f}) px {row[e]['median_relative']:.3f}"
                 for e in ESTIMATES]
        print(f"{name:>20} {row['bases']:>6} " + ' '.join(f'{c:>26}' for c in cells))
    print('px: pixels of the images; the number after: the median in box sizes (sqrt of the true box area)')
    if 'refine_ms_per_image' in result:
        print(f"refining: {result['refine_ms_per_image']:.1f} ms per image with detections, "
              f"{result['refine_ms_per_detection']:.2f} ms per detection ({args.threads} threads)")


def _number(value: float | None) -> str:
    return 'n/a' if value is None else f'{value:.3f}'


def command_bench(args: argparse.Namespace) -> None:
    """Predict time per image, stage by stage: ours in torch, ONNX Runtime (and int8), ultralytics' when importable."""
    torch.set_num_threads(args.threads)
    model, _ = checkpoint.load(args.weights, kind='detector')
    size = args.imgsz or model.config.image_size
    images = [image for image, _ in read_images(args.source)]
    if not images:
        raise SystemExit(f'weed-detector bench: no images in {" ".join(args.source)}')
    calibration = calibration_images(args.data, args.calibration_images) if args.data else []
    with tempfile.TemporaryDirectory(prefix='weed-detector-bench-') as folder:
        engines = our_engines(model.eval(), size, args.threads, Path(folder), rect=not args.square,
                              calibration_images=calibration)
        if args.ultralytics_weights:
            try:
                engines += [(f"ultralytics {Path(args.ultralytics_weights).stem}{', onnxruntime' * onnx}",
                             ultralytics_engine(args.ultralytics_weights, size, onnx, Path(folder)))
                            for onnx in (False, True)]
            except ImportError:
                print('ultralytics is not installed: its YOLOv8n rows are skipped (pip install ultralytics in '
                      'another environment to compare)')
        timed = run_bench(engines, images, warmup=args.warmup, runs=args.runs)
    print(f'{model.config.variant} ({args.weights}), input {size}'
          f"{' square' if args.square else ' rect'}, {len(images)} images, median of {args.runs} per engine after "
          f'{args.warmup} warm-ups, engines taking turns, batch 1, {args.threads} threads')
    print(bench_table(timed))


def read_images(sources: list[str]):
    """(RGB uint8 image, path) for every readable image file in `sources` (files or folders, recursively)."""
    files = [p for source in map(Path, sources) for p in (sorted(source.rglob('*')) if source.is_dir() else [source])
             if p.suffix.lower() in IMAGE_SUFFIXES]
    for path in files:
        image = cv2.imread(str(path), cv2.IMREAD_COLOR)
        if image is None:
            print(f'skipped {path}: not an image', file=sys.stderr)
            continue
        yield np.ascontiguousarray(image[..., ::-1]), path


def calibration_images(data: str, count: int) -> list[Path]:
    """The first `count` images of DATA's train split, evenly spread over it (int8 calibration)."""
    images = YoloDataset(data, 'train').images
    return [images[k] for k in np.linspace(0, len(images) - 1, min(count, len(images))).astype(int)]


def calibration_set(args: argparse.Namespace) -> list[Path]:
    data = args.calibration_data or getattr(args, 'data', '')
    if not data:
        raise SystemExit('--int8 needs --data (its train split calibrates the int8 graph)')
    return calibration_images(data, args.calibration_images)


def inference_engine(args: argparse.Namespace, model, size: int, folder: Path):
    """The model itself or its ONNX graph (int8 with --int8, calibrated on --data's train split) in ONNX Runtime."""
    if args.backend == 'torch':
        if args.int8:
            raise SystemExit('--int8 runs on --backend onnxruntime')
        return model.to(memory_format=torch.channels_last)
    onnx_path = export_onnx(model, folder / 'model.onnx', size)
    if args.int8:
        onnx_path = quantize_int8(onnx_path, folder / 'model.int8.onnx', calibration_set(args), size)
    return OnnxDetector(onnx_path, args.threads, keypoints=model.config.keypoints)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog='weed-detector', description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    commands = parser.add_subparsers(dest='command', required=True)
    info = commands.add_parser('info', help='parameters and GFLOPs of a model configuration')
    info.add_argument('--model', choices=sorted(MODELS), default='mcs-yolov8')
    info.add_argument('--ablation', default=None, metavar='MODULES',
                      help='modules on the YOLOv8n base, any of M, C, S (e.g. MC); overrides --model')
    info.add_argument('--imgsz', type=int, default=640, help='square input size, a multiple of 32')
    info.add_argument('--classes', type=int, default=0, help='number of classes (default: the six weeds)')
    info.add_argument('--keypoints', type=int, choices=[0, 1], default=0, help='1: with the base keypoint head')
    info.add_argument('--threads', type=int, default=2, help='torch CPU threads')
    info.add_argument('--json', action='store_true', help='print one JSON object')
    splitting = commands.add_parser('split', help="hold part of a data set's train split out as a val split of a new "
                                                  'data set (symbolic links), for choices that keep the real val split '
                                                  'a fair test')
    splitting.add_argument('--data', required=True, help='data.yaml with a train split')
    splitting.add_argument('--holdout', type=int, required=True, help='train images to hold out')
    splitting.add_argument('--seed', type=int, default=0, help='which images (default 0)')
    splitting.add_argument('--output', required=True, help='folder of the new data set (OUTPUT/data.yaml)')
    defaults = TrainOptions(data='')
    training = commands.add_parser('train', help="train on a YOLO-format data.yaml (the paper's recipe by default)")
    training.add_argument('--data', required=True, help='data.yaml with train and val splits')
    training.add_argument('--model', default=defaults.model,
                          help=f"yolov8n, mcs-yolov8, ablation modules (M, C, S) or a baseline: {', '.join(BASELINES)}")
    for name, kind, help_text in (('imgsz', int, 'square input size'), ('epochs', int, 'epochs'),
                                  ('batch', int, 'images per batch'), ('lr0', float, 'initial learning rate'),
                                  ('momentum', float, 'SGD momentum'), ('weight_decay', float, 'weight decay'),
                                  ('warmup_epochs', float, 'warm-up epochs'), ('workers', int, 'data loader workers'),
                                  ('threads', int, 'torch CPU threads'),
                                  ('val_interval', int, 'validate every N epochs')):
        field = 'image_size' if name == 'imgsz' else name
        training.add_argument(f'--{name.replace("_", "-")}', dest=field, type=kind, default=getattr(defaults, field),
                              help=f'{help_text} (default {getattr(defaults, field)})')
    training.add_argument('--box-loss', default=None, help='giou, diou, ciou or shape_iou (default: by variant)')
    training.add_argument('--no-augment', action='store_true', help='train without augmentation')
    training.add_argument('--device', default='cpu', help='cpu or cuda[:N]')
    training.add_argument('--output', default=defaults.output, help='folder for checkpoints and history')
    training.add_argument('--resume', action='store_true', help='continue from OUTPUT/last_state.pt')
    training.add_argument('--init', default='', metavar='WEIGHTS',
                          help='start from this checkpoint where layer shapes match (fine-tune; other classes or '
                               'no keypoint head are fine: those layers start afresh)')
    validation = commands.add_parser('val', help='COCO metrics, latency, memory, PR curves and confusion matrix '
                                                 'of a checkpoint on a split of a data.yaml')
    validation.add_argument('--weights', required=True, help=WEIGHTS_HELP)
    validation.add_argument('--data', required=True)
    validation.add_argument('--split', default='val')
    validation.add_argument('--imgsz', type=int, default=0, help="input size (default: the checkpoint's)")
    validation.add_argument('--batch', type=int, default=8, help='images per batch for the metrics')
    validation.add_argument('--conf', type=float, default=0.25,
                            help='confidence for precision, recall, the confusion matrix and the latency runs')
    validation.add_argument('--iou', type=float, default=0.45, help='NMS IoU of the latency runs; matching IoU of '
                                                                    'the confusion matrix')
    validation.add_argument('--device', default='cpu', help='cpu or cuda[:N]')
    validation.add_argument('--threads', type=int, default=2, help='torch CPU threads')
    validation.add_argument('--warmup', type=int, default=50, help='untimed batch-1 runs before the latency runs')
    validation.add_argument('--runs', type=int, default=100, help='timed batch-1 runs (0: no latency, no memory)')
    validation.add_argument('--output', default='runs/val', help='folder for metrics.json and the PNGs')
    validation.add_argument('--json', action='store_true', help='print the report as one JSON object')
    base_defaults = BaseTrainOptions(data=[], output='')
    base_training = commands.add_parser('base-train', help="train the base refiner (BaseNet) on a pose data set's "
                                                           'weeds (sim yolo); the best validation epoch is kept')
    base_training.add_argument('--data', required=True, nargs='+',
                               help='data.yaml files with train and val splits and base keypoints')
    base_training.add_argument('--output', required=True, help='checkpoint file to write (.pt)')
    base_training.add_argument('--proposals', default='', help='a detector (' + WEIGHTS_HELP + ') run over the '
                               'images first: its boxes of the weeds are trained on beside the jittered true ones '
                               '(default: none)')
    base_training.add_argument('--proposal-share', dest='proposal_share', type=float,
                               default=base_defaults.proposal_share,
                               help="share of a proposed weed's samples cut from the detector's box "
                                    f'(default {base_defaults.proposal_share})')
    for name, field, kind, help_text in (('epochs', 'epochs', int, 'epochs'),
                                         ('batch', 'batch', int, 'crops per batch'),
                                         ('imgsz', 'input_size', int, 'crop side (multiple of 16)'),
                                         ('context', 'context', float, "crop side over the box's longer side"),
                                         ('lr', 'lr', float, 'peak learning rate (one-cycle AdamW)'),
                                         ('seed', 'seed', int, 'random seed'),
                                         ('threads', 'threads', int, 'CPU threads')):
        base_training.add_argument(f'--{name}', dest=field, type=kind, default=getattr(base_defaults, field),
                                   help=f'{help_text} (default {getattr(base_defaults, field)})')
    base_validation = commands.add_parser('base-val', help="base error of a split's weeds on the detector's boxes: "
                                                           "box centre, the detector's keypoint and the refiner's")
    base_validation.add_argument('--weights', required=True, help='base refiner checkpoint or shipped name (sim-base)')
    base_validation.add_argument('--detector', default='sim', help=WEIGHTS_HELP + ' (default: sim)')
    base_validation.add_argument('--data', required=True)
    base_validation.add_argument('--split', default='val')
    base_validation.add_argument('--imgsz', type=int, default=0, help="detector input size (default: the checkpoint's)")
    base_validation.add_argument('--conf', type=float, default=0.25, help='detection score threshold')
    base_validation.add_argument('--threads', type=int, default=2, help='CPU threads')
    base_validation.add_argument('--json', action='store_true', help='print the result as one JSON object')
    predicting = commands.add_parser('predict', help='detect weeds in images; annotated PNGs and JSON lines out')
    predicting.add_argument('--weights', required=True, help=WEIGHTS_HELP)
    predicting.add_argument('--source', nargs='+', required=True, help='image files or folders')
    predicting.add_argument('--output', default='runs/predict')
    predicting.add_argument('--conf', type=float, default=0.25, help='confidence threshold')
    predicting.add_argument('--iou', type=float, default=0.45, help='NMS IoU threshold')
    predicting.add_argument('--imgsz', type=int, default=0, help="input size (default: the checkpoint's)")
    exporting = commands.add_parser('export', help='ONNX model with box decoding inside (NMS outside), any input '
                                                   'shape; --int8: quantised')
    exporting.add_argument('--weights', required=True, help=WEIGHTS_HELP)
    exporting.add_argument('--output', default=None, help='default: the weights path with .onnx (.int8.onnx)')
    exporting.add_argument('--imgsz', type=int, default=0, help='input size traced and calibrated (default: the '
                                                                "checkpoint's)")
    bench = commands.add_parser('bench', help='predict time per image (letterbox, forward, NMS) of ours in torch, '
                                              "ONNX Runtime and int8, and ultralytics' YOLOv8n when installed")
    bench.add_argument('--weights', default='', help=WEIGHTS_HELP + ' (default: sim)')
    bench.add_argument('--source', nargs='+', required=True, help='image files or folders')
    bench.add_argument('--imgsz', type=int, default=640, help="input size, the long side (0: the checkpoint's)")
    bench.add_argument('--square', action='store_true', help='square letterbox (default: rectangular)')
    bench.add_argument('--data', default='', help='data.yaml whose train split calibrates an int8 row (default: none)')
    bench.add_argument('--calibration-images', type=int, default=64, help='int8 calibration images')
    bench.add_argument('--ultralytics-weights', default='',
                       help='ultralytics YOLOv8n weights (.pt): adds its predict in torch and through its own ONNX '
                            'export, when the ultralytics package is importable')
    bench.add_argument('--runs', type=int, default=40, help='timed images per engine')
    bench.add_argument('--warmup', type=int, default=5, help='untimed images per engine first')
    bench.add_argument('--threads', type=int, default=2, help='CPU threads of torch and ONNX Runtime')
    for engine_user in (predicting, exporting, validation):
        if engine_user is not exporting:
            engine_user.add_argument('--backend', choices=['torch', 'onnxruntime'], default='torch',
                                     help='torch, or the ONNX graph in ONNX Runtime (default torch)')
        engine_user.add_argument('--int8', action='store_true', help='the int8 ONNX graph (static quantisation, '
                                                                     "calibrated on --data's train split)")
        engine_user.add_argument('--calibration-data' if engine_user is validation else '--data',
                                 dest='calibration_data', default='',
                                 help='data.yaml whose train split calibrates --int8' +
                                      (' (default: --data)' if engine_user is validation else ''))
        engine_user.add_argument('--calibration-images', type=int, default=64, help='int8 calibration images')
    predicting.add_argument('--square', action='store_true', help='square letterbox (default: rectangular)')
    predicting.add_argument('--threads', type=int, default=2, help='CPU threads')
    ablation = commands.add_parser('ablation', help="train and evaluate the paper's ablation configurations with one "
                                                    'recipe and budget; its Tables 3, 4 and 7 beside ours')
    baselines = commands.add_parser('baselines', help="Table 5: train YOLOv8n, MCS-YOLOv8 and torchvision's SSDlite, "
                                                      'Faster R-CNN and RetinaNet with one recipe and budget; mAP, '
                                                      "params, FLOPs and CPU FPS beside the paper's")
    for comparing, folders in ((ablation, 'variant'), (baselines, 'model')):
        comparing.add_argument('--data', required=True, help='data.yaml with train and val splits')
        comparing.add_argument('--output', default=f'runs/{comparing.prog.split()[-1]}',
                               help=f'one folder per {folders}, the tables and plot')
        for name, field, help_text in (('imgsz', 'image_size', 'square input size'), ('epochs', 'epochs', 'epochs'),
                                       ('batch', 'batch', 'images per batch'),
                                       ('workers', 'workers', 'data loader workers'),
                                       ('threads', 'threads', 'torch CPU threads'), ('seed', 'seed', 'random seed')):
            comparing.add_argument(f'--{name}', dest=field, type=int, default=getattr(defaults, field),
                                   help=f'{help_text} (default {getattr(defaults, field)})')
        comparing.add_argument('--device', default='cpu', help='cpu or cuda[:N]')
    ablation.add_argument('--variants', nargs='+', choices=VARIANT_NAMES, default=list(VARIANT_NAMES),
                          help='configurations to train and report (default: all nine)')
    baselines.add_argument('--models', nargs='+', choices=ENTRY_NAMES, default=list(ENTRY_NAMES),
                           help='models to train and report (default: all five)')
    baselines.add_argument('--warmup', type=int, default=10, help='untimed batch-1 runs before the FPS runs')
    baselines.add_argument('--runs', type=int, default=50, help='timed batch-1 runs per model')
    cam = commands.add_parser('cam', help='KPCA-CAM heatmaps of models on a split (Figure 11) and their AAR and TAR '
                                          "beside the paper's Table 8")
    compare = commands.add_parser('compare', help="per class, the input with its ground truth beside each model's "
                                                  'detections (Figure 12)')
    for explaining in (cam, compare):
        explaining.add_argument('--weights', nargs='+', required=True, help=WEIGHTS_HELP + ', one column each')
        explaining.add_argument('--data', required=True, help='data.yaml')
        explaining.add_argument('--split', default='val')
        explaining.add_argument('--conf', type=float, default=0.25,
                                help='detection score threshold (cam: of the TAR boxes where the split has no labels)')
        explaining.add_argument('--imgsz', type=int, default=0, help="input size (default: each checkpoint's)")
        explaining.add_argument('--device', default='cpu', help='cpu or cuda[:N]')
        explaining.add_argument('--threads', type=int, default=2, help='torch CPU threads')
    cam.add_argument('--limit', type=int, default=0, help='first N images of the split (default: all)')
    cam.add_argument('--layers', nargs='+', default=list(DEFAULT_LAYERS),
                     help=f"{', '.join(f'{k} = {v.module} (stride {v.stride})' for k, v in NECK_OUTPUTS.items())}, "
                          f"or any module name (default: {' '.join(DEFAULT_LAYERS)})")
    cam.add_argument('--threshold', type=float, default=DEFAULT_THRESHOLD,
                     help=f'AAR counts pixels above this share of the peak response (default {DEFAULT_THRESHOLD})')
    cam.add_argument('--landmarks', type=int, default=DEFAULT_LANDMARKS,
                     help=f'positions the kernel PCA is fitted on per map (default {DEFAULT_LANDMARKS})')
    cam.add_argument('--output', default='runs/cam', help='per-image PNGs, table8.md, cam.json')
    compare.add_argument('--per-class', type=int, default=1, help='images (rows) per class')
    compare.add_argument('--iou', type=float, default=0.45, help='NMS IoU threshold')
    compare.add_argument('--output', default='runs/compare', help='one PNG per class and compare_grid.png')
    args = parser.parse_args(argv)
    try:
        if args.command in ('val', 'predict', 'export', 'bench', 'base-val'):
            args.weights = str(checkpoint.resolve(args.weights))
        if args.command == 'base-val':
            args.detector = str(checkpoint.resolve(args.detector))
        elif args.command in ('cam', 'compare'):
            args.weights = [str(checkpoint.resolve(w)) for w in args.weights]
    except ValueError as exc:
        parser.error(str(exc))
    if args.command in ('cam', 'compare'):
        torch.set_num_threads(args.threads)
        common = {'split': args.split, 'confidence': args.conf, 'image_size': args.imgsz, 'device': args.device}
        try:
            if args.command == 'cam':
                run_cam(args.weights, args.data, args.output, limit=args.limit, layers=args.layers,
                        threshold=args.threshold, landmarks=args.landmarks, **common)
            else:
                run_compare(args.weights, args.data, args.output, per_class=args.per_class, iou_threshold=args.iou,
                            **common)
        except ValueError as exc:
            parser.error(str(exc))
        return 0
    if args.command in ('ablation', 'baselines'):
        options = TrainOptions(**{k: v for k, v in vars(args).items() if k in TrainOptions.__dataclass_fields__})
        try:
            if args.command == 'ablation':
                run_ablation(options, Path(args.output), args.variants)
            else:
                run_comparison(options, Path(args.output), args.models, warmup=args.warmup, runs=args.runs)
        except ValueError as exc:
            parser.error(str(exc))
        return 0
    if args.command == 'split':
        try:
            data_yaml = holdout_split(args.data, args.output, args.holdout, args.seed)
        except DatasetError as exc:
            parser.error(str(exc))
        print(f'wrote {data_yaml}')
        return 0
    if args.command == 'bench':
        command_bench(args)
        return 0
    if args.command == 'predict':
        command_predict(args)
        return 0
    if args.command == 'export':
        model, _ = checkpoint.load(args.weights, kind='detector')
        size = args.imgsz or model.config.image_size
        output = Path(args.output) if args.output else onnx_beside(args.weights, args.int8)
        try:
            if args.int8:
                with tempfile.TemporaryDirectory() as folder:
                    quantize_int8(export_onnx(model, Path(folder) / 'model.onnx', size), output, calibration_set(args),
                                  size)
            else:
                export_onnx(model, output, size)
        except ValueError as exc:
            parser.error(str(exc))
        print(f'wrote {output}')
        return 0
    if args.command == 'train':
        options = {k: v for k, v in vars(args).items() if k in TrainOptions.__dataclass_fields__}
        best = train(TrainOptions(**options, augment=not args.no_augment))
        if Distributed.from_environment().main:
            print(json.dumps({k: v for k, v in best.items() if k != 'per_class'}))
        return 0
    if args.command == 'val':
        command_val(args)
        return 0
    if args.command == 'base-train':
        fields = BaseTrainOptions.__dataclass_fields__
        options = BaseTrainOptions(**{k: v for k, v in vars(args).items() if k in fields})
        try:
            history = train_base_net(options)
        except ValueError as exc:
            parser.error(str(exc))
        print(json.dumps(min(history, key=lambda row: row['val_median_px'])))
        return 0
    if args.command == 'base-val':
        command_base_val(args)
        return 0
    if args.command == 'info':
        if args.imgsz % 32:
            parser.error(f'--imgsz must be a multiple of 32, got {args.imgsz}')
        try:
            command_info(args)
        except ValueError as exc:
            parser.error(str(exc))
    return 0


def entry_point() -> None:
    sys.exit(main())


if __name__ == '__main__':
    entry_point()
