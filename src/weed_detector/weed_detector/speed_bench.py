"""`weed-detector bench`: predict time per image, stage by stage, of several engines in one process.

Ours (a checkpoint in eager torch, its ONNX graph and its int8 graph in ONNX Runtime) and, when the
`ultralytics` package is importable and its weights are given, ultralytics' YOLOv8n predict in torch
and through its own ONNX export. The engines take turns image by image (A, B, C, A, B, C, ...), so
that load from other processes on a shared machine falls on all of them alike; each stage's figure
is the median over the timed images.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
import statistics
from typing import Callable, Sequence

import numpy as np
import torch

from weed_detector.export import export_onnx, OnnxDetector, quantize_int8
from weed_detector.inference import detect
from weed_detector.models import Detector

STAGES = ('preprocess', 'forward', 'nms')

# An engine: RGB uint8 image in, the milliseconds of each of STAGES out.
Engine = Callable[[np.ndarray], dict[str, float]]


@dataclass
class EngineTimes:
    name: str
    run: Engine
    stages: dict[str, list[float]] = field(default_factory=lambda: {stage: [] for stage in STAGES})

    def medians(self) -> dict[str, float]:
        totals = [sum(parts) for parts in zip(*self.stages.values())]
        return {**{stage: statistics.median(times) for stage, times in self.stages.items()},
                'total': statistics.median(totals)}


def our_engine(forward, image_size: int, rect: bool) -> Engine:
    def run(rgb: np.ndarray) -> dict[str, float]:
        seconds: dict[str, float] = {}
        detect(forward, rgb, image_size, rect=rect, timings=seconds)
        return {stage: seconds[stage] * 1000 for stage in STAGES}
    return run


def ultralytics_engine(weights: str | Path, image_size: int, onnx: bool, folder: Path) -> Engine:
    """The ultralytics package's own predict (its letterbox, forward and NMS, as its `speed` reports them)."""
    from ultralytics import YOLO

    model = YOLO(str(weights))
    if onnx:
        exported = model.export(format='onnx', imgsz=image_size, project=str(folder))
        model = YOLO(exported, task='detect')

    def run(rgb: np.ndarray) -> dict[str, float]:
        speed = model.predict(np.ascontiguousarray(rgb[..., ::-1]), imgsz=image_size, verbose=False)[0].speed
        return {'preprocess': speed['preprocess'], 'forward': speed['inference'], 'nms': speed['postprocess']}
    return run


def our_engines(model: Detector, image_size: int, threads: int, folder: Path, *, rect: bool = True,
                calibration_images: Sequence[Path] = ()) -> list[tuple[str, Engine]]:
    """Eager torch (channels-last, as the node runs it), ONNX Runtime, and int8 given calibration images."""
    onnx_path = export_onnx(model, folder / 'model.onnx', image_size)
    engines = [('ours, torch', our_engine(model.to(memory_format=torch.channels_last), image_size, rect)),
               ('ours, onnxruntime', our_engine(OnnxDetector(onnx_path, threads, model.config.keypoints), image_size,
                                                rect))]
    if calibration_images:
        int8_path = quantize_int8(onnx_path, folder / 'model.int8.onnx', calibration_images, image_size, rect=rect)
        engines.append(('ours, onnxruntime int8', our_engine(OnnxDetector(int8_path, threads, model.config.keypoints),
                                                             image_size, rect)))
    return engines


def run_bench(engines: Sequence[tuple[str, Engine]], images: Sequence[np.ndarray], *, warmup: int,
              runs: int) -> list[EngineTimes]:
    """Each engine on `warmup` then `runs` images (cycling through `images`), taking turns image by image."""
    timed = [EngineTimes(name, run) for name, run in engines]
    for index in range(warmup + runs):
        for engine in timed:
            stages = engine.run(images[index % len(images)])
            if index >= warmup:
                for stage in STAGES:
                    engine.stages[stage].append(stages[stage])
    return timed


def bench_table(timed: Sequence[EngineTimes]) -> str:
    """A Markdown table of the medians, each total also as a share of the first engine's."""
    first = timed[0].medians()['total']
    lines = ['| engine | preprocess | forward | NMS | total | vs first |', '| --- | ---: | ---: | ---: | ---: | ---: |']
    for engine in timed:
        m = engine.medians()
        lines.append(f"| {engine.name} | {m['preprocess']:.1f} ms | {m['forward']:.1f} ms | {m['nms']:.1f} ms | "
                     f"{m['total']:.1f} ms | x{m['total'] / first:.2f} |")
    return '\n'.join(lines)
