"""WLS refiner node: detection-guided adaptive WLS of the disparity map (paper eq. 8-10).

Subscribes `stereo/disparity` (stereo_msgs/DisparityImage), `detections`
(weed_msgs/WeedDetectionArray) and `stereo/left/image_rect` (the guide), pairs the three by
exact stamp (all carry the left image's capture stamp), and publishes
`stereo/disparity_refined`: a DisparityImage with the input's header, f, T, range and delta_d,
holding the refined disparity (NaN where no valid input disparity reaches). Input disparities
outside [min_disparity, max_disparity] of the message count as invalid, as do NaN and inf (a frame
with inf, which no estimator writes, is counted). Unpaired, mis-sized or malformed inputs are
dropped and counted in /diagnostics.
"""
from __future__ import annotations

import time

import numba
import numpy as np
from rcl_interfaces.msg import SetParametersResult
from rclpy.node import Node
from rclpy.parameter import Parameter as RclpyParameter
from sensor_msgs.msg import Image
from stereo_msgs.msg import DisparityImage

from weed_common.cdr import decode_disparity, decode_image, DisparityView, ImageView
from weed_common.diagnostics import NodeDiagnostics
from weed_common.images import disparity_bytes, image_to_numpy, ImageError, to_rgb
from weed_common.node_main import main_for
from weed_common.parameters import declare_parameters, Parameter, ParameterError
from weed_common.qos import overridable, publisher_qos, sensor_qos
from weed_common.sync import stamp_ns
from weed_common.synced_inputs import SyncedInput, SyncedInputs
from weed_msgs.msg import WeedDetectionArray
from wls_refiner import solvers
from wls_refiner.refinement import DEFAULT_LAMBDA_BACKGROUND, DEFAULT_LAMBDA_TARGET, DEFAULT_S_MIN, refine
from wls_refiner.weights import CONFIDENCE_MAPS, DEFAULT_EDGE_ALPHA, DEFAULT_EDGE_SIGMA

PARAMETERS = [
    Parameter('lambda_background', DEFAULT_LAMBDA_BACKGROUND, 'λ_bg of eq. 9: smoothing weight outside '
              'detections (larger = smoother background).', minimum=0.0, maximum=1e6),
    Parameter('lambda_target', DEFAULT_LAMBDA_TARGET, 'λ_t of eq. 9: smoothing weight inside a detection '
              'of confidence 1 (<= lambda_background).', minimum=0.0, maximum=1e6),
    Parameter('s_min', DEFAULT_S_MIN, 'Eq. 10: data weight outside detections (inside: up to 1 with the score).',
              minimum=1e-6, maximum=1.0),
    Parameter('confidence_mapping', 'linear', 'f of eq. 9, from a detection score to its smoothing reduction.',
              choices=sorted(CONFIDENCE_MAPS)),
    Parameter('min_score', 0.0, 'Detections below this score do not guide the refinement.',
              minimum=0.0, maximum=1.0),
    Parameter('solver', 'fast', 'fast (separable, linear time) or exact (sparse direct solve; slow, offline).',
              choices=['fast', 'exact']),
    Parameter('iterations', solvers.DEFAULT_ITERATIONS, 'Fast solver: row/column pass pairs.', minimum=1, maximum=10),
    Parameter('edge_alpha', DEFAULT_EDGE_ALPHA,
              'Exponent of the edge weight w = exp(-|ΔI|^alpha / sigma), ΔI in [0, 1].',
              minimum=0.1, maximum=4.0),
    Parameter('edge_sigma', DEFAULT_EDGE_SIGMA, 'Sigma of the edge weight (smaller = stronger edge stops).',
              minimum=1e-5, maximum=10.0),
    Parameter('threads', 1, 'CPU threads of the fast solver (at most the cores numba sees). 1: in the graph the '
              'other stages keep the cores busy, and a second thread only waits for them.', minimum=1, maximum=64,
              read_only=True),
    Parameter('sync_queue_size', 4, 'Messages per input kept while waiting for the same stamp on the others.',
              minimum=1, maximum=100, read_only=True),
]


def lambda_problem(values: dict) -> str | None:
    if values['lambda_target'] > values['lambda_background']:
        return (f"lambda_target={values['lambda_target']} must not exceed "
                f"lambda_background={values['lambda_background']}")
    return None


def detection_arrays(msg: WeedDetectionArray, min_score: float) -> tuple[np.ndarray, np.ndarray]:
    """(N, 4) boxes and (N,) scores of the detections scoring at least `min_score`."""
    kept = [d for d in msg.detections if d.score >= min_score]
    boxes = np.array([[d.x_min, d.y_min, d.x_max, d.y_max] for d in kept], dtype=np.float64).reshape(-1, 4)
    return boxes, np.array([d.score for d in kept], dtype=np.float64)


