"""Speed and memory as the paper reports them.

Latency = pre-processing + forward + NMS at batch 1 after warm-up runs, and the peak memory that took.
"""
from __future__ import annotations

import resource
import statistics

import numpy as np
import torch

from weed_detector.inference import detect


def detection_latency(forward, images: list[np.ndarray], image_size: int, *, warmup: int = 50, runs: int = 100,
                      device: str = 'cpu', confidence: float = 0.25, iou_threshold: float = 0.45) -> dict:
    """Per-stage and total latency in ms (mean and median over `runs` images, cycling through `images`)."""
    stages: dict[str, list[float]] = {'preprocess': [], 'forward': [], 'nms': []}
    for index in range(warmup + runs):
        timings: dict[str, float] = {}
        detect(forward, images[index % len(images)], image_size, confidence=confidence,
               iou_threshold=iou_threshold, device=device, timings=timings)
        if index >= warmup:
            for stage, seconds in timings.items():
                stages[stage].append(seconds * 1000)
    totals = [sum(parts) for parts in zip(*stages.values())]
    result = {f'{stage}_ms': round(statistics.mean(values), 3) for stage, values in stages.items()}
    result.update(total_ms=round(statistics.mean(totals), 3), total_median_ms=round(statistics.median(totals), 3),
                  fps=round(1000 / statistics.mean(totals), 2), warmup=warmup, runs=runs)
    return result


def peak_memory_mb(device: str = 'cpu') -> dict:
    """This process's peak resident memory (Linux ru_maxrss), and on CUDA the peak tensor memory."""
    result = {'peak_rss_mb': round(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024, 1)}
    if device.startswith('cuda'):
        result['peak_cuda_mb'] = round(torch.cuda.max_memory_allocated(device) / 2 ** 20, 1)
    return result
