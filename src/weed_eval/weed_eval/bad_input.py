"""Bad input through a bag: malformed messages among a bag's good frames, and how the graph took them.

Every node must keep running, count and log what it drops, and give the good frames the same output
as a replay of the good frames alone. This module (no ROS graph needed) makes the bags and judges what
the graph recorded; `bad_input_cli` runs the graphs. Three graphs take the bags:

- camera: the whole replay pipeline (`pipeline_graph`) from the camera's topics: wrong encodings, a
  zero-size image, data shorter than step x height, left/right sizes that differ, camera_info that
  does not fit the images, stamps out of order and duplicated, a left image without its right partner;
- downstream: the WLS refiner, localizer and laser driver alone, fed the detections and disparities a
  detector and disparity node would publish (NaN and inf disparities, empty, oversized and off-image
  detection arrays, a disparity of the wrong size, unpaired, out-of-order and duplicated inputs). The
  good frames' detections and disparities are the simulated bag's exact ground truth: deterministic,
  and no detector or matcher has to run to make them;
- player: the bag player and a recorder on a copy of the good frames cut mid-file and on one holding a
  channel of a message type no package knows.

Each bad case is its own frame (its own stamp, between two good frames) unless its point is the stamp
(out of order, duplicated). A case names the nodes that must count it on /diagnostics, under which key
and how often, and what /weeds/targets must carry at its stamp. Counts are taken beyond those of the
clean replay, so what the good frames themselves cause is not credited to a case.

Bags are deterministic: good frames are copied byte for byte, and every message made here is
serialised without rclpy's uninitialised alignment padding (see `canonical_cdr`).
"""
from __future__ import annotations

from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
import re
import shutil
from typing import Any, Literal

import numpy as np
from rclpy.serialization import deserialize_message, serialize_message
from sensor_msgs.msg import CameraInfo, Image
from stereo_msgs.msg import DisparityImage

from weed_bag.cli import EXIT_PLAYED_WITH_SKIPS
from weed_bag.reader import BagReader
from weed_bag.types import message_definition
from weed_bag.writer import BagWriter
from weed_bringup.pipeline import PLAYER as PLAYER_NODE, RECORDER
from weed_common.cdr import header_stamp_ns, same_payload
from weed_common.images import image_to_numpy, numpy_to_image
from weed_common.markdown import markdown_table
from weed_common.stereo import OAK_D_SR, RectifiedStereo
from weed_common.sync import stamp_ns
from weed_eval.recorded_run import CAMERA_TOPICS, last_status_values
from weed_msgs.msg import WeedDetection, WeedDetectionArray, WeedTargetArray
from weed_sim.truth_detector_node import truth_detection

LEFT, RIGHT, LEFT_INFO, RIGHT_INFO = CAMERA_TOPICS
DISPARITY = '/stereo/disparity'
DETECTIONS = '/detections'
TARGETS = '/weeds/targets'
TRUE_DISPARITY = '/ground_truth/disparity'
TRUE_TARGETS = '/ground_truth/targets'
# What the WLS refiner and localizer read, when no detector or disparity node runs.
DOWNSTREAM_TOPICS = (LEFT, LEFT_INFO, DISPARITY, DETECTIONS)
TYPES: dict[str, type] = {LEFT: Image, RIGHT: Image, LEFT_INFO: CameraInfo, RIGHT_INFO: CameraInfo,
                          DISPARITY: DisparityImage, DETECTIONS: WeedDetectionArray}

CAMERA, DOWNSTREAM, PLAYER = 'camera', 'downstream', 'player'
GRAPHS = (CAMERA, DOWNSTREAM, PLAYER)
# Bag time between a bag's frames (good or bad): the detector (the slowest stage) on a loaded 2-core CPU
# keeps up, so no lossless subscriber's queue of 10 overflows.
SLOT_NS = 300_000_000
FRESH_STAMP_STEP_NS = 1_000_000   # a bad frame's own stamp: 1 ms steps after the good frame before it
OUT_OF_ORDER_NS = 40_000_000      # an out-of-order frame: this much older than the good frame before it
OVERSIZED_DETECTIONS = 10_000
TRUNCATE_AT = 0.6                 # fraction of the .mcap kept by the truncated copy
TRUNCATED_CHUNK_BYTES = 64 * 1024  # small chunks, so that a cut loses one chunk, not the whole file
UNKNOWN_TOPIC, UNKNOWN_TYPE = '/alien/thing', 'alien_msgs/msg/Thing'
# Of a target array, what the frame alone decides (track ids and velocities depend on the frames
# before, which differ when bad frames are among them), with the tolerance of a platform's rounding
# (a replay is bit-identical run to run: test_pipeline_replay).
TOLERANCES = {'classes': 0.0, 'scores': 1e-6, 'boxes': 1e-3, 'camera': 1e-6, 'laser': 1e-6, 'depths': 1e-6}


