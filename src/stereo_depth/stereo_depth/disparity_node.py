"""Disparity node: a rectified stereo pair in, stereo_msgs/DisparityImage out, with the left image's header.

Subscribes `stereo/left/image_rect`, `stereo/right/image_rect` (sensor_msgs/Image, rgb8,
bgr8 or mono8) and `stereo/{left,right}/camera_info` (rectified layout: the right
`P[3] = -fx*B`); publishes `stereo/disparity`: 32FC1 left-view disparity in pixels of the
input images, `d = x_l - x_r > 0`, `Z = f*T/d` with `f` and `T` filled; NaN where the
backend has no valid estimate. Pairs are matched by stamp (exact, or within
`sync_tolerance_ms`); a slow backend keeps only the newest frames (sensor-data QoS,
depth 1), so stale frames are dropped, never queued. As image_pipeline's stereo nodes do,
each image is paired with the camera_info of its own stamp (four inputs, one set).
"""
from __future__ import annotations

import time

import numpy as np
from rclpy.node import Node
from sensor_msgs.msg import CameraInfo, Image
from stereo_msgs.msg import DisparityImage

from stereo_depth.estimator import DisparityEstimator
from stereo_depth.presets import preset_names, speed_preset
from stereo_depth.sgbm import (check_depth_range, FARTHEST_DEPTH_M, NEAREST_DEPTH_M, search_window, SgbmConfig,
                               SgbmEstimator)
from stereo_depth.stage import DisparityStage
from weed_common.cdr import decode_image, ImageView, RegionOfInterest
from weed_common.diagnostics import NodeDiagnostics
from weed_common.images import disparity_bytes, ImageError, to_rgb
from weed_common.node_main import main_for, StartupError
from weed_common.parameters import declare_parameters, Parameter
from weed_common.qos import overridable, publisher_qos, sensor_qos
from weed_common.stereo import RectifiedStereo
from weed_common.sync import stamp_ns
from weed_common.synced_inputs import SyncedInput, SyncedInputs

PARAMETERS = [
    Parameter('backend', 'sgbm', 'Disparity estimator: raft (RAFT-Stereo) or sgbm (OpenCV StereoSGBM).',
              choices=['raft', 'sgbm'], read_only=True),
    Parameter('weights', '', 'RAFT-Stereo weights: our checkpoint or an official .pth (raft backend); empty = '
              'the shipped realtime weights trained on simulated scenes (weights/MODEL_CARD.md).', read_only=True),
    Parameter('preset', '', 'Speed preset (stereo_depth/presets.py, README): sets processing_scale, sgbm.mode, '
              "sgbm.block_size, the left-right check and iterations where those are 0 or empty; '' = the backend's "
              'default preset.',
              choices=['', *preset_names()], read_only=True),
    Parameter('iterations', 0, 'RAFT-Stereo update iterations per pair (the paper: 32; realtime weights: 7); '
              "0 = the preset's.", minimum=0, maximum=64, read_only=True),
    Parameter('device', 'cpu', "Torch device for RAFT-Stereo ('cpu', 'cuda', 'cuda:1').", read_only=True),
    Parameter('threads', 2, 'Torch CPU threads for RAFT-Stereo.', minimum=1, maximum=64, read_only=True),
    Parameter('processing_scale', 0.0, 'Match at this fraction of the input resolution, then scale the '
              "disparities back up to input pixels (0.5 = a quarter of the pixels); 0 = the preset's.", minimum=0.0,
              maximum=1.0, read_only=True,
              check=lambda v: None if v == 0 or v >= 0.1 else f'processing_scale={v} is below 0.1 (0 = the preset)'),
    Parameter('min_depth_m', NEAREST_DEPTH_M, 'Nearest depth to resolve (m); with max_depth_m it sets the SGBM '
              'search window from fx and the baseline when sgbm.num_disparities is 0.', minimum=0.01, maximum=100.0,
              read_only=True),
    Parameter('max_depth_m', FARTHEST_DEPTH_M, 'Farthest depth to resolve (m; SGBM): the window starts just below '
              "its disparity, so SGBM's time is spent on the working range only; anything farther gets no "
              'disparity or a wrong one; 0 = no far limit.', minimum=0.0, maximum=1000.0, read_only=True),
    Parameter('sync_tolerance_ms', 0.0, 'Largest stamp difference of a left/right pair (ms); 0 = exact time, '
              'for hardware-synchronised cameras.', minimum=0.0, maximum=1000.0, read_only=True),
    Parameter('sync_queue_size', 4, 'Frames per side kept while waiting for a partner.', minimum=1, maximum=100,
              read_only=True),
    Parameter('sgbm.min_disparity', SgbmConfig.min_disparity, 'SGBM: smallest disparity searched (px); with '
              'sgbm.num_disparities 0, the larger of this and where max_depth_m puts it.',
              minimum=0, maximum=1024, read_only=True),
    Parameter('sgbm.num_disparities', 0, 'SGBM: search range (px, multiple of 16); 0 = from min_depth_m.',
              minimum=0, maximum=1024, read_only=True,
              check=lambda v: None if v % 16 == 0 else f'sgbm.num_disparities={v} is not a multiple of 16'),
    Parameter('sgbm.block_size', 0, "SGBM: matched block side (odd px); 0 = the preset's.", minimum=0,
              maximum=31, read_only=True,
              check=lambda v: None if v == 0 or v % 2 else f'sgbm.block_size={v} is not odd'),
    Parameter('sgbm.uniqueness_ratio', SgbmConfig.uniqueness_ratio, 'SGBM: margin (%) of the best cost.',
              minimum=0, maximum=100, read_only=True),
    Parameter('sgbm.speckle_window_size', SgbmConfig.speckle_window_size, 'SGBM: largest speckle removed (px).',
              minimum=0, maximum=10000, read_only=True),
    Parameter('sgbm.speckle_range', SgbmConfig.speckle_range, 'SGBM: disparity step inside a component (px).',
              minimum=0, maximum=64, read_only=True),
    Parameter('sgbm.mode', '', "SGBM: 3way, sgbm, hh or hh4; '' = the preset's.",
              choices=['', '3way', 'sgbm', 'hh', 'hh4'], read_only=True),
    Parameter('sgbm.lr_check', True, 'SGBM: drop pixels failing the left-right check where the preset checks; '
              'false: never check.', read_only=True),
]


