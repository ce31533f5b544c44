"""`weed-detector`: the detector's user command.

    weed-detector info --model mcs-yolov8 --imgsz 640 --json
    weed-detector info --ablation MC            (any of M, C, S on the YOLOv8n base)
"""
from __future__ import annotations

import argparse
import json
import sys

import torch

from weed_detector.complexity import gflops, parameter_count
from weed_detector.models import WEED_CLASSES, Detector, ablation_config

MODELS = {'yolov8n': '', 'mcs-yolov8': 'MCS'}


def command_info(args: argparse.Namespace) -> None:
    modules = args.ablation if args.ablation is not None else MODELS[args.model]
    class_names = tuple(f'class{i}' for i in range(args.classes)) if args.classes else WEED_CLASSES
    config = ablation_config(modules.replace(',', ''), class_names, args.imgsz)
    torch.set_num_threads(args.threads)
    model = Detector(config)
    info = {'variant': config.variant, 'image_size': args.imgsz, 'num_classes': config.num_classes,
            'mobilenet': config.mobilenet, 'cbam': config.cbam, 'shape_iou': config.shape_iou,
            'params': parameter_count(model), 'gflops': round(gflops(model, args.imgsz), 3)}
    if args.json:
        print(json.dumps(info))
    else:
        print(f"{info['variant']}: {info['params'] / 1e6:.3f} M parameters, {info['gflops']:.2f} GFLOPs at "
              f"{args.imgsz}x{args.imgsz}, {info['num_classes']} classes")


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
    info.add_argument('--threads', type=int, default=2, help='torch CPU threads')
    info.add_argument('--json', action='store_true', help='print one JSON object')
    args = parser.parse_args(argv)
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
