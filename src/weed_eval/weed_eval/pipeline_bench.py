"""pipeline-bench: what the node graph costs on top of its stages' own compute (the paper's Table 10).

    ./ws run weed_eval pipeline-bench --bag BAG --backend sgbm|raft --output DIR
        [--rate R] [--loop N] [--max-in-flight N] [--processing-scale S] [--torch-threads N] [--drain S] [--json]

It runs the replay graph once on BAG with the robot's QoS (each image subscriber keeps only
the newest frame, so a stage that falls behind drops frames instead of queueing them), then
reads the bag the graph recorded (DIR/bag):

- End-to-end latency of each frame: the recorder's receipt time of the /weeds/targets message
  minus its receipt time of the /camera/left/camera_info message with the same header stamp.
  One observer takes both times on one clock, so no clocks have to agree: it spans the frame's
  capture (the player publishing it, before the frame gate: the camera_info goes out just after
  the two images) to its targets being published, give or take the difference of the two hops to
  the recorder. (The graph's own recorder leaves the camera's topics out; the benchmark records
  the left camera_info of every capture, admitted or not, so that the latency starts at the source.)
- Each stage's own compute time: the median over its last frames that the node reported in its
  last /diagnostics status (detector and disparity: the algorithm alone; WLS: the solve;
  localizer: representative depth, 3D point, hand-eye and tracking, the paper's "Calc.").
- Throughput: frames completed per second over the run, from the recorder's receipt times of
  /weeds/targets ((completed - 1) / the time from the first to the last). With the frame gate
  pipelining (detector and disparity on the next frame while WLS and the localizer finish one)
  it exceeds 1 / latency.
- CPU: each node's user + system time (from /proc, sampled while the graph runs) between the first
  and the last /weeds/targets, as shares of one core and in ms per frame out, beside the whole
  machine's busy cores: on a CPU with fewer cores than busy stages, what each stage costs the others.
- Table 10 as the paper has it: Det., disparity, WLS, Calc., Total (their sum) and FPS =
  1000 / Total (the paper's definition, not a measured rate), beside the measured throughput.
  The "No WLS" row takes the same run's stage times without WLS (the graph ran with it).
  Beside them what the graph adds: the critical path, max(Det., disparity) + WLS + Calc.
  (detector and disparity run in parallel processes), and the transport overhead =
  end-to-end median - critical path: messages, serialisation and copies, stamp pairing, time
  waiting for a busy stage, and the CPU the graph's other processes (player, recorder, report)
  take from the stages.

Rate. At the bag's rate (`--rate 1`, the default: the camera's own rate, the robot's case) a
2-core CPU is slower than the camera: the frame gate admits a frame only once the detector and
the disparity node are free and fewer than `--max-in-flight` frames (default: the gate's own, 2)
are inside, and drops the captures that come meanwhile, so the latency does not grow over the
run (the output compares the median of its first and last third of frames) and the detector and
disparity branches work on the same frame (the output counts where frames were lost: at the
gate or later). A rate slow enough that each frame is done before the next one
is played drops nothing and gives the latency without waiting: pick a frame period above the
critical path (1280x800 SGBM on a busy 2-core CPU took about 4.5 s: `--rate 0.02`, a frame
every 5 s at the bag's 10 Hz, dropped nothing).

`--loop N` plays the bag N times (`bag play --loop --passes N`); every frame is stamped anew as it
is played, so that every stage takes each pass for new frames: a 30-frame bag at 10 Hz measures
over N x 3 s (`--loop 20`: a minute, over which the latency must not grow).

The player waits `--drain` seconds after the last frame before the graph stops; a frame still
inside a stage then counts as dropped. At the bag's rate the last frame may wait for a whole
pass of the slowest stage before its own: give it twice the slowest stage time (RAFT-Stereo on
a 2-core CPU: `--drain 90`).

The graph is the replay graph with the robot's QoS and the robot's timing: the player plays only
the camera's topics (a simulated bag's ground truth is more bytes than its images and no robot has
it), as a camera does: the bag read into memory before the first frame (no reading or decompressing
while the graph works), each frame stamped with the wall clock as it goes out, every node on the
wall clock (no /clock at 50 Hz waking every node, which a replay has and a robot does not). The
recorder keeps only the headers of the images and disparities, as on the robot (`main --live`): their
receipt times are all the figures need, and compressing megabytes would take the CPU it measures.

Writes DIR/bench.json (every figure, the hardware and the run's settings), DIR/table10.md (our
rows beside the paper's) and DIR/latency.png, and prints the table (`--json`: bench.json instead).
"""
from __future__ import annotations