# --- the good frames --------------------------------------------------------------------------------
@dataclass(frozen=True)
class Frame:
    """One good frame of the source bag: its capture stamp and serialized messages by topic.

    The downstream topics come from the ground truth: its disparity as /stereo/disparity, its weeds
    (crops left out, as a detector would) as /detections.
    """

    stamp_ns: int
    data: dict[str, bytes] = field(repr=False)

    def message(self, topic: str) -> Any:
        """A fresh copy of the frame's message on `topic`, to alter."""
        return deserialize_message(self.data[topic], TYPES[topic])

    def restamped(self, topics: Iterable[str], stamp: int) -> dict[str, Any]:
        """Fresh copies of the frame's messages on `topics` with header.stamp `stamp`."""
        copies = {topic: self.message(topic) for topic in topics}
        for message in copies.values():
            message.header.stamp.sec, message.header.stamp.nanosec = divmod(stamp, 1_000_000_000)
        return copies

    def detection_count(self) -> int:
        return len(self.message(DETECTIONS).detections)


def detections_from_truth(truth: WeedTargetArray, info: CameraInfo) -> WeedDetectionArray:
    """The ground truth's plants as a perfect detector with the base keypoint reports them (weed_sim's)."""
    # The baseline does not enter a projection into the left image.
    stereo = RectifiedStereo.from_left_camera_info(info, OAK_D_SR.baseline_m)
    return WeedDetectionArray(header=truth.header, image_width=info.width, image_height=info.height,
                              detections=[truth_detection(t, stereo, info.width, info.height) for t in truth.targets])


def load_frames(bag: Path) -> list[Frame]:
    """The source bag's frames, in stamp order; it must carry the ground truth (the simulated bags do)."""
    reader = BagReader(bag)
    reader.check_topics([*CAMERA_TOPICS, TRUE_DISPARITY, TRUE_TARGETS])
    by_stamp: dict[int, dict[str, bytes]] = {}
    for message in reader.messages([*CAMERA_TOPICS, TRUE_DISPARITY, TRUE_TARGETS]):
        by_stamp.setdefault(header_stamp_ns(message.data), {})[message.topic] = message.data
    frames = []
    for stamp, data in sorted(by_stamp.items()):
        if len(data) < len(CAMERA_TOPICS) + 2:
            continue   # a frame the bag holds only in part is no good frame
        detections = detections_from_truth(deserialize_message(data[TRUE_TARGETS], WeedTargetArray),
                                           deserialize_message(data[LEFT_INFO], CameraInfo))
        frames.append(Frame(stamp, {**{t: data[t] for t in CAMERA_TOPICS}, DISPARITY: data[TRUE_DISPARITY],
                                    DETECTIONS: canonical_cdr(detections)}))
    if len(frames) < 2:
        raise ValueError(f'{bag}: {len(frames)} complete frame(s) with ground truth; the cases go between two')
    return frames


# --- deterministic serialisation --------------------------------------------------------------------
def type_name(kind: type) -> str:
    """'sensor_msgs/msg/Image' of a generated message class."""
    return f"{kind.__module__.split('.')[0]}/msg/{kind.__name__}"


_typestore = None


def canonical_cdr(message: Any) -> bytes:
    """The message's CDR bytes with zero alignment padding, the same every time.

    rclpy leaves the padding bytes uninitialised (bags/README.md), so its bytes for one message differ run
    to run; rosbags' pure-Python serialiser writes zeros. Round-tripping through it keeps every value.
    """
    global _typestore
    from rosbags.typesys import get_types_from_msg, get_typestore, Stores

    if _typestore is None:
        _typestore = get_typestore(Stores.ROS2_JAZZY)
    name = type_name(type(message))
    if name not in _typestore.fielddefs:
        _typestore.register(get_types_from_msg(message_definition(name), name))
    return bytes(_typestore.serialize_cdr(_typestore.deserialize_cdr(serialize_message(message), name), name))


# --- the cases ---------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Drop:
    """A /diagnostics counter (`{key} total` of `node`'s status) that a case must raise by `count`."""

    node: str
    key: str
    count: int = 1

    def counter(self) -> tuple[str, str]:
        return self.node, self.key


# What /weeds/targets must carry at a case's stamp: nothing, one array without targets, one array whose
# targets are all finite numbers, or exactly one array (the good frame's, which a duplicate must not double);
# for the player: what it can read of the bag, byte for byte.
Output = Literal['none', 'empty', 'finite', 'once', 'readable']
Messages = list[tuple[str, Any]]   # (topic, message object or serialized bytes), in publishing order
# (the good frame before the case, a fresh stamp) -> (the case's stamp, its messages)
Make = Callable[[Frame, int], tuple[int, Messages]]


@dataclass(frozen=True)
class BadCase:
    name: str
    graph: str
    description: str                  # the input tried
    # Every counter it must raise, the node it is meant for first; a function of the good frame before
    # it where the count depends on that frame.
    dropped_by: tuple[Drop, ...] | Callable[[Frame], tuple[Drop, ...]]
    output: Output
    make: Make = field(repr=False, compare=False)

    def drops(self, previous: Frame | None = None) -> tuple[Drop, ...]:
        """The counters it must raise, placed after `previous` (needed where they depend on it)."""
        return self.dropped_by(previous) if callable(self.dropped_by) else self.dropped_by


