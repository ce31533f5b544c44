"""Detector node: left rectified image in, weed detections out, with the image's header.

Subscribes `image` (sensor_msgs/Image; remap to /stereo/left/image_rect), publishes
`detections` (weed_msgs/WeedDetectionArray: per plant its class, score, box and, from a
model with the keypoint head, its base keypoint and confidence; crops are the class
`crop`) and, optionally, `detections/image` with the boxes and bases drawn. A slow detector
drops stale frames (sensor-data QoS, depth 1).
"""
from __future__ import annotations

import time

import numpy as np
from rclpy.node import Node
from sensor_msgs.msg import Image
import torch

from weed_common.cdr import CdrError, decode_image
from weed_common.diagnostics import NodeDiagnostics
from weed_common.images import image_bytes, ImageError, ros_header, to_rgb
from weed_common.node_main import main_for, StartupError
from weed_common.parameters import declare_parameters, Parameter
from weed_common.qos import overridable, publisher_qos, sensor_qos
from weed_common.stereo import OAK_D_SR
from weed_common.sync import stamp_ns
from weed_detector import checkpoint
from weed_detector.base_refiner import BaseRefiner, crop_class_ids, DEFAULT_TURNS, TURNS
from weed_detector.export import inference_backend, open_onnx_beside
from weed_detector.inference import detect, draw, takes_any_shape
from weed_msgs.msg import WeedDetection, WeedDetectionArray

PARAMETERS = [
    Parameter('weights', '', "Checkpoint file (weed-detector train output) or a shipped one's short name: sim "
              '(simulated beds, six weed species, crop, base keypoint) or sesame (real sesame-field photos, crop and '
              "weed); '' = sim (share/weed_detector/weights/MODEL_CARD.md).", read_only=True),
    Parameter('backend', 'auto', 'Inference engine: onnxruntime runs the .onnx beside WEIGHTS (exported at start when '
              'missing or older than WEIGHTS), torch the checkpoint itself; auto = onnxruntime where it is installed, '
              'else torch.', choices=['auto', 'onnxruntime', 'torch'], read_only=True),
    Parameter('int8', False, 'onnxruntime: run the int8 graph beside WEIGHTS (.int8.onnx, written by weed-detector '
              'export --int8).', read_only=True),
    Parameter('device', 'cpu', "Torch device ('cpu', 'cuda', 'cuda:1'); onnxruntime runs on the CPU.", read_only=True),
    Parameter('threads', 2, 'CPU threads of torch or ONNX Runtime.', minimum=1, maximum=64, read_only=True),
    Parameter('image_size', 0, "Network input's long side in pixels (multiple of 32); 0 = the checkpoint's.",
              minimum=0, maximum=2048, read_only=True, check=lambda v: None if v % 32 == 0 else
              f'image_size={v} is not a multiple of 32'),
    Parameter('rect', True, "Letterbox to the image's aspect (the short side padded to a multiple of 32), not to a "
              'square: less padding to compute.', read_only=True),
    Parameter('confidence_threshold', 0.25, 'Minimum class score of a published detection.', minimum=0.0,
              maximum=1.0),
    Parameter('crop_confidence_threshold', 0.25, "A crop's minimum score: a box whose crop score reaches it is "
              'published as a crop too, whichever class scores higher (the localizer then makes the plant a crop, '
              'never a target). Below confidence_threshold it keeps a crop seen with some doubt clear of the beam, '
              'at the cost of weeds next to it; at or above, it changes nothing.', minimum=0.0, maximum=1.0),
    Parameter('iou_threshold', 0.45, 'IoU above which NMS suppresses a same-class box.', minimum=0.0, maximum=1.0),
    Parameter('max_detections', 100, 'Most detections per image.', minimum=1, maximum=1000),
    Parameter('base_refiner', 'auto', "Base refiner (BaseNet) that estimates each weed's base again from a crop of "
              'its box: a checkpoint (weed-detector base-train) or shipped name (sim-base); auto = the shipped one '
              "that goes with the shipped WEIGHTS (sim: sim-base; none for others); '' or none = the detector's "
              'keypoint.',
              read_only=True),
    Parameter('base_refiner_turns', DEFAULT_TURNS, 'Quarter turns of each crop whose bases the refiner averages '
              '(1, 2 or 4): more is closer to the base and costs one forward pass per turn.', choices=list(TURNS),
              read_only=True),
    Parameter('publish_annotated', False, 'Also publish detections/image with the boxes drawn.', read_only=True),
]


