"""Write bags/cones_stereo: a real rectified stereo pair with ground truth, as a bag.

Middlebury 2003 "Cones" (quarter size, 450x375 grey; Scharstein and Szeliski,
CVPR 2003), from ../shared/data/stereo-gt/cones, replayed as a static camera: ten
frames at 10 Hz with the topics the graph consumes and the ground-truth disparity on
its own namespace. No focal length or baseline is published for Cones, so the
CameraInfo carries the OAK-D-SR's nominal baseline and a nominal focal length scaled
to 450 px width: depths computed from it are not metric. Deterministic: the same
inputs give a byte-identical bag.

    ./ws python bags/make_cones_bag.py [--data ../shared/data/stereo-gt/cones] [--output bags/cones_stereo]
"""
from __future__ import annotations

import argparse
import shutil
from pathlib import Path

import cv2
import numpy as np
from rclpy.serialization import serialize_message
from sensor_msgs.msg import CameraInfo, Image
from stereo_msgs.msg import DisparityImage

from weed_bringup.bag.writer import BagWriter

FRAMES = 10
PERIOD_NS = 100_000_000
START_NS = 1_765_000_000 * 1_000_000_000  # a fixed epoch keeps the bag deterministic
BASELINE_M = 0.020  # OAK-D-SR
FX_NOMINAL = 760.0 * 450 / 1280
FRAME_ID = 'oak_left_camera_optical_frame'
RELIABLE = [{'history': 1, 'depth': 10, 'reliability': 1, 'durability': 2, 'liveliness': 1}]


def camera_info(stamp_ns: int, width: int, height: int, right: bool) -> CameraInfo:
    info = CameraInfo(width=width, height=height, distortion_model='plumb_bob')
    info.header.frame_id = FRAME_ID
    info.header.stamp.sec, info.header.stamp.nanosec = divmod(stamp_ns, 1_000_000_000)
    cx, cy = (width - 1) / 2, (height - 1) / 2
    info.d = [0.0] * 5
    info.k = [FX_NOMINAL, 0.0, cx, 0.0, FX_NOMINAL, cy, 0.0, 0.0, 1.0]
    info.r = [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0]
    tx = -FX_NOMINAL * BASELINE_M if right else 0.0
    info.p = [FX_NOMINAL, 0.0, cx, tx, 0.0, FX_NOMINAL, cy, 0.0, 0.0, 0.0, 1.0, 0.0]
    return info


def mono_image(stamp_ns: int, pixels: np.ndarray) -> Image:
    msg = Image(height=pixels.shape[0], width=pixels.shape[1], encoding='mono8', step=pixels.shape[1])
    msg.header.frame_id = FRAME_ID
    msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(stamp_ns, 1_000_000_000)
    msg.data = pixels.tobytes()
    return msg


def disparity_image(stamp_ns: int, disparity: np.ndarray) -> DisparityImage:
    valid = np.isfinite(disparity)
    values = np.where(valid, disparity, 0.0).astype(np.float32)
    msg = DisparityImage(f=FX_NOMINAL, t=BASELINE_M, delta_d=1.0 / 16)
    msg.header.frame_id = FRAME_ID
    msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(stamp_ns, 1_000_000_000)
    msg.image = Image(height=values.shape[0], width=values.shape[1], encoding='32FC1', step=values.shape[1] * 4)
    msg.image.header = msg.header
    msg.image.data = values.tobytes()
    msg.min_disparity = float(values[valid].min())  # 0 marks unknown pixels, below this
    msg.max_disparity = float(values[valid].max())
    return msg


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    here = Path(__file__).resolve().parent
    parser.add_argument('--data', type=Path, default=here.parent.parent / 'shared/data/stereo-gt/cones')
    parser.add_argument('--output', type=Path, default=here / 'cones_stereo')
    args = parser.parse_args()

    left = cv2.imread(str(args.data / 'left.png'), cv2.IMREAD_GRAYSCALE)
    right = cv2.imread(str(args.data / 'right.png'), cv2.IMREAD_GRAYSCALE)
    truth = np.load(args.data / 'disp_gt.npy').astype(np.float32)
    height, width = left.shape
    if args.output.exists():
        shutil.rmtree(args.output)
    # One large chunk holds all frames, so zstd stores the repeated static images once.
    with BagWriter(args.output, compression='zstd', chunk_size=64 << 20) as bag:
        topics = {
            '/stereo/left/image_rect': 'sensor_msgs/msg/Image',
            '/stereo/right/image_rect': 'sensor_msgs/msg/Image',
            '/stereo/left/camera_info': 'sensor_msgs/msg/CameraInfo',
            '/stereo/right/camera_info': 'sensor_msgs/msg/CameraInfo',
            '/ground_truth/disparity': 'stereo_msgs/msg/DisparityImage',
        }
        for name, type_name in topics.items():
            bag.add_topic(name, type_name, RELIABLE)
        for frame in range(FRAMES):
            stamp = START_NS + frame * PERIOD_NS
            messages = {
                '/stereo/left/image_rect': mono_image(stamp, left),
                '/stereo/right/image_rect': mono_image(stamp, right),
                '/stereo/left/camera_info': camera_info(stamp, width, height, right=False),
                '/stereo/right/camera_info': camera_info(stamp, width, height, right=True),
                '/ground_truth/disparity': disparity_image(stamp, truth),
            }
            for name, msg in messages.items():
                bag.write(name, serialize_message(msg), stamp)
    print(f'wrote {args.output}')


if __name__ == '__main__':
    main()