import argparse
from dataclasses import dataclass
import json
import os
from pathlib import Path
import sys
from typing import Any

import yaml

from stereo_depth.presets import speed_preset
from weed_bag.errors import BagError
from weed_bag.reader import BagReader
from weed_bringup.pipeline import BACKENDS, node_parameter, overrides_from, pipeline_graph, PipelineOptions, PLAYER
from weed_eval.cpu_usage import CpuSampler, MACHINE, usage_between
from weed_eval.machine import cpu_model, load_average
from weed_eval.recorded_run import (CALC, CAMERA_TOPICS, DETECTOR, DISPARITY, first_receipt_by_stamp, frame_rate, LEFT,
                                    LEFT_INFO, measure, record_captures, TARGETS, WLS)
from weed_graph.config import GraphConfig, GraphConfigError
from weed_graph.supervisor import GraphRunner


@dataclass(frozen=True)
class Row:
    hardware: str
    model: str
    det_ms: float
    disparity_ms: float
    wls_ms: float
    calc_ms: float
    measured_fps: float | None = None   # frames completed per second in the run (ours with WLS; the paper gives none)

    @property
    def total_ms(self) -> float:
        return self.det_ms + self.disparity_ms + self.wls_ms + self.calc_ms

    @property
    def fps(self) -> float:
        return 1000.0 / self.total_ms

    def as_dict(self) -> dict[str, Any]:
        return {'hardware': self.hardware, 'model': self.model, 'det_ms': self.det_ms,
                'disparity_ms': self.disparity_ms, 'wls_ms': self.wls_ms, 'calc_ms': self.calc_ms,
                'total_ms': round(self.total_ms, 2), 'fps': round(self.fps, 2), 'measured_fps': self.measured_fps}


# The paper's Table 10 (RAFT-Stereo as the disparity stage), ms.
PAPER_ROWS = (
    Row('RTX 4060 (paper)', 'No WLS', 8.00, 168.40, 0.0, 1.12),
    Row('RTX 4060 (paper)', 'WLS', 8.00, 168.40, 7.85, 1.12),
    Row('EAT230 (paper)', 'No WLS', 19.60, 718.60, 0.0, 2.45),
    Row('EAT230 (paper)', 'WLS', 19.60, 718.60, 18.40, 2.45),
)