class DetectorNode(Node):
    def __init__(self) -> None:
        super().__init__('detector')
        self.params = declare_parameters(self, PARAMETERS)
        torch.set_num_threads(self.params['threads'])
        weights = self.params['weights']
        try:
            weights = str(checkpoint.resolve(weights))
            self.model, self.metadata = checkpoint.load(weights, self.params['device'], kind='detector')
        except (OSError, ValueError, RuntimeError) as exc:
            raise StartupError(f"cannot load weights '{weights}': {exc}") from None
        self.image_size = self.params['image_size'] or self.model.config.image_size
        self.forward = self.model
        try:
            self.backend = inference_backend(self.params['backend'], self.params['int8'])
            if self.backend == 'onnxruntime':
                self.forward = open_onnx_beside(self.model, weights, self.params['threads'], self.image_size,
                                                self.params['int8'])
                self.image_size = self.forward.input_size or self.image_size  # an old fixed-size export fixes it
        except ValueError as exc:
            raise StartupError(str(exc)) from None
        if self.forward is self.model and self._device() == 'cpu':
            self.model.to(memory_format=torch.channels_last)   # the letterbox's layout; faster CPU convolutions
        self.class_names = self.model.config.class_names
        self.crop_ids = crop_class_ids(self.class_names)
        self.refiner, refiner_path = self._refiner(weights)
        # One pass before the first frame, at the camera's aspect (a rectangular input has its own shape):
        # lazy initialisation would otherwise delay the first frame by a second or more.
        blank = np.zeros((OAK_D_SR.height, OAK_D_SR.width, 3), np.uint8)
        detect(self.forward, blank, self.image_size, device=self._device(), rect=self.params['rect'])
        if self.refiner is not None:
            self.refiner.bases(blank, np.array([[0.0, 0.0, 64.0, 64.0]]))
        self.diagnostics = NodeDiagnostics(self)
        self.diagnostics.set_value('model', f'{self.model.config.variant} ({weights})')
        self.diagnostics.set_value('base refiner', refiner_path)
        self.publisher = self.create_publisher(WeedDetectionArray, 'detections', publisher_qos(),
                                               qos_overriding_options=overridable())
        self.annotated = (self.create_publisher(Image, 'detections/image', publisher_qos(depth=2))
                          if self.params['publish_annotated'] else None)
        # Raw: the pixels are read where they arrived (weed_common.cdr), not copied by rclpy's conversion.
        self.create_subscription(Image, 'image', self.on_image, sensor_qos(depth=1),
                                 qos_overriding_options=overridable(), raw=True)
        self.get_logger().info(f'{self.model.config.variant} on {self.backend}{" int8" * self.params["int8"]}/'
                               f'{self._device()} (backend {self.params["backend"]}), input {self.image_size}'
                               f'{" rect" * (self.params["rect"] and takes_any_shape(self.forward))}, '
                               f'classes {", ".join(self.class_names)}, base refiner {refiner_path}')

    def _refiner(self, weights: str) -> tuple[BaseRefiner | None, str]:
        name = self.params['base_refiner']
        try:
            chosen = checkpoint.refiner_for(weights, name)
            if not chosen:
                return None, 'none'
            chosen = str(checkpoint.resolve(chosen))
            model, _ = checkpoint.load(chosen, kind='base refiner')
        except (OSError, ValueError, RuntimeError) as exc:
            raise StartupError(f"cannot load base_refiner '{name}': {exc}") from None
        return BaseRefiner(model, crop_class_ids(self.class_names), self.params['base_refiner_turns']), chosen

    def _device(self) -> str:
        return 'cpu' if self.backend == 'onnxruntime' else self.params['device']

    def on_image(self, data: bytes) -> None:
        self.diagnostics.count('images in')
        try:
            msg = decode_image(data)
            rgb = to_rgb(msg)
        except (CdrError, ImageError) as exc:
            self.diagnostics.error('bad images', f'skipped an image: {exc}')
            return
        started = time.perf_counter()
        # Read the live values: thresholds may be changed at run time.
        kept = detect(self.forward, rgb, self.image_size,
                      confidence=self.get_parameter('confidence_threshold').value,
                      iou_threshold=self.get_parameter('iou_threshold').value,
                      max_detections=self.get_parameter('max_detections').value,
                      device=self._device(), rect=self.params['rect'],
                      class_floors=dict.fromkeys(self.crop_ids,
                                                 self.get_parameter('crop_confidence_threshold').value))
        if self.refiner is not None:
            kept = self.refiner.refine(rgb, kept)
        # The stage's own compute time, without the message and its publishing (the graph's transport).
        elapsed_ms = (time.perf_counter() - started) * 1000
        out = WeedDetectionArray(header=ros_header(msg.header), image_width=msg.width, image_height=msg.height)
        for x0, y0, x1, y1, score, class_id, base_x, base_y, base_confidence in kept.tolist():
            out.detections.append(WeedDetection(class_id=int(class_id), label=self.class_names[int(class_id)],
                                                score=float(score), x_min=x0, y_min=y0, x_max=x1, y_max=y1,
                                                base_x=base_x, base_y=base_y, base_confidence=base_confidence))
        self.publisher.publish(out)
        self.diagnostics.count('detection arrays out')
        self.diagnostics.latency(stamp_ns(msg.header))
        self.diagnostics.duration('compute', elapsed_ms)
        if self.annotated is not None:
            self.annotated.publish(image_bytes(draw(rgb, kept, self.class_names), 'rgb8', msg.header))


main = main_for(DetectorNode)