def _messages(frame: Frame, stamp: int, topics: Sequence[str],
              changes: dict[str, Callable[[Any], Any]] | None = None) -> tuple[int, Messages]:
    """The frame's messages on `topics` at `stamp`, each topic's change (if any) applied to its message."""
    messages = frame.restamped(topics, stamp)
    for topic, change in (changes or {}).items():
        messages[topic] = change(messages[topic])
    return stamp, list(messages.items())


# Changes of one message, each returning the changed (or a new) message.
def _yuv422(image: Image) -> Image:
    image.encoding, image.step = 'yuv422', 2 * image.width
    image.data = bytes(image.data[:image.step * image.height])
    return image


def _rgb8_label_on_mono_data(image: Image) -> Image:
    image.step = image.width   # a mono8 row: a third of what rgb8 needs
    image.data = bytes(image.data[:image.step * image.height])
    return image


def _float_image(image: Image) -> Image:
    grey = image_to_numpy(image).mean(axis=2).astype(np.float32)
    image.encoding, image.step, image.data = '32FC1', 4 * image.width, grey.tobytes()
    return image


def _zero_size(image: Image) -> Image:
    return Image(header=image.header, height=0, width=0, encoding=image.encoding, step=0, data=b'')


def _short_data(image: Image) -> Image:
    image.data = bytes(image.data[:len(image.data) // 2])
    return image


def _half_size(image: Image) -> Image:
    return numpy_to_image(np.ascontiguousarray(image_to_numpy(image)[::2, ::2]), image.encoding, image.header)


def _doubled_camera_info(info: CameraInfo) -> CameraInfo:
    info.width, info.height = 2 * info.width, 2 * info.height
    info.k[[0, 2, 4, 5]] *= 2      # fx, cx, fy, cy
    info.p[[0, 2, 3, 5, 6]] *= 2   # fx, cx, -fx*B, fy, cy
    return info


Region = tuple[slice, slice]        # rows, columns
EVERYWHERE: Region = (slice(None), slice(None))
TOP_ROWS: Region = (slice(0, 10), slice(None))


def _filled(*fills: tuple[float, Region]) -> Callable[[DisparityImage], DisparityImage]:
    """A change of a disparity: each (value, region) written into its map."""
    def apply(disparity: DisparityImage) -> DisparityImage:
        values = image_to_numpy(disparity.image).copy()
        for value, region in fills:
            values[region] = value
        disparity.image = numpy_to_image(values, '32FC1', disparity.header)
        return disparity
    return apply


def _first_box(frame: Frame) -> Region:
    box = frame.message(DETECTIONS).detections[0]
    return slice(int(box.y_min), int(box.y_max) + 1), slice(int(box.x_min), int(box.x_max) + 1)


def _half_size_disparity(disparity: DisparityImage) -> DisparityImage:
    disparity.image = _half_size(disparity.image)
    return disparity


def _no_detections(detections: WeedDetectionArray) -> WeedDetectionArray:
    detections.detections = []
    return detections


def _oversized(detections: WeedDetectionArray) -> WeedDetectionArray:
    rng = np.random.default_rng(0)    # fixed: the bag is the same every time
    width, height = detections.image_width, detections.image_height
    corners = rng.uniform((0, 0), (width, height), (OVERSIZED_DETECTIONS, 2))
    sizes = rng.uniform(2, 60, (OVERSIZED_DETECTIONS, 2))
    classes = rng.integers(0, 6, OVERSIZED_DETECTIONS)
    scores = rng.uniform(0.25, 1.0, OVERSIZED_DETECTIONS)
    detections.detections = [
        WeedDetection(class_id=int(c), label=f'class_{c}', score=float(s), x_min=float(x), y_min=float(y),
                      x_max=float(x + w), y_max=float(y + h))
        for (x, y), (w, h), c, s in zip(corners, sizes, classes, scores)]
    return detections


def _outside_boxes(detections: WeedDetectionArray) -> WeedDetectionArray:
    width = float(detections.image_width)
    template = detections.detections[0]
    boxes = [(width + 10, 20, width + 60, 70),      # right of the image
             (20, -80, 70, -30),                    # above it
             (90, 60, 40, 30)]                      # inverted: x_max < x_min, y_max < y_min
    detections.detections = [
        WeedDetection(class_id=template.class_id, label=template.label, score=template.score,
                      x_min=float(x0), y_min=float(y0), x_max=float(x1), y_max=float(y1)) for x0, y0, x1, y1 in boxes]
    return detections


def _non_finite_box(detections: WeedDetectionArray) -> WeedDetectionArray:
    template = detections.detections[0]
    detections.detections.append(WeedDetection(class_id=template.class_id, label=template.label, score=0.5,
                                               x_min=float('nan'), y_min=10.0, x_max=50.0, y_max=float('inf')))
    return detections


def _exact_copy(frame: Frame, topics: Sequence[str]) -> tuple[int, Messages]:
    return frame.stamp_ns, [(topic, frame.data[topic]) for topic in topics]


def _older(frame: Frame) -> int:
    return frame.stamp_ns - OUT_OF_ORDER_NS


# Consequences downstream of a first drop: the stamp pairing of the WLS refiner (disparity, detections,
# left image) and the localizer (refined disparity, detections, left camera_info, left image) drops a
# frame's other inputs once a newer frame completes.
def _unpaired(node: str, count: int) -> Drop:
    return Drop(node, 'unpaired inputs dropped', count)


DETECTOR, DISPARITY_NODE, WLS, LOCALIZER, FRAME_GATE = '/detector', '/disparity', '/wls_refiner', '/localizer', \
    '/frame_gate'
LEFT_IMAGE_DROPPED = (Drop(DETECTOR, 'bad images'), Drop(DISPARITY_NODE, 'bad images'),
                      _unpaired(WLS, 1), _unpaired(LOCALIZER, 2))       # left image; its image and camera_info
PAIR_DROPPED = (_unpaired(WLS, 2), _unpaired(LOCALIZER, 3))           # its detections and image; + camera_info
GATE_DROP = 'unpaired messages dropped'


def _camera(changes: dict[str, Callable[[Any], Any]]) -> Make:
    return lambda frame, stamp: _messages(frame, stamp, CAMERA_TOPICS, changes)


def _downstream(changes: dict[str, Callable[[Any], Any]]) -> Make:
    return lambda frame, stamp: _messages(frame, stamp, DOWNSTREAM_TOPICS, changes)


CAMERA_CASES = (
    BadCase('yuv422_left', CAMERA, 'left image labelled yuv422 (2 bytes a pixel): an encoding no node decodes',
            LEFT_IMAGE_DROPPED, 'none', _camera({LEFT: _yuv422})),
    BadCase('rgb8_label_on_mono_data', CAMERA, 'left image labelled rgb8 with the step and data of a mono8 image',
            LEFT_IMAGE_DROPPED, 'none', _camera({LEFT: _rgb8_label_on_mono_data})),
    BadCase('float_right', CAMERA, 'right image as 32FC1 floats where a colour image belongs',
            (Drop(DISPARITY_NODE, 'bad images'), *PAIR_DROPPED), 'none', _camera({RIGHT: _float_image})),
    BadCase('zero_size_left', CAMERA, 'left image of 0x0 pixels, no data', LEFT_IMAGE_DROPPED, 'none',
            _camera({LEFT: _zero_size})),
    BadCase('short_data_right', CAMERA, 'right image whose data hold half of step x height',
            (Drop(DISPARITY_NODE, 'bad images'), *PAIR_DROPPED), 'none', _camera({RIGHT: _short_data})),
    BadCase('left_right_size_mismatch', CAMERA, 'right image at half the size of the left one',
            (Drop(DISPARITY_NODE, 'size mismatch'), *PAIR_DROPPED), 'none', _camera({RIGHT: _half_size})),
    BadCase('camera_info_mismatch', CAMERA, 'both camera_infos for twice the size of the images (K, P scaled)',
            (Drop(DISPARITY_NODE, 'size mismatch'), *PAIR_DROPPED), 'none',
            _camera({LEFT_INFO: _doubled_camera_info, RIGHT_INFO: _doubled_camera_info})),
    BadCase('unpaired_left', CAMERA, 'left image and left camera_info without their right partners',
            (Drop(FRAME_GATE, GATE_DROP, 2),), 'none', lambda f, s: _messages(f, s, (LEFT, LEFT_INFO))),
    BadCase('stamp_out_of_order', CAMERA, 'a whole capture stamped 40 ms before the good frame played before it',
            (Drop(FRAME_GATE, GATE_DROP, 4),), 'none', lambda f, s: _messages(f, _older(f), CAMERA_TOPICS)),
    BadCase('stamp_duplicated', CAMERA, 'the good capture before it again: same stamp, same bytes',
            (Drop(FRAME_GATE, GATE_DROP, 4),), 'once', lambda f, s: _exact_copy(f, CAMERA_TOPICS)),
)

DOWNSTREAM_CASES = (
    # Each of the frame's detections is left without depth.
    BadCase('nan_disparity', DOWNSTREAM, 'a disparity that is NaN everywhere (no pixel measured)',
            lambda f: (Drop(LOCALIZER, 'targets without depth', f.detection_count()),), 'empty',
            _downstream({DISPARITY: _filled((np.nan, EVERYWHERE))})),
    BadCase('inf_disparity', DOWNSTREAM, '+inf disparities over the first weed, -inf over the top 10 rows',
            (Drop(WLS, 'infinite disparities'),), 'finite',
            lambda f, s: _messages(f, s, DOWNSTREAM_TOPICS,
                                   {DISPARITY: _filled((np.inf, _first_box(f)), (-np.inf, TOP_ROWS))})),
    BadCase('empty_detections', DOWNSTREAM, 'a detection array without detections (a frame with no weeds)',
            (), 'empty', _downstream({DETECTIONS: _no_detections})),
    BadCase('oversized_detections', DOWNSTREAM,
            f'{OVERSIZED_DETECTIONS} detections in one array (a detector sends at most 1000)',
            (Drop(LOCALIZER, 'oversized detection arrays'),), 'none', _downstream({DETECTIONS: _oversized})),
    BadCase('boxes_outside_image', DOWNSTREAM, 'boxes right of the image, above it, and one inverted',
            (Drop(LOCALIZER, 'targets without depth', 3),), 'empty', _downstream({DETECTIONS: _outside_boxes})),
    BadCase('non_finite_box', DOWNSTREAM, 'the detections plus a box with NaN and inf corners',
            (Drop(WLS, 'bad input'), _unpaired(LOCALIZER, 3)), 'none', _downstream({DETECTIONS: _non_finite_box})),
    BadCase('disparity_size_mismatch', DOWNSTREAM, 'a disparity at half the size of the image',
            (Drop(WLS, 'size mismatch'), _unpaired(LOCALIZER, 3)), 'none',
            _downstream({DISPARITY: _half_size_disparity})),
    BadCase('detections_without_disparity', DOWNSTREAM, 'detections, image and camera_info with no disparity',
            (_unpaired(WLS, 2), _unpaired(LOCALIZER, 3)), 'none',
            lambda f, s: _messages(f, s, (LEFT, LEFT_INFO, DETECTIONS))),
    BadCase('stamp_out_of_order', DOWNSTREAM, 'a whole frame stamped 40 ms before the good frame played before it',
            (_unpaired(WLS, 3), _unpaired(LOCALIZER, 3)), 'none',
            lambda f, s: _messages(f, _older(f), DOWNSTREAM_TOPICS)),
    BadCase('stamp_duplicated', DOWNSTREAM, "the good frame before it again: its disparity and detections' bytes",
            (_unpaired(WLS, 2), _unpaired(LOCALIZER, 1)), 'once',
            lambda f, s: _exact_copy(f, (DISPARITY, DETECTIONS))),
)

PLAYER_CASES = (
    BadCase('truncated_bag', PLAYER, f"the good frames' bag cut at {TRUNCATE_AT:.0%} of its .mcap (no summary, "
            'a chunk cut in two)', (Drop(PLAYER_NODE, 'skipped'),), 'readable', lambda f, s: (s, [])),
    BadCase('unknown_type', PLAYER, f'the good frames plus {UNKNOWN_TOPIC} of type {UNKNOWN_TYPE}, which no '
            'package knows', (Drop(PLAYER_NODE, 'skipped'),), 'readable', lambda f, s: (s, [])),
)
TRUNCATED_BAG, UNKNOWN_TYPE_BAG = PLAYER_CASES


# --- the bags ----------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Placed:
    """A bad case as a bag holds it: after which good frame, at which stamp."""

    case: BadCase
    previous: Frame
    stamp_ns: int
    messages: Messages = field(repr=False)

    @property
    def drops(self) -> tuple[Drop, ...]:
        return self.case.drops(self.previous)


def place_cases(frames: Sequence[Frame], cases: Sequence[BadCase]) -> list[Placed]:
    """The cases spread over the gaps between good frames, in order; none after the last good frame.

    The player's --hold-until waits for the last frame's targets, which a bad frame would never give.
    """
    gaps = len(frames) - 1
    placed = []
    for index, case in enumerate(cases):
        previous = frames[index * gaps // len(cases)]
        fresh = previous.stamp_ns + (len([p for p in placed if p.previous is previous]) + 1) * FRESH_STAMP_STEP_NS
        stamp, messages = case.make(previous, fresh)
        placed.append(Placed(case, previous, stamp, messages))
    good = {frame.stamp_ns for frame in frames}
    own = [p.stamp_ns for p in placed if p.case.output != 'once']
    if len(set(own)) != len(own) or good & set(own) or max(own, default=0) >= frames[-1].stamp_ns:
        raise ValueError("bad frames need stamps of their own between the good frames: the bag's frames "
                         f'are too close together for {len(cases)} cases')
    return placed


def write_bag(source: Path, frames: Sequence[Frame], cases: Sequence[BadCase], topics: Sequence[str],
              output: Path, chunk_size: int = 1 << 20) -> list[Placed]:
    """A bag of the good frames' `topics`, each frame and each bad case in its own slot SLOT_NS apart.

    The good frames keep their bytes and stamps; with no cases it is the clean bag the bad one is held
    against. Topics keep the source's offered QoS (the downstream ones: the ground truth's they are made of).
    """
    reader = BagReader(source)
    qos_source = {DISPARITY: TRUE_DISPARITY, DETECTIONS: TRUE_TARGETS}
    placed = place_cases(frames, cases)
    slots: list[Messages] = []
    for frame in frames:
        slots.append([(topic, frame.data[topic]) for topic in topics])
        slots += [p.messages for p in placed if p.previous is frame]
    with BagWriter(output, chunk_size=chunk_size) as bag:
        for topic in topics:
            bag.add_topic(topic, type_name(TYPES[topic]),
                          reader.topics[qos_source.get(topic, topic)].offered_qos_profiles)
        for index, slot in enumerate(slots):
            for topic, message in slot:
                data = message if isinstance(message, bytes) else canonical_cdr(message)
                bag.write(topic, data, frames[0].stamp_ns + index * SLOT_NS)
    return placed


def write_truncated_copy(source: Path, frames: Sequence[Frame], output: Path) -> Path:
    """The good frames' camera bag in small chunks, its .mcap cut at TRUNCATE_AT of its size.

    Returns the complete bag it was cut from (output/../uncut/<name>: its file names are the copy's).
    """
    complete = output.parent / 'uncut' / output.name
    write_bag(source, frames, (), CAMERA_TOPICS, complete, chunk_size=TRUNCATED_CHUNK_BYTES)
    shutil.copytree(complete, output)
    mcap = next(output.glob('*.mcap'))
    mcap.write_bytes(mcap.read_bytes()[:int(mcap.stat().st_size * TRUNCATE_AT)])
    return complete


def write_unknown_type_bag(source: Path, frames: Sequence[Frame], output: Path) -> None:
    """The good frames' camera bag plus a channel of a type no package here knows, one message per frame.

    Written by rosbags, as a bag from another installation would be: our writer needs the type.
    """
    from rosbags.rosbag2 import StoragePlugin, Writer

    reader = BagReader(source)
    with Writer(output, version=9, storage_plugin=StoragePlugin.MCAP) as writer:
        connections = {topic: writer.add_connection(
            topic, reader.topics[topic].type, msgdef=reader.definitions[reader.topics[topic].type],
            rihs01=reader.topics[topic].type_description_hash) for topic in CAMERA_TOPICS}
        alien = writer.add_connection(UNKNOWN_TOPIC, UNKNOWN_TYPE, msgdef='int32 value\n',
                                      rihs01='RIHS01_' + '0' * 64)
        for index, frame in enumerate(frames):
            log_time = frames[0].stamp_ns + index * SLOT_NS
            for topic in CAMERA_TOPICS:
                writer.write(connections[topic], log_time, frame.data[topic])
            writer.write(alien, log_time, b'\x00\x01\x00\x00' + index.to_bytes(4, 'little'))


# --- what a run left -----------------------------------------------------------------------------------
@dataclass
class Run:
    """One graph run: its exit status, its log (the graph runner's lines) and its recorded bag."""

    name: str
    status: int
    lines: list[str] = field(repr=False)
    recording: Path
    timed_out: bool = False     # stopped by the caller's time limit, not by the player's end

    def failures(self) -> list[str]:
        """Why the run as a whole went wrong: a time-out, nodes that died."""
        return ([f'{self.name} timed out'] if self.timed_out else []) + [f'{self.name}: {d}' for d in self.deaths()]

    def recorded(self) -> dict[str, list[bytes]]:
        if not (self.recording / 'metadata.yaml').is_file():
            return {}
        found: dict[str, list[bytes]] = {}
        for message in BagReader(self.recording).messages():
            found.setdefault(message.topic, []).append(message.data)
        return found

    def target_arrays(self) -> dict[int, list[WeedTargetArray]]:
        arrays: dict[int, list[WeedTargetArray]] = {}
        for data in self.recorded().get(TARGETS, []):
            array = deserialize_message(data, WeedTargetArray)
            arrays.setdefault(stamp_ns(array.header), []).append(array)
        return arrays

    def totals(self) -> dict[tuple[str, str], int]:
        """(node, key) -> the `{key} total` of the node's last /diagnostics status."""
        if not (self.recording / 'metadata.yaml').is_file() or '/diagnostics' not in BagReader(self.recording).topics:
            return {}
        return {(node, key.removesuffix(' total')): int(value)
                for node, values in last_status_values(BagReader(self.recording)).items()
                for key, value in values.items() if key.endswith(' total')}

    def node_lines(self, node: str) -> list[str]:
        prefix = re.compile(rf'^\[{re.escape(node)}\s*\] ')
        return [prefix.sub('', line) for line in self.lines if prefix.match(line)]

    def deaths(self) -> list[str]:
        """What the graph runner saw exit before it stopped the graph (the player's exit ends a replay)."""
        exits = re.compile(r'^(\w+) (exited with status -?\d+|killed by \w+)')
        return [line for line in self.node_lines('graph')
                if (match := exits.match(line)) and match.group(1) != PLAYER_NODE]

    def restarts(self) -> int:
        return sum('; restart ' in line for line in self.node_lines('graph'))

    def recorder_received(self) -> int | None:
        """What the recorder says it received (its closing line), None when it said nothing."""
        closed = re.compile(r'closed .*: (\d+) messages')
        found = [int(m.group(1)) for line in self.node_lines(RECORDER) if (m := closed.search(line))]
        return found[-1] if found else None

    def player_published(self) -> int | None:
        published = re.compile(r'published (\d+) messages from')
        found = [int(m.group(1)) for line in self.node_lines(PLAYER_NODE) if (m := published.search(line))]
        return found[-1] if found else None

    def player_skipped(self) -> list[str]:
        return [line for line in self.node_lines(PLAYER_NODE) if '] skipped: ' in line]


# --- judging --------------------------------------------------------------------------------------------
def target_figures(array: WeedTargetArray) -> dict[str, np.ndarray]:
    """What a frame's target array says about the frame alone (see TOLERANCES)."""
    targets = list(array.targets)

    def xyz(point) -> list[float]:
        return [point.x, point.y, point.z]

    return {
        'classes': np.array([t.class_id for t in targets], float),
        'scores': np.array([t.score for t in targets]),
        'boxes': np.array([[t.x_min, t.y_min, t.x_max, t.y_max] for t in targets]).reshape(-1, 4),
        'camera': np.array([xyz(t.position_camera) for t in targets]).reshape(-1, 3),
        'laser': np.array([xyz(t.position_laser) for t in targets]).reshape(-1, 3),
        'depths': np.array([[t.depth, t.depth_spread] for t in targets]).reshape(-1, 2),
    }


def target_difference(found: WeedTargetArray, clean: WeedTargetArray) -> str | None:
    """How a frame's targets differ from the clean run's, None when they agree within TOLERANCES."""
    a, b = target_figures(found), target_figures(clean)
    if a['classes'].shape != b['classes'].shape:
        return f'{len(found.targets)} targets, the clean run {len(clean.targets)}'
    for key, tolerance in TOLERANCES.items():
        if a[key].size and np.max(np.abs(a[key] - b[key])) > tolerance:
            return f'{key} differ by up to {np.max(np.abs(a[key] - b[key])):.3g}'
    return None


def all_finite(array: WeedTargetArray) -> bool:
    return all(np.all(np.isfinite(figures)) for figures in target_figures(array).values())


@dataclass(frozen=True)
class CaseReport:
    case: BadCase
    drops: tuple[Drop, ...]
    counted: dict[tuple[str, str], tuple[int, int]]   # (node, key) -> (counted beyond the clean run, expected)
    at_stamp: str                                     # what /weeds/targets carried at its stamp
    output_ok: bool

    @property
    def counted_ok(self) -> bool:
        """Each counter rose by exactly what the bad cases sent: nothing bad got through, nothing else dropped."""
        return all(seen == wanted for seen, wanted in self.counted.values())

    @property
    def ok(self) -> bool:
        return self.counted_ok and self.output_ok


@dataclass(frozen=True)
class RunReport:
    """What survived a run and what was lost."""

    graph: str
    name: str                      # the run of the bad bag
    status: int
    good: int                      # good frames (player runs: messages that should be played)
    right: int                     # of them, out as they should be
    problems: list[str]            # why the others are not
    deaths: list[str]
    restarts: int
    received: int | None           # what the recorder says it received
    recorded: int                  # what its bag holds
    cases: list[CaseReport]

    @property
    def alive(self) -> bool:
        return not self.deaths and not self.restarts

    @property
    def recorder_lost(self) -> int | None:
        return None if self.received is None else self.received - self.recorded

    @property
    def ok(self) -> bool:
        return (self.alive and self.right == self.good and self.recorder_lost == 0 and not self.problems
                and all(c.ok for c in self.cases))


def describe_output(arrays: list[WeedTargetArray]) -> str:
    if not arrays:
        return 'no target array'
    return ', '.join(f'{len(a.targets)} target(s)' for a in arrays)


def output_matches(expected: Output, arrays: list[WeedTargetArray]) -> bool:
    return {'none': not arrays,
            'empty': len(arrays) == 1 and not arrays[0].targets,
            'finite': len(arrays) == 1 and all_finite(arrays[0]),
            'once': len(arrays) == 1}[expected]


def judge_replay(graph: str, frames: Sequence[Frame], placed: Sequence[Placed], run: Run, clean: Run) -> RunReport:
    """A camera or downstream run of the bad bag against the clean run of its good frames."""
    found, reference = run.target_arrays(), clean.target_arrays()
    problems = []
    right = 0
    for frame in frames:
        mine, theirs = found.get(frame.stamp_ns, []), reference.get(frame.stamp_ns, [])
        if len(mine) != 1 or len(theirs) != 1:
            problems.append(f'frame {frame.stamp_ns}: {len(mine)} target arrays, the clean run {len(theirs)}')
            continue
        difference = target_difference(mine[0], theirs[0])
        if difference:
            problems.append(f'frame {frame.stamp_ns}: {difference}')
        else:
            right += 1
    totals, clean_totals = run.totals(), clean.totals()
    expected: dict[tuple[str, str], int] = {}
    for p in placed:
        for drop in p.drops:
            expected[drop.counter()] = expected.get(drop.counter(), 0) + drop.count
    cases = []
    for p in placed:
        counted = {d.counter(): (totals.get(d.counter(), 0) - clean_totals.get(d.counter(), 0), expected[d.counter()])
                   for d in p.drops}
        arrays = found.get(p.stamp_ns, [])
        cases.append(CaseReport(p.case, p.drops, counted, describe_output(arrays),
                                output_matches(p.case.output, arrays)))
    if run.status or clean.status:
        problems.append(f'the graphs ended with status {run.status} (the clean run: {clean.status})')
    problems += run.failures() + clean.failures()
    recorded = sum(map(len, run.recorded().values()))
    return RunReport(graph, run.name, run.status, len(frames), right, problems, run.deaths(), run.restarts(),
                     run.recorder_received(), recorded, cases)


def judge_player(case: BadCase, played: Path, complete: Path, run: Run) -> RunReport:
    """A player run on a damaged bag, judged.

    What it played must be what it could read of `complete` (the bag it was made from: a prefix of each
    topic for a truncated copy, every known topic for an unknown type), byte for byte; it says what it
    skipped, one line each, and exits with EXIT_PLAYED_WITH_SKIPS.
    """
    expected = {topic: [m.data for m in BagReader(complete).messages([topic])] for topic in CAMERA_TOPICS}
    recorded = run.recorded()
    problems = []
    right = 0
    for topic, sent in expected.items():
        got = recorded.get(topic, [])
        if case is UNKNOWN_TYPE_BAG and len(got) != len(sent):
            problems.append(f'{topic}: {len(got)} of {len(sent)} messages played')
        if len(got) > len(sent) or not all(map(same_payload, sent, got)):
            problems.append(f"{topic}: what was played is not the bag's first {len(got)} messages")
        right += sum(map(same_payload, sent, got))
    total = sum(map(len, expected.values()))
    readable = BagReader(played, salvage=True).metadata.message_count
    if case is TRUNCATED_BAG and not 0 < readable < total:
        problems.append(f'the cut left {readable} of {total} messages readable: no test of a partial bag')
    if UNKNOWN_TOPIC in recorded:
        problems.append(f'{UNKNOWN_TOPIC} was played')
    if run.player_published() != right:
        problems.append(f'the player says it published {run.player_published()}, the recorder got {right}')
    if run.status != EXIT_PLAYED_WITH_SKIPS:
        problems.append(f'the player exited with status {run.status}, not {EXIT_PLAYED_WITH_SKIPS} (played with skips)')
    problems += run.failures()
    skipped = run.player_skipped()
    report = CaseReport(case, case.drops(), {(PLAYER_NODE, 'skipped'): (len(skipped), 1)},
                        f'{right} of {total} messages played', len(skipped) == 1)
    good = readable if case is TRUNCATED_BAG else total
    return RunReport(PLAYER, run.name, run.status, good, right, problems, run.deaths(), run.restarts(),
                     run.recorder_received(), sum(map(len, recorded.values())), [report])


# --- the table --------------------------------------------------------------------------------------------
def _yes(value: bool) -> str:
    return 'yes' if value else '**no**'


def _counted(report: CaseReport) -> str:
    if not report.counted:
        return '(nothing to drop)'
    return '; '.join(f'{node} {key}: {seen}/{wanted}' for (node, key), (seen, wanted) in report.counted.items())


def summary_markdown(reports: Sequence[RunReport]) -> str:
    """Per case: the input tried, who should drop it, what they counted; per run: what survived, what was lost."""
    def should_drop(case: CaseReport) -> str:
        return f'{case.drops[0].node} ({case.drops[0].key})' if case.drops else 'none: valid input'

    cases = markdown_table(
        ['graph', 'case', 'input tried', 'should drop it', 'counted', 'at its stamp', 'nodes ran to the end',
         'good frames right', 'ok'],
        [(run.graph, case.case.name, case.case.description, should_drop(case), _counted(case),
          f'{case.at_stamp} (want {case.case.output})', _yes(run.alive), f'{run.right}/{run.good}', _yes(case.ok))
         for run in reports for case in run.cases],
        [False] * 9)
    runs = markdown_table(
        ['run', 'bad inputs dropped as expected', 'good frames out right', 'restarts', 'nodes that died',
         'recorder received', 'recorded', 'lost', 'problems'],
        [(run.name, f'{sum(c.ok for c in run.cases)}/{len(run.cases)}', f'{run.right}/{run.good}', run.restarts,
          '; '.join(run.deaths) or 'none', run.received, run.recorded, run.recorder_lost,
          '; '.join(run.problems) or 'none') for run in reports],
        [False, True, True, True, False, True, True, True, False])
    lines = [
        '# Bad input through a bag',
        '',
        "Counted: the counter's total beyond the clean replay / what the cases sharing that counter must add, "
        'exactly (a case row shows the shared total). For the player: the lines it printed saying what it skipped.',
        '', cases, '', runs,
    ]
    verdict = 'every case handled as it should be' if all(r.ok for r in reports) else '**some cases failed**'
    return '\n'.join([*lines, '', f'Result: {verdict}.', ''])