class WlsRefinerNode(Node):
    def __init__(self) -> None:
        super().__init__('wls_refiner')
        self.params = declare_parameters(self, PARAMETERS)
        problem = lambda_problem(self.params)
        if problem:
            raise ParameterError(problem)
        # The refinement settings may change at run time (for tuning while a bag plays).
        self.add_on_set_parameters_callback(self._check_change)
        self.add_post_set_parameters_callback(self._adopt)
        self.diagnostics = NodeDiagnostics(self)
        self.publisher = self.create_publisher(DisparityImage, 'stereo/disparity_refined', publisher_qos(),
                                               qos_overriding_options=overridable())
        # Detections are small and must not be lost: reliable; the images follow sensor-data QoS.
        self.inputs = SyncedInputs(self, self.diagnostics, [
            SyncedInput(DisparityImage, 'stereo/disparity', sensor_qos(depth=2), 'disparities in', decode_disparity),
            SyncedInput(WeedDetectionArray, 'detections', publisher_qos(), 'detections in'),
            SyncedInput(Image, 'stereo/left/image_rect', sensor_qos(depth=2), 'images in', decode_image),
        ], self.on_frame, queue_size=self.params['sync_queue_size'])
        self.inputs.subscribe()
        numba.set_num_threads(min(self.params['threads'], numba.config.NUMBA_NUM_THREADS))
        # Compile the solver now, for read-only inputs as the subscriptions' views over the messages are.
        warm_up = np.ones((4, 4), np.float32), np.zeros((4, 4, 3), np.uint8)
        for array in warm_up:
            array.flags.writeable = False
        refine(*warm_up, [], [])
        self.get_logger().info('adaptive WLS ready, waiting for disparity, detections and images')

    def _check_change(self, changes: list[RclpyParameter]) -> SetParametersResult:
        problem = lambda_problem({**self.params, **{change.name: change.value for change in changes}})
        if problem:
            self.get_logger().error(f'refused parameter change: {problem}')
        return SetParametersResult(successful=not problem, reason=problem or '')

    def _adopt(self, changes: list[RclpyParameter]) -> None:
        self.params.update({change.name: change.value for change in changes})

    def on_frame(self, disparity_msg: DisparityView, detections: WeedDetectionArray, image: ImageView) -> None:
        try:
            disparity = image_to_numpy(disparity_msg.image)
            guide = to_rgb(image)
        except ImageError as exc:
            self.diagnostics.error('bad input', f'dropped a frame: {exc}')
            return
        if disparity.ndim != 2 or disparity.shape != guide.shape[:2]:
            self.diagnostics.error('size mismatch', f'dropped a frame: disparity {disparity.shape[::-1]}, '
                                   f'image {guide.shape[1::-1]}')
            return
        infinite = int(np.count_nonzero(np.isinf(disparity)))
        if infinite:
            # No estimator writes inf (no measurement is NaN): refine() ignores such pixels like NaN ones.
            self.diagnostics.error('infinite disparities', f'frame {stamp_ns(disparity_msg.header)}: ignored '
                                   f'{infinite} infinite disparities (taken as not measured)')
        boxes, scores = detection_arrays(detections, self.params['min_score'])
        valid_range = None
        if disparity_msg.max_disparity > disparity_msg.min_disparity:
            valid_range = (float(disparity_msg.min_disparity), float(disparity_msg.max_disparity))
        started = time.perf_counter()
        try:
            refined = refine(disparity, guide, boxes, scores, lambda_background=self.params['lambda_background'],
                             lambda_target=self.params['lambda_target'], s_min=self.params['s_min'],
                             solver=self.params['solver'], iterations=self.params['iterations'],
                             confidence_map=CONFIDENCE_MAPS[self.params['confidence_mapping']],
                             valid_range=valid_range, alpha=self.params['edge_alpha'],
                             sigma=self.params['edge_sigma'])
        except ValueError as exc:
            self.diagnostics.error('bad input', f'dropped a frame: {exc}')
            return
        elapsed_ms = (time.perf_counter() - started) * 1000
        self.publisher.publish(disparity_bytes(
            refined, disparity_msg.header, f=disparity_msg.f, t=disparity_msg.t,
            valid_window=disparity_msg.valid_window, min_disparity=disparity_msg.min_disparity,
            max_disparity=disparity_msg.max_disparity, delta_d=disparity_msg.delta_d))
        self.diagnostics.count('refined out')
        self.diagnostics.latency(stamp_ns(disparity_msg.header))
        self.diagnostics.duration('refine', elapsed_ms)
        self.diagnostics.set_value('detections guiding', len(scores))


main = main_for(WlsRefinerNode)
