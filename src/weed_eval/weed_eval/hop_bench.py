"""hop-bench: what one image hop between two node processes costs, the old way against the raw codec.

    ./ws run weed_eval hop-bench [--size 1280x800] [--frames N] [--period S] [--system-malloc] [--json]

Three processes on a ROS domain of their own, with the graph's QoS (reliable publishers, best-effort
image subscribers) and Fast DDS profile: a publisher, a relay (a node that turns each image into
numpy and publishes it again, as the pipeline's stages do) and a subscriber. Each frame takes one
of two paths, publisher -> subscriber or publisher -> relay -> subscriber, in one of two modes:

- typed: rclpy's messages, the way the nodes worked before (`numpy_to_image` and rclpy's
  serialisation on the way out, rclpy's deserialisation and `image_to_numpy` on the way in);
- raw: CDR bytes (`image_bytes` out; a raw subscription, `decode_image` and `image_to_numpy` in:
  the pixels are a view of the received buffer).

The four (mode, path) combinations take turns frame by frame, so that load from other work on
the machine falls on all of them alike. A frame's time runs from the publisher's clock before it
builds the message to the subscriber's once the pixels are a numpy array (one clock: one machine).
Prints, per mode and path, the median and 95th percentile in ms and the frames that arrived
(`--json`: the same as JSON). The processes keep freed buffers for the next frame as the nodes do
(`weed_common.memory`); `--system-malloc` leaves glibc's defaults, as the nodes were before.
"""
from __future__ import annotations

import argparse
import json
import os
import sys
import time
from typing import Any

import numpy as np

from weed_common.markdown import markdown_table
from weed_common.memory import keep_freed_memory
from weed_common.testing import Process, reserved_domain_id
from weed_eval.machine import cpu_model, load_average

MODES = ('typed', 'raw')
PATHS = ('direct', 'relay')
ENCODING = 'rgb8'
READY = 'hop-bench ready'
LATENCY = 'hop-bench latency'
SYSTEM_MALLOC = 'HOP_BENCH_SYSTEM_MALLOC'   # set: the three processes leave glibc's thresholds as they are


def topic(mode: str, path: str, stage: str = 'in') -> str:
    """The topic a frame of `mode` takes on `path`; a relayed one has an `in` and an `out` topic."""
    return f'/hop_bench/{mode}/{path}' if path == 'direct' else f'/hop_bench/{mode}/relay_{stage}'


def percentile(values: list[float], q: float) -> float:
    return float(np.percentile(values, q))


def summarise(latencies: dict[tuple[str, str], list[float]], sent: int) -> dict[str, dict[str, dict[str, Any]]]:
    """Median, 95th percentile (ms) and the frames received of each (mode, path)."""
    summary: dict[str, dict[str, dict[str, Any]]] = {}
    for mode in MODES:
        for path in PATHS:
            values = latencies.get((mode, path), [])
            summary.setdefault(mode, {})[path] = {
                'median_ms': round(percentile(values, 50), 2) if values else None,
                'p95_ms': round(percentile(values, 95), 2) if values else None,
                'received': len(values), 'sent': sent}
    return summary


def parse_latency(line: str) -> tuple[tuple[str, str], float] | None:
    """A subscriber's `hop-bench latency MODE PATH MS` line."""
    if not line.startswith(LATENCY):
        return None
    mode, path, ms = line[len(LATENCY):].split()
    return (mode, path), float(ms)


# The three roles, each its own process.

def _node(name: str):
    import rclpy

    if not os.environ.get(SYSTEM_MALLOC):
        keep_freed_memory()   # as every node does (weed_common.node_main)
    rclpy.init()
    return rclpy.create_node(name)


def _spin(node, until=lambda: False) -> None:
    import rclpy

    try:
        while rclpy.ok() and not until():
            rclpy.spin_once(node, timeout_sec=0.05)
    except KeyboardInterrupt:
        pass


