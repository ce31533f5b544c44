"""What a recorded run of the pipeline graph says, read from the bag its recorder wrote.

Shared by pipeline-bench (Table 10), faults, soak and bad-input: the graph's topics along a frame's
path, each frame's receipt times by header stamp, the nodes' last /diagnostics, where frames were
lost, and the latency figures of a run. One observer (the recorder) takes every receipt time on one
clock, so no clocks have to agree.
"""
from __future__ import annotations

from dataclasses import dataclass
import statistics
from typing import Any

from weed_bag.errors import BagError
from weed_bag.reader import BagReader
from weed_bringup.pipeline import PLAYER, RECORDER
from weed_common.cdr import header_stamp_ns
from weed_graph.config import GraphConfig

LEFT = '/stereo/left/image_rect'
# The player publishes the bag's camera topics under /camera/ (the frame gate's inputs): the receipt of
# its left camera_info is a capture's start, admitted or not. The camera_info, not the image: the
# recorder would otherwise take megabytes at the camera's rate from the CPU it measures, and a capture's
# camera_info goes out with its images (just after them, from the player).
CAPTURED = '/camera/left/camera_info'
LEFT_INFO = '/stereo/left/camera_info'
# What the camera publishes; a simulated bag's ground truth (more bytes than the images) is not played.
CAMERA_TOPICS = (LEFT, '/stereo/right/image_rect', LEFT_INFO, '/stereo/right/camera_info')
TARGETS = '/weeds/targets'
DIAGNOSTICS = '/diagnostics'
# Where a frame can be lost on its way to the targets, in pipeline order: the frame gate admits it to
# /stereo/left/image_rect or drops it.
STAGE_TOPICS = (LEFT, '/detections', '/stereo/disparity', '/stereo/disparity_refined', TARGETS)
# Recorder arguments that keep, of the camera's topics, the left camera_info only: the capture times,
# admitted or not (argparse: the last --exclude given, after the graph file's).
RECORD_CAPTURES = ['--exclude', f'^/camera/(?!{CAPTURED.removeprefix("/camera/")}$)']
OBSERVER = ("capture to targets published: the recorder's receipt time of /weeds/targets minus that of "
            f'{CAPTURED} with the same stamp, one observer on one clock')


@dataclass(frozen=True)
class Stage:
    column: str      # Table 10's column
    node: str        # the node's fully qualified name (its /diagnostics status name)
    key: str         # its NodeDiagnostics.duration key


DETECTOR = Stage('Det.', '/detector', 'compute')
DISPARITY = Stage('disparity', '/disparity', 'compute')
WLS = Stage('WLS', '/wls_refiner', 'refine')
CALC = Stage('Calc.', '/localizer', 'localize')
STAGES = (DETECTOR, DISPARITY, WLS, CALC)


def record_captures(graph: GraphConfig) -> None:
    """The recorder also takes the camera's left camera_info (each capture's receipt, admitted or not).

    The player then waits for three subscribers there: the frame gate, the topic monitor and the recorder.
    """
    graph.node(RECORDER).arguments += RECORD_CAPTURES
    graph.node(PLAYER).arguments += ['--expect-subscribers', f'{CAPTURED}:=3']


def first_receipt_by_stamp(recorded: BagReader, topic: str) -> dict[int, int]:
    """Header stamp -> the recorder's receipt time (ns) of the first message with that stamp."""
    found: dict[int, int] = {}
    if topic not in recorded.topics:
        return found
    for message in recorded.messages([topic]):
        found.setdefault(header_stamp_ns(message.data), message.log_time_ns)
    return found


def last_status_values(recorded: BagReader) -> dict[str, dict[str, str]]:
    """Node name -> the key/values of its last /diagnostics status."""
    from diagnostic_msgs.msg import DiagnosticArray
    from rclpy.serialization import deserialize_message

    last: dict[str, dict[str, str]] = {}
    for message in recorded.messages([DIAGNOSTICS]):
        for status in deserialize_message(message.data, DiagnosticArray).status:
            last[status.name] = {v.key: v.value for v in status.values}
    return last


def stage_medians(statuses: dict[str, dict[str, str]]) -> dict[Stage, float]:
    medians = {}
    for stage in STAGES:
        value = statuses.get(stage.node, {}).get(f'{stage.key} median (ms)')
        if value is None:
            raise BagError(f'{stage.node} reported no "{stage.key} median (ms)" on {DIAGNOSTICS}: '
                           f'no frame reached it')
        medians[stage] = float(value)
    return medians


def median_ms(values_ms: list[float]) -> float:
    return round(statistics.median(values_ms), 2)


def latency_trend(latencies_ms: list[float], critical_ms: float) -> dict[str, Any]:
    """Median of the first and the last third of the frames: queueing shows as growth, dropping does not.

    Keeping only the newest frame bounds a frame's wait for busy stages to about one pass through
    them, so a growth of more than one critical path is frames queueing.
    """
    third = len(latencies_ms) // 3
    if third == 0:
        return {'first_third_median_ms': None, 'last_third_median_ms': None, 'grew': None,
                'note': 'fewer than 3 frames: too few to tell'}
    first, last = median_ms(latencies_ms[:third]), median_ms(latencies_ms[-third:])
    return {'first_third_median_ms': first, 'last_third_median_ms': last, 'grew': last - first > critical_ms}


def frame_rate(receipts_ns: list[int]) -> float | None:
    """Frames per second between the first and the last of `receipts_ns`."""
    if len(receipts_ns) < 2:
        return None
    return round((len(receipts_ns) - 1) / ((max(receipts_ns) - min(receipts_ns)) / 1e9), 2)


