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
from pathlib import Path
import shutil

import cv2
import numpy as np
from rclpy.serialization import serialize_message
from stereo_msgs.msg import DisparityImage

from weed_bag.writer import BagWriter
from weed_sim.camera import StereoCamera
from weed_sim.export import camera_info, image_message, LEFT_FRAME, RELIABLE, RIGHT_FRAME

FRAMES = 10
PERIOD_NS = 100_000_000
START_NS = 1_765_000_000 * 1_000_000_000  # a fixed epoch keeps the bag deterministic
BASELINE_M = 0.020  # OAK-D-SR
FX_NOMINAL = 760.0 * 450 / 1280


def disparity_image(stamp_ns: int, disparity: np.ndarray, camera: StereoCamera) -> DisparityImage:
    valid = np.isfinite(disparity)
    values = np.where(valid, disparity, 0.0).astype(np.float32)
    msg = DisparityImage(f=camera.fx, t=camera.baseline, delta_d=1.0 / 16)
    msg.image = image_message(values, '32FC1', stamp_ns, LEFT_FRAME)
    msg.header = msg.image.header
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
    camera = StereoCamera(width=width, height_px=height, fx=FX_NOMINAL, fy=FX_NOMINAL, cx=(width - 1) / 2,
                          cy=(height - 1) / 2, baseline=BASELINE_M)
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
                '/stereo/left/image_rect': image_message(left, 'mono8', stamp, LEFT_FRAME),
                '/stereo/right/image_rect': image_message(right, 'mono8', stamp, RIGHT_FRAME),
                '/stereo/left/camera_info': camera_info(camera, stamp, right=False),
                '/stereo/right/camera_info': camera_info(camera, stamp, right=True),
                '/ground_truth/disparity': disparity_image(stamp, truth, camera),
            }
            for name, msg in messages.items():
                bag.write(name, serialize_message(msg), stamp)
    print(f'wrote {args.output}')


if __name__ == '__main__':
    main()