def _wait_for_subscribers(node, publishers) -> None:
    deadline = time.monotonic() + 30
    while any(p.get_subscription_count() == 0 for p in publishers):
        if time.monotonic() > deadline:
            raise SystemExit('hop-bench: a subscriber did not match within 30 s')
        time.sleep(0.05)


def _to_numpy(mode: str, message) -> tuple[np.ndarray, Any]:
    """The pixels and header of a received image, as a node of `mode` gets them."""
    from weed_common.cdr import decode_image
    from weed_common.images import image_to_numpy

    image = decode_image(message) if mode == 'raw' else message
    return image_to_numpy(image), image.header


def run_subscriber() -> None:
    from sensor_msgs.msg import Image
    from weed_common.qos import sensor_qos
    from weed_common.sync import stamp_ns

    node = _node('hop_bench_subscriber')

    def received(mode: str, path: str):
        def callback(message) -> None:
            _, header = _to_numpy(mode, message)
            print(f'{LATENCY} {mode} {path} {(time.time_ns() - stamp_ns(header)) / 1e6:.3f}', flush=True)
        return callback

    for mode in MODES:
        for path in PATHS:
            node.create_subscription(Image, topic(mode, path, 'out'), received(mode, path), sensor_qos(depth=2),
                                     raw=mode == 'raw')
    print(READY, flush=True)
    _spin(node)


def run_relay() -> None:
    from sensor_msgs.msg import Image
    from weed_common.images import image_bytes, numpy_to_image
    from weed_common.qos import publisher_qos, sensor_qos

    node = _node('hop_bench_relay')
    outputs = {mode: node.create_publisher(Image, topic(mode, 'relay', 'out'), publisher_qos()) for mode in MODES}
    republish = {'typed': numpy_to_image, 'raw': image_bytes}

    def relay(mode: str):
        def callback(message) -> None:
            pixels, header = _to_numpy(mode, message)
            outputs[mode].publish(republish[mode](pixels, ENCODING, header))
        return callback

    for mode in MODES:
        node.create_subscription(Image, topic(mode, 'relay', 'in'), relay(mode), sensor_qos(depth=2),
                                 raw=mode == 'raw')
    _wait_for_subscribers(node, outputs.values())
    print(READY, flush=True)
    _spin(node)


def run_publisher(width: int, height: int, frames: int, period_s: float) -> None:
    from sensor_msgs.msg import Image
    from weed_common.cdr import Header
    from weed_common.images import image_bytes, numpy_to_image, ros_header
    from weed_common.qos import publisher_qos

    node = _node('hop_bench_publisher')
    publishers = {(mode, path): node.create_publisher(Image, topic(mode, path), publisher_qos())
                  for mode in MODES for path in PATHS}
    _wait_for_subscribers(node, publishers.values())
    time.sleep(1.0)   # the other side's matching too: discovery is not symmetric in time
    pixels = np.random.default_rng(0).integers(0, 256, (height, width, 3), np.uint8)
    for _ in range(frames):
        for (mode, path), publisher in publishers.items():
            header = Header.at(time.time_ns(), 'hop_bench')
            if mode == 'raw':
                publisher.publish(image_bytes(pixels, ENCODING, header))
            else:
                publisher.publish(numpy_to_image(pixels, ENCODING, ros_header(header)))
            time.sleep(period_s)
    time.sleep(1.0)   # the last frames are still on their way