def frame_counts(played: list[int], reached: dict[str, dict[int, int]]) -> dict[str, Any]:
    """Where frames were lost: at the frame gate, at a busy stage, or in pairing.

    At the frame gate: admitted to /stereo/left/image_rect or not; at a busy stage: never detected, or
    no disparity.
    The WLS node pairs a frame's detections, disparity and image by stamp, each input from a short
    queue: a frame that has both detections and disparity but no refined disparity was lost there.
    """
    n_reached = sum(1 for s in played if s in reached[TARGETS])
    detected, disparity, refined = (reached[t] for t in STAGE_TOPICS[1:4])
    both = [s for s in played if s in detected and s in disparity]
    return {'played': len(played), 'reached_targets': n_reached, 'dropped': len(played) - n_reached,
            'reached_each_stage': {t: sum(1 for s in played if s in reached[t]) for t in STAGE_TOPICS},
            'detected_with_disparity': len(both),
            'lost_pairing_at_wls': sum(1 for s in both if s not in refined)}


def segments(frames: list[int], left: dict[int, int], reached: dict[str, dict[int, int]],
             medians: dict[Stage, float]) -> dict[str, dict[str, float]]:
    """Where a frame's time goes, between the recorder's receipts.

    Each segment's median over the frames, and what it adds beyond its stage's compute (the hop in,
    conversions, publishing).
    Per frame the last three segments add up to its end-to-end latency (their medians need not). The
    join (the later of detector and disparity) also takes the spread of the two: a frame waits for
    whichever is slower this time, so its median exceeds the larger of the two medians.
    """
    if not frames:   # the recorder missed a message of every frame that reached the targets
        return {}
    admitted, detected, disparity, refined, targets = (reached[t] for t in STAGE_TOPICS)
    joined = {s: max(detected[s], disparity[s]) for s in frames}
    spans = {
        'capture -> admitted by the frame gate': (0.0, [admitted[s] - left[s] for s in frames]),
        'capture -> /detections': (medians[DETECTOR], [detected[s] - left[s] for s in frames]),
        'capture -> /stereo/disparity': (medians[DISPARITY], [disparity[s] - left[s] for s in frames]),
        'capture -> the later of the two': (max(medians[DETECTOR], medians[DISPARITY]),
                                            [joined[s] - left[s] for s in frames]),
        'the later -> /stereo/disparity_refined': (medians[WLS], [refined[s] - joined[s] for s in frames]),
        '/stereo/disparity_refined -> /weeds/targets': (medians[CALC], [targets[s] - refined[s] for s in frames]),
    }
    result = {}
    for name, (compute_ms, spans_ns) in spans.items():
        median = statistics.median(spans_ns) / 1e6
        result[name] = {'median_ms': round(median, 2), 'beyond_compute_ms': round(median - compute_ms, 2)}
    return result


def measure(recorded: BagReader, played: int) -> dict[str, Any]:
    """The figures of a run whose source played `played` frames stamped with the wall clock as they went out.

    Which frames those were, the recorder says: it receives every capture (`record_captures`). Should it
    have missed some, the figures cover those it got (`played`) and say how many went out.
    """
    captured = sorted(first_receipt_by_stamp(recorded, CAPTURED))
    figures = measure_frames(captured, recorded)
    figures['frames']['sent_by_the_player'] = played
    return figures


def measure_frames(played: list[int], recorded: BagReader) -> dict[str, Any]:
    """The figures of a run whose source played the frames stamped `played` (sorted).

    The source played a bag once, or a looped bag as one long recording (`bag play --loop --restamp`).
    """
    left = first_receipt_by_stamp(recorded, CAPTURED)
    reached = {topic: first_receipt_by_stamp(recorded, topic) for topic in STAGE_TOPICS}
    targets = reached[TARGETS]
    measured = [s for s in played if s in targets and s in left]
    latencies_ms = [(targets[s] - left[s]) / 1e6 for s in measured]
    completed = [targets[s] for s in played if s in targets]
    if not latencies_ms:
        raise BagError(f'no played frame reached {TARGETS}: a stage may still have been busy when the graph '
                       f'stopped (give --drain more) or failed (see the graph log above)')
    medians = stage_medians(last_status_values(recorded))
    critical = max(medians[DETECTOR], medians[DISPARITY]) + medians[WLS] + medians[CALC]
    end_to_end = median_ms(latencies_ms)
    return {
        'stages_median_ms': {stage.column: medians[stage] for stage in STAGES},
        'end_to_end_ms': {'median': end_to_end, 'max': round(max(latencies_ms), 2), 'frames': len(latencies_ms),
                          'measured_as': OBSERVER},
        'critical_path_ms': round(critical, 2),
        'transport_overhead': {'ms': round(end_to_end - critical, 2),
                               'percent_of_end_to_end': round(100 * (end_to_end - critical) / end_to_end, 1)},
        'segments': segments([s for s in measured if all(s in reached[t] for t in STAGE_TOPICS)], left, reached,
                             medians),
        'frames': frame_counts(played, reached),
        'input_rate_fps': frame_rate([left[s] for s in played if s in left]),
        # The throughput: frames completed per second, from the first completion to the last.
        'output_rate_fps': frame_rate(completed),
        'completions_span_s': round((max(completed) - min(completed)) / 1e9, 3),
        'latency_trend': latency_trend(latencies_ms, critical),
        # Capture times from the first frame's: gaps are the dropped frames.
        'per_frame': [{'capture_s': round((s - played[0]) / 1e9, 3), 'latency_ms': round(v, 2)}
                      for s, v in zip(measured, latencies_ms)],
        'dropped_capture_s': [round((s - played[0]) / 1e9, 3) for s in played if s not in targets],
    }
