"""Detector node: left rectified image in, weed detections out, with the image's header.

Subscribes `image` (sensor_msgs/Image; remap to /stereo/left/image_rect), publishes
`detections` (weed_msgs/WeedDetectionArray) and, optionally, `detections/image` with the
boxes drawn. A slow detector drops stale frames (sensor-data QoS, depth 1).
"""
from __future__ import annotations

import time
from pathlib import Path

import cv2
import torch
from rclpy.node import Node
from sensor_msgs.msg import Image

from weed_common.diagnostics import NodeDiagnostics
from weed_common.images import ImageError, numpy_to_image, to_rgb
from weed_common.node_main import StartupError, main_for
from weed_common.parameters import Parameter, declare_parameters
from weed_common.qos import overridable, publisher_qos, sensor_qos
from weed_detector import checkpoint
from weed_detector.export import OnnxDetector, export_onnx
from weed_detector.inference import letterbox, non_max_suppression
from weed_msgs.msg import WeedDetection, WeedDetectionArray

PARAMETERS = [
    Parameter('weights', '', 'Checkpoint file (weed-detector train output).', read_only=True,
              check=lambda v: None if v else 'weights: a checkpoint path is required'),
    Parameter('backend', 'torch', 'Inference engine; onnxruntime runs WEIGHTS with .onnx beside the checkpoint '
              '(exported at start when missing).', choices=['torch', 'onnxruntime'], read_only=True),
    Parameter('device', 'cpu', "Torch device ('cpu', 'cuda', 'cuda:1'); onnxruntime runs on the CPU.", read_only=True),
    Parameter('threads', 2, 'Torch CPU threads.', minimum=1, maximum=64, read_only=True),
    Parameter('image_size', 0, 'Square network input in pixels (multiple of 32); 0 = the checkpoint\'s.',
              minimum=0, maximum=2048, read_only=True, check=lambda v: None if v % 32 == 0 else
              f'image_size={v} is not a multiple of 32'),
    Parameter('confidence_threshold', 0.25, 'Minimum class score of a published detection.', minimum=0.0,
              maximum=1.0),
    Parameter('iou_threshold', 0.45, 'IoU above which NMS suppresses a same-class box.', minimum=0.0, maximum=1.0),
    Parameter('max_detections', 100, 'Most detections per image.', minimum=1, maximum=1000),
    Parameter('publish_annotated', False, 'Also publish detections/image with the boxes drawn.', read_only=True),
]


class DetectorNode(Node):
    def __init__(self) -> None:
        super().__init__('detector')
        self.params = declare_parameters(self, PARAMETERS)
        torch.set_num_threads(self.params['threads'])
        try:
            self.model, self.metadata = checkpoint.load(self.params['weights'], self.params['device'])
        except (OSError, ValueError, RuntimeError) as exc:
            raise StartupError(f"cannot load weights '{self.params['weights']}': {exc}") from None
        self.image_size = self.params['image_size'] or self.model.config.image_size
        self.forward = self.model
        if self.params['backend'] == 'onnxruntime':
            onnx_path = Path(self.params['weights']).with_suffix('.onnx')
            if not onnx_path.is_file():
                export_onnx(self.model, onnx_path, self.image_size)
            self.forward = OnnxDetector(onnx_path, self.params['threads'])
            self.image_size = self.forward.input_size  # an .onnx found beside the weights fixes the input size
        self.class_names = self.model.config.class_names
        self.diagnostics = NodeDiagnostics(self)
        self.diagnostics.set_value('model', f'{self.model.config.variant} ({self.params["weights"]})')
        self.publisher = self.create_publisher(WeedDetectionArray, 'detections', publisher_qos(),
                                               qos_overriding_options=overridable())
        self.annotated = (self.create_publisher(Image, 'detections/image', publisher_qos(depth=2))
                          if self.params['publish_annotated'] else None)
        self.create_subscription(Image, 'image', self.on_image, sensor_qos(depth=1))
        self.get_logger().info(f'{self.model.config.variant} on {self.params["backend"]}/{self.params["device"]}, '
                               f'input {self.image_size}, '
                               f'classes {", ".join(self.class_names)}')

    def on_image(self, msg: Image) -> None:
        self.diagnostics.count('images in')
        try:
            rgb = to_rgb(msg)
        except ImageError as exc:
            self.diagnostics.error('bad images', f'skipped an image: {exc}')
            return
        started = time.perf_counter()
        tensor, fit = letterbox(rgb, self.image_size)
        with torch.no_grad():
            decoded = self.forward(tensor if self.params['backend'] == 'onnxruntime'
                                   else tensor.to(self.params['device']))[0].cpu()
        # Read the live values: thresholds may be changed at run time.
        kept = non_max_suppression(decoded, self.get_parameter('confidence_threshold').value,
                                   self.get_parameter('iou_threshold').value,
                                   self.get_parameter('max_detections').value)
        boxes = fit.to_image(kept[:, :4])
        out = WeedDetectionArray(header=msg.header, image_width=msg.width, image_height=msg.height)
        for (x0, y0, x1, y1), score, class_id in zip(boxes.tolist(), kept[:, 4].tolist(), kept[:, 5].tolist()):
            out.detections.append(WeedDetection(class_id=int(class_id), label=self.class_names[int(class_id)],
                                                score=float(score), x_min=x0, y_min=y0, x_max=x1, y_max=y1))
        self.publisher.publish(out)
        self.diagnostics.count('detection arrays out')
        self.diagnostics.latency(msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec)
        self.diagnostics.set_value('compute (ms)', f'{(time.perf_counter() - started) * 1000:.1f}')
        if self.annotated is not None:
            self.annotated.publish(numpy_to_image(draw(rgb, out), 'rgb8', msg.header))


def draw(rgb, detections: WeedDetectionArray):
    """The image with each detection's box, label and score."""
    canvas = rgb.copy()
    for d in detections.detections:
        cv2.rectangle(canvas, (int(d.x_min), int(d.y_min)), (int(d.x_max), int(d.y_max)), (255, 220, 40), 2)
        cv2.putText(canvas, f'{d.label} {d.score:.2f}', (int(d.x_min), max(int(d.y_min) - 4, 10)),
                    cv2.FONT_HERSHEY_SIMPLEX, 0.45, (255, 220, 40), 1, cv2.LINE_AA)
    return canvas


main = main_for(DetectorNode)
