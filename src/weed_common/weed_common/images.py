"""sensor_msgs/Image <-> numpy without cv_bridge (not on PyPI), with the checks a node needs.

Arrays share the message's buffer where the layout allows (no copy on the hot path). The functions
take a sensor_msgs/Image or the `ImageView` that `weed_common.cdr.decode_image` reads from a raw
subscription's bytes; `image_bytes` and `disparity_bytes` write what a publisher sends as bytes.
"""
from __future__ import annotations

import numpy as np
from sensor_msgs.msg import Image
from std_msgs.msg import Header as RosHeader

from weed_common.cdr import encode_disparity, encode_image, Header, ImageView

# encoding -> (numpy dtype, channels)
ENCODINGS = {
    'rgb8': (np.uint8, 3), 'bgr8': (np.uint8, 3), 'mono8': (np.uint8, 1), 'rgba8': (np.uint8, 4),
    'bgra8': (np.uint8, 4), 'mono16': (np.uint16, 1), '32FC1': (np.float32, 1), '32SC1': (np.int32, 1),
}


class ImageError(ValueError):
    """An Image message whose fields do not describe its data."""


def image_to_numpy(msg: Image | ImageView) -> np.ndarray:
    """(H, W) or (H, W, C) view of the message's pixels, in its encoding's channel order."""
    if msg.encoding not in ENCODINGS:
        raise ImageError(f"unsupported encoding '{msg.encoding}' (supported: {', '.join(ENCODINGS)})")
    dtype, channels = ENCODINGS[msg.encoding]
    if msg.width == 0 or msg.height == 0:
        raise ImageError(f'empty image ({msg.width}x{msg.height})')
    row_bytes = msg.width * channels * np.dtype(dtype).itemsize
    if msg.step < row_bytes:
        raise ImageError(f'step {msg.step} is shorter than a row of {msg.width} {msg.encoding} pixels ({row_bytes})')
    if len(msg.data) != msg.step * msg.height:
        raise ImageError(f'data holds {len(msg.data)} bytes, step x height = {msg.step * msg.height}')
    buffer = np.frombuffer(msg.data, np.uint8).reshape(msg.height, msg.step)[:, :row_bytes]
    pixels = buffer.view(dtype) if np.dtype(dtype).itemsize > 1 else buffer
    if msg.is_bigendian and np.dtype(dtype).itemsize > 1:
        pixels = pixels.byteswap()
    shape = (msg.height, msg.width) if channels == 1 else (msg.height, msg.width, channels)
    return pixels.reshape(shape)


def to_rgb(msg: Image | ImageView) -> np.ndarray:
    """Any 8-bit colour or mono image as (H, W, 3) RGB uint8."""
    pixels = image_to_numpy(msg)
    if msg.encoding == 'rgb8':
        return pixels
    if msg.encoding == 'bgr8':
        return pixels[..., ::-1]
    if msg.encoding == 'mono8':
        return np.repeat(pixels[..., None], 3, axis=2)
    if msg.encoding in ('rgba8', 'bgra8'):
        return pixels[..., :3] if msg.encoding == 'rgba8' else pixels[..., 2::-1]
    raise ImageError(f"'{msg.encoding}' is not a colour or grey 8-bit image")


def _rows(pixels: np.ndarray, encoding: str) -> tuple[np.ndarray, int]:
    """`pixels` C-contiguous and its row length in bytes, once they are checked to be an `encoding` image."""
    if encoding not in ENCODINGS:
        raise ImageError(f"unsupported encoding '{encoding}'")
    dtype, channels = ENCODINGS[encoding]
    if pixels.dtype != dtype or pixels.ndim != (2 if channels == 1 else 3) or (
            channels > 1 and pixels.shape[2] != channels):
        raise ImageError(f'a {pixels.dtype} array of shape {pixels.shape} is not a {encoding} image')
    pixels = np.ascontiguousarray(pixels)
    return pixels, pixels.shape[1] * pixels.itemsize * channels


def numpy_to_image(pixels: np.ndarray, encoding: str, header=None) -> Image:
    pixels, step = _rows(pixels, encoding)
    msg = Image(height=pixels.shape[0], width=pixels.shape[1], encoding=encoding, step=step)
    if header is not None:
        msg.header = header
    msg.data = pixels.tobytes()
    return msg


def image_bytes(pixels: np.ndarray, encoding: str, header: RosHeader | Header) -> bytes:
    """The serialized sensor_msgs/Image of `pixels`, for `publisher.publish`: one copy of the pixels."""
    pixels, step = _rows(pixels, encoding)
    return encode_image(header, pixels.shape[0], pixels.shape[1], encoding, step, pixels.data)


def disparity_bytes(disparity: np.ndarray, header: RosHeader | Header, *, f: float, t: float, valid_window,
                    min_disparity: float, max_disparity: float, delta_d: float) -> bytes:
    """The serialized stereo_msgs/DisparityImage of a float32 disparity map (see `cdr.encode_disparity`)."""
    pixels, step = _rows(disparity, '32FC1')
    return encode_disparity(header, pixels.shape[0], pixels.shape[1], step, pixels.data, f=f, t=t,
                            valid_window=valid_window, min_disparity=min_disparity, max_disparity=max_disparity,
                            delta_d=delta_d)


def ros_header(header: RosHeader | Header) -> RosHeader:
    """A std_msgs/Header with `header`'s stamp and frame, for a message built with rclpy's classes."""
    if isinstance(header, RosHeader):
        return header
    ros = RosHeader(frame_id=header.frame_id)
    ros.stamp.sec, ros.stamp.nanosec = header.stamp.sec, header.stamp.nanosec
    return ros
