"""ONNX export with the box decoding inside the graph.

The exported model takes `images` (N, 3, S, S) float RGB in [0, 1] and returns
`detections` (N, 4 + C + 3K, A): xyxy boxes in input pixels, class probabilities, then the K
keypoints' x, y and confidence, exactly the torch model's eval output. NMS stays outside
(weed_detector.inference), where its thresholds can change at run time.
"""
from __future__ import annotations

from pathlib import Path
import warnings

import torch

from weed_detector.models import Detector

OPSET = 17


def export_onnx(model: Detector, path: str | Path, image_size: int | None = None, *,
                dynamic_batch: bool = True) -> Path:
    if not isinstance(model, Detector):
        raise ValueError(f'ONNX export covers YOLOv8n and MCS-YOLOv8, not {model.config.variant} (a torchvision '
                         'baseline: the node and the other commands run it in torch)')
    path = Path(path)
    size = image_size or model.config.image_size
    model = model.eval()
    example = torch.zeros(1, 3, size, size)
    with warnings.catch_warnings():
        # The TorchScript-based exporter is the one that needs no onnxscript; it is deprecated, not gone.
        warnings.simplefilter('ignore', DeprecationWarning)
        torch.onnx.export(model, (example,), str(path), input_names=['images'], output_names=['detections'],
                          opset_version=OPSET, dynamo=False,
                          dynamic_axes={'images': {0: 'batch'}, 'detections': {0: 'batch'}} if dynamic_batch else None)
    return path


class OnnxDetector:
    """onnxruntime session with the torch model's eval-mode call signature.

    `keypoints`: the exported model's (its checkpoint's config.keypoints), for splitting its output rows.
    """

    def __init__(self, path: str | Path, threads: int = 2, keypoints: int = 0) -> None:
        import onnxruntime

        options = onnxruntime.SessionOptions()
        options.intra_op_num_threads = threads
        self.session = onnxruntime.InferenceSession(str(path), options, providers=['CPUExecutionProvider'])
        self.input_size = int(self.session.get_inputs()[0].shape[2])  # exported graphs have a fixed square input
        self.keypoints = keypoints

    def __call__(self, images: torch.Tensor) -> torch.Tensor:
        return torch.from_numpy(self.session.run(None, {'images': images.numpy()})[0])