class DisparityNode(Node):
    def __init__(self) -> None:
        super().__init__('disparity')
        self.params = params = declare_parameters(self, PARAMETERS)
        try:
            self.preset = speed_preset(params['backend'], params['preset']).with_overrides(
                params['processing_scale'], params['iterations'], params['sgbm.mode'], params['sgbm.block_size'])
        except ValueError as exc:
            raise StartupError(f'preset: {exc}') from None
        try:   # checked now: the window itself is worked out when the first calibration comes
            check_depth_range(params['min_depth_m'], params['max_depth_m'])
        except ValueError as exc:
            raise StartupError(str(exc)) from None
        raft = self._raft() if params['backend'] == 'raft' else None
        # RAFT-Stereo is loaded once, whatever the geometry; SGBM's search range follows each calibration.
        backend = self._sgbm if raft is None else (lambda stereo: raft)
        self.stage = DisparityStage(backend, self.preset.processing_scale)
        self.diagnostics = NodeDiagnostics(self)
        self.diagnostics.set_value('backend', params['backend'])
        self.diagnostics.set_value('preset', self.preset.name)
        self.publisher = self.create_publisher(DisparityImage, 'stereo/disparity', publisher_qos(),
                                               qos_overriding_options=overridable())
        self.inputs = SyncedInputs(self, self.diagnostics, [
            SyncedInput(Image, 'stereo/left/image_rect', sensor_qos(depth=1), 'left images in', decode_image),
            SyncedInput(Image, 'stereo/right/image_rect', sensor_qos(depth=1), 'right images in', decode_image),
            SyncedInput(CameraInfo, 'stereo/left/camera_info', sensor_qos(depth=1)),
            SyncedInput(CameraInfo, 'stereo/right/camera_info', sensor_qos(depth=1)),
        ], self.on_capture, tolerance_ns=round(self.params['sync_tolerance_ms'] * 1e6),
            queue_size=self.params['sync_queue_size'], dropped_as='unpaired frames dropped')
        self.inputs.subscribe()
        self.get_logger().info(f"{params['backend']} disparity, preset {self.preset.name}, at scale "
                               f'{self.stage.scale:g}, waiting for images')

    def _raft(self) -> DisparityEstimator:
        from stereo_depth.raft import RAFTStereoEstimator  # torch only for this backend
        from stereo_depth.raft.checkpoint import shipped_weights

        weights = self.params['weights'] or shipped_weights()
        try:
            raft = RAFTStereoEstimator(weights, iters=self.preset.iterations,
                                       device=self.params['device'], threads=self.params['threads'])
        except (OSError, ValueError, RuntimeError) as exc:
            raise StartupError(f"cannot load RAFT-Stereo weights '{weights}': {exc}") from None
        # Weights trained on one domain can fail on another (the shipped ones on real images): say which.
        self.get_logger().info(f'RAFT-Stereo {weights}: {raft.trained_on}')
        return raft

    def _sgbm(self, stereo: RectifiedStereo) -> SgbmEstimator:
        """The SGBM matcher for images of `stereo` (the matching size): its window spans min_depth_m to max_depth_m."""
        start, search = self.params['sgbm.min_disparity'], self.params['sgbm.num_disparities']
        if search == 0:
            start, search = search_window(stereo, self.params['min_depth_m'], self.params['max_depth_m'], start)
        options = {name.removeprefix('sgbm.'): value for name, value in self.params.items()
                   if name.startswith('sgbm.') and name not in ('sgbm.num_disparities', 'sgbm.min_disparity')}
        options.update(mode=self.preset.sgbm_mode, block_size=self.preset.sgbm_block_size,
                       lr_check=self.preset.sgbm_lr_check and self.params['sgbm.lr_check'])
        estimator = SgbmEstimator(SgbmConfig(min_disparity=start, num_disparities=search, **options))
        self.diagnostics.set_value('sgbm search (px)', f'{start}..{start + search - 1}')
        self.get_logger().info(f'SGBM search window {start}..{start + search - 1} px at the processing scale '
                               f'({stereo.width}x{stereo.height}, fx {stereo.fx:.1f} px, '
                               f'baseline {stereo.baseline_m * 1000:.1f} mm)')
        return estimator

    def on_capture(self, left: ImageView, right: ImageView, left_info: CameraInfo, right_info: CameraInfo) -> None:
        """A pair with the camera_info of its stamp: adopt the calibration, then match the pair."""
        if self._update_camera(left_info, right_info):
            self.on_pair(left, right)

    def _update_camera(self, left_info: CameraInfo, right_info: CameraInfo) -> bool:
        """Adopt the pair's camera_info (once per calibration); False when it is unusable."""
        try:
            self.stage.set_camera(left_info, right_info)
        except ValueError as exc:
            self.diagnostics.error('bad camera_info', f'dropped a pair: unusable camera_info: {exc}')
            return False
        return True

    def on_pair(self, left_msg: ImageView, right_msg: ImageView) -> None:
        try:
            left, right = to_rgb(left_msg), to_rgb(right_msg)
        except ImageError as exc:
            self.diagnostics.error('bad images', f'dropped a pair: {exc}')
            return
        problem = self.stage.size_problem(left, right)
        if problem:
            self.diagnostics.error('size mismatch', f'dropped a pair: {problem}')
            return
        started = time.perf_counter()
        try:
            disparity = self.stage(left, right)
        except ValueError as exc:
            self.diagnostics.error('bad images', f'dropped a pair: {exc}')
            return
        # The stage's own compute time, without the message and its publishing (the graph's transport).
        elapsed_ms = (time.perf_counter() - started) * 1000
        self.publisher.publish(self._message(disparity, left_msg))
        self.diagnostics.count('disparities out')
        self.diagnostics.latency(stamp_ns(left_msg.header))
        self.diagnostics.duration('compute', elapsed_ms)

    def _message(self, disparity: np.ndarray, left_msg: ImageView) -> bytes:
        """The serialized DisparityImage, published as bytes (one copy of the map)."""
        stereo, values = self.stage.stereo, self.stage.output_range()
        window = RegionOfInterest(width=stereo.width, height=stereo.height)
        return disparity_bytes(disparity.astype(np.float32, copy=False), left_msg.header, f=stereo.fx,
                               t=stereo.baseline_m, valid_window=window, min_disparity=values.min_px,
                               max_disparity=values.max_px, delta_d=values.delta_px)


main = main_for(DisparityNode)