def measure(width: int, height: int, frames: int, period_s: float, system_malloc: bool = False) -> dict[str, Any]:
    """Run the three processes on a domain of their own; the summary of what the subscriber measured."""
    command = [sys.executable, '-m', 'weed_eval.hop_bench']
    with reserved_domain_id() as domain_id:
        env = {**os.environ, 'ROS_DOMAIN_ID': str(domain_id), 'PYTHONUNBUFFERED': '1',
               SYSTEM_MALLOC: '1' if system_malloc else ''}
        subscriber = Process([*command, '--role', 'subscriber'], env)
        relay = Process([*command, '--role', 'relay'], env)
        try:
            subscriber.wait_for_line(READY, timeout=60)
            relay.wait_for_line(READY, timeout=60)
            publisher = Process([*command, '--role', 'publisher', '--size', f'{width}x{height}',
                                 '--frames', str(frames), '--period', str(period_s)], env)
            if publisher.wait(timeout=120 + frames * len(MODES) * len(PATHS) * (period_s + 1)) != 0:
                raise RuntimeError(f'hop-bench: the publisher failed:\n{publisher.output}')
        finally:
            for process in (relay, subscriber):
                process.signal()
                process.wait()
    latencies: dict[tuple[str, str], list[float]] = {}
    for line in subscriber.lines:
        parsed = parse_latency(line)
        if parsed:
            latencies.setdefault(parsed[0], []).append(parsed[1])
    return {
        'image': {'width': width, 'height': height, 'encoding': ENCODING, 'bytes': width * height * 3},
        'frames_per_combination': frames, 'period_s': period_s,
        'freed_memory': 'returned to the kernel (glibc defaults)' if system_malloc else 'kept (weed_common.memory)',
        'hops': summarise(latencies, frames),
        'fastdds_profile': os.environ.get('FASTRTPS_DEFAULT_PROFILES_FILE', ''),
        'machine': {'cpu': cpu_model(), 'cores': os.cpu_count(), 'load_average_1min_at_end': load_average()},
    }


def table(report: dict[str, Any]) -> str:
    def cell(figures: dict[str, Any]) -> str:
        if figures['median_ms'] is None:
            return 'nothing arrived'
        return f"{figures['median_ms']:.2f} / {figures['p95_ms']:.2f} ({figures['received']}/{figures['sent']})"

    rows = [[mode, cell(report['hops'][mode]['direct']), cell(report['hops'][mode]['relay'])] for mode in MODES]
    image = report['image']
    return (f"hop-bench: {image['width']}x{image['height']} {image['encoding']}, median / p95 ms "
            f"(frames received/sent), freed memory {report['freed_memory']}, "
            f"load {report['machine']['load_average_1min_at_end']}\n\n"
            + markdown_table(['mode', 'publisher -> subscriber', 'publisher -> relay -> subscriber'], rows,
                             [False, False, False]))


def parse_size(text: str) -> tuple[int, int]:
    try:
        width, height = (int(value) for value in text.lower().split('x'))
    except ValueError:
        raise argparse.ArgumentTypeError(f"'{text}' is not WIDTHxHEIGHT") from None
    if width <= 0 or height <= 0:
        raise argparse.ArgumentTypeError(f"'{text}': width and height must be positive")
    return width, height


def parse_args(argv: list[str] | None) -> argparse.Namespace:
    p = argparse.ArgumentParser(prog='hop-bench', description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument('--size', type=parse_size, default=(1280, 800), help='WIDTHxHEIGHT of the rgb8 image')
    p.add_argument('--frames', type=int, default=30, help='frames of each mode on each path')
    p.add_argument('--period', type=float, default=0.15, help='seconds between two frames (of any mode and path)')
    p.add_argument('--system-malloc', action='store_true',
                   help="leave glibc's malloc thresholds as they are (the nodes' before weed_common.memory)")
    p.add_argument('--json', action='store_true', help='print the report as JSON')
    p.add_argument('--role', choices=['publisher', 'relay', 'subscriber'], help=argparse.SUPPRESS)
    args = p.parse_args(argv)
    if args.frames < 1 or args.period < 0:
        p.error('--frames must be at least 1 and --period not negative')
    return args


def main(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    width, height = args.size
    if args.role == 'subscriber':
        run_subscriber()
    elif args.role == 'relay':
        run_relay()
    elif args.role == 'publisher':
        run_publisher(width, height, args.frames, args.period)
    else:
        report = measure(width, height, args.frames, args.period, args.system_malloc)
        print(json.dumps(report, indent=2) if args.json else table(report))
    return 0


def entry_point() -> None:
    sys.exit(main())


if __name__ == '__main__':
    entry_point()