def parse_args(argv: list[str] | None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(prog='pipeline-bench', description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument('--bag', required=True, help='bag to replay (stereo images and camera_info)')
    parser.add_argument('--backend', choices=BACKENDS, default='sgbm', help='disparity backend')
    parser.add_argument('--output', required=True, help='output folder (the recorded bag and the reports)')
    parser.add_argument('--rate', type=float, default=1.0,
                        help="playback speed factor (default 1: the camera's rate; slower: nothing drops)")
    parser.add_argument('--loop', type=positive_int, default=1, metavar='N',
                        help='play the bag N times, each pass restamped as new frames (default 1)')
    parser.add_argument('--max-in-flight', type=positive_int, default=None, metavar='N',
                        help="the frame gate's max_in_flight (default: its own, 2; 1: a frame goes in only once "
                             'the one before is out)')
    parser.add_argument('--processing-scale', type=float, default=None,
                        help="the disparity node's processing_scale (default: its preset's, 1.0; 0.5 for the "
                             'shipped RAFT-Stereo weights on 1280x800, trained at 640x400)')
    parser.add_argument('--torch-threads', type=int, default=None,
                        help="torch CPU threads of the detector and of RAFT-Stereo (default: the nodes' own, 2); "
                             'the two run in parallel, so 2 each oversubscribe a 2-core CPU')
    parser.add_argument('--param', action='append', default=[], metavar='NODE.NAME=VALUE', type=node_parameter,
                        help="a node's parameter for this run, VALUE read as YAML (e.g. detector.base_refiner=none); "
                             'repeatable, over the options above')
    parser.add_argument('--drain', type=float, default=10.0,
                        help='seconds the graph keeps running after the last frame (default 10)')
    parser.add_argument('--json', action='store_true', help='print bench.json instead of the table')
    return parser.parse_args(argv)


def positive_int(text: str) -> int:
    value = int(text)
    if value < 1:
        raise argparse.ArgumentTypeError(f'must be 1 or more, got {value}')
    return value


# --- the run ------------------------------------------------------------------------------------
def bench_graph(args: argparse.Namespace, output: Path) -> GraphConfig:
    overrides: dict[str, dict[str, Any]] = {'detector': {}, 'disparity': {}, 'frame_gate': {}}
    if args.max_in_flight is not None:
        overrides['frame_gate']['max_in_flight'] = args.max_in_flight
    if args.processing_scale is not None:
        overrides['disparity']['processing_scale'] = args.processing_scale
    if args.torch_threads is not None:
        overrides['detector']['threads'] = overrides['disparity']['threads'] = args.torch_threads
    overrides_from(args.param, overrides)
    graph = pipeline_graph(PipelineOptions(output=output, bag=Path(args.bag), rate=args.rate, backend=args.backend,
                                           lossless=False, overrides=overrides, wall_clock=True,
                                           record_images=False))
    # The player's own --hold comes first in its arguments; argparse takes the last one given.
    graph.node(PLAYER).arguments += ['--hold', str(args.drain), '--topics', *CAMERA_TOPICS]
    if args.loop > 1:
        graph.node(PLAYER).arguments += ['--loop', '--passes', str(args.loop)]
    record_captures(graph)
    return graph


def image_size(input_bag: BagReader) -> tuple[int, int]:
    from rclpy.serialization import deserialize_message
    from sensor_msgs.msg import CameraInfo

    info = deserialize_message(next(input_bag.messages([LEFT_INFO])).data, CameraInfo)
    return info.width, info.height


def our_rows(figures: dict[str, Any], label: str) -> list[Row]:
    stages = figures['stages_median_ms']
    with_wls = Row(label, 'WLS', stages[DETECTOR.column], stages[DISPARITY.column], stages[WLS.column],
                   stages[CALC.column], figures['throughput']['frames_per_s'])
    return [Row(label, 'No WLS (same run, WLS time left out)', with_wls.det_ms, with_wls.disparity_ms, 0.0,
                with_wls.calc_ms), with_wls]


def configured(graph: GraphConfig, node: str, package: str, config: str, name: str) -> Any:
    """A node parameter's value in this run: the graph's override, else its package config's default."""
    if name in graph.node(node).parameters:
        return graph.node(node).parameters[name]
    from ament_index_python.packages import get_package_share_directory

    path = Path(get_package_share_directory(package)) / 'config' / config
    return yaml.safe_load(path.read_text())[node]['ros__parameters'].get(name)


def settings(args: argparse.Namespace, graph: GraphConfig, input_bag: BagReader) -> dict[str, Any]:
    width, height = image_size(input_bag)
    disparity = {name: configured(graph, 'disparity', 'stereo_depth', 'disparity.yaml', name)
                 for name in ('backend', 'preset', 'processing_scale', 'iterations')}
    # What the node runs: its preset with the settings given explicitly (0 = the preset's).
    preset = speed_preset(disparity['backend'], disparity['preset'] or '').with_overrides(
        disparity['processing_scale'] or 0.0, disparity['iterations'] or 0)
    disparity.update(preset=preset.name, processing_scale=preset.processing_scale, iterations=preset.iterations)
    if args.backend != 'raft':
        del disparity['iterations']
    gate = {name: configured(graph, 'frame_gate', 'weed_bringup', 'frame_gate.yaml', name)
            for name in ('max_in_flight', 'wait_for_first_stages')}
    return {
        'bag': str(input_bag.path), 'image_size': [width, height], 'rate': args.rate, 'passes': args.loop,
        'frame_gate': gate,
        'bag_frame_rate_fps': frame_rate([m.log_time_ns for m in input_bag.messages([LEFT])]),
        'backend': args.backend, 'disparity': disparity, 'drain_s': args.drain,
        'hardware': {
            'cpu': cpu_model(), 'cores': os.cpu_count(),
            'torch_threads': {'detector': configured(graph, 'detector', 'weed_detector', 'detector.yaml', 'threads'),
                              'disparity': configured(graph, 'disparity', 'stereo_depth', 'disparity.yaml',
                                                      'threads')},
            # Other work on the machine slows every stage: the load beside the run says how much there was.
            'load_average_1min_at_start': load_average(),
        },
    }


def hardware_label(report: dict[str, Any]) -> str:
    width, height = report['image_size']
    return (f"this CPU ({report['hardware']['cores']} cores, {report['backend'].upper()} {width}x{height}, "
            f"rate {report['rate']:g}, max in flight {report['frame_gate']['max_in_flight']})")


# --- outputs --------------------------------------------------------------------------------------
def table_lines(rows: list[Row]) -> list[str]:
    lines = ['| hardware | model | Det. (ms) | disparity (ms) | WLS (ms) | Calc. (ms) | Total (ms) | '
             "FPS = 1000 / Total (the paper's) | measured throughput (frames/s) |",
             '| --- | --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: |']
    lines += [f'| {r.hardware} | {r.model} | {r.det_ms:.2f} | {r.disparity_ms:.2f} | {r.wls_ms:.2f} | '
              f'{r.calc_ms:.2f} | {r.total_ms:.2f} | {r.fps:.2f} | {fps_text(r.measured_fps)} |' for r in rows]
    return lines


def throughput_and_latency_lines(report: dict[str, Any]) -> list[str]:
    """The two figures of a run, apart: how many frames a second come out, and how old each is when it does."""
    throughput, e2e, trend = report['throughput'], report['end_to_end_ms'], report['latency_trend']
    return [
        f"- Throughput: {fps_text(throughput['frames_per_s'])} frames/s ({throughput['measured_as']}: "
        f"{throughput['frames_completed']} frames over {throughput['seconds']:.1f} s)",
        f"- End-to-end latency ({e2e['measured_as']}): median {e2e['median']:.1f} ms, max {e2e['max']:.1f} ms "
        f"over {e2e['frames']} frames",
        f'- Latency over the run: {growth(trend)}',
    ]


def unseen(frames: dict[str, Any]) -> str:
    missed = frames['sent_by_the_player'] - frames['played']
    return f' ({missed} more that the recorder missed and the figures leave out)' if missed else ''


def overhead_lines(report: dict[str, Any]) -> list[str]:
    frames, overhead = report['frames'], report['transport_overhead']
    per_stage = ', '.join(f'{topic} {count}' for topic, count in frames['reached_each_stage'].items())
    return [
        f'- Critical path, max(Det., disparity) + WLS + Calc. (detector and disparity run in parallel '
        f"processes): {report['critical_path_ms']:.1f} ms",
        f"- Transport overhead, end-to-end median - critical path: {overhead['ms']:.1f} ms "
        f"({overhead['percent_of_end_to_end']:.1f} % of end-to-end)",
        "- Per segment, between the recorder's receipts (median over the frames; in parentheses what it adds to "
        "its stage's compute; per frame the last three add up to its end-to-end latency):",
        *(f"  - {name}: {v['median_ms']:.1f} ms ({v['beyond_compute_ms']:+.1f})"
          for name, v in report['segments'].items()),
        f"- Frames: {frames['played']} played{unseen(frames)}, {frames['reached_targets']} reached {TARGETS}, "
        f"{frames['dropped']} dropped (reached each stage: {per_stage}; {frames['detected_with_disparity']} had "
        f"detections and disparity, {frames['lost_pairing_at_wls']} of them lost in the WLS node's stamp pairing)",
        f"- Rate: {fps_text(report['input_rate_fps'])} frames/s in (bag rate x {report['rate']:g}, "
        f"{report['passes']} pass(es) of the bag), {fps_text(report['throughput']['frames_per_s'])} frames/s out",
    ]


def growth(trend: dict[str, Any]) -> str:
    if trend['grew'] is None:
        return trend['note']
    verdict = ('grew by more than a critical path: frames queued' if trend['grew'] else
               'did not grow by more than a critical path: no frames queued')
    return (f"median of the first third {trend['first_third_median_ms']:.1f} ms, of the last third "
            f"{trend['last_third_median_ms']:.1f} ms; {verdict}")


def fps_text(value: float | None) -> str:
    return 'n/a' if value is None else f'{value:.2f}'


def cpu_figures(samples: dict, recorded: BagReader, cores: int) -> dict[str, Any]:
    """Each node's CPU from its first frame out to its last: share of one core, and ms per frame out."""
    out = sorted(first_receipt_by_stamp(recorded, TARGETS).values())
    if len(out) < 2:
        return {}
    span_s, intervals = (out[-1] - out[0]) / 1e9, len(out) - 1
    used = usage_between(samples, out[0], out[-1])
    machine = used.pop(MACHINE, 0.0)
    graph = sum(used.values())
    return {
        'span_s': round(span_s, 3), 'cores': cores,
        'graph_cores_busy': round(graph / span_s, 3), 'machine_cores_busy': round(machine / span_s, 3),
        'graph_ms_per_frame_out': round(1000 * graph / intervals, 1),
        'nodes': {node: {'share_of_a_core': round(cpu_s / span_s, 3),
                         'ms_per_frame_out': round(1000 * cpu_s / intervals, 1)}
                  for node, cpu_s in sorted(used.items(), key=lambda item: -item[1])},
        'measured_as': "user + system CPU time of each node's process (/proc), between the recorder's receipts of "
                       'the first and the last /weeds/targets',
    }


def cpu_lines(report: dict[str, Any]) -> list[str]:
    cpu = report.get('cpu')
    if not cpu:
        return []
    nodes = ', '.join(f"{node} {100 * v['share_of_a_core']:.0f} %" for node, v in cpu['nodes'].items()
                      if v['share_of_a_core'] >= 0.005)
    return [f"- CPU from the first frame out to the last ({cpu['span_s']:.1f} s): the graph's nodes kept "
            f"{cpu['graph_cores_busy']:.2f} of {cpu['cores']} cores busy "
            f"({cpu['graph_ms_per_frame_out']:.0f} ms of CPU per frame out), the whole machine "
            f"{cpu['machine_cores_busy']:.2f}; per node, in shares of one core: {nodes}"]


def markdown(report: dict[str, Any], ours: list[Row]) -> str:
    hardware = report['hardware']
    lines = [
        f"### Table 10, per-stage times (ms), beside the paper's: {report['backend'].upper()} on "
        f"{hardware['cpu']}, {hardware['cores']} cores (load average {hardware['load_average_1min_at_start']:g} "
        f"at the start, {hardware['load_average_1min_at_end']:g} at the end)",
        '',
        *table_lines([*PAPER_ROWS, *ours]),
        '',
        "Stage times: each node's median compute time over its last frames (its /diagnostics); Total = their "
        'sum, FPS = 1000 / Total as the paper defines it (a rate only if one frame at a time went through the '
        'stages one after another). Measured throughput: frames completed per second in this run (the graph '
        "ran with WLS). The paper's disparity stage is RAFT-Stereo. Our \"No WLS\" row is the same run's stage "
        'times without WLS.',
        '',
        f"Frame gate: at most {report['frame_gate']['max_in_flight']} frame(s) in flight"
        + (', each admitted once detector and disparity are free.' if report['frame_gate']['wait_for_first_stages']
           else '.'),
        '',
        *throughput_and_latency_lines(report),
        '',
        *overhead_lines(report),
        *cpu_lines(report),
    ]
    return '\n'.join(lines) + '\n'


def plot(report: dict[str, Any], path: Path) -> None:
    """Per-frame end-to-end latency over the run against the critical path, and the stage medians stacked."""
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    capture_s = [frame['capture_s'] for frame in report['per_frame']]
    latencies = [frame['latency_ms'] for frame in report['per_frame']]
    critical = report['critical_path_ms']
    stages = report['stages_median_ms']
    figure, (over_run, stacked) = plt.subplots(1, 2, figsize=(11, 4), gridspec_kw={'width_ratios': [2, 1]})
    over_run.plot(capture_s, latencies, 'o-', label='end-to-end (capture to /weeds/targets)')
    dropped = report['dropped_capture_s']
    if dropped:
        over_run.plot(dropped, [0] * len(dropped), 'x', color='tab:gray', clip_on=False, label='dropped frame')
    over_run.axhline(critical, color='tab:red', linestyle='--', label=f'critical path compute {critical:.0f} ms')
    over_run.set(xlabel="capture time (s from the bag's first frame)", ylabel='ms',
                 ylim=(0, 1.3 * max(*latencies, critical)),
                 title=f"{report['backend'].upper()}, rate {report['rate']:g}: "
                       f"{fps_text(report['throughput']['frames_per_s'])} frames/s out")
    over_run.legend(loc='best', fontsize='small')
    parallel = max(stages[DETECTOR.column], stages[DISPARITY.column])
    parts = [(f'max(Det., disparity) {parallel:.0f}', parallel), (f'WLS {stages[WLS.column]:.0f}', stages[WLS.column]),
             (f'Calc. {stages[CALC.column]:.1f}', stages[CALC.column])]
    bottom = 0.0
    for label, value in parts:
        stacked.bar(0, value, bottom=bottom, label=label)
        bottom += value
    stacked.bar(1, report['end_to_end_ms']['median'], color='tab:gray', label='end-to-end median')
    stacked.set_xticks([0, 1], ['critical path', 'end-to-end'])
    stacked.set(ylabel='ms', ylim=(0, 1.5 * max(bottom, report['end_to_end_ms']['median'])),
                title='stage medians vs end-to-end')
    stacked.legend(fontsize='small')
    figure.tight_layout()
    figure.savefig(path, dpi=100)
    plt.close(figure)


def write_outputs(report: dict[str, Any], ours: list[Row], output: Path) -> str:
    (output / 'bench.json').write_text(json.dumps(report, indent=2) + '\n')
    table = markdown(report, ours)
    (output / 'table10.md').write_text(table)
    plot(report, output / 'latency.png')
    return table


def main(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    output = Path(args.output)
    try:
        input_bag = BagReader(args.bag)
        input_bag.check_topics(CAMERA_TOPICS)
    except BagError as exc:
        print(f'pipeline-bench: error: {exc}', file=sys.stderr)
        return 1
    output.mkdir(parents=True, exist_ok=True)
    try:
        graph = bench_graph(args, output)
    except GraphConfigError as exc:
        print(f'pipeline-bench: error: {exc}', file=sys.stderr)
        return 2
    report = settings(args, graph, input_bag)
    print(f'pipeline-bench: {args.bag}, {input_bag.topics[LEFT].message_count} frames x {args.loop} pass(es) at rate '
          f'{args.rate:g}, '
          f'{args.backend}: running the graph (its nodes log below)', flush=True)
    runner = GraphRunner(graph)
    sampler = CpuSampler(runner.pids).start()
    status = runner.run()
    sampler.stop()
    report['hardware']['load_average_1min_at_end'] = load_average()
    print(f'pipeline-bench: graph done (status {status}); reading {output / "bag"}', flush=True)
    try:
        recorded = BagReader(output / 'bag')
        report.update(measure(recorded, played=input_bag.topics[LEFT].message_count * args.loop))
    except BagError as exc:
        print(f'pipeline-bench: error: {exc}', file=sys.stderr)
        return status or 1
    report['throughput'] = {
        'frames_per_s': report.pop('output_rate_fps'), 'frames_completed': report['frames']['reached_targets'],
        'seconds': report.pop('completions_span_s'),
        'measured_as': "(frames completed - 1) / time from the first to the last /weeds/targets, the recorder's "
                       'receipt times'}
    report['cpu'] = cpu_figures(sampler.samples, recorded, report['hardware']['cores'])
    ours = our_rows(report, hardware_label(report))
    report['table10'] = [row.as_dict() for row in ours]
    table = write_outputs(report, ours, output)
    print(json.dumps(report, indent=2) if args.json else table)
    print(f'pipeline-bench: wrote {output}/bench.json, table10.md, latency.png')
    return status


def entry_point() -> None:
    sys.exit(main())
