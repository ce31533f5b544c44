"""ONNX export with the box decoding inside the graph.

The exported model takes `images` (N, 3, H, W) float RGB in [0, 1], H and W any multiples of 32
(the square and the rectangular letterbox alike), and returns `detections` (N, 4 + C + 3K, A): xyxy
boxes in input pixels, class probabilities, then the K keypoints' x, y and confidence, exactly the
torch model's eval output. NMS stays outside (weed_detector.inference), where its thresholds can
change at run time.

`quantize_int8` makes an int8 copy: ONNX Runtime's static quantisation (QDQ, per-channel weights),
its activation ranges calibrated on training images letterboxed as at run time.
"""
from __future__ import annotations

import os
from pathlib import Path
import tempfile
from typing import Sequence
import warnings

import cv2
import numpy as np
import torch

from weed_detector.inference import letterbox
from weed_detector.models import Detector

OPSET = 17
NETWORK_SCOPES = ('/backbone/', '/neck/', '/head/')   # ONNX node names of Detector's modules; the rest decodes


def export_onnx(model: Detector, path: str | Path, image_size: int | None = None) -> Path:
    """Write the ONNX graph of `model` (traced at `image_size`, default the checkpoint's; any size runs)."""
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
                          dynamic_axes={'images': {0: 'batch', 2: 'height', 3: 'width'},
                                        'detections': {0: 'batch', 2: 'anchors'}})
    return path


def quantize_int8(onnx_path: str | Path, path: str | Path, calibration_images: Sequence[str | Path], image_size: int,
                  *, rect: bool = True) -> Path:
    """Write an int8 copy of the float graph at `onnx_path`, calibrated on `calibration_images` (files).

    Raises ValueError when no calibration image can be read.
    """
    import onnx
    from onnxruntime.quantization import CalibrationDataReader, QuantFormat, QuantType, quantize_static
    from onnxruntime.quantization.shape_inference import quant_pre_process

    inputs = []
    for file in calibration_images:
        image = cv2.imread(str(file), cv2.IMREAD_COLOR)
        if image is not None:
            tensor, _ = letterbox(image[..., ::-1], image_size, rect=rect)
            inputs.append({'images': np.ascontiguousarray(tensor.numpy())})
    if not inputs:
        raise ValueError('no readable calibration image')

    class Images(CalibrationDataReader):
        def __init__(self) -> None:
            self.pending = iter(inputs)

        def get_next(self):
            return next(self.pending, None)

    path = Path(path)
    with tempfile.TemporaryDirectory() as folder:
        prepared = Path(folder) / 'prepared.onnx'
        quant_pre_process(str(onnx_path), str(prepared), skip_symbolic_shape=True)  # symbolic: fails on the anchors
        # The network's convolutions only, not the decoding after the head: boxes in pixels and class
        # probabilities share no int8 scale, so they stay float. Unsigned activations with signed weights
        # are ONNX Runtime's fast int8 kernels on x86.
        network = [node.name for node in onnx.load(str(prepared)).graph.node if node.name.startswith(NETWORK_SCOPES)]
        quantize_static(str(prepared), str(path), Images(), quant_format=QuantFormat.QDQ, per_channel=True,
                        activation_type=QuantType.QUInt8, weight_type=QuantType.QInt8, op_types_to_quantize=['Conv'],
                        nodes_to_quantize=network)
    return path


def inference_backend(choice: str, int8: bool = False) -> str:
    """'torch' or 'onnxruntime' for a choice of those or 'auto' (ONNX Runtime where it is installed).

    Raises ValueError for int8 without ONNX Runtime.
    """
    if choice == 'auto':
        try:
            import onnxruntime  # noqa: F401 (whether it is installed)
            choice = 'onnxruntime'
        except ImportError:
            choice = 'torch'
    if int8 and choice != 'onnxruntime':
        raise ValueError(f'int8 runs on onnxruntime, not {choice}' + (' (not installed)' * (choice == 'torch')))
    return choice


def onnx_beside(weights: str | Path, int8: bool = False) -> Path:
    """Where the ONNX graph of a checkpoint lives: beside it, `.int8.onnx` for the quantised one."""
    return Path(weights).with_suffix('.int8.onnx' if int8 else '.onnx')


def open_onnx_beside(model: Detector, weights: str | Path, threads: int, image_size: int,
                     int8: bool = False) -> OnnxDetector:
    """The checkpoint's ONNX graph in ONNX Runtime; the float one is (re-)exported when missing or older.

    Raises ValueError for a missing or outdated int8 graph: its calibration needs training images
    (`weed-detector export --int8 --data ...`).
    """
    path = onnx_beside(weights, int8)
    outdated = not path.is_file() or path.stat().st_mtime < Path(weights).stat().st_mtime
    if outdated and int8:
        raise ValueError(f'{path} is {"outdated" if path.is_file() else "missing"}: write it with '
                         f'`weed-detector export --weights {weights} --int8 --data DATA.yaml` (calibrated on the '
                         "training images of DATA.yaml's train split)")
    if outdated:
        # Written aside and renamed: a node starting at the same time never reads a half-written graph.
        partial = path.with_name(f'.{path.name}.{os.getpid()}')
        os.replace(export_onnx(model, partial, image_size), path)
    return OnnxDetector(path, threads, keypoints=model.config.keypoints)


class OnnxDetector:
    """onnxruntime session with the torch model's eval-mode call signature.

    `keypoints`: the exported model's (its checkpoint's config.keypoints), for splitting its output rows.
    """

    def __init__(self, path: str | Path, threads: int = 2, keypoints: int = 0) -> None:
        import onnxruntime

        options = onnxruntime.SessionOptions()
        options.intra_op_num_threads = threads
        # Idle threads sleep instead of spinning: the detector shares the CPU with the disparity stage.
        options.add_session_config_entry('session.intra_op.allow_spinning', '0')
        self.session = onnxruntime.InferenceSession(str(path), options, providers=['CPUExecutionProvider'])
        side = self.session.get_inputs()[0].shape[2]
        # None: any input shape; an int: a graph exported with a fixed square input takes only that size.
        self.input_size = side if isinstance(side, int) else None
        self.keypoints = keypoints

    def eval(self) -> OnnxDetector:  # noqa: A003 (nn.Module's name)
        """An exported graph is always in eval mode (this mirrors nn.Module for callers that set it)."""
        return self

    def __call__(self, images: torch.Tensor) -> torch.Tensor:
        return torch.from_numpy(self.session.run(None, {'images': np.ascontiguousarray(images.numpy())})[0])
