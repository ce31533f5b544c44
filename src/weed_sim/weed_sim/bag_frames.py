"""Reading a simulator bag back frame by frame: images, calibration and ground truth together.

The counterpart of export.write_bag for evaluations and tests: every topic of a frame shares
the left image's stamp, so messages are grouped by log time.
"""
from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from rclpy.serialization import deserialize_message

from weed_bag import BagReader
from weed_common.images import image_to_numpy, to_rgb
from weed_common.stereo import RectifiedStereo
from weed_sim.export import TOPICS


@dataclass
class BagFrame:
    stamp_ns: int
    messages: dict[str, object]   # topic -> deserialised message

    @property
    def left(self) -> np.ndarray:
        return to_rgb(self.messages['/stereo/left/image_rect'])

    @property
    def right(self) -> np.ndarray:
        return to_rgb(self.messages['/stereo/right/image_rect'])

    @property
    def stereo(self) -> RectifiedStereo:
        """The rectified pair's geometry, from the frame's two CameraInfo messages."""
        return RectifiedStereo.from_camera_info(self.messages['/stereo/left/camera_info'],
                                                self.messages['/stereo/right/camera_info'])

    @property
    def truth_disparity(self) -> np.ndarray:
        """(H, W) float32 px, 0 where unknown."""
        return image_to_numpy(self.messages['/ground_truth/disparity'].image)

    @property
    def instances(self) -> np.ndarray:
        """(H, W) int32 plant instance ids, -1 ground (export: WeedTarget.track_id = instance + 1)."""
        return image_to_numpy(self.messages['/ground_truth/instances'])

    @property
    def markers_camera(self) -> np.ndarray:
        """(N, 3) board targets in the left optical frame, m."""
        poses = self.messages['/ground_truth/markers'].poses
        return np.array([[p.position.x, p.position.y, p.position.z] for p in poses]).reshape(-1, 3)


def read_frames(bag: str | Path) -> Iterator[BagFrame]:
    """The frames of a simulator bag in stamp order, each with every topic's message of that stamp."""
    reader = BagReader(bag)
    types = {name: _message_class(type_name) for name, type_name in TOPICS.items()}
    reader.check_topics(types)
    frame: BagFrame | None = None
    for message in reader.messages(list(types)):
        if frame is not None and message.log_time_ns != frame.stamp_ns:
            yield frame
            frame = None
        if frame is None:
            frame = BagFrame(message.log_time_ns, {})
        frame.messages[message.topic] = deserialize_message(message.data, types[message.topic])
    if frame is not None:
        yield frame


def _message_class(type_name: str):
    package, _, name = type_name.split('/')
    return getattr(__import__(f'{package}.msg', fromlist=[name]), name)
